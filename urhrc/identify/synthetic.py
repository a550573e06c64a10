"""Synthetic experiments with a planted truth (for tests, benchmarks and demos).

Currents are :func:`urhrc.motor_currents` of the *true* robot (``paper_truth().robot``, with
the payload where the experiment has one) along an analytic trajectory, plus Gaussian noise of
``Sensors.current_std``; positions get ``Sensors.q_std`` noise. Nothing here is used by the
identification itself.
"""
from __future__ import annotations


import jax
import numpy as np

from ..io import Dataset
from ..model.dynamics import eq23
from ..model.robot import Robot
from ._common import rigid_body_torque
from ..model.effects import recording_currents

__all__ = ["simulate", "static_poses_experiment", "joint1_experiment", "friction_experiment",
           "sinusoid_experiment", "PAYLOAD_COM"]

#: an asymmetric payload centre of mass [m] (flange frame), so that K_6 is observable
PAYLOAD_COM = (0.06, 0.05, 0.06)


def _currents(robot, q, qd, qdd, t=None):
    """Eq. (24), ``urhrc.motor_currents`` batched (Newton-Euler inverse dynamics), with the true
    robot's effects (``robot.effects``, stateful ones by a scan along ``t``)."""
    f = robot.friction
    fr = eq23(f.a, f.b, f.S, f.alpha, f.nu, qd, xp=np)
    tau = rigid_body_torque(robot, q, qd, qdd)
    i = tau / np.asarray(robot.drive_gain) + fr
    if not robot.effects:
        return i
    t = np.arange(len(q)) * 0.008 if t is None else np.asarray(t, float)
    return np.asarray(recording_currents(robot, t, q, qd, qdd, i, tau))


def simulate(truth, t, q, qd, qdd, payload=None, seed=0, name="sim", labels=None, noise=True) -> Dataset:
    """A :class:`Dataset` of the true plant along ``q(t)`` (analytic qd, qdd)."""
    robot: Robot = truth.robot
    if payload is not None:
        robot = robot.with_payload(*payload)
    with jax.enable_x64(True):
        i = _currents(robot, *(np.asarray(x, np.float64) for x in (q, qd, qdd)), t=np.asarray(t, np.float64))
    rng = np.random.default_rng(seed)
    s = truth.sensors
    if noise:
        i = i + rng.normal(size=i.shape) * np.asarray(s.current_std)
        qm = q + rng.normal(size=q.shape) * np.asarray(s.q_std)
        qdm = qd + rng.normal(size=q.shape) * np.asarray(s.qd_std)
    else:
        qm, qdm = q, qd
    meta = {"experiment": name, "payload_mass": float(payload[0]) if payload else 0.0,
            "source": f"synthetic:{name}"}
    return Dataset(t=t, q=qm, qd=qdm, current=i, labels=labels or {}, robot=robot.name, meta=meta)


def static_poses_experiment(truth, n_poses=500, seed=0, payload=None, noise_seed=None,
                            samples_per_pose=25, fs=125.0) -> Dataset:
    """``n_poses`` random static configurations like the paper's 500 poses.

    Each pose is held for ``samples_per_pose`` samples (``labels['pose']`` tells them apart;
    :func:`urhrc.identify.paper.static_poses` averages them, as a controller reading the
    current "statically when each desired position was reached" would).
    """
    rng = np.random.default_rng(seed)
    qp = rng.uniform(-np.pi, np.pi, (n_poses, 6))
    q = np.repeat(qp, samples_per_pose, axis=0)
    z = np.zeros_like(q)
    pose = np.repeat(np.arange(n_poses), samples_per_pose)
    return simulate(truth, np.arange(len(q)) / fs, q, z, z, payload,
                    seed=seed + 1 if noise_seed is None else noise_seed, name="static_poses",
                    labels={"pose": pose})


