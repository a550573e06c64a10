"""The README's chain, by CLI, file to file, at small size on synthetic data with a planted effect:

    urhrc simulate (excitation, excitation with payload, hold at rest) -> urhrc identify ->
    urhrc diagnose --add -> urhrc tune -> urhrc export -> urhrc run (sim) and a replay

Planted truth: friction with memory on joint 2 (Dahl, fh = 0.6 A, delta = 2 mrad): at rest the
joint holds a torque that depends on the direction of its last motion, which neither the rigid
body nor eq. (23) can represent. Checked: the added effect is in the model folder and in the
exported step (its header and hash), and it lowers the residual RMS at rest on a recording not
used for fitting (a joint-2 run), against the same chain without ``--add`` (RMS 0.45x), and
the rest samples over the paper gains' joint-2 threshold fall from 15 to at most two.

Smaller than the README's chain to keep the suite's time: ``diagnose --add`` fits the effect on
the excitation run alone (its joint 2 reverses often enough to fix fh, 0.56 A), so one joint-2
run, never fitted on, is the held-out recording (the README records two and fits on one); tune
runs the search on one 0.5 s scenario for two generations of four (only its file is checked,
through export). Most of the time is tracing and compiling, once per command (about 80 s on 2
loaded cores, was 120 s, before the search replaced the gradient tune here).
"""
import json
import os
import re
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest

