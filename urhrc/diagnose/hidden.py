"""Recordings with hidden effects: a planted ground truth for testing diagnosis.

:func:`hidden_effect_case` draws a smooth exciting trajectory
(:func:`urhrc.sim.recordings.exciting_trajectory`: sums of sines within the limits, analytic
``qd`` and ``qdd``) and one or two effects the model lacks, on random joints, with random shapes
and random sizes (4 to 12 times the current noise on the joint it acts on), and records the true
robot (``urhrc.sim.truth.paper_truth``'s, the hidden effects appended) along it with
:func:`urhrc.sim.recordings.record` (the model's evaluation along a recording,
:func:`urhrc.model.evaluate.model_currents`, plus the truth's Gaussian current noise).
"""
from __future__ import annotations

import dataclasses

import jax
import numpy as np

from ..io.signals import differentiate
from ..model import dynamics as dyn
from ..model.effects import PAYLOAD_PARAMS, make
from ..model.evaluate import model_currents, rigid_torque
from ..sim.recordings import exciting_trajectory, record
from ..sim.truth import Sensors, Truth, paper_truth

#: the kinds a hidden case draws from (eq. (23)'s sigmoid is in every model already)
HIDDEN_KINDS = ("viscous", "coulomb", "stribeck", "load_friction", "drift_friction", "armature",
                "cogging", "spring", "current_offset", "gain_error", "deadzone", "payload", "tilt",
                "joint_elasticity", "delay")

def _draw(kind, rng, n, q, T):
    """An effect of ``kind`` with unit size and random shape on a random joint, and the names of its
    size params: :func:`unit_effect`, except the shapes this older set draws its own way."""
    j = int(rng.integers(n))
    if kind == "coulomb":
        return make(kind, j, fc_pos=1.0, fc_neg=rng.uniform(0.4, 1.6),
                    v_eps=float(np.exp(rng.uniform(np.log(0.003), np.log(0.03))))), ("fc_pos", "fc_neg")
    if kind == "cogging":
        ph = rng.uniform(0, 2 * np.pi)
        return make(kind, j, A=np.cos(ph), B=np.sin(ph), period=2 * np.pi / int(rng.integers(3, 41))), ("A", "B")
    if kind == "spring":
        return make(kind, j, k=1.0, q0=float(np.mean(q[:, j]) + rng.uniform(-0.5, 0.5))), ("k",)
    if kind == "joint_elasticity":
        return make(kind, j, c=1.0), ("c",)
    if kind in ("memory_friction", "backlash"):
        raise KeyError(kind)
    return unit_effect(kind, j, rng, T)


def unit_effect(kind, j, rng, duration):
    """A unit-size effect of ``kind`` on 0-based joint ``j`` with a drawn shape, and its size names."""
    if kind == "viscous":
        return make(kind, j, fv=1.0), ("fv",)
    if kind == "coulomb":
        return make(kind, j, fc_pos=1.0, fc_neg=rng.uniform(0.4, 1.6), v_eps=float(rng.choice([0.003, 0.01, 0.03]))), \
            ("fc_pos", "fc_neg")
    if kind == "stribeck":
        return make(kind, j, fs=1.0, vs=rng.uniform(0.03, 0.2)), ("fs",)
    if kind == "load_friction":
        return make(kind, j, mu=1.0), ("mu",)
    if kind == "drift_friction":
        return make(kind, j, fv0=-rng.uniform(0, 0.5) * duration, rate=1.0), ("fv0", "rate")
    if kind == "armature":
        return make(kind, j, Ia=1.0), ("Ia",)
    if kind == "cogging":
        ph = rng.uniform(0, 2 * np.pi)
        return make(kind, j, A=np.cos(ph), B=np.sin(ph), period=2 * np.pi / int(rng.integers(3, 30))), ("A", "B")
    if kind == "spring":
        return make(kind, j, k=1.0, q0=float(rng.uniform(-0.5, 0.5))), ("k",)   # q0 set from the run below
    if kind == "current_offset":
        return make(kind, j, c=float(rng.choice([-1.0, 1.0]))), ("c",)
    if kind == "gain_error":
        return make(kind, j, e=float(rng.choice([-1.0, 1.0]))), ("e",)
    if kind == "deadzone":
        return make(kind, j, width=0.05), ("width",)
    if kind == "payload":
        m = rng.uniform(1.0, 4.0)
        com = np.array([rng.uniform(-0.05, 0.05), rng.uniform(-0.05, 0.05), rng.uniform(0.02, 0.12)])
        pi = np.asarray(dyn.inertia_to_params(m, com, np.diag(rng.uniform(0.002, 0.01, 3)))) / m
        return make(kind, -1, **dict(zip(PAYLOAD_PARAMS, pi.tolist()))), PAYLOAD_PARAMS
    if kind == "tilt":
        a = rng.uniform(0, 2 * np.pi)
        return make(kind, -1, rx=0.01 * np.cos(a), ry=0.01 * np.sin(a)), ("rx", "ry")
    if kind == "joint_elasticity":
        return make(kind, j, c=float(rng.choice([-1.0, 1.0]))), ("c",)
    if kind == "delay":
        return make(kind, -1, d=float(rng.choice([-1.0, 1.0])) * 0.01), ("d",)
    if kind == "memory_friction":
        return make(kind, j, fh=1.0, delta=float(rng.uniform(0.001, 0.004)), alpha=45.0), ("fh",)
    if kind == "backlash":
        return make(kind, j, fb=1.0, beta=float(rng.uniform(0.002, 0.01)), alpha=45.0), ("fb",)
    raise KeyError(kind)


