"""The stateful effect kinds of :mod:`urhrc.model.memory`: ``memory_friction`` (Dahl) and ``backlash``
(stop operator).

* the held torque after a positive and a negative approach, against the closed forms
  (``K fh (1 - exp(-L/delta))``, ``K fb min(L/beta, 1)``), with the exact update independent of
  the sampling (one sample or a thousand for the same travel) and bounded however stiff;
* the gradient w.r.t. the parameters through ``jax.lax.scan`` against central differences;
* a 50 s, 500 Hz recording of six joints scanned in well under a second once compiled;
* the plant with a planted memory friction: the current at rest depends on the direction of
  the last motion, by ``2 fh`` (closed form) at the same pose.
"""
from __future__ import annotations

import time

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import urhrc
from urhrc import sim
from urhrc.model import effects as fx
from urhrc.model.effects import REGISTRY, EffectInput, make

K = 12.0                                                           # [N m/A]


def _xs(q, qd, dt=0.002):
    n = len(q)
    return EffectInput(q=jnp.asarray(q), qd=jnp.asarray(qd), qdd=jnp.zeros(n), t=jnp.arange(n) * dt,
                       tau=jnp.zeros(n), drive_gain=jnp.full(n, K))


_N = 4096                                                          # padded length: one compile per kind
_SCANS: dict = {}


def scan_kind(kind, p, q, qd):
    """Torques (N,) [N m] of one joint's ``kind`` along ``(q, qd)`` (state from ``init`` at sample 0;
    500 Hz). Padded with rest at the last position to :data:`_N` samples (causal: no effect on
    the first N)."""
    t = REGISTRY[kind]
    if kind not in _SCANS:
        _SCANS[kind] = jax.jit(lambda p, xs: jax.lax.scan(
            lambda s, x: t.update(p, s, x, 0.002), t.init(p, jax.tree_util.tree_map(lambda a: a[0], xs)), xs)[1])
    n = len(q)
    assert n <= _N
    qp = np.concatenate([q, np.full(_N - n, q[-1])])
    qdp = np.concatenate([qd, np.zeros(_N - n)])
    return np.asarray(_SCANS[kind]({k: jnp.asarray(p[k], float) for k in t.param_names}, _xs(qp, qdp)))[:n]


def _approach(L, n_move, n_rest, sign=1.0):
    """A monotone travel of ``sign * L`` [rad] in ``n_move`` samples (smooth), then rest."""
    u = 0.5 - 0.5 * np.cos(np.pi * np.arange(1, n_move + 1) / n_move)
    q = np.concatenate([[0.0], sign * L * u, np.full(n_rest, sign * L)])
    qd = np.gradient(q, 0.002)
    qd[0] = 0.0                                                       # from rest ...
    qd[-n_rest:] = 0.0                                                # ... to rest
    return q, qd


@pytest.mark.parametrize("n_move", [1, 7, 1000])
def test_memory_friction_holds_the_closed_form(n_move):
    fh, delta, L = 0.4, 1e-3, 2.5e-3
    p = dict(fh=fh, delta=delta, alpha=45.0)
    want = K * fh * (1 - np.exp(-L / delta))                       # Dahl, from w0 = 0 at rest
    for sgn in (1.0, -1.0):
        q, qd = _approach(L, n_move, 20, sgn)
        tau = scan_kind("memory_friction", p, q, qd)
        np.testing.assert_allclose(tau[-20:], sgn * want, rtol=1e-10)   # held at rest, whatever the sampling
    # a reversal after a travel L2 < L: from w1 towards -1
    q, qd = _approach(L, 50, 5)
    q2 = np.concatenate([q, L - 0.4e-3 * np.linspace(0, 1, 11)[1:], np.full(5, L - 0.4e-3)])
    qd2 = np.concatenate([qd, np.full(10, -0.02), np.zeros(5)])
    tau = scan_kind("memory_friction", p, q2, qd2)
    w1 = 1 - np.exp(-L / delta)
    assert tau[-1] == pytest.approx(K * fh * (-1 + (w1 + 1) * np.exp(-0.4e-3 / delta)), rel=1e-10)


