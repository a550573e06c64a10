"""urhrc.model.evaluate (the one evaluation of a model along a recording) against pinocchio's RNEA
and the closed forms of eq. (23) and of the effects."""
import numpy as np
import pinocchio as pin
import pytest

import urhrc
from urhrc.model.dynamics import eq23, link_params
from urhrc.model.effects import make
from urhrc.model.evaluate import (friction_currents, gravity_jacobian_batch, link_regressor, model_currents,
                                  rigid_torque)
from urhrc.model.pinocchio_bridge import to_pinocchio
from urhrc.sim.truth import paper_truth

pytestmark = pytest.mark.usefixtures("x64")
N = 300


@pytest.fixture(scope="module")
def rec():
    robot = paper_truth().robot.with_payload(2.5, (0.02, -0.01, 0.06))     # armature, payload, true K, friction
    rng = np.random.default_rng(3)
    q = rng.uniform(-np.pi, np.pi, (N, 6))
    qd = rng.uniform(-1.0, 1.0, (N, 6))
    qdd = rng.uniform(-2.0, 2.0, (N, 6))
    model = to_pinocchio(robot)
    data = model.createData()
    tau = np.stack([pin.rnea(model, data, a, b, c).copy() for a, b, c in zip(q, qd, qdd)])
    g = np.stack([pin.computeGeneralizedGravity(model, data, a).copy() for a in q])
    return dict(robot=robot, t=np.arange(N) * 0.01, q=q, qd=qd, qdd=qdd, tau=tau, g=g)


def _fric(robot, qd):
    f = robot.friction
    return eq23(*(np.asarray(x, float) for x in (f.a, f.b, f.S, f.alpha, f.nu)), qd, xp=np)


def _rel(a, b):
    return float(np.abs(a - b).max() / max(np.abs(b).max(), 1.0))


def test_rigid_torque_is_pinocchio_rnea(rec):
    r = rec["robot"]
    assert _rel(rigid_torque(r, rec["q"], rec["qd"], rec["qdd"]), rec["tau"]) < 1e-10
    assert _rel(rigid_torque(r, rec["q"], rec["qd"], rec["qdd"], gravity=False), rec["tau"] - rec["g"]) < 1e-10
    # params replace the robot's own; an effect that is no rigid body does not change it
    p = np.asarray(link_params(r))
    rv = r.with_effects(make("viscous", 2, fv=4.0))
    assert _rel(rigid_torque(rv, rec["q"], rec["qd"], rec["qdd"], params=p), rec["tau"]) < 1e-10
    assert rigid_torque(r, rec["q"][:0], rec["qd"][:0], rec["qdd"][:0]).shape == (0, 6)


@pytest.mark.slow
def test_regressor_and_gravity_jacobian(rec):      # compiles the link regressor (2048-sample chunks)
    r = rec["robot"]
    Y = link_regressor(r, rec["q"], rec["qd"], rec["qdd"])
    tau_lin = np.einsum("sjkp,kp->sj", Y, np.asarray(link_params(r)))
    assert _rel(tau_lin + np.asarray(r.armature) * rec["qdd"], rec["tau"]) < 1e-10
    G = gravity_jacobian_batch(r, rec["q"])
    assert _rel(G @ np.asarray(r.gravity, float), rec["g"]) < 1e-10


def test_currents_closed_form(rec):
    r, q, qd, qdd, t = rec["robot"], rec["q"], rec["qd"], rec["qdd"], rec["t"]
    K = np.asarray(r.drive_gain)
    np.testing.assert_allclose(friction_currents(r, qd), _fric(r, qd), atol=1e-13)
    base = rec["tau"] / K + _fric(r, qd)                                   # eq. (24)
    assert _rel(model_currents(r, t, q, qd, qdd), base) < 1e-10
    assert _rel(model_currents(r, t, q, qd, qdd, friction=False), rec["tau"] / K) < 1e-10
    gc = np.random.default_rng(1).normal(size=(N, 6))
    assert _rel(model_currents(r, t, q, qd, qdd, gravity_current=gc), (rec["tau"] - rec["g"]) / K + _fric(r, qd) + gc) < 1e-10
    # a torque effect, a measurement effect and a time-dependent one, against their closed forms
    rf = r.with_effects(make("viscous", 1, fv=3.0), make("current_offset", 4, c=0.25),
                        make("drift_friction", 2, fv0=0.5, rate=0.1))
    want = base.copy()
    want[:, 1] += 3.0 * qd[:, 1] / K[1]
    want[:, 2] += (0.5 + 0.1 * t) * qd[:, 2] / K[2]
    want[:, 4] += 0.25
    assert _rel(model_currents(rf, t, q, qd, qdd), want) < 1e-10
    assert _rel(model_currents(rf, t, q, qd, qdd, effects=False), base) < 1e-10
    # a given rigid-body torque is the one the currents and the load-dependent effects see
    rl = r.with_effects(make("load_friction", 0, mu=0.1))
    got = model_currents(rl, t, q, qd, qdd, tau=rec["tau"])
    load = 0.1 * np.abs(rec["tau"][:, 0]) * np.tanh(qd[:, 0] / 0.01) / K[0]
    assert _rel(got[:, 0], base[:, 0] + load) < 1e-10


def test_gravity_current_excludes_tau():
    r = urhrc.ur10()
    z = np.zeros((3, 6))
    with pytest.raises(ValueError, match="tau or gravity_current"):
        model_currents(r, None, z, z, z, tau=z, gravity_current=z)
