"""Progress of long work on stderr, through ``tqdm``: the one progress reporter of urhrc.

    rep = Reporter("urhrc tune", quiet=a.quiet)
    with rep:                                    # a heartbeat runs while inside
        with rep.stage("compiling the closed-loop rollout"):
            ...                                  # a ticking "elapsed" line (a terminal) / a line every 2 s
        with rep.bar(10, "tuning") as bar:       # a bar with its ETA
            bar.update(1, loss=0.41)
        rep.say("done")

On a terminal a stage is a tqdm status line with its elapsed time, and a :meth:`Reporter.bar` a
tqdm bar with rate and ETA. On a pipe or a file (CI logs, tests) tqdm's carriage returns would be
noise, so a stage prints its line once and repeats it with its elapsed time whenever nothing was
printed for ``every`` seconds, and a bar prints ``k/n, elapsed, eta`` at most every ``every``
seconds. Lines go through ``tqdm.write`` so they never tear a bar. XLA releases the GIL while it
compiles, so the heartbeat keeps ticking. Host-side only; imports nothing of urhrc.
"""
from __future__ import annotations

import sys
import threading
import time
from contextlib import contextmanager

from tqdm import tqdm

__all__ = ["Reporter", "Bar"]


def _tty(stream) -> bool:
    try:
        return bool(stream.isatty())
    except (AttributeError, ValueError):
        return False


class Bar:
    """A counted loop's progress (``total`` steps) with its ETA; a context manager.

    ``update(k=1, **post)`` advances it, ``post`` (``loss=0.41``) is shown beside it. ``enabled=False``:
    silent. A terminal gets a tqdm bar; a pipe a plain line at most every ``every`` s.
    """

    def __init__(self, total: int, desc: str = "", stream=None, enabled: bool = True, every: float = 2.0):
        self.total, self.desc, self.n = int(total), desc, 0
        self.stream = sys.stderr if stream is None else stream
        self.enabled, self.every = enabled, float(every)
        self.t0 = self._last = time.perf_counter()
        self.post = ""
        self._bar = (tqdm(total=self.total, desc=desc, file=self.stream, dynamic_ncols=True, leave=True)
                     if enabled and _tty(self.stream) else None)

    def update(self, k: int = 1, **post):
        self.n += k
        if post:
            self.post = " ".join(f"{a}={b:.4g}" if isinstance(b, float) else f"{a}={b}" for a, b in post.items())
        if not self.enabled:
            return
        if self._bar is not None:
            if post:
                self._bar.set_postfix_str(self.post, refresh=False)
            self._bar.update(k)
            return
        now = time.perf_counter()
        if now - self._last >= self.every or self.n >= self.total:
            el = now - self.t0
            eta = el * (self.total - self.n) / self.n if self.n else float("nan")
            print(f"{self.desc}: {self.n}/{self.total}, {el:.1f} s, eta {eta:.1f} s {self.post}".rstrip(),
                  file=self.stream, flush=True)
            self._last = now

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        if self._bar is not None:
            self._bar.close()
        return False


class Reporter:
    """stderr progress of one command (see the module docstring); ``quiet=True`` prints nothing."""

    def __init__(self, prog: str, quiet: bool = False, every: float = 2.0, stream=None):
        self.prog, self.quiet, self.every = prog, quiet, float(every)
        self.stream = stream
        self._status, self._t_status, self._line = None, 0.0, None
        self._last = time.perf_counter()
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread = None

    @property
    def _out(self):
        return self.stream or sys.stderr

    def say(self, msg: str):
        """One line ``<prog>: msg`` on stderr (flushed; above a running status line)."""
        if self.quiet:
            return
        with self._lock:
            tqdm.write(f"{self.prog}: {msg}", file=self._out)
            self._out.flush()
            self._last = time.perf_counter()

    def bar(self, total: int, desc: str, enabled: bool = True) -> Bar:
        """A :class:`Bar` of ``total`` steps named ``<prog>: desc`` (silent when quiet)."""
        return Bar(total, f"{self.prog}: {desc}", stream=self._out, enabled=enabled and not self.quiet,
                   every=self.every)

    def _open_status(self, what):
        if not self.quiet and _tty(self._out):
            self._line = tqdm(total=None, desc=f"{self.prog}: {what}", file=self._out, leave=False,
                              bar_format="{desc} ({elapsed})")
        else:
            self.say(f"{what} ...")

    def _close_status(self):
        if self._line is not None:
            self._line.close()
            self._line = None

    def begin(self, what: str, announce: bool = True):
        """Start stage ``what`` (ending the one running, if any): for callers that cannot use
        :meth:`stage` as a context manager. ``announce=False``: no line now (the heartbeat still
        shows it if it takes longer than ``every``)."""
        self._close_status()
        self._status, self._t_status = what, time.perf_counter()
        if announce:
            self._open_status(what)
        else:
            self._last = self._t_status

    def end(self):
        """End the stage started by :meth:`begin`."""
        self._close_status()
        self._status = None

    @contextmanager
    def stage(self, what: str, done: bool = True):
        """Announce ``what``; its elapsed time ticks while it runs; ``done in X s`` at the end."""
        prev = (self._status, self._t_status)
        t0 = time.perf_counter()
        self._close_status()
        self._status, self._t_status = what, t0
        self._open_status(what)
        try:
            yield
        finally:
            self._close_status()
            self._status, self._t_status = prev
        if done:
            self.say(f"{what}: done in {time.perf_counter() - t0:.1f} s")

    def _beat(self):
        while not self._stop.wait(0.25):
            if self._status is None:
                continue
            if self._line is not None:
                self._line.refresh()
            elif time.perf_counter() - self._last >= self.every:
                self.say(f"{self._status} ({time.perf_counter() - self._t_status:.0f} s)")

    def __enter__(self):
        if not self.quiet:
            self._stop.clear()
            self._thread = threading.Thread(target=self._beat, daemon=True)
            self._thread.start()
        return self

    def __exit__(self, *exc):
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=1.0)
            self._thread = None
        self._close_status()
        return False
