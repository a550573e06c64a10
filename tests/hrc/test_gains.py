"""hrc/gains: one schema, one mapping gains -> step parameters, one build_step; the library and the
command export the same bytes; one robot hash."""
import json
import os
import subprocess
import sys
import zipfile
from pathlib import Path

import jax
import numpy as np
import pytest

import urhrc
from urhrc.hrc import gains as hg
from urhrc.io import gains as io_gains
from urhrc.tune import gains as tg

ROOT = Path(__file__).resolve().parents[2]


def _leaves(p):
    return [np.asarray(x) for x in jax.tree_util.tree_leaves(p)]


def test_one_schema_and_mapping():
    assert io_gains.SCHEMA is hg.SCHEMA and set(hg.DETECTION_GAINS) <= set(hg.SCHEMA)
    g = hg.validate({"G": 1.8, "th_on": 5.0, "th_move": [1, 2, 3, 4, 5, 6], "settle_time": 0.4,
                     "kr": 0.2, "temperature": 0.3, "ft_bias": [1, 2, 3, 4, 5, 6]})
    p = hg.step_params(g, 6)
    # the step's numbers are the gains' numbers (independent reference: the dict itself)
    assert np.array_equal(p.residual.gain, [1.8] * 6) and np.array_equal(p.detection.th_on, [5.0] * 6)
    assert np.allclose(p.detection.th_off, [3.5] * 6) and np.allclose(p.detection.norm_off, 7.0)
    assert np.array_equal(p.detection.th_move, [1, 2, 3, 4, 5, 6]) and float(p.detection.settle_time) == 0.4
    assert float(p.detection.temperature) == 0.3 and np.array_equal(p.admittance.kr, [0.2] * 6)
    assert np.array_equal(p.ft.bias, [1, 2, 3, 4, 5, 6]) and np.isinf(float(p.detection.max_contact))
    step = hg.build_step(urhrc.ur10e(), g, 500.0)
    assert all(np.array_equal(a, b) for a, b in zip(_leaves(step.params), _leaves(p)))
    # the tuner's overlay and its inverse are the same mapping on the tuned fields
    base = hg.build_step(urhrc.ur10e(), hg.validate({}), 500.0).params
    q = tg.to_params(g, base)
    for part, f in hg.TUNED.values():
        assert np.allclose(getattr(getattr(q, part), f), getattr(getattr(p, part), f)), f
    back = tg.from_params(q)
    assert all(back[k] == pytest.approx(g[k]) for k in hg.TUNED)
    with pytest.raises(io_gains.GainsError, match="'th_on' must have 6 values"):
        io_gains.validate({"th_on": [1, 2]})
    with pytest.raises(hg.GainsError, match="unknown detector gain"):
        hg.check_detection_gains({"G": 1.0})


def test_tool_payload():
    g = hg.validate({"tool_mass": 1.5, "tool_com": [0, 0, 0.05]})
    assert float(hg.build_step(urhrc.ur10e(), g, 500.0).robot.payload.mass) == 1.5
    with pytest.warns(UserWarning, match="carries no payload"):
        s = hg.build_step(urhrc.ur10e(), g, 500.0, tool_in_model=True)
    assert float(s.robot.payload.mass) == 0.0


@pytest.mark.slow
def test_library_and_command_export_the_same_bytes(tmp_path):
    """``urhrc.export_step`` in this process and ``urhrc export`` in another: same header, same
    serialized programs, same sha256 (the source locations in the program were the difference)."""
    jax.config.update("jax_enable_x64", True)
    gains = {"G": 2.0, "th_on": [5, 5, 4, 2, 2, 1]}
    gp = tmp_path / "g.json"
    io_gains.save(gp, gains)
    st = urhrc.export_step("ur10e", io_gains.load(gp), 500.0)
    out = tmp_path / "cli.urhrc"
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    r = subprocess.run([sys.executable, "-m", "urhrc", "export", "--robot", "ur10e", "--rate", "500",
                        "--gains", str(gp), "--out", str(out), "--quiet"], cwd=tmp_path, env=env,
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    with zipfile.ZipFile(out) as z:
        header = json.loads(z.read("header.json"))
        blobs = {k: z.read(k) for k in ("init.bin", "update.bin")}
    assert blobs == st._blobs
    assert header["sha256"] == st.sha256
    # one robot hash: the header's robot_sha256 is model_hash, and the gains file's robot id is its prefix
    from urhrc.model.store import model_hash
    assert header["robot_sha256"] == model_hash(urhrc.ur10e())
    assert tg.robot_id(urhrc.ur10e())["hash"] == header["robot_sha256"][:16]
