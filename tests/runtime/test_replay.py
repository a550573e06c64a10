"""Replay (``urhrc run --robot replay://FILE``): a plain recording replays from its first row, a
rate mismatch is refused, and the session log goes to the output folder (issue 15 item 4)."""
from __future__ import annotations

import os

import numpy as np
import pytest

import urhrc
from urhrc import io
from urhrc.io import ur10e_real_dir
from urhrc.runtime import Loop, ReplayBackend, export_step, load_step, save_step
from urhrc.commands.run import _default_log

RATE = 100.0                              # the rate of the real UR10e logs
PUSH = ur10e_real_dir() / "collision" / "ur-20_01_22-push_pose_1.csv"


@pytest.fixture(scope="module")
def step100(tmp_path_factory):
    path = tmp_path_factory.mktemp("step") / "ur10e_100hz.urhrc"
    with pytest.warns(UserWarning, match="not a UR rate"):
        save_step(export_step("ur10e", None, RATE), path)
    return load_step(path), path


def _recording(tmp_path, n=60, rate=RATE, t0=200.533):
    """A plain ur_rtde-style CSV (no urhrc header) of a UR10e at rest: gravity currents, no wrench."""
    robot = urhrc.ur10e()
    q = np.array([-0.28, -1.95, -1.67, -1.53, 0.99, 0.39])
    cur = np.asarray(urhrc.motor_currents(robot, q, np.zeros(6), np.zeros(6)))
    rng = np.random.default_rng(0)
    ds = io.Dataset(t=t0 + np.arange(n) / rate, q=np.tile(q, (n, 1)) + 1e-5 * rng.normal(size=(n, 6)),
                    qd=np.zeros((n, 6)), current=np.tile(cur, (n, 1)) + 0.01 * rng.normal(size=(n, 6)),
                    robot="ur10e")
    path = tmp_path / "plain.csv"
    io.save(ds, path, write_meta=False)
    return path


def _replay(step, path, log):
    with pytest.warns(UserWarning, match="no F/T wrench"):
        be = ReplayBackend(path, rate=step.rate)
    s = Loop(step, be, log=log).run()
    return be, s


def test_plain_recording_replays_every_row(step100, tmp_path):
    """Row 0 initialises the step, rows 1.. are the cycles: the session log's measurement time
    stamps are the file's own, each once, and no stop (it used to stop at once: stale time stamp)."""
    st, _ = step100
    path = _recording(tmp_path)
    be, s = _replay(st, path, tmp_path / "session.csv")
    want_t = io.load(path).t
    assert s.stop_reason == 0, s.stop_text
    assert s.cycles == len(want_t) - 1 and len(be.commands) == s.cycles + 1     # + the closing stop
    out = io.load(tmp_path / "session.csv")
    np.testing.assert_array_equal(out.labels["t_meas"], want_t)
    assert (out.labels["reason"][1:] == 0).all()
    np.testing.assert_array_equal(out.q, io.load(path).q)


def test_rate_mismatch_is_refused(tmp_path):
    path = _recording(tmp_path, n=20)
    with pytest.warns(UserWarning, match="no F/T wrench"):
        with pytest.raises(ValueError, match=r"recorded at 100 Hz but the step runs at 125 Hz.*--rate 100"):
            ReplayBackend(path, rate=125.0)
        with pytest.raises(ValueError, match=r"recorded at 100 Hz but the step runs at 500 Hz"):
            ReplayBackend(path, rate=500.0)
        assert ReplayBackend(path, rate=101.0).rate == 101.0          # within 2 %: a clock's jitter
        assert ReplayBackend(path).rate == pytest.approx(100.0)


def test_default_log_is_in_the_output_folder(tmp_path):
    out = tmp_path / "out"
    assert _default_log(str(out), "sim") == os.path.join(str(out), "session.csv")
    assert _default_log(str(out), "ur_rtde://192.168.1.10") == os.path.join(str(out), "session.csv")
    out.mkdir()
    (out / "session.csv").write_text("x")
    # replaying the default log itself: the new log does not overwrite it
    assert _default_log(str(out), f"replay://{out / 'session.csv'}") == os.path.join(str(out), "session-replay.csv")


@pytest.mark.skipif(not PUSH.exists(), reason=f"real UR10e data absent ({PUSH}); see /work/shared/data/ur10e-real")
def test_push_pose_1_replays_all_rows(step100, tmp_path):
    """The real push recording (about 100 Hz, 1727 rows) through a 100 Hz step: every row."""
    st, _ = step100
    be, s = _replay(st, PUSH, tmp_path / "push.csv")
    ref = io.load(PUSH)
    assert s.stop_reason == 0, s.stop_text
    assert be.recorded_rate == pytest.approx(100.0, rel=0.02)
    assert s.cycles == ref.n_samples - 1
    out = io.load(tmp_path / "push.csv")
    assert out.n_samples == ref.n_samples
    np.testing.assert_array_equal(out.labels["t_meas"], ref.t)