import urhrc
from conftest import TEST_XLA_FLAGS
from urhrc import io
from urhrc.cli import main
from urhrc.model.effects import REGISTRY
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
    _run("tune", "--robot", d / "m2", "--plant-effect", EFFECT, "--scenarios", 1, "--duration", 0.5, "--generations", 2,
         "--popsize", 4, "--kr-scales", 1,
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
    rms, over = {}, {}
    th = np.asarray(gm.paper_gains()["th_on"])
    for k in ("1", "2"):
        log = io.load(chain / f"replay{k}" / "session.csv")
        assert log.n_samples == held.n_samples                               # every row replayed
        r = np.asarray(log.labels["r"])
        rms[k] = np.sqrt(np.mean(r[rest] ** 2, 0))
        over[k] = (np.abs(r[rest]) > th).sum(0)                               # samples at rest over th_on
    # the per-joint detection thresholds that go with the paper's gains (th_on 6, 6, 4, 1.5, 1.5, 1
    # N m, urhrc.tune.gains.paper_gains; the paper itself gives only r_th = 10 N m on ||r||):
    # without the effect joint 2's residual at rest crosses its threshold (15 of 183 samples on
    # 2026-12-22: an alarm with nobody touching the robot); with it at most a sample or two, where
    # joint 2 slows to a reversal and both models carry the same motion error (the tuned G, about
    # 3 1/s, lets it decay into those samples). Counts, not the peak: the peak is that shared sample.
    assert over["1"][1] >= 8, over
    assert over["2"][1] <= 2 and over["2"][1] * 5 <= over["1"][1], over
    np.testing.assert_array_equal(over["2"][[0, 2, 3, 4, 5]], over["1"][[0, 2, 3, 4, 5]])
    # joint 2 carries the memory: the model with it leaves much less at rest; the others are unchanged
    assert rms["2"][1] < 0.6 * rms["1"][1], rms
    np.testing.assert_allclose(rms["2"][[0, 2, 3, 4, 5]], rms["1"][[0, 2, 3, 4, 5]], rtol=0.05, atol=0.02)


def test_run_sim_with_the_exported_step(chain, capsys):
    _run("run", "--step", chain / "m2.urhrc", "--duration", 1, "--out", chain / "sim")
    log = io.load(chain / "sim" / "session.csv")
    assert log.n_samples >= 100


def test_replay_of_a_cut_recording_says_the_dropped_row(chain, tmp_path, capsys):
    """Issue 26.7: ``run --robot replay://`` says a cut-off last line in one stderr line, as
    detect, diagnose and identify do (tests/commands/test_detect_truncated.py), and replays every
    complete row."""
    lines = (chain / "held.csv").read_text().rstrip("\n").splitlines()
    cut = tmp_path / "cut.csv"
    cut.write_text("\n".join(lines[:-1] + [lines[-1][:lines[-1].rfind(",")]]))
    n = io.load(chain / "held.csv").n_samples
    capsys.readouterr()
    _run("run", "--step", chain / "m2.urhrc", "--robot", f"replay://{cut}", "--out", tmp_path / "r", "--quiet")
    out, err = capsys.readouterr()
    said = [ln for ln in err.splitlines() if "cut off" in ln]
    assert len(said) == 1 and said[0].startswith(f"urhrc run: warning: {cut}: last line {len(lines)} (data row {n})"), err
    assert f"replayed {n - 1} of {n - 1} rows" in out, out


# ------------------------------------------------------------------ the README's own chain, as written
#
# The README block "One model, file to file" runs as written (its sizes: 20 s excitations, 32
# scenarios x 10 iterations of tune) in a temporary folder, and what it prints is compared with
# the figures of the README paragraph after it ("What that run printed"), read from the README:
# the paragraph is the one place they live, so a change of them is one edit there. Tolerances:
# the chain is seeded (simulate's seeds, the truth and noise seeds, tune's scenarios), and two
# fresh runs on different days (issue 26's and the one that wrote the paragraph) printed the
# same figures to every digit shown; the tolerances cover only what another machine's BLAS/XLA
# rounding can move through the unconverged LM (80 iterations) and the greedy diagnosis:
# ratios +-5 %, percentages +-3 points, fh +-0.02 A, delta +-0.2 mrad, residuals +-5 %.
# Figures that depend on the diagnosis rule (urhrc/diagnose): the two held-out percentages, the
# first finding, the number rejected, fh and delta (fitted by diagnose --add) and the m2 residual.
# About 6 min on 2 cores (5:40 on 2026-12-22; tune is most of it): half the whole suite's budget, so these two
# tests run only when asked: `URHRC_README_CHAIN=1 python -m pytest -q -n 0 tests/e2e/test_chain.py -k readme`
# (skipped with that line otherwise); run it whenever the README's chain paragraph or the diagnosis rule changes.
README_CHAIN = os.environ.get("URHRC_README_CHAIN", "0") not in ("", "0")
readme_chain = pytest.mark.skipif(not README_CHAIN, reason="the README chain as written takes about 6 min on 2 cores; "
                                  "run it with URHRC_README_CHAIN=1 (tests/e2e/test_chain.py)")

REPO = next(p for p in Path(__file__).resolve().parents if (p / "README.md").is_file())    # tests/ or tests/e2e/
TOL = {"ratio": 0.05, "points": 3.0, "fh": 0.02, "delta_mrad": 0.2, "residual": 0.05}
WORDS = {w: k for k, w in enumerate("zero one two three four five six seven eight nine ten".split())}


def readme_figures(text=None):
    """The figures of the README paragraph after the chain (one regular expression each)."""
    text = text or (REPO / "README.md").read_text(encoding="utf-8")
    para = text[text.index("What that run printed"):]
    para = " ".join(para[:para.index("\n\n")].split())
    m = {k: re.search(p, para) for k, p in {
        "K": r"K₁ and K₆ came out ([\d.]+)x and ([\d.]+)x nominal",
        "held": r"by (\d+) % \(exc\.csv\) and (\d+) % \(joint2\.csv\)",
        "rejected": r"rejected (\w+) other candidates",
        "fh": r"fitted fh = ([\d.]+) A", "delta": r"delta = ([\d.]+) mrad",
        "residual": r"fell from ([\d.]+) N m RMS \(m1.*?\) to ([\d.]+) N m \(m2\)"}.items()}
    missing = [k for k, v in m.items() if v is None]
    assert not missing, f"README paragraph lacks {missing}: {para}"
    return {"K1": float(m["K"][1]), "K6": float(m["K"][2]), "held_exc": float(m["held"][1]),
            "held_joint2": float(m["held"][2]), "rejected": WORDS[m["rejected"][1]], "fh": float(m["fh"][1]),
            "delta_mrad": float(m["delta"][1]), "rest_m1": float(m["residual"][1]), "rest_m2": float(m["residual"][2])}


def readme_block():
    text = (REPO / "README.md").read_text(encoding="utf-8")
    sec = text[text.index("## One model, file to file"):]
    return re.search(r"```bash\n(.*?)```", sec, re.S).group(1)


@pytest.fixture(scope="module")
def readme_run(tmp_path_factory):
    d = tmp_path_factory.mktemp("readme_chain")
    script = (f'set -e\nurhrc() {{ nice -n 10 "{sys.executable}" -m urhrc "$@"; }}\n' + readme_block()
              # beyond the README: m1 exported with the same gains and replayed, for the m1 residual
              + "urhrc export --robot m1/ --gains gains.json --rate 125 --out step1.urhrc --quiet\n"
              + "urhrc run --step step1.urhrc --robot replay://rec/joint2_heldout.csv --out replay1/ --quiet\n")
    env = dict(os.environ, PYTHONPATH=str(REPO) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    # as a user runs it: XLA's default flags, not the suite's (tests/conftest.py TEST_XLA_FLAGS); the
    # chain is an optimisation over a stick-slip simulation, and another code generator's rounding
    # took it to other gains (a replay that stops on the acceleration limit)
    flags = " ".join(f for f in env.get("XLA_FLAGS", "").split() if f not in TEST_XLA_FLAGS.split())
    env.pop("XLA_FLAGS", None)
    if flags:
        env["XLA_FLAGS"] = flags
    r = subprocess.run(["bash", "-c", script], cwd=d, env=env, capture_output=True, text=True, timeout=3600)
    (d / "chain.log").write_text(r.stdout + r.stderr)
    assert r.returncode == 0, (r.stdout + r.stderr)[-3000:]
    return d, r.stdout + "\n" + r.stderr


def _rest_rms(d, log):
    held = io.load(d / "rec" / "joint2_heldout.csv")
    rest = (np.abs(held.qd[:, 1]) < 0.002) & (held.t > held.t[0] + 1.0)      # joint 2 at rest, after the start
    r = np.asarray(io.load(d / log / "session.csv").labels["r"])
    return np.sqrt(np.mean(r[rest] ** 2, 0))


@pytest.mark.slow
@readme_chain
def test_the_readme_chain_prints_the_readme_figures(readme_run):
    d, out = readme_run
    want = readme_figures()
    K = {int(j): float(x) for j, x in re.findall(r"drive gain of joint (\d) is [\d.]+ N m/A, ([\d.]+)x the nominal", out)}
    assert set(K) == {1, 6}, K
    first = out[out.index("1. joint 2:"):]
    first = first[:first.index("report: ")]                         # the first diagnose's answer
    assert "friction with memory (Dahl pre-sliding)" in first.splitlines()[0]
    assert "add it: --add memory_friction:joint=2" in first
    held = re.search(r"held out: exc\.csv -(\d+) %(?: \([^)]*\))?, joint2\.csv -(\d+) %", first)
    fh, delta = map(float, re.search(r"added memory_friction on joint 2 \(fh=([\d.]+), delta=([\d.]+)", out).groups())
    m1, m2 = _rest_rms(d, "replay1"), _rest_rms(d, "replay")
    got = {"K1": K[1], "K6": K[6], "held_exc": float(held[1]), "held_joint2": float(held[2]),
           "rejected": first.count("\nrejected: "), "fh": fh, "delta_mrad": 1e3 * delta, "rest_m1": m1[1], "rest_m2": m2[1]}
    ok = {"K1": abs(got["K1"] / want["K1"] - 1) <= TOL["ratio"], "K6": abs(got["K6"] / want["K6"] - 1) <= TOL["ratio"],
          "held_exc": abs(got["held_exc"] - want["held_exc"]) <= TOL["points"],
          "held_joint2": abs(got["held_joint2"] - want["held_joint2"]) <= TOL["points"],
          "rejected": got["rejected"] == want["rejected"], "fh": abs(got["fh"] - want["fh"]) <= TOL["fh"],
          "delta_mrad": abs(got["delta_mrad"] - want["delta_mrad"]) <= TOL["delta_mrad"],
          "rest_m1": abs(got["rest_m1"] / want["rest_m1"] - 1) <= TOL["residual"],
          "rest_m2": abs(got["rest_m2"] / want["rest_m2"] - 1) <= TOL["residual"]}
    assert all(ok.values()), {k: (got[k], want[k]) for k, v in ok.items() if not v}
    np.testing.assert_allclose(m2[[0, 2, 3, 4, 5]], m1[[0, 2, 3, 4, 5]], rtol=0.05)   # "joints 1 and 3-6 unchanged"


@pytest.mark.slow
@readme_chain
def test_a_rejected_candidate_is_never_a_finding(readme_run):
    """Issue 26.7: on these recordings ``diagnose`` listed armature on joint 2 as finding 3 and
    rejected it in the same report (rejected on the first step's error, accepted on the third's)."""
    d, _ = readme_run
    rep = urhrc.diagnose_model(urhrc.load_model(d / "m1"), [io.load(d / "rec" / f) for f in ("exc.csv", "joint2.csv")],
                         names=["exc.csv", "joint2.csv"])
    assert rep.findings and rep.rejected
    found = {f"{REGISTRY[f.kind].description.split(':')[0]} on {f.where}:" for f in rep.findings}
    both = [msg for msg in rep.rejected if any(msg.startswith(w) for w in found)]
    assert not both, both
