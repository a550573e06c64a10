"""Append-only session log in urhrc.io's ur_rtde-style CSV (readable by ``urhrc.io.load``).

Layout: a ``# urhrc: {json}`` line (robot, meta, label columns), the column header, one
row per cycle: ``timestamp, actual_q_k, actual_qd_k, actual_current_k, actual_TCP_force_k``
then labels ``label_r_k, label_r_norm, label_contact, label_link, label_moving,
label_qd_cmd_k`` (command sent), ``label_reason`` (runtime code, see
:data:`urhrc.runtime.safety.REASONS`), ``label_step_reason``, ``label_stopped``,
``label_wrench_valid``, ``label_t_meas`` (the measurement's own time stamp, as received),
``label_p_k`` (flange position of the model [m]) and ``label_compute_us``.

Each row goes to the file with one ``os.write`` on an ``O_APPEND`` descriptor (a killed
process leaves whole rows; the kernel keeps them), rows are batched ``flush_every`` cycles
at most, and ``os.fsync`` runs every ``fsync_every`` cycles (power loss costs at most that), in a
background thread: an fsync can block for milliseconds (6.8 ms seen on the development VM), longer
than a 2 ms cycle, and it releases the GIL, so the control thread only pays the ``os.write``.
``timestamp`` is kept non-decreasing and the measurement columns finite (a non-finite value
is replaced by the last logged one; the row's reason says why), so the file always loads.
"""
from __future__ import annotations

import json
import os
import threading
from pathlib import Path

import numpy as np

_MAGIC = "# urhrc:"


class SessionLog:
    """Write one row per cycle; ``close()`` (or the context manager) flushes and syncs."""

    def __init__(self, path, n: int = 6, robot: str = "unknown", meta: dict | None = None,
                 flush_every: int = 1, fsync_every: int = 50):
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.n = n
        self.flush_every, self.fsync_every = max(1, int(flush_every)), max(1, int(fsync_every))
        cols = ["timestamp"] + [f"{p}_{k}" for p in ("actual_q", "actual_qd", "actual_current") for k in range(n)]
        cols += [f"actual_TCP_force_{k}" for k in range(6)]
        self.labels = [("r", "<f8", n), ("r_norm", "<f8", 0), ("contact", "|i1", 0), ("link", "<i4", 0),
                       ("moving", "|i1", 0), ("qd_cmd", "<f8", n), ("reason", "<i4", 0),
                       ("step_reason", "<i4", 0), ("stopped", "|i1", 0), ("wrench_valid", "|i1", 0),
                       ("t_meas", "<f8", 0), ("p", "<f8", 3), ("compute_us", "<f8", 0)]
        spec = {}
        for name, dt, w in self.labels:
            c = [f"label_{name}_{k}" for k in range(w)] if w else [f"label_{name}"]
            spec[name] = {"columns": c, "dtype": dt, "shape": [w] if w else []}
            cols += c
        self.columns = cols
        header = {"format": "urhrc-csv", "version": 1, "robot": robot, "n_joints": n,
                  "meta": dict(meta or {}, format="rtde_csv", writer="urhrc.runtime"), "labels": spec}
        self.fd = os.open(self.path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC | os.O_APPEND, 0o644)
        os.write(self.fd, (_MAGIC + " " + json.dumps(header, separators=(",", ":")) + "\n"
                           + ",".join(cols) + "\n").encode())
        os.fsync(self.fd)
        self._buf = []
        self.rows = 0
        self._last_t = -np.inf
        self._last = None
        self._sync_wanted = threading.Event()
        self._closing = False
        self._sync_error = None
        self._syncer = threading.Thread(target=self._sync_loop, name="urhrc-log-fsync", daemon=True)
        self._syncer.start()

    def _sync_loop(self):
        while True:
            self._sync_wanted.wait()
            self._sync_wanted.clear()
            if self._closing:
                return
            try:
                os.fsync(self.fd)
            except OSError as exc:           # reported by the next row() / close()
                self._sync_error = exc
                return

    def row(self, meas, info: dict, cmd, reason: int, stopped: bool, compute_us: float = 0.0):
        """Append one cycle (``meas`` a Measurement, ``info`` the unpacked step output)."""
        n = self.n
        t = float(np.asarray(meas.t))
        t_log = t if np.isfinite(t) and t >= self._last_t else (self._last_t if np.isfinite(self._last_t) else 0.0)
        self._last_t = t_log
        vals = np.concatenate([np.ravel(np.asarray(x, float)) for x in (meas.q, meas.qd, meas.current, meas.wrench)])
        if self._last is None:
            self._last = np.zeros_like(vals)
        bad = ~np.isfinite(vals)
        if bad.any():
            vals = np.where(bad, self._last, vals)
        self._last = vals
        r = info.get("r", np.zeros(n))
        parts = [repr(t_log)] + [repr(x) for x in vals.tolist()]
        parts += [repr(float(x)) for x in np.ravel(r)]
        parts += [repr(float(info.get("r_norm", 0.0))), str(int(bool(info.get("contact", False)))),
                  str(int(info.get("link", 0))), str(int(bool(info.get("moving", False))))]
        parts += [repr(float(x)) for x in np.ravel(cmd)]
        parts += [str(int(reason)), str(int(info.get("reason", 0))), str(int(bool(stopped))),
                  str(int(bool(np.asarray(meas.wrench_valid)))), repr(t)]
        parts += [repr(float(x)) for x in np.ravel(info.get("p", np.zeros(3)))] + [repr(float(compute_us))]
        self._buf.append(",".join(parts) + "\n")
        self.rows += 1
        if len(self._buf) >= self.flush_every:
            self.flush()
        if self.rows % self.fsync_every == 0:
            if self._sync_error is not None:
                raise OSError(f"session log '{self.path}': fsync failed ({self._sync_error}); the disk may be "
                              "full or gone: the rows so far are in the file") from self._sync_error
            self._sync_wanted.set()           # the background thread syncs; this one does not wait

    def flush(self):
        if self._buf:
            os.write(self.fd, "".join(self._buf).encode())
            self._buf = []

    def close(self):
        if self.fd is None:
            return
        self.flush()
        self._closing = True
        self._sync_wanted.set()
        self._syncer.join()
        os.fsync(self.fd)
        os.close(self.fd)
        self.fd = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