def test_memory_friction_is_bounded_for_any_stiffness_and_step():
    """An exponential map, never explicit Euler: |w| <= 1 with bristles a million times stiffer
    than the step's travel, and no oscillation on a noisy hold."""
    rng = np.random.default_rng(0)
    q = np.cumsum(rng.normal(0, 1e-3, 4000))
    qd = np.gradient(q, 0.002)
    for delta in (1e-9, 1e-3, 1.0):
        tau = scan_kind("memory_friction", dict(fh=0.5, delta=delta, alpha=45.0), q, qd)
        w = tau / (K * 0.5) + np.tanh(0.5 * 45.0 * qd)
        assert np.all(np.abs(w) <= 1 + 1e-12) and np.all(np.isfinite(tau))


def test_backlash_holds_the_closed_form():
    fb, beta = 0.3, 2e-3
    p = dict(fb=fb, beta=beta, alpha=45.0)
    for L in (0.5e-3, 1.5e-3, 5e-3):                                 # inside the play and past it
        for sgn in (1.0, -1.0):
            for n_move in (1, 40):
                q, qd = _approach(L, n_move, 10, sgn)
                tau = scan_kind("backlash", p, q, qd)
                np.testing.assert_allclose(tau[-10:], sgn * K * fb * min(L / beta, 1.0), rtol=1e-10)
    # a reversal from saturation: the torque falls linearly over 2 beta
    q, qd = _approach(5e-3, 40, 2)
    q2 = np.concatenate([q, 5e-3 - 3e-3 * np.linspace(0, 1, 31)[1:], np.zeros(0)])
    qd2 = np.concatenate([qd, np.zeros(30)])
    tau = scan_kind("backlash", p, q2, qd2)
    travel = 3e-3 * np.linspace(0, 1, 31)[1:]
    np.testing.assert_allclose(tau[-30:], K * fb * np.clip(1 - travel / beta, -1, 1), rtol=1e-10, atol=1e-12)


def _wobble(n=600, dt=0.002):
    """Back and forth with rests: reversals, small steps inside the pre-sliding range, holds."""
    t = np.arange(n) * dt
    q = 0.004 * np.sin(2 * np.pi * 1.3 * t) + 0.0015 * np.sin(2 * np.pi * 4.1 * t)
    q[200:260] = q[200]                                               # a hold
    qd = np.gradient(q, dt)
    return q, qd


@pytest.mark.parametrize("kind,p", [("memory_friction", dict(fh=0.4, delta=1.3e-3, alpha=40.0)),
                                    ("backlash", dict(fb=0.3, beta=2.2e-3, alpha=40.0))])
def test_gradient_matches_finite_differences(kind, p):
    q, qd = _wobble()
    weights = jnp.asarray(np.random.default_rng(1).normal(size=len(q)))
    t = REGISTRY[kind]
    xs = _xs(q, qd)

    def loss(pv):
        pp = dict(zip(t.param_names, pv))
        s0 = t.init(pp, jax.tree_util.tree_map(lambda a: a[0], xs))
        _, tau = jax.lax.scan(lambda s, x: t.update(pp, s, x, 0.002), s0, xs)
        return jnp.sum(weights * tau)
    p0 = jnp.asarray([p[k] for k in t.param_names], float)
    g = np.asarray(jax.jit(jax.grad(loss))(p0))
    f = jax.jit(loss)
    for k in range(len(p0)):
        h = 1e-6 * float(p0[k])
        e = np.zeros(len(p0))
        e[k] = h
        fd = (float(f(p0 + e)) - float(f(p0 - e))) / (2 * h)
        assert g[k] == pytest.approx(fd, rel=1e-5, abs=1e-6 * abs(float(f(p0)) / float(p0[k]))), t.param_names[k]
    assert np.all(np.abs(g) > 0)


