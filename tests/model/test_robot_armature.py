"""Why ``load_model`` accepts the shipped ``data/models/ur10e_full`` with armature[0] = -0.725
kg m^2 while it refuses negative masses (issue 26.7). Data fix only the sums on the mass matrix's
diagonal (a joint's rotor inertia plus the link inertias about its axis), so a fit may move
inertia between them; the physical requirement is M(q) positive definite. Checked against
pinocchio's CRBA (its own armature term) at 500 configurations in the joint limits: positive
definite, joint 1's diagonal well above zero, and equal to urhrc's M."""
from pathlib import Path

import jax
import numpy as np
import pytest

import urhrc
from urhrc.model.dynamics import mass_matrix
from urhrc.model.robot import RobotDescriptionError, validate

pin = pytest.importorskip("pinocchio")
from urhrc.model.pinocchio_bridge import to_pinocchio  # noqa: E402

MODEL = Path(__file__).resolve().parents[2] / "data" / "models" / "ur10e_full"


def test_negative_armature_is_accepted_because_m_stays_positive_definite(x64):
    r = urhrc.load_model(MODEL)
    arm = np.asarray(r.armature)
    assert arm[0] == pytest.approx(-0.7249, abs=1e-4) and np.all(arm[1:] > 0)
    model = to_pinocchio(r)
    data = model.createData()
    lo, hi = np.maximum(np.asarray(r.q_min), -np.pi), np.minimum(np.asarray(r.q_max), np.pi)
    Q = np.random.default_rng(0).uniform(lo, hi, (500, 6))
    M_pin = []
    for q in Q:
        M = pin.crba(model, data, q).copy()
        M_pin.append(np.triu(M) + np.triu(M, 1).T)
    M_pin = np.asarray(M_pin)
    M_ur = np.asarray(jax.vmap(lambda q: mass_matrix(r, q))(Q))
    np.testing.assert_allclose(M_ur, M_pin, atol=1e-8)
    assert np.linalg.eigvalsh(M_pin).min() > 0.2                 # 0.25 kg m^2 at the worst sample
    assert M_pin[:, 0, 0].min() > 3.0                            # joint 1: 3.9 kg m^2 at least, armature included


def test_a_negative_mass_is_still_refused():
    r = urhrc.load_model(MODEL)
    m = np.asarray(r.mass).copy()
    m[2] = -1.0
    with pytest.raises(RobotDescriptionError, match="masses must be >= 0"):
        validate(r.replace(mass=m))
