"""Ctrl-C (SIGINT) at any moment of a command ends it cleanly: exit 130, no traceback, no crash,
and a session log that is either absent or loads (urhrc._interrupt).

The processes run side by side (the blind offsets end at their offset), so the whole file takes
about as long as one ``urhrc run --duration 3``. ``urhrc run`` re-executes itself with mimalloc
preloaded (urhrc.runtime.malloc): the same process id, so the signal reaches it; a Ctrl-C during
the exec waits, blocked, for the new process's handler.
"""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from urhrc import io
from urhrc.runtime import safety as sf

pytestmark = pytest.mark.slow       # urhrc run/demo as subprocesses, compiling without the shared cache

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def _spawn(args, cwd):
    from conftest import NO_CACHE_ENV           # the offsets aim into compilation: no shared cache
    env = dict(NO_CACHE_ENV)
    env.pop("URHRC_MALLOC_REEXEC", None)
    env.pop("URHRC_MALLOC", None)
    return subprocess.Popen([sys.executable, "-m", "urhrc", *args], cwd=cwd, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env=env)


def _rows(path):
    try:
        with open(path, "rb") as fh:
            return max(fh.read().count(b"\n") - 2, 0)      # the JSON line, the column header
    except OSError:
        return 0


def _check_log(path):
    """Absent, or loads (returns the Dataset or None)."""
    if not os.path.exists(path):
        return None
    return io.load(path)


def _in_urhrc(pid) -> bool:
    """The process runs urhrc's code (numpy is mapped: the interpreter's own start-up, where
    Python itself turns a SIGINT into a traceback before any urhrc code can run, is over)."""
    try:
        with open(f"/proc/{pid}/maps") as fh:
            return "_multiarray_umath" in fh.read()
    except OSError:
        return False


def _reexecuted(pid) -> bool:
    """``urhrc run`` has re-executed itself (the new image's environment has the marker)."""
    try:
        with open(f"/proc/{pid}/environ", "rb") as fh:
            return b"URHRC_MALLOC_REEXEC=1" in fh.read()
    except OSError:
        return False


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
def test_ctrl_c_at_any_moment_exits_130_cleanly(tmp_path):
    """SIGINT at several moments: as ``urhrc run`` re-executes itself, 0 / 0.7 / 1.5 / 2.5 / 4 s after it runs
    urhrc's code (imports, export, XLA compilation), in the control loop (20 rows logged), and
    in ``urhrc demo`` and ``urhrc export``. Offsets count from the moment urhrc's code runs."""
    cases = {}                 # name -> (Popen, folder, trigger, offset [s] after the trigger)
    runs = [("exec", 0.0), ("code", 0.0), ("code", 1.5), ("code", 4.0), ("loop", 0.0),
            ("code", 0.7), ("code", 2.5)]             # start-up again, at other moments of the imports/compile
    for trig, off in runs:
        d = tmp_path / f"run_{trig}_{off:g}"
        d.mkdir()
        cases[f"run@{trig}+{off:g}s"] = (_spawn(["run", "--duration", "3", "--out", str(d)], d), d, trig, off)
    for args, off in ((["demo", "--duration", "5"], 0.5), (["export", "--out", "step.urhrc"], 1.5)):
        d = tmp_path / args[0]
        d.mkdir()
        cases[f"{args[0]}@code+{off:g}s"] = (_spawn(args, d), d, "code", off)
    t0 = time.monotonic()
    fired_at, signalled = {}, set()
    pending = dict(cases)
    while pending and time.monotonic() - t0 < 150:
        for name, (p, d, trig, off) in list(pending.items()):
            if p.poll() is not None:
                del pending[name]
                continue
            if name not in fired_at:
                hit = {"exec": _reexecuted, "code": _in_urhrc}.get(trig, lambda pid: _rows(d / "session.csv") >= 20)
                if hit(p.pid):
                    fired_at[name] = time.monotonic()
            if name in fired_at and time.monotonic() >= fired_at[name] + off:
                p.send_signal(signal.SIGINT)
                signalled.add(name)
                del pending[name]
        time.sleep(0.005)
    results = {}
    for name, (p, d, trig, off) in cases.items():
        try:
            out, err = p.communicate(timeout=max(5.0, 180 - (time.monotonic() - t0)))
        except subprocess.TimeoutExpired:
            p.kill()
            out, err = p.communicate()
            raise AssertionError(f"{name}: still running after SIGINT\n{err[-2000:]}")
        results[name] = (p.returncode, out, err)
    assert {"run@loop+0s", "run@exec+0s", "run@code+0s"} <= signalled, {k: v[0] for k, v in results.items()}
    for name, (rc, out, err) in results.items():
        assert "Traceback" not in err and "Segmentation" not in err and "Fatal Python error" not in err, (name, err)
        if name in signalled:
            assert rc == 130, (name, rc, out, err[-2000:])
        else:                                       # it had ended before its offset (a fast machine)
            assert rc == 0, (name, rc, err[-2000:])
        if name.startswith("run@"):
            _check_log(cases[name][1] / "session.csv")
    # the loop was wound down, not killed: the log holds the stop and ends at rest
    ds = _check_log(cases["run@loop+0s"][1] / "session.csv")
    rc, out, err = results["run@loop+0s"]
    assert "STOP: stop requested" in out, out
    lab = ds.labels
    assert ds.n_samples >= 21 and lab["reason"][0] == sf.INIT
    first = int(np.argmax(lab["stopped"] > 0))
    assert first > 0 and lab["reason"][first] == sf.USER_STOP and (lab["stopped"][first:] == 1).all()
    np.testing.assert_array_equal(lab["qd_cmd"][-1], 0.0)


