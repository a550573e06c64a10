"""Transfer-checked diagnosis on the real UR10e logs (skips when the data are absent).

A rigid-body + rotor-inertia + eq. (23) model is fitted on the 14-harmonic run
(``fit_rigid_friction``) and diagnosed on five recordings it never saw, together: the
15-harmonic run, the joint-wise runs of joints 2 and 5, the static poses p2 and p4. Whatever
diagnosis proposes must not make any of them worse, checked independently: the finding is
refitted with ``add_effect`` on four of them and the fifth's error is measured with
``before_after`` (the issue measured proposals of the old single-file diagnosis that raised
the error on other runs up to 5x). Writes nothing; ``python examples/diagnose_ur10e.py
--write`` regenerates docs/diagnosis_ur10e.md. Subsampled (every 4th sample of the moving
runs, 25 Hz) and with fewer candidate kinds, for time.
"""
import numpy as np
import pytest

import urhrc
from urhrc import io
from urhrc.io import ur10e_real_dir

ROOT = ur10e_real_dir()
FIT = "identification/ur-20_02_19_14harm50sec.csv"
HELD = {"15harm": "identification/ur-20_02_19_15harm50sec.csv",
        "joint_2": "jointwise/ur-20_01_22-joint_2.csv",
        "joint_5": "jointwise/ur-20_01_22-joint_5.csv",
        "p2": "validation/ur-20_01_17-p2.csv",
        "p4": "validation/ur-20_01_17-p4.csv"}
KINDS = ("coulomb", "stribeck", "spring", "cogging", "current_offset", "armature", "memory_friction")

pytestmark = pytest.mark.skipif(not (ROOT / FIT).exists(),
                                reason=f"real UR10e data not found at {ROOT} (set URHRC_DATA to the folder "
                                       "holding ur10e-real; see its README.md)")
pytestmark = [pytestmark, pytest.mark.slow]      # the real logs at full size


def _load(rel, stride):
    d = io.load(ROOT / rel)
    keep = np.flatnonzero((d.t >= d.t[0] + 1.0) & (d.t <= d.t[-1] - 1.0))
    return d.slice(int(keep[0]), int(keep[-1]) + 1, stride)


@pytest.fixture(scope="module")
def real():
    from urhrc.diagnose.refit import fit_rigid_friction
    model = fit_rigid_friction(_load(FIT, 4), urhrc.ur10e(), alpha=(20.0, 45.0, 90.0), armature=True)
    names = list(HELD)
    held = [_load(HELD[k], 1 if k.startswith("p") else 4) for k in names]
    return model, names, held


def test_fitted_model_predicts_the_held_out_run(real):
    """Honest numbers: on the 15-harmonic run it never saw, the fit is far better than nominal and
    close to the full identification's 0.30 / 0.28 / 0.13 / 0.05 / 0.10 / 0.07 A (README)."""
    from urhrc.diagnose.compare import context
    model, names, held = real
    rms = np.sqrt(np.mean(context(model, held[0]).r ** 2, 0))
    nom = np.sqrt(np.mean(context(urhrc.ur10e(), held[0]).r ** 2, 0))
    print("held-out RMS [A]", np.round(rms, 3), "nominal", np.round(nom, 3))
    assert np.all(rms < 0.6)
    assert np.all(rms[:3] < 0.5 * nom[:3])


def test_no_finding_makes_a_held_out_recording_worse(real):
    from urhrc.diagnose import add_effect, before_after, diagnose
    model, names, held = real
    rep = diagnose(model, held, kinds=KINDS, max_effects=1, names=names)
    print(rep.text())
    assert rep.transfer and rep.verdict != "bad input"
    for f in rep.findings:
        assert [h["recording"] for h in f.held_out] == names
        J = list(range(6)) if f.joint < 0 else [f.joint]
        for k, d in enumerate(held):
            others = [x for i, x in enumerate(held) if i != k]
            ba = before_after(model, add_effect(model, others, f), d)
            for j in J:
                assert ba["rms_after"][j] <= ba["rms_before"][j] + 0.25 * ba["noise"][j], (names[k], j + 1, ba)
    for msg in rep.rejected:
        assert "worse" in msg and "noise" in msg