def _scaled(e, names, s):
    return make(e.kind, e.joint, **{k: float(np.asarray(v)) * (s if k in names else 1.0)
                                   for k, v in e.params.items()})


def hidden_effect_case(key_or_seed=0, n_effects: int = 1, noise: float = 1.0, T: float = 30.0,
                       fs: float = 100.0, kinds=HIDDEN_KINDS, snr=(5.0, 15.0)):
    """A recording of the true robot with ``n_effects`` (0, 1 or 2) effects the model lacks.

    Args:
      key_or_seed: an int seed or a ``jax.random`` key (its data seeds numpy).
      n_effects: how many hidden effects (distinct kinds).
      noise: scale of the Gaussian current noise (1: a UR10's, 0.03-0.08 A).
      T, fs: duration [s] and sampling rate [Hz].
      kinds: the kinds to draw from.
      snr: range of the effect's size: RMS of its current on the joint it acts on most,
        over that joint's noise level.

    Returns:
      ``(data, truth_effects)``: a :class:`urhrc.io.Dataset` (``robot="ur10"``, ``qdd``
      included, ``meta["model"]`` says the model to diagnose it with: ``paper_truth().robot``)
      and the tuple of hidden :class:`~urhrc.model.effects.Effect`.
    """
    seed = key_or_seed
    if not isinstance(seed, (int, np.integer)):
        seed = int(np.asarray(jax.random.key_data(seed)).ravel()[-1]) if hasattr(jax.random, "key_data") else int(np.asarray(seed).ravel()[-1])
    rng = np.random.default_rng(seed)
    robot = case_model()
    n = robot.n
    chosen = list(rng.choice(len(kinds), size=n_effects, replace=False)) if n_effects else []
    # a delay only shows in fast motion: such cases move twice as fast (up to 1 Hz)
    f0 = 0.2 if any(kinds[c] == "delay" for c in chosen) else 0.1
    t, q, qd, qdd = exciting_trajectory(rng, T, fs, n, f0=f0)
    tau = rigid_torque(robot, q, qd, qdd)
    tau_dd = differentiate(differentiate(tau, t), t)
    ur10_noise = np.asarray(Sensors.ur10().current_std)
    sigma = ur10_noise * noise * rng.uniform(0.7, 1.4, n) if noise > 0 else np.full(n, 1e-3)
    i0 = model_currents(robot, t, q, qd, qdd, tau, tau_dd)
    effects = []
    for c in chosen:
        e, names = _draw(kinds[c], rng, n, q, T)
        target = rng.uniform(*snr)
        s = 1.0
        for _ in range(1 if e.type.linear else 4):   # scale to the drawn size
            rs = robot.with_effects(_scaled(e, names, s))
            de = model_currents(rs, t, q, qd, qdd, None if e.type.rigid is not None else tau, tau_dd) - i0
            z = np.sqrt(np.mean(de ** 2, 0)) / sigma
            s *= target / max(z.max(), 1e-12)
            if e.kind == "delay":
                s = float(np.clip(s, -9.5, 9.5))     # |d| <= 95 ms (the search range)
        effects.append(_scaled(e, names, s))
    sensors = dataclasses.replace(Sensors.ur10(0.0), current_std=sigma)
    data = record(Truth(robot=robot.with_effects(*effects), sensors=sensors), t, q, qd, qdd, rng=rng, with_qdd=True,
                  name="hidden", meta={"source": "urhrc.diagnose.hidden", "seed": int(seed),
                                       "noise_std": sigma.tolist(), "model": "paper_truth(noise=0).robot",
                                       "hidden": [e.describe() for e in effects]})
    return data, tuple(effects)


def case_model():
    """The model the hidden cases are diagnosed with: the true robot without the hidden effects."""
    return paper_truth(noise=0.0).robot