def test_library_use_keeps_keyboard_interrupt():
    """Imported as a library (not the urhrc command), urhrc leaves SIGINT to Python. The child
    starts with SIGINT at its default, as from a terminal (a suite started in the background by a
    non-interactive shell inherits SIGINT ignored, which Python then keeps)."""
    code = ("import signal, urhrc\n"
            "print(signal.getsignal(signal.SIGINT) is signal.default_int_handler)\n")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, cwd=REPO,
                       preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    assert r.stdout.strip() == "True", r.stderr[-2000:]


@pytest.mark.parametrize("argv0, orig, want", [
    ("/usr/bin/urhrc", ["python", "/usr/bin/urhrc", "run"], True),
    ("-m", ["python", "-m", "urhrc", "run"], True),
    ("-m", ["python", "-X", "importtime", "-m", "urhrc"], True),
    ("-m", ["python", "-m", "urhrc.commands.run"], False),
    ("-c", ["python", "-c", "import urhrc"], False),
    ("/x/pytest", ["python", "/x/pytest", "-q"], False),
])
def test_is_command(monkeypatch, argv0, orig, want):
    from urhrc import _interrupt
    monkeypatch.setattr(sys, "argv", [argv0])
    monkeypatch.setattr(sys, "orig_argv", orig)
    assert _interrupt.is_command() is want


def _env_blocks_signals() -> bool:
    try:
        return subprocess.run(["env", "--block-signal=INT", "true"], capture_output=True, timeout=10).returncode == 0
    except (OSError, subprocess.SubprocessError):
        return False


@pytest.mark.skipif(not sys.platform.startswith("linux") or not _env_blocks_signals(),
                    reason="needs GNU env --block-signal (coreutils >= 8.31)")
def test_ctrl_c_in_the_interpreter_start_up_with_the_signal_blocked():
    """The README's way round Python's own start-up: started with SIGINT blocked, a Ctrl-C at
    5 / 15 / 30 ms (before any urhrc code runs; without the block Python itself prints a traceback
    there) waits until urhrc's handler is in, which unblocks it: exit 130, nothing on stderr."""
    from conftest import NO_CACHE_ENV
    procs = []
    for off in (0.005, 0.015, 0.03):
        p = subprocess.Popen(["env", "--block-signal=INT", sys.executable, "-m", "urhrc", "demo", "--duration", "1"],
                             cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=dict(NO_CACHE_ENV))
        time.sleep(off)
        p.send_signal(signal.SIGINT)
        procs.append((off, p))
    for off, p in procs:
        out, err = p.communicate(timeout=120)
        assert p.returncode == 130 and "Traceback" not in err and "Fatal" not in err, (off, p.returncode, err[-1500:])
