"""The simulated UR servo's integral action and friction feed-forward (``Truth.servo_ki``,
``Truth.servo_ff_friction``; law in :mod:`urhrc.sim.plant`).

A held pose (``qd_cmd = 0``) under a constant wrench on the tool, noise-free paper plant, MuJoCo C
(``Plant.c_step``). References: the exact static equilibria ``M w^2 e = -(tau_ext - (1 - c) tau_f(0))``
of the PD, and for the PI the continuous closed loop ``M (e''' + 2 w e'' + w^2 e' + ki w^2 e) =
-d/dt tau_ext`` (impulse response of ``1 / (s^3 + 2 w s^2 + w^2 s + ki w^2)``, by ``expm``).
"""
from __future__ import annotations

import jax
import mujoco
import numpy as np
import pytest
from scipy.linalg import expm

import urhrc
from urhrc import sim
from urhrc.model.dynamics import friction_torque
from urhrc.model.robot import Friction

Q0 = np.array([0.3, -1.2, 1.4, -1.8, -1.5, 0.4])
WRENCH = np.array([20.0, -15.0, 30.0, 0.0, 0.0, 0.0])      # [N] on the held part, world
#: ``q - q0`` [rad] after 0.5 s of WRENCH, default servo (w = 150 rad/s), from the PD servo before
#: servo_ki / servo_ff_friction existed (commit 89d02b8)
OLD_DEFLECTION = np.array([1.2292590623930177e-04, -9.0540793504789718e-05, -1.5109387382650219e-04,
                           -1.5713142666440305e-04, 4.6079406527610445e-04, 7.3535314376593774e-07])


pytestmark = pytest.mark.usefixtures("x64")       # float64 for the module (tests/conftest.py)


def hold(truth, T, h=0.002):
    """``(q - q0)`` (T, 6) [rad] and the last labels' tau_ext (6,), wrench on from the first step."""
    p = sim.Plant(urhrc.ur10(), truth=truth)
    p.c_reset(Q0, dt=h)
    qs = []
    for _ in range(T):
        m, lab = p.c_step(np.zeros(6), ee_wrench=WRENCH)
        qs.append(np.asarray(m.q))
    return p, np.array(qs) - Q0, np.asarray(lab.tau_ext)


def inertia(p, q):
    m = p.mjmodel()
    d = mujoco.MjData(m)
    d.qpos[:] = q
    mujoco.mj_forward(m, d)
    M = np.zeros((6, 6))
    mujoco.mj_fullM(m, d, M)
    return M


@pytest.fixture(scope="module")
def truth0(x64):
    return sim.paper_truth(noise=0.0)


def test_defaults_are_the_pd_servo(truth0):
    """Defaults = the fields given explicitly (bit for bit), the old servo's deflection (to rounding)
    and the PD's static equilibrium ``(w^2 M)^-1 tau_ext`` (friction fed forward: no friction offset)."""
    assert np.array_equal(truth0.servo_ki, np.zeros(6)) and float(truth0.servo_ff_friction) == 1.0
    p, d, te = hold(truth0, 250)
    _, d2, _ = hold(truth0.replace(servo_ki=np.zeros(6), servo_ff_friction=np.asarray(1.0)), 250)
    np.testing.assert_array_equal(d, d2)
    np.testing.assert_allclose(d[-1], OLD_DEFLECTION, rtol=1e-9, atol=1e-13)
    w = np.asarray(truth0.servo_gain)
    ref = np.linalg.solve(w[:, None] ** 2 * inertia(p, Q0 + d[-1]), te)
    np.testing.assert_allclose(d[-1], ref, rtol=2e-3, atol=1e-7)


@pytest.mark.parametrize("c", [0.0, 0.5])
def test_unknown_friction_deflects_the_pd(truth0, c):
    """``servo_ff_friction = c``: the PD holds ``tau_ext - (1 - c) tau_f(0)`` (the friction at rest it
    does not feed forward), joints 1-3 (the wrist's tanh friction creeps for seconds)."""
    t = truth0.replace(servo_ff_friction=np.asarray(c))
    p, d, te = hold(t, 250)
    tf0 = np.asarray(friction_torque(t.robot, np.zeros(6)))
    w = np.asarray(t.servo_gain)
    ref = np.linalg.solve(w[:, None] ** 2 * inertia(p, Q0 + d[-1]), te - (1.0 - c) * tf0)
    np.testing.assert_allclose(d[-1, :3], ref[:3], rtol=5e-3)
    ref1 = np.linalg.solve(w[:, None] ** 2 * inertia(p, Q0 + d[-1]), te)
    assert np.all(np.abs(ref - ref1)[:3] > 20 * np.abs(d[-1] - ref)[:3])     # the offset is resolved


def test_integral_removes_the_deflection(truth0):
    """ki > 0, friction not fed forward: the held joints return to q_ref (error -> 0 while the PD
    deflects by (w^2 M)^-1 tau_ext), along the analytic third-order response (frictionless arm,
    w = 30 rad/s so that the 2 ms step is close to continuous)."""
    w, ki, T, h = 30.0, 10.0, 600, 0.002
    t = truth0.replace(robot=truth0.robot.replace(friction=Friction.zeros(6)), servo_gain=np.full(6, w),
                       servo_ki=np.full(6, ki), servo_ff_friction=np.asarray(0.0))
    p, d, te = hold(t, T, h)
    x = np.linalg.solve(inertia(p, Q0), te)                       # M^-1 tau_ext
    pd = x / w ** 2                                               # the PD's deflection
    A = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [-ki * w * w, -w * w, -2.0 * w]])
    imp = np.array([(expm(A * (k + 1) * h) @ np.array([0.0, 0.0, 1.0]))[0] for k in range(T)])
    ref = imp[:, None] * x[None]
    peak = np.abs(ref).max(0)
    assert np.all(np.abs(d - ref).max(0) < 0.06 * peak)          # discretisation: ~3 %
    assert np.all(np.abs(d[-1]) < 1e-3 * np.abs(pd) + 1e-9)       # steady-state error -> 0
    # with the paper's friction (not fed forward) and the default gain: joints 1-3 back at q_ref
    t2 = truth0.replace(servo_ki=np.full(6, 20.0), servo_ff_friction=np.asarray(0.0))
    p2, d2, te2 = hold(t2, 400)
    pd2 = np.linalg.solve(np.asarray(t2.servo_gain)[:, None] ** 2 * inertia(p2, Q0), te2)
    assert np.all(np.abs(d2[-1, :3]) < 0.02 * np.abs(pd2[:3]))


@pytest.mark.slow
def test_integral_state_through_both_backends(truth0):
    """The integral is carried by the MJX scan as by the C backend (same traces, float64; the MJX
    compile is most of this test's time)."""
    t = truth0.replace(servo_ki=np.full(6, 20.0), servo_ff_friction=np.asarray(0.0))
    p = sim.Plant(urhrc.ur10(), truth=t)
    sc = sim.scenarios(jax.random.key(4), n=2, duration=0.3, p_contact=1.0, motions=("hold",))
    a = sim.rollout(p, sc, backend="mujoco")
    b = sim.rollout(p, sc, backend="mjx")
    np.testing.assert_allclose(a.state.q, b.state.q, atol=1e-9)
    np.testing.assert_allclose(a.state.tau_motor, b.state.tau_motor, rtol=1e-6, atol=1e-6)
    pd = sim.rollout(sim.Plant(urhrc.ur10(), truth=t.replace(servo_ki=np.zeros(6))), sc, backend="mujoco")
    assert np.abs(a.state.tau_motor - pd.state.tau_motor).max() > 1e-3   # the integral acts
