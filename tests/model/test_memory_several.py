"""Several stateful effects at once (stacked one state per kind, ``effects.EffectStates``) against
each effect alone, written out in numpy: the Dahl update of ``memory_friction`` and the stop
operator of ``backlash`` (``urhrc.model.memory``), summed at their joints.

Covers ``effects.torque`` in a scan (with the state of ``init_state`` and with a tuple of
per-effect states), ``recording_currents``, the per-effect view ``states[k]`` and the gradient
w.r.t. each effect's linear parameter (the torque is ``K f (w - m)``: linear in ``fh`` / ``fb``).
"""
from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import urhrc
from urhrc.model import effects as fx
from urhrc.model.effects import EffectInput, make

DT, N = 0.002, 600

# memory_friction twice on joint 3 (0-based 2), joints not contiguous, a memoryless kind between
EFFECTS = [("memory_friction", 1, dict(fh=0.3, delta=1e-3, alpha=45.0)),
           ("viscous", 2, dict(fv=0.2)),
           ("backlash", 0, dict(fb=0.2, beta=2e-3, alpha=30.0)),
           ("memory_friction", 2, dict(fh=0.5, delta=3e-3, alpha=20.0)),
           ("memory_friction", 4, dict(fh=0.1, delta=5e-4, alpha=60.0)),
           ("backlash", 3, dict(fb=0.4, beta=1e-3, alpha=45.0)),
           ("memory_friction", 2, dict(fh=0.2, delta=2e-3, alpha=45.0))]


def _motion():
    t = np.arange(N) * DT
    q = 0.01 * np.sin(2 * np.pi * 1.3 * t)[:, None] * np.linspace(0.5, 1.5, 6) + 0.002 * np.cos(7 * t)[:, None]
    q[250:350] = q[250]                                                   # a hold
    return t, q, np.gradient(q, DT, axis=0)


def _alone(kind, p, q, qd, K):
    """One effect's torque (N,) [N m] and final ``w``, by a plain loop of its closed-form update."""
    m = np.tanh(0.5 * p["alpha"] * qd)
    w, out = m[0], np.empty_like(q)
    for k in range(len(q)):
        dq = q[k] - q[k - 1] if k else 0.0
        if kind == "memory_friction":
            s = np.sign(dq)
            w = s + (w - s) * np.exp(-abs(dq) / p["delta"])
        else:
            w = min(max(w + dq / p["beta"], -1.0), 1.0)
        out[k] = K * p["fh" if kind == "memory_friction" else "fb"] * (w - m[k])
    return out, w


@pytest.fixture(scope="module")
def case():
    jax.config.update("jax_enable_x64", True)
    rob = urhrc.ur10()
    K = np.asarray(rob.drive_gain, float)
    t, q, qd = _motion()
    robot = rob.with_effects(*[make(kind, j, **p) for kind, j, p in EFFECTS])
    want, w_end = np.zeros((N, 6)), {}
    for k, (kind, j, p) in enumerate(EFFECTS):
        if kind == "viscous":
            want[:, j] += p["fv"] * qd[:, j]
        else:
            tau_k, w_end[k] = _alone(kind, p, q[:, j], qd[:, j], K[j])
            want[:, j] += tau_k
    xs = EffectInput(q=jnp.asarray(q), qd=jnp.asarray(qd), qdd=jnp.zeros((N, 6)), t=jnp.asarray(t),
                     tau=jnp.zeros((N, 6)), drive_gain=jnp.broadcast_to(jnp.asarray(K), (N, 6)))
    return robot, xs, want, w_end, K


def _scan(robot, xs, legacy=False):
    s0 = fx.init_state(robot, jax.tree_util.tree_map(lambda a: a[0], xs))
    if legacy:                                   # a tuple, one state per effect, as before the stacking
        s0 = tuple(s0)
    return jax.lax.scan(lambda s, x: fx.torque(robot, x, s, DT)[::-1], s0, xs)


@pytest.mark.parametrize("legacy", [False, True])
def test_several_effects_torque_is_the_sum_of_each_alone(case, legacy):
    robot, xs, want, w_end, _ = case
    s_end, tau = jax.jit(lambda r, xs: _scan(r, xs, legacy))(robot, xs)
    assert np.max(np.abs(want)) > 1.0                                     # the effects act (N m)
    np.testing.assert_allclose(np.asarray(tau), want, rtol=0, atol=1e-12)
    assert isinstance(s_end, tuple) == legacy and len(s_end) == len(EFFECTS)
    for k, w in w_end.items():                                            # each effect's own state
        assert float(s_end[k].w) == pytest.approx(w, abs=1e-13)
    assert s_end[1] == ()                                                 # viscous: stateless


def test_several_effects_recording_currents_and_gradient(case):
    robot, xs, want, _, K = case
    i_rigid = jnp.asarray(np.random.default_rng(0).normal(0, 1, (N, 6)))

    def cur(r):
        return fx.recording_currents(r, xs.t, xs.q, xs.qd, xs.qdd, i_rigid, tau=xs.tau)
    np.testing.assert_allclose(np.asarray(jax.jit(cur)(robot)), np.asarray(i_rigid) + want / K, rtol=0, atol=1e-12)
    # d/d f_k of sum(c * i) = sum(c * tau_k / K) / f_k: each effect's own column, by linearity in f_k
    c = jnp.asarray(np.random.default_rng(1).normal(0, 1, (N, 6)))
    g = jax.jit(jax.grad(lambda r: jnp.sum(c * cur(r))))(robot)
    for k, (kind, j, p) in enumerate(EFFECTS):
        if kind == "viscous":
            continue
        name = "fh" if kind == "memory_friction" else "fb"
        tau_k = _alone(kind, p, np.asarray(xs.q)[:, j], np.asarray(xs.qd)[:, j], K[j])[0]
        want_g = float(np.sum(np.asarray(c)[:, j] * tau_k / K[j]) / p[name])
        assert float(g.effects[k].params[name]) == pytest.approx(want_g, rel=1e-9, abs=1e-12)
