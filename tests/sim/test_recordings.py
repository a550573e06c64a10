"""urhrc.sim.recordings.record (the one generator of synthetic recordings) against pinocchio's RNEA,
the closed forms of eq. (23) and of the effects, and the truth's noise table."""
import numpy as np
import pinocchio as pin
import pytest

from urhrc.model.dynamics import eq23
from urhrc.model.effects import make
from urhrc.model.pinocchio_bridge import to_pinocchio
from urhrc.sim.recordings import exciting_trajectory, record, sinusoid_experiment
from urhrc.sim.truth import paper_truth, ur10e_real_truth

pytestmark = pytest.mark.usefixtures("x64")


def _rnea(robot, q, qd, qdd):
    m = to_pinocchio(robot)
    d = m.createData()
    return np.stack([pin.rnea(m, d, a, b, c).copy() for a, b, c in zip(q, qd, qdd)])


def _fric(robot, qd):
    f = robot.friction
    return eq23(*(np.asarray(x, float) for x in (f.a, f.b, f.S, f.alpha, f.nu)), qd, xp=np)


def test_currents_are_the_true_robots():
    """Noise-free: rigid body (payload folded in) / K + eq. (23) + a load-dependent effect that sees
    the rigid-body torque of the loaded arm, as the plant's effects do."""
    truth = paper_truth().with_effects(make("load_friction", 1, mu=0.05), make("current_offset", 3, c=-0.1))
    t, q, qd, qdd = exciting_trajectory(np.random.default_rng(0), T=3.0, fs=100.0)
    payload = (2.0, (0.0, 0.02, 0.08))
    d = record(truth, t, q, qd, qdd, payload=payload, noise=False, with_qdd=True)
    r = truth.robot.with_payload(*payload)
    tau = _rnea(r, q, qd, qdd)
    K = np.asarray(r.drive_gain)
    want = tau / K + _fric(r, qd)
    want[:, 1] += 0.05 * np.abs(tau[:, 1]) * np.tanh(qd[:, 1] / 0.01) / K[1]
    want[:, 3] -= 0.1
    assert np.abs(d.current - want).max() < 1e-9
    np.testing.assert_array_equal(d.q, q)
    np.testing.assert_array_equal(d.qdd, qdd)
    assert d.meta["payload_mass"] == 2.0


def test_noise_is_the_truths_sensors():
    truth = ur10e_real_truth(seed=1)                        # the real UR10e's measured noise table
    d0 = sinusoid_experiment(truth, duration=40.0, seed=0).current
    s = truth.sensors
    t = np.arange(len(d0)) / 125.0
    w = np.pi / 20
    q = np.array([0.0, -np.pi / 2, 0.0, -np.pi / 2, 0.0, 0.0]) + np.pi / 4 * np.sin(w * t)[:, None]
    qd = np.pi / 4 * w * np.cos(w * t)[:, None] * np.ones(6)
    qdd = -np.pi / 4 * w ** 2 * np.sin(w * t)[:, None] * np.ones(6)
    clean = record(truth, t, q, qd, qdd, noise=False).current
    noisy = record(truth, t, q, qd, qdd, seed=3000)
    np.testing.assert_allclose(d0, noisy.current, atol=1e-12)           # the experiment is record()
    ratio = np.std(noisy.current - clean, 0) / np.asarray(s.current_std)
    assert np.all(np.abs(ratio - 1) < 0.05), ratio                   # 5000 samples: 1 % standard error
    rq = np.std(noisy.q - q, 0) / np.asarray(s.q_std)
    assert np.all(np.abs(rq - 1) < 0.05), rq
    # the same rng gives the same recording; noise drawn current first, then q, then qd
    rng = np.random.default_rng(3000)
    i = clean + rng.normal(size=clean.shape) * np.asarray(s.current_std)
    np.testing.assert_allclose(noisy.current, i, atol=1e-12)
