"""`urhrc identify` on the real UR10e logs, scored on recordings it did not fit.

Runs by default where ``../shared/data/ur10e-real`` (or ``$URHRC_DATA/ur10e-real``) is present
and skips with a message otherwise. To stay under a minute it runs a lighter form of the
documented command (docs/identification_ur10e.md): the same 14-harmonic pair, without the
joint-wise runs, every 6th sample and at most 40 LM iterations; it is scored on the same held-out
15-harmonic run and static poses p1-p7. The reference numbers below were measured with this
light command (docs/identification_ur10e.md, "A lighter split"); the tolerances say what each
comparison allows and why. About 30 s of CPU (2 min wall on the loaded shared VM).
"""
import json

import numpy as np
import pytest

from urhrc.io.paths import data_root

ROOT = data_root() / "ur10e-real"
FIT = ROOT / "identification" / "ur-20_02_19_14harm50sec.csv"
pytestmark = pytest.mark.skipif(
    not FIT.exists(),
    reason=f"real UR10e data not found under {ROOT} (set URHRC_DATA to the folder holding ur10e-real/)")
pytestmark = [pytestmark, pytest.mark.slow]      # the real logs at full size

PAYLOAD = 2.805        # [kg]
# the light command on the held-out 15-harmonic run, joints moving (|qd| > 0.05 rad/s): RMS current
# error [A] (measured; docs/identification_ur10e.md, "A lighter split")
REF_MOVING = {"nominal": [2.394, 2.116, 1.288, 0.394, 0.398, 0.349],
              "eq23": [0.158, 0.244, 0.098, 0.022, 0.019, 0.012]}
# drive gains [N m/A]: the light command, and the documented command (docs/identification_ur10e.md)
REF_K_LIGHT = [11.3233, 12.0271, 9.7115, 10.3993, 10.3968, 10.3363]
REF_K_DOC = [10.7055, 11.6300, 9.3448, 9.9095, 9.4196, 9.7264]


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    from urhrc.commands.identify import main_identify
    out = tmp_path_factory.mktemp("ur10e") / "m"
    ident = ROOT / "identification"
    argv = [str(FIT), "--payload", str(ident / "ur-20_02_19_14harm50secLoad.csv"), "--payload-mass", str(PAYLOAD),
            "--robot", "ur10e", "--validate", str(ident / "ur-20_02_19_15harm50sec.csv"),
            *sorted(str(p) for p in (ROOT / "validation").glob("ur-20_01_17-p*.csv")),
            "--out", str(out), "--stride", "6", "--iters", "40", "--quiet"]
    rc = main_identify(argv)
    return rc, out, json.loads((out / "summary.json").read_text())


def test_writes_model_and_report_and_says_it_did_not_converge(run):
    rc, out, s = run
    assert rc == 0
    assert (out / "robot.json").exists() and (out / "report.md").exists()
    assert s["method"] == "full"
    # 40 iterations are too few here (the documented command converges in 72): it must say so
    assert s["convergence"]["iterations"] == 40 and not s["convergence"]["converged"]
    assert any("did not converge" in w for w in s["warnings"])


def test_held_out_run_moving(run):
    _, _, s = run
    v = s["validation"]["ur-20_02_19_15harm50sec.csv"]
    nom, got = np.asarray(v["nominal"]["moving"]), np.asarray(v["eq23"]["moving"])
    np.testing.assert_allclose(nom, REF_MOVING["nominal"], rtol=1e-3, atol=1e-3)  # same data, same nominal
    # at most 20 % (+0.01 A) above the reference on every joint, and at most 0.15x nominal on
    # joints 1-3 (the ones gravity and inertia dominate; measured 0.066x, 0.115x, 0.076x)
    assert np.all(got <= 1.2 * np.asarray(REF_MOVING["eq23"]) + 0.01), got
    assert np.all(got[:3] < 0.15 * nom[:3]), (got, nom)


def test_memory_friction_lowers_slow_error_on_held_out_run(run):
    _, _, s = run
    v = s["validation"]["ur-20_02_19_15harm50sec.csv"]
    # measured 7-43 % lower on every joint at 0.002 < |qd| < 0.05 rad/s
    assert np.all(np.asarray(v["eq23+memory"]["slow"]) < np.asarray(v["eq23"]["slow"])), v


def test_drive_gains(run):
    _, _, s = run
    K = np.asarray(s["drive_gain"])
    # same command: within 1 %; against the documented split (joint-wise runs added, converged):
    # within 11 % (the two differ by 3-10 %: the split, not the standard errors of 0.06-0.6, sets it)
    np.testing.assert_allclose(K, REF_K_LIGHT, rtol=0.01)
    assert np.all(np.abs(K / np.asarray(REF_K_DOC) - 1) < 0.11), K
