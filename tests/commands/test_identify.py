"""``urhrc identify`` on recordings a user has, simulated: the plant's truth is planted and known.

Recordings are made by ``urhrc.sim.experiments.experiment`` on a ``Plant(truth=paper_truth())``
(MuJoCo C; low rates and short runs to stay fast) and written with ``urhrc.io.save``; the
command must classify them, pick the procedure, recover the planted drive gains and friction,
and refuse input mistakes with one line, exit 2, before writing anything.
"""
import json
import subprocess
import sys

import numpy as np
import pytest

import urhrc
from urhrc import io
from urhrc.commands.identify import main_identify
from urhrc.identify.workflow import classify

PAYLOAD = 4.0                      # [kg]
PAYLOAD_COM = (0.05, 0.03, 0.06)   # [m] flange frame, off the flange axis: joint 6 feels it
STATIC_COM = ("0.05", "0.03", "0.05")  # [m] the static poses' asymmetric payload: (0, 0, 0.05) + (0.05, 0.03, 0)


@pytest.fixture(scope="module")
def truth():
    from urhrc.sim.truth import paper_truth
    return paper_truth()


@pytest.fixture(scope="module")
def recordings(tmp_path_factory, truth):
    from urhrc.sim import Plant
    from urhrc.sim.experiments import experiment
    d = tmp_path_factory.mktemp("rec")
    plant = Plant(truth=truth)
    ex = dict(duration=15.0, rate=125.0, dt=0.008)
    files = {"exc": experiment("excitation", plant, **ex),
             "exc_load": experiment("excitation", plant, payload=PAYLOAD, payload_com=PAYLOAD_COM, **ex),
             "exc_val": experiment("excitation", plant, seed=5, **ex),
             # poses need the 2 ms step to come to rest (at 8 ms they creep and the currents carry it)
             "static": experiment("static_poses", plant, n_poses=60),
             "static_load": experiment("static_poses", plant, n_poses=60, payload=PAYLOAD, asymmetric=True)}
    out = {}
    for k, ds in files.items():
        out[k] = str(io.save(ds, d / f"{k}.npz"))
    return out


def _run(argv, capsys):
    rc = main_identify(argv)
    cap = capsys.readouterr()
    return rc, cap.out, cap.err


@pytest.mark.slow
def test_classify_by_motion(recordings):
    assert classify(io.load(recordings["exc"]))[0] == "excitation"
    assert classify(io.load(recordings["static"])) == ("static", ())
    ds = io.load(recordings["exc"])
    one = io.Dataset(t=ds.t, q=np.where(np.arange(6) == 2, ds.q, ds.q[:1]), qd=ds.qd * (np.arange(6) == 2),
                     current=ds.current, robot=ds.robot)
    assert classify(one) == ("single", (2,))


@pytest.mark.slow
def test_full_identification_recovers_gains(recordings, truth, tmp_path, capsys):
    out = tmp_path / "m"
    rc, so, err = _run([recordings["exc"], "--payload", recordings["exc_load"], "--payload-mass", str(PAYLOAD),
                        "--robot", "ur10", "--validate", recordings["exc_val"], "--out", str(out),
                        "--iters", "150", "--memory-friction", "off"], capsys)
    # (60 iterations stopped the LM before it converged, where the end point, and joint 5's
    # held-out error, moved with the last bits of the dynamics kernels' rounding)
    assert rc == 0, err
    assert "procedure: full" in err and "LM:" in err
    robot = urhrc.load_model(out)
    prov = urhrc.model.store.load_provenance(out)
    assert prov["method"] == "full" and prov["split"]["validate"] == [recordings["exc_val"]]
    K, K_true = np.asarray(robot.drive_gain), np.asarray(truth.robot.drive_gain)
    # planted gains (paper eqs. 19-20) from two 15 s runs at 125 Hz: K_2..K_4 (fixed by the
    # payload's weight) within 7 %; K_1 (through link and rotor inertia only) and K_5, K_6 (through
    # the payload's first moment and inertia) within 25 %
    rel = np.abs(K / K_true - 1)
    assert np.all(rel[1:4] < 0.07) and np.all(rel[[0, 4, 5]] < 0.25), (K, K_true)
    summ = json.loads((out / "summary.json").read_text())
    assert summ["convergence"]["iterations"] >= 1 and "reason" in summ["convergence"]
    # the held-out run (another excitation): the identified model's current error while moving is
    # below the nominal model's on every joint and below 0.3x on joints 4-6 (measured: 0.57, 0.80,
    # 0.50x on joints 1-3, 0.15-0.23x on 4-6; eq. (23)'s parameters trade against the inertias on
    # 15 s of data, so they are not compared one by one)
    v = summ["validation"]["exc_val.npz"]
    got, nom = np.asarray(v["eq23"]["moving"]), np.asarray(v["nominal"]["moving"])
    assert np.all(got < nom) and np.all(got[3:] < 0.3 * nom[3:]), (got, nom)
    assert "Procedure: full" in (out / "report.md").read_text()


