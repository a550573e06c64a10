"""The README's chain, by CLI, file to file, at small size on synthetic data with a planted effect:

    urhrc simulate (excitation, excitation with payload, hold at rest) -> urhrc identify ->
    urhrc diagnose --add -> urhrc tune -> urhrc export -> urhrc run (sim) and a replay

Planted truth: friction with memory on joint 2 (Dahl, fh = 0.6 A, delta = 2 mrad): at rest the
joint holds a torque that depends on the direction of its last motion, which neither the rigid
body nor eq. (23) can represent. Checked: the added effect is in the model folder and in the
exported step (its header and hash), and it lowers the residual RMS at rest on a recording not
used for fitting (a joint-2 run), against the same chain without ``--add``, from above the
detection threshold that goes with the paper's gains on joint 2 to below it on every joint.

Smaller than the README's chain to keep the suite's time: ``diagnose --add`` fits the effect on
the excitation run alone (its joint 2 reverses often enough to fix fh, 0.56 A), so one joint-2
run, never fitted on, is the held-out recording (the README records two and fits on one); tune
runs one 0.5 s scenario for one iteration (only its file is checked, through export). Most of the
time is tracing and compiling, once per command (about 80 s on 2 loaded cores, was 120 s).
"""
import json
import zipfile

import numpy as np
import pytest

from urhrc import io
from urhrc.cli import main
from urhrc.tune import gains as gm

pytestmark = pytest.mark.slow       # the README chain by CLI, six commands, each compiling its programs

EFFECT = "memory_friction:joint=2,fh=0.6,delta=0.002"


def _run(*argv):
    rc = main([str(a) for a in argv])
    assert rc == 0, argv


@pytest.fixture(scope="module")
def chain(tmp_path_factory):
    d = tmp_path_factory.mktemp("chain")
    _run("simulate", "excitation", "--duration", 12, "--effect", EFFECT, "--out", d / "exc.csv", "--quiet")
    _run("simulate", "excitation", "--duration", 12, "--effect", EFFECT, "--payload", 4, "--seed", 1,
         "--out", d / "exc_load.csv", "--quiet")
    _run("simulate", "friction", "--joint", 2, "--effect", EFFECT, "--seed", 3, "--out", d / "held.csv", "--quiet")
    _run("identify", d / "exc.csv", "--payload", d / "exc_load.csv", "--payload-mass", 4, "--payload-com", 0, 0, 0.05,
         "--robot", "ur10", "--memory-friction", "off", "--iters", 40, "--out", d / "m1", "--quiet")
    # fitted on the excitation run only: held.csv (joint 2 alone, rests between moves) is not seen by any fit
    _run("diagnose", d / "exc.csv", "--robot", d / "m1", "--add", "memory_friction:joint=2", "--out", d / "m2")
    _run("tune", "--robot", d / "m2", "--plant-effect", EFFECT, "--scenarios", 1, "--duration", 0.5, "--iters", 1,
         "--rate", 125, "--out", d / "gains.json", "--no-progress", "--quiet")
    for m in ("m1", "m2"):
        _run("export", "--robot", d / m, "--gains", d / "gains.json", "--rate", 125, "--out", d / f"{m}.urhrc",
             "--quiet")
    _run("run", "--step", d / "m2.urhrc", "--robot", f"replay://{d / 'held.csv'}", "--out", d / "replay2")
    _run("run", "--step", d / "m1.urhrc", "--robot", f"replay://{d / 'held.csv'}", "--out", d / "replay1")
    return d


def test_effect_travels_to_the_exported_step(chain):
    m2 = json.loads((chain / "m2" / "robot.json").read_text())
    assert [(e["kind"], e["joint"]) for e in m2["robot"]["effects"]] == [("memory_friction", 2)]
    fh = m2["robot"]["effects"][0]["params"]["fh"]
    assert 0.4 < fh < 0.8, fh                                        # planted: 0.6 A
    with zipfile.ZipFile(chain / "m2.urhrc") as z:
        h2 = json.loads(z.read("header.json"))
    with zipfile.ZipFile(chain / "m1.urhrc") as z:
        h1 = json.loads(z.read("header.json"))
    assert [e["kind"] for e in h2["robot"]["effects"]] == ["memory_friction"]
    assert h1["robot"]["effects"] == [] and h1["robot_sha256"] != h2["robot_sha256"]
    g = json.loads((chain / "gains.json").read_text())
    assert g["format"] == "urhrc-gains" and h2["gains"]["G"] == g["G"]       # tune's file, read by export


def test_added_effect_lowers_the_residual_at_rest(chain):
    held = io.load(chain / "held.csv")
    rest = (np.abs(held.qd[:, 1]) < 0.002) & (held.t > held.t[0] + 1.0)      # joint 2 at rest, after the start
    assert rest.sum() > 100
    rms, peak = {}, {}
    for k in ("1", "2"):
        log = io.load(chain / f"replay{k}" / "session.csv")
        assert log.n_samples == held.n_samples                               # every row replayed
        r = np.asarray(log.labels["r"])
        rms[k] = np.sqrt(np.mean(r[rest] ** 2, 0))
        peak[k] = np.abs(r[rest]).max(0)
    # the per-joint detection thresholds that go with the paper's gains (th_on 6, 6, 4, 1.5, 1.5, 1
    # N m, urhrc.tune.gains.paper_gains; the paper itself gives only r_th = 10 N m on ||r||, which
    # neither residual reaches at rest here, 8.8 and 8.7 N m): without the effect joint 2's residual
    # at rest crosses its threshold (6.6 N m on 15 of 183 samples: an alarm with nobody touching
    # the robot); with it every joint's residual at rest stays below (joint 2: 5.8 N m at most)
    th = np.asarray(gm.paper_gains()["th_on"])
    assert peak["1"][1] > th[1], peak
    assert np.all(peak["2"] < th), (peak, th)
    # joint 2 carries the memory: the model with it leaves much less at rest; the others are unchanged
    assert rms["2"][1] < 0.6 * rms["1"][1], rms
    np.testing.assert_allclose(rms["2"][[0, 2, 3, 4, 5]], rms["1"][[0, 2, 3, 4, 5]], rtol=0.05, atol=0.02)


def test_run_sim_with_the_exported_step(chain, capsys):
    _run("run", "--step", chain / "m2.urhrc", "--duration", 1, "--out", chain / "sim")
    log = io.load(chain / "sim" / "session.csv")
    assert log.n_samples >= 100
