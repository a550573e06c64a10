"""The batched closed forms of a constant robot (numbers folded into the program) against pinocchio.

``jax.jit(jax.vmap(...))`` of the public functions with the robot closed over takes the
structure-of-arrays closed form of :mod:`urhrc.model.rbd` with the robot's numbers folded in
(zeros and ones of the DH table dropped). tests/model/test_dynamics.py passes the robot as a jit argument
(nothing folded); here the UR10 (alpha in {0, +-pi/2}: most entries fold) and a generic DH arm
(alpha, theta offsets and base with no zero or one: nothing folds but the identity parts).
"""
from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pinocchio as pin
import pytest

import urhrc
from urhrc.model import dynamics as D
from urhrc.model.pinocchio_bridge import to_pinocchio

N = 24
TOL = 1e-9


def _generic():
    r = urhrc.ur10()
    dh = np.array([[0.05, 1.2, 0.13, 0.1], [-0.6, 0.3, 0.02, -0.2], [-0.55, -0.4, 0.01, 0.3],
                   [0.02, 1.1, 0.16, 0.0], [0.01, -1.3, 0.12, 0.25], [0.0, 0.2, 0.09, -0.15]])
    base = pin.SE3(pin.rpy.rpyToMatrix(np.array([0.2, -0.1, 0.4])), np.array([0.1, -0.05, 0.3])).homogeneous
    return r.replace(dh=dh, base=base, gravity=np.array([0.3, -0.2, -9.79]))


ROBOTS = {"ur10": urhrc.ur10(), "generic": _generic()}


def _rel(a, b):
    a, b = np.asarray(a), np.asarray(b)
    return float(np.abs(a - b).max() / max(np.abs(b).max(), 1.0))


def _pin_refs(robot, q, qd):
    """pinocchio's M, g, C and flange Jacobian (world-aligned) per state."""
    model = to_pinocchio(robot)
    data = model.createData()
    fid = model.getFrameId("flange")
    out = []
    for s in range(len(q)):
        Mp = pin.crba(model, data, q[s])
        Cp = pin.computeCoriolisMatrix(model, data, q[s], qd[s]).copy()
        gp = pin.computeGeneralizedGravity(model, data, q[s]).copy()
        pin.computeJointJacobians(model, data, q[s])
        pin.framesForwardKinematics(model, data, q[s])
        out.append((np.triu(Mp) + np.triu(Mp, 1).T, gp, Cp, pin.getFrameJacobian(model, data, fid, pin.LOCAL_WORLD_ALIGNED)))
    return out


def _states(robot, n, seed):
    rng = np.random.default_rng(seed)
    return rng.uniform(-np.pi, np.pi, (n, 6)), rng.uniform(-1, 1, (n, 6)) * np.asarray(robot.qd_max)


@pytest.mark.parametrize("name", list(ROBOTS))
def test_folded_batch_matches_pinocchio(name):
    """The public M, g, C^T qd and C (ur10), dynamics_terms' M, C^T qd, g, J (generic): within
    1e-9 of pinocchio."""
    robot = ROBOTS[name]
    q, qd = _states(robot, N, 7)
    if name == "ur10":                 # one closed form (rbd.terms) behind both: each compile is seconds
        f = lambda q, qd: (D.mass_matrix(robot, q), D.gravity(robot, q), D.coriolis_transpose_qd(robot, q, qd),
                           D.coriolis_matrix(robot, q, qd))
    else:
        f = lambda q, qd: D.dynamics_terms(robot, q, qd)        
    got = [np.asarray(x) for x in jax.jit(jax.vmap(f))(q, qd)]
    for s, (Mp, gp, Cp, Jp) in enumerate(_pin_refs(robot, q, qd)):
        ref = {"M": Mp, "g": gp, "CTqd": Cp.T @ qd[s], "C": Cp, "J": Jp}
        keys = ("M", "g", "CTqd", "C") if name == "ur10" else ("M", "CTqd", "g", "J")
        for a, k in zip(got, keys):
            assert _rel(a[s], ref[k]) < TOL, (name, k, s, _rel(a[s], ref[k]))


def test_folded_float32():
    """With x64 on, a float32 robot's batched program is float32 throughout (no promoted
    constants) and agrees with pinocchio (float64) to float32 rounding."""
    r = urhrc.ur10().astype(jnp.float32)
    f = jax.jit(jax.vmap(lambda q, qd: (D.mass_matrix(r, q), D.gravity(r, q), D.coriolis_transpose_qd(r, q, qd))))
    q, qd = _states(r, 8, 3)
    q32, qd32 = jnp.asarray(q, jnp.float32), jnp.asarray(qd, jnp.float32)
    with jax.enable_x64(True):
        assert "f64" not in f.lower(q32, qd32).as_text()
        got = f(q32, qd32)
    assert all(o.dtype == jnp.float32 for o in got)
    q, qd = np.asarray(q32, np.float64), np.asarray(qd32, np.float64)
    for s, (Mp, gp, Cp, _) in enumerate(_pin_refs(urhrc.ur10(), q, qd)):
        for a, b in zip(got, (Mp, gp, Cp.T @ qd[s])):
            assert _rel(a[s], b) < 2e-6
