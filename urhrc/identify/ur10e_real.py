"""Identification on the real UR10e logs (``<data_root>/ur10e-real``, see its README).

Fit on the 14-harmonic pair (without / with the 2.805 kg payload) and the single-joint runs of
``jointwise/``; predict the held-out run ``ur-20_02_19_15harm50sec.csv`` and the static poses of
``validation/``. Three models:

(a) nominal: ``urhrc.ur10e()`` (UR's published inertials, the reference drive gains), no friction;
(b) the paper's procedure, adapted: the data set has no static poses, so eq. (11) is solved per
    joint on the excitation runs with the nominal inertial torque as an extra column (its
    coefficient is 1/K_j; it gives K_1) and a linearised friction (:func:`fit_gravity_dynamic`);
    K_2..K_6 from the loaded-minus-unloaded coefficients, eqs. (15)-(18), with the payload's
    unknown centre of mass estimated (:func:`fit_drive_gains_unknown_com`); friction of eq. (23)
    by LM on the single-joint runs (eq. 22 residuals); prediction by eq. (24).
(c) full identification (:func:`identify_full`) on the pair plus the single-joint runs.
"""
from __future__ import annotations

import glob
import time
import warnings
from pathlib import Path

import numpy as np

from .. import io
from ..model.catalog import MAMEDOV_UR10E_DRIVE_GAINS, ur10e
from ._common import rms
from .filtering import FilterSpec, prepare
from .full import EXCITATION_FILTER, Experiment, identify_full
from .paper import (assemble_robot, combine_xi, fit_drive_gains_unknown_com, fit_gravity_dynamic,
                    friction_residuals, predict_currents, static_poses)
from .friction import fit_friction_lm

PAYLOAD_MASS = 2.805
SKIP = {"ur-20_02_19_15harm50secLoad.csv": 10, "ur-19_09_27-11_32_02.csv": 20}
FIT = ("ur-20_02_19_14harm50sec.csv", "ur-20_02_19_14harm50secLoad.csv")
HOLDOUT = "ur-20_02_19_15harm50sec.csv"


def load(path):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return io.load(path, skip_rows=SKIP.get(Path(path).name, 0))


def run(root=None, stride: int = 3, iters: int = 60):
    """Run (a), (b), (c); returns a dict of RMS errors per joint [A], gains and timings."""
    root = Path(root or io.ur10e_real_dir())
    if not (root / "identification" / FIT[0]).exists():
        raise FileNotFoundError(f"UR10e data not found under {root}")
    nom = ur10e()
    u, l = (load(root / "identification" / f) for f in FIT)
    joints = [load(f) for f in sorted(glob.glob(str(root / "jointwise" / "*joint_*.csv")))]
    hold = load(root / "identification" / HOLDOUT)
    poses = [load(f) for f in sorted(glob.glob(str(root / "validation" / "*.csv")))]
    spec = EXCITATION_FILTER
    out = {"timings_s": {}}
    # ---- (b) paper, adapted
    t0 = time.perf_counter()
    pu, pl = prepare(u, spec, trim=1.0), prepare(l, spec, trim=1.0)
    gu, invK_u, _ = fit_gravity_dynamic(nom, [pu])
    gl, invK_l, _ = fit_gravity_dynamic(nom, [pl])
    gains = fit_drive_gains_unknown_com(nom, gu, gl, PAYLOAD_MASS)
    K = gains.K.copy()
    # no joint-1 payload twin here and the nominal inertia lacks rotor inertia (1/K_1 from the
    # inertial column gives K_1 ~ 6.7): K_1 is fixed at the reference 10, as Mamedov & Mikhel did
    K[0] = MAMEDOV_UR10E_DRIVE_GAINS[0]
    out["K1_from_inertial_column"] = 1.0 / invK_u[0]
    xi, _ = combine_xi(gu, K)
    model_b = assemble_robot(nom, xi, K)
    fspec = FilterSpec(cutoff=2.0, q_cutoff=4.0)
    data = friction_residuals(model_b, joints, fspec, gravity_fit=gu)
    ff = fit_friction_lm([d[0] for d in data], [d[1] for d in data])
    model_b = model_b.replace(friction=ff.friction)
    out["timings_s"]["paper"] = time.perf_counter() - t0
    out["K_paper"] = K
    out["K_paper_se"] = gains.se
    # ---- (c) full
    t0 = time.perf_counter()
    exps = [Experiment(u), Experiment(l, True)] + [Experiment(j) for j in joints]
    full = identify_full(nom, exps, payload_mass=PAYLOAD_MASS, stride=stride, iters=iters,
                         friction0=ff.friction, K0=K)
    out["timings_s"]["full"] = time.perf_counter() - t0
    out["K_full"], out["K_full_se"] = full.K, full.K_se
    out["base_rank"], out["base_cond"] = full.base["rank"], full.base["cond"]
    out["K_reference"] = MAMEDOV_UR10E_DRIVE_GAINS
    # ---- predictions
    ph = prepare(hold, spec, trim=1.0)
    meas = ph.current
    pred = {"nominal": predict_currents(nom, ph.q, ph.qd, ph.qdd, friction=False),
            "paper": predict_currents(model_b, ph.q, ph.qd, ph.qdd, gu),
            "full": predict_currents(full.robot, ph.q, ph.qd, ph.qdd)}
    out["holdout_rms"] = {k: rms(v - meas) for k, v in pred.items()}
    Q, I = zip(*(static_poses(p, max_speed=0.05) for p in poses))
    Q, I = np.concatenate(Q), np.concatenate(I)
    z = np.zeros_like(Q)
    # at rest the friction of eq. (23) is undetermined (static friction anywhere within the
    # Coulomb band): static poses are predicted by the rigid-body part alone, g(q) / K
    sp = {"nominal": predict_currents(nom, Q, z, z, friction=False),
          "paper": predict_currents(model_b, Q, z, z, gu, friction=False),
          "full": predict_currents(full.robot, Q, z, z, friction=False)}
    out["static_rms"] = {k: rms(v - I) for k, v in sp.items()}
    out["static_rms_with_rest_friction"] = {
        "paper": rms(predict_currents(model_b, Q, z, z, gu, friction=False) + gu.offset - I),
        "full": rms(predict_currents(full.robot, Q, z, z) - I)}
    out["models"] = {"paper": model_b, "full": full.robot}
    return out


def markdown(out) -> str:
    """The docs table."""
    J = " | ".join(f"J{j + 1}" for j in range(6))
    lines = ["| data | model | " + J + " |", "|---|---|" + "---:|" * 6]
    for what, key in (("held-out 15harm run", "holdout_rms"), ("static poses p1-p7", "static_rms")):
        for m in ("nominal", "paper", "full"):
            lines.append(f"| {what} | {m} | " + " | ".join(f"{x:.3f}" for x in out[key][m]) + " |")
    lines += ["", "| drive gain [N m/A] | " + J + " |", "|---|" + "---:|" * 6]
    lines.append("| published (Mamedov & Mikhel; K1 fixed) | " + " | ".join(f"{x:.4f}" for x in out["K_reference"]) + " |")
    lines.append("| (b) paper, adapted | " + " | ".join(f"{x:.4f}" for x in out["K_paper"]) + " |")
    lines.append("| (c) full identification | " + " | ".join(f"{x:.4f}" for x in out["K_full"]) + " |")
    lines.append("| (c) standard error | " + " | ".join(f"{x:.2g}" for x in out["K_full_se"]) + " |")
    return "\n".join(lines)
