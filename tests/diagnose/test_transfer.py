"""Transfer-checked diagnosis: several recordings, leave one out, an identified model, static data.

The truth is ``paper_truth()`` (rigid body with rotor inertia, eq. (23) friction, drive gains of
the paper); recordings are its currents along random exciting trajectories with sensor noise
(``urhrc.sim.recordings.record``). The model is *identified* from two other recordings
(``fit_rigid_friction``: link parameters, rotor inertia, eq. (23)), so it is close to the truth
but not exact, as a user's model is.
"""
import json
import re

import numpy as np
import pytest

import urhrc
from urhrc.diagnose import add_effect, before_after, diagnose
from urhrc.diagnose.candidates import effect_current
from urhrc.diagnose.compare import context
from urhrc.diagnose.refit import fit_rigid_friction
from urhrc.sim.recordings import exciting_trajectory, record
from urhrc.model.effects import make
from urhrc.sim.truth import paper_truth

pytestmark = pytest.mark.slow       # identification and diagnosis kernels compile per effect set

TRUTH = paper_truth()


def _rec(seed, T=20.0, fs=50.0, f0=0.1):
    t, q, qd, qdd = exciting_trajectory(np.random.default_rng(seed), T, fs, f0=f0)
    return record(TRUTH, t, q, qd, qdd, seed=seed)


@pytest.fixture(scope="module")
def setup():
    model = fit_rigid_friction([_rec(1), _rec(2)], urhrc.ur10(), alpha=(20.0, 30.0, 45.0, 60.0, 90.0),
                               armature=True)
    recs = [_rec(10), _rec(11, f0=0.15), _rec(12)]
    return model, recs


def _plant(model, recs, e, only=None):
    """The recordings with effect ``e`` added to the measured current (on the recordings ``only``)."""
    import dataclasses
    out = []
    for k, d in enumerate(recs):
        if only is None or k in only:
            d = dataclasses.replace(d, current=d.current + effect_current(e, context(model, d)))
        out.append(d)
    return out


def test_identified_model_nothing_hidden_reports_nothing(setup):
    """Nothing hidden: neither the three recordings together nor any one alone gives a finding
    (the issue measured a missing armature on joint 1 in 3 of 3 before)."""
    model, recs = setup
    rep = diagnose(model, recs, names=["a", "b", "c"])
    assert rep.transfer and rep.findings == [], rep.text()
    assert rep.verdict in ("nothing beyond noise", "unexplained"), rep.verdict
    assert "transfer unchecked" not in rep.text()
    # the model is not exact: its error is above the noise somewhere (so the test is not trivial)
    assert max(rep.comparison["rms_over_noise"]) > 1.05
    for d in recs:
        one = diagnose(model, d)
        assert one.findings == [], one.text()
        assert "transfer unchecked" in one.text()


def test_planted_effect_found_with_per_recording_improvement(setup):
    """The same recordings with a Stribeck term on joint 3 (about 5x its noise): found first, and
    every left-out recording improves; the JSON numbers joints from 1 and holds plain floats."""
    model, recs = setup
    unit = np.sqrt(np.mean(effect_current(make("stribeck", 2, fs=1.0, vs=0.08), context(model, recs[0]))[:, 2] ** 2))
    e = make("stribeck", 2, fs=0.3 / unit, vs=0.08)          # 0.3 A RMS on joint 3: about 5x its noise
    rep = diagnose(model, _plant(model, recs, e), names=["a", "b", "c"], max_effects=1)
    assert rep.findings and rep.best.kind == "stribeck" and rep.best.joint == 2, rep.text()
    held = rep.best.held_out
    assert [h["recording"] for h in held] == ["a", "b", "c"]
    assert all(h["improvement"] > 0.5 for h in held), held
    txt = rep.text()
    assert "held out: a " in txt and "np.float64" not in txt
    d = json.loads(rep.to_json())
    f = d["findings"][0]
    assert f["joint"] == 3 and f["where"] == "joint 3" and f["add"] == "stribeck:joint=3"
    assert "np.float64" not in rep.to_json()
    for row in d["ranking"]:
        if row["joint"] is not None:
            assert row["where"] == f"joint {row['joint']}"
            assert all(h["joints"] == [row["joint"]] for h in row["held_out"])
    # --add on all recordings: the error of joint 3 falls on each of them
    m2 = add_effect(model, _plant(model, recs, e), "stribeck", joint=2, vs=0.08)     # vs held: fs fitted on all three
    for dd in _plant(model, recs, e):
        ba = before_after(model, m2, dd)
        assert ba["rms_after"][2] < 0.6 * ba["rms_before"][2]