def _cubic_moves(targets, durations, rest, fs):
    """Rest-to-rest quintic segments through ``targets`` (positions, velocities, accelerations)."""
    qs, vs, as_ = [], [], []
    q0 = targets[0]
    for q1, T in zip(targets[1:], durations):
        n = int(round(T * fs))
        s = np.arange(n) / fs / T
        d = q1 - q0
        # quintic (minimum jerk): continuous acceleration, as a real servo would produce
        qs.append(q0 + d * (10 * s ** 3 - 15 * s ** 4 + 6 * s ** 5))
        vs.append(d * (30 * s ** 2 - 60 * s ** 3 + 30 * s ** 4) / T)
        as_.append(d * (60 * s - 180 * s ** 2 + 120 * s ** 3) / T ** 2)
        nr = int(round(rest * fs))
        qs.append(np.full(nr, q1))
        vs.append(np.zeros(nr))
        as_.append(np.zeros(nr))
        q0 = q1
    q, v, a = (np.concatenate(x) for x in (qs, vs, as_))
    return np.arange(len(q)) / fs, q, v, a


def friction_experiment(truth, joint, n_samples=10000, fs=125.0, seed=0, base_pose=None) -> Dataset:
    """Joint ``joint`` (0-based) moving alone in rest-to-rest quintic moves of several speeds (Sec. 4.4)."""
    rng = np.random.default_rng(100 + joint + 7 * seed)
    base = np.array([0.0, -np.pi / 2, 0.0, -np.pi / 2, 0.0, 0.0]) if base_pose is None else np.asarray(base_pose)
    amp = 1.2
    targets, durs = [0.0], []
    total = 0.0
    k = 0
    while total * fs < n_samples:
        vmax = 0.05 + 0.95 * rng.uniform() ** 1.5           # [rad/s] peak speed of the move
        d = amp * (1 if k % 2 == 0 else -1) * rng.uniform(0.5, 1.0)
        tgt = np.clip(targets[-1] + d, -amp, amp)
        T = max(1.875 * abs(tgt - targets[-1]) / vmax, 4.0)   # slow: qdd < ~0.9 rad/s^2
        targets.append(tgt)
        durs.append(T)
        total += T + 0.4
        k += 1
    t, qj, vj, aj = _cubic_moves(np.array(targets), durs, 0.4, fs)
    t, qj, vj, aj = t[:n_samples], qj[:n_samples], vj[:n_samples], aj[:n_samples]
    q = np.tile(base, (len(t), 1))
    qd = np.zeros_like(q)
    qdd = np.zeros_like(q)
    q[:, joint] += qj
    qd[:, joint] = vj
    qdd[:, joint] = aj
    return simulate(truth, t, q, qd, qdd, seed=1000 + joint + seed, name=f"friction_joint_{joint + 1}")


def joint1_experiment(truth, payload=None, duration=60.0, fs=125.0, seed=0) -> Dataset:
    """Joint 1 alone, arm stretched almost parallel to the ground (for K_1, Sec. 4.3)."""
    t = np.arange(int(duration * fs)) / fs
    w = 2 * np.pi * np.array([0.1, 0.23, 0.37])
    A = np.array([1.0, 0.35, 0.15])
    q1 = (A[:, None] * np.sin(w[:, None] * t)).sum(0)
    v1 = (A[:, None] * w[:, None] * np.cos(w[:, None] * t)).sum(0)
    a1 = -(A[:, None] * w[:, None] ** 2 * np.sin(w[:, None] * t)).sum(0)
    q = np.tile(np.array([0.0, -0.1, 0.0, -np.pi / 2, 0.0, 0.0]), (len(t), 1))
    qd = np.zeros_like(q)
    qdd = np.zeros_like(q)
    q[:, 0], qd[:, 0], qdd[:, 0] = q1, v1, a1
    return simulate(truth, t, q, qd, qdd, payload, seed=2000 + seed + (0 if payload is None else 1),
                    name="joint1")


def sinusoid_experiment(truth, duration=80.0, fs=125.0, seed=0, payload=None) -> Dataset:
    """The paper's validation motion: q_j = -pi/2 + pi/4 sin(pi t/20) (j = 2, 4), pi/4 sin(...) else."""
    t = np.arange(int(duration * fs)) / fs
    w = np.pi / 20
    off = np.array([0.0, -np.pi / 2, 0.0, -np.pi / 2, 0.0, 0.0])
    s, c = np.sin(w * t)[:, None], np.cos(w * t)[:, None]
    q = off + np.pi / 4 * s
    qd = np.pi / 4 * w * c * np.ones(6)
    qdd = -np.pi / 4 * w ** 2 * s * np.ones(6)
    return simulate(truth, t, q, qd, qdd, payload, seed=3000 + seed, name="sinusoid")