@pytest.mark.slow
def test_paper_procedure_from_static_pairs(recordings, truth, tmp_path, capsys):
    out = tmp_path / "p"
    rc, so, err = _run([recordings["static"], "--payload", recordings["static_load"], "--payload-mass",
                        str(PAYLOAD), "--payload-com", *STATIC_COM, "--robot", "ur10", "--out", str(out) + "/", "--quiet"],
                       capsys)
    assert rc == 0, err
    assert "procedure" not in err          # --quiet
    assert f"written to {out / 'robot.json'} " in so, so          # one slash, though --out ends in one
    prov = urhrc.model.store.load_provenance(out)
    assert prov["method"] == "paper"
    K, K_true = np.asarray(urhrc.load_model(out).drive_gain), np.asarray(truth.robot.drive_gain)
    # K_2..K_6 from 60 poses with and without 4 kg (eqs. 15-18): within 1 % (measured 0.1 %);
    # K_1 stays nominal (no joint-1 twin)
    assert np.all(np.abs(K[1:] / K_true[1:] - 1) < 0.01), (K, K_true)
    assert "WARNING: no single-joint run of joint(s) 1, 2, 3, 4, 5, 6" in err
    assert K[0] == urhrc.ur10().drive_gain[0]


@pytest.mark.slow
def test_sanity_warning_on_wrong_payload_mass(recordings, tmp_path, capsys):
    # a payload mass 10x off makes gains 10x off: the command must say so, and --strict fail
    out = tmp_path / "w"
    rc, so, err = _run([recordings["static"], "--payload", recordings["static_load"], "--payload-mass", "40",
                        "--payload-com", *STATIC_COM, "--robot", "ur10", "--out", str(out), "--quiet", "--strict"],
                       capsys)
    assert rc == 1
    assert "WARNING: drive gain of joint 2" in err


# ------------------------------------------------------------------ input mistakes
@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    d = tmp_path_factory.mktemp("tiny")
    r = np.random.default_rng(0)
    n = 400
    t = np.arange(n) * 0.008
    q = 0.3 * np.sin(t[:, None] * np.arange(1, 7))
    ds = io.Dataset(t=t, q=q, qd=np.gradient(q, t, axis=0), current=r.normal(size=(n, 6)), robot="ur10")
    rec = io.save(ds, d / "run.npz")
    gains = d / "gains.json"
    gains.write_text(json.dumps({"format": "urhrc-gains", "version": 1, "G": [3.6] * 6}))
    return {"rec": str(rec), "gains": str(gains), "dir": d}


@pytest.mark.parametrize("case, words", [
    ("missing", "no such file"),
    ("robot", "ur10ee"),
    ("gains", "urhrc-gains file, not a recording"),
    ("validate", "--validate"),
    ("payload_mass", "--payload-mass"),
    ("payload_without_runs", "no payload recording"),
])
def test_input_mistakes_one_line_exit_2_nothing_written(tiny, tmp_path, capsys, case, words):
    out = tmp_path / "never"
    argv = {"missing": [str(tiny["dir"] / "nope.csv"), "--robot", "ur10"],
            "robot": [tiny["rec"], "--robot", "ur10ee"],
            "gains": [tiny["gains"], "--robot", "ur10"],
            "validate": [tiny["rec"], "--robot", "ur10", "--validate", str(tiny["dir"] / "typo.csv")],
            "payload_mass": [tiny["rec"], "--payload", tiny["rec"], "--robot", "ur10"],
            "payload_without_runs": [tiny["rec"], "--payload-mass", "2.0", "--robot", "ur10"]}[case]
    rc, so, err = _run(argv + ["--out", str(out)], capsys)
    assert rc == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("urhrc identify: error:") and words in lines[0], err
    assert "Traceback" not in err
    assert not out.exists()


def test_command_line_entry_point_exit_2(tiny, tmp_path):
    # through `python -m urhrc`: the exit status and a single line, no traceback
    out = tmp_path / "never"
    p = subprocess.run([sys.executable, "-m", "urhrc", "identify", tiny["rec"], "--robot", "ur10ee",
                        "--out", str(out)], capture_output=True, text=True, timeout=120)
    assert p.returncode == 2 and "Traceback" not in p.stderr
    assert len(p.stderr.strip().splitlines()) == 1, p.stderr
    assert not out.exists()