def test_effect_in_one_recording_only_is_rejected(setup):
    """An offset on joint 5 in one recording only (a quirk of that file, 6x its noise): fitted on
    the others it makes them worse, so it is rejected with a message naming the recording."""
    model, recs = setup
    e = make("current_offset", 4, c=0.18)
    rep = diagnose(model, _plant(model, recs, e, only={0}), names=["a", "b", "c"], max_effects=1)
    assert not any(f.joint == 4 for f in rep.findings), rep.text()
    assert any(re.search(r"on joint 5: .*makes these worse: .*\b[bc] \(joint 5", m) for m in rep.rejected), rep.rejected
    assert "rejected:" in rep.text()
    # one recording alone would have reported it (transfer unchecked)
    one = diagnose(model, _plant(model, recs, e)[0], max_effects=1)
    assert one.findings and one.best.joint == 4


def test_static_recording_no_confident_findings(setup):
    """At rest (no joint moves) the error is a constant per joint: payload, tilt, gain error and
    offsets look alike, so nothing is reported (the issue: 'explains 97-100 %'), and the warning
    names the motion."""
    model, _ = setup
    fs, T = 50.0, 8.0
    t = np.arange(int(T * fs)) / fs
    recs = []
    for k, pose in enumerate(([0.3, -1.2, 1.4, -1.7, -1.5, 0.2], [-0.4, -1.7, 1.9, -1.2, -1.4, 0.6])):
        q = np.tile(np.asarray(pose), (len(t), 1))
        z = np.zeros_like(q)
        d = record(TRUTH, t, q, z, z, payload=(1.5, (0.0, 0.0, 0.12)), seed=20 + k)     # a tool the model lacks
        recs.append(d)
    for data in (recs, recs[0]):
        rep = diagnose(model, data, max_effects=1)
        assert rep.findings == [], rep.text()
        assert any("hardly moves" in w for w in rep.warnings)
        assert rep.comparison["rms_over_noise"][1] > 3            # the payload is there: joint 2 is off
        assert all(not r["revealed"] for r in rep.ranking)


def test_diagnose_accepts_one_dataset_and_a_list(setup):
    model, recs = setup
    a = diagnose(model, recs[0], max_effects=1)
    b = diagnose(model, [recs[0]], max_effects=1)
    assert a.verdict == b.verdict and np.allclose(a.comparison["rms"], b.comparison["rms"])
    with pytest.raises(ValueError, match="empty"):
        diagnose(model, [])


def test_planted_memory_friction_ranked_first():
    """A simulated plant (MuJoCo, the UR-like servo) whose joint 3 holds friction with memory
    (Dahl, 0.4 A): a friction run of joint 3 (rest-to-rest moves there and back), diagnosed
    against the truth without it, ranks the memory kind first."""
    from urhrc.model.effects import REGISTRY
    if "memory_friction" not in REGISTRY:
        pytest.skip("no memory_friction kind registered")
    from urhrc.sim import Plant
    from urhrc.sim.experiments import experiment
    truth = paper_truth()
    plant = Plant(truth=truth.with_effects(make("memory_friction", 2, fh=0.4, delta=2e-3, alpha=42.0)))
    data = experiment("friction", plant, joint=3, speeds=[0.05, 0.3], rate=50.0)
    rep = diagnose(truth.loaded_robot(), data, max_effects=1)
    print(rep.text())
    assert rep.findings and rep.best.kind == "memory_friction" and rep.best.joint == 2, rep.text()
    assert rep.best.explained > 0.5
    assert rep.ranking[0]["kind"] == "memory_friction" and rep.ranking[0]["joint"] == 3


def test_cli_several_recordings_and_add(setup, tmp_path, capsys):
    """``urhrc diagnose a b c --robot m/ [--add ... --out m2/] --json``: transfer checked, --add
    fitted on all three, joints from 1 in the JSON."""
    from urhrc import io
    from urhrc.commands.diagnose import main_diagnose
    from urhrc.model.store import save_model
    model, recs = setup
    unit = np.sqrt(np.mean(effect_current(make("stribeck", 2, fs=1.0, vs=0.08), context(model, recs[0]))[:, 2] ** 2))
    files = []
    for k, d in enumerate(_plant(model, recs, make("stribeck", 2, fs=0.3 / unit, vs=0.08))):
        files.append(str(tmp_path / f"r{k}.npz"))
        io.save(d, files[-1])
    save_model(model, tmp_path / "m")
    assert main_diagnose(files + ["--robot", str(tmp_path / "m"), "--json", "--max-effects", "1",
                                  "--report", str(tmp_path / "rep")]) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["transfer_checked"] and d["findings"][0]["joint"] == 3
    assert [h["recording"] for h in d["findings"][0]["held_out"]] == ["r0.npz", "r1.npz", "r2.npz"]
    assert main_diagnose(files + ["--robot", str(tmp_path / "m"), "--add", "stribeck:joint=3,vs=0.08",
                                  "--out", str(tmp_path / "m2"), "--max-effects", "1"]) == 0
    out = capsys.readouterr().out
    assert "added stribeck on joint 3" in out and "RMS before" in out
    m2 = urhrc.load_model(tmp_path / "m2")
    assert [e.kind for e in m2.effects] == ["stribeck"]
    assert abs(float(m2.effects[0].params["fs"]) - 0.3 / unit) < 0.15 * 0.3 / unit     # the planted size