def test_scan_over_a_long_recording_is_fast():
    """50 s at 500 Hz once compiled: one joint's ``update`` scan well under a second (about 1 ms),
    six joints through ``effects.torque`` under 2 s even on a loaded shared CPU (about 0.1 s
    idle; benchmarks/bench_memory.py gives the figures)."""
    n = 25_000
    rng = np.random.default_rng(2)
    q = np.cumsum(rng.normal(0, 2e-4, (n, 6)), 0)
    qd = np.gradient(q, 0.002, axis=0)
    rob = urhrc.ur10().with_effects(*[make("memory_friction", j, fh=0.3, delta=1e-3, alpha=45.0) for j in range(6)])
    K6 = jnp.asarray(rob.drive_gain, float)
    xs = EffectInput(q=jnp.asarray(q), qd=jnp.asarray(qd), qdd=jnp.zeros((n, 6)), t=jnp.arange(n) * 0.002,
                     tau=jnp.zeros((n, 6)), drive_gain=jnp.broadcast_to(K6, (n, 6)))
    t = REGISTRY["memory_friction"]
    p = rob.effects[1].params

    @jax.jit
    def one(p, x1):
        s0 = t.init(p, jax.tree_util.tree_map(lambda a: a[0], x1))
        return jax.lax.scan(lambda s, x: t.update(p, s, x, 0.002), s0, x1)[1]

    @jax.jit
    def six(rob, xs):
        s0 = fx.init_state(rob, jax.tree_util.tree_map(lambda a: a[0], xs))
        return jax.lax.scan(lambda s, x: fx.torque(rob, x, s, 0.002)[::-1], s0, xs)[1]
    x1 = jax.tree_util.tree_map(lambda a: a[:, 1] if a.ndim == 2 else a, xs)
    times = {}
    for name, f, args in (("one", one, (p, x1)), ("six", six, (rob, xs))):
        out = jax.block_until_ready(f(*args))
        t0 = time.perf_counter()
        out = jax.block_until_ready(f(*args))
        times[name] = time.perf_counter() - t0
        assert np.all(np.isfinite(np.asarray(out)))
    np.testing.assert_allclose(np.asarray(one(p, x1)), np.asarray(six(rob, xs))[:, 1], rtol=1e-12)
    print(f"25,000 samples: one joint {times['one'] * 1e3:.1f} ms, six joints {times['six'] * 1e3:.1f} ms")
    assert times["one"] < 0.2 and times["six"] < 2.0


def test_plant_rest_current_depends_on_the_last_motion():
    """The simulated arm with a planted Dahl friction on joint 2: resting at the same pose after a
    motion up and after a motion down, the current differs by ``2 fh (1 - exp(-L/delta))`` on
    joint 2 (and by nothing elsewhere)."""
    j, fh, delta, L = 1, 0.4, 1e-3, 0.02
    tr = sim.paper_truth(noise=0.0).with_effects(make("memory_friction", j, fh=fh, delta=delta, alpha=40.0))
    plant = sim.Plant(urhrc.ur10(), truth=tr)
    q0 = np.array([0.3, -1.4, 1.2, -1.0, -1.5, 0.2])
    n = 200                                                           # 0.4 s of smooth motion
    prof = np.sin(np.pi * np.arange(n) / n) ** 2
    prof *= L / (prof.sum() * 0.002)                                  # integrates to L [rad]
    rest = {}
    for sgn in (1.0, -1.0):
        start = q0.copy()
        start[j] -= sgn * L
        plant.c_reset(start)
        for k in range(n):
            v = np.zeros(6)
            v[j] = sgn * prof[k]
            m, _ = plant.c_step(v)
        for _ in range(100):
            m, _ = plant.c_step(np.zeros(6))
        assert np.abs(m.q - q0).max() < 2e-4 and np.abs(m.qd).max() < 1e-6
        rest[sgn] = np.asarray(m.current)
    d = rest[1.0] - rest[-1.0]
    want = 2 * fh * (1 - np.exp(-L / delta))
    print(f"rest current after + vs - approach, joint {j + 1}: {d[j]:.4f} A (Dahl: {want:.4f} A)")
    assert d[j] == pytest.approx(want, rel=0.02)
    others = np.delete(d, j)
    assert np.abs(others).max() < 0.01                                 # [A]
