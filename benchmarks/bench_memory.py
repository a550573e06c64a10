"""Benchmark: the stateful effects (``memory_friction``, ``backlash``) over a 50 s, 500 Hz recording.

25,000 samples; times after compilation (best of ``--repeats``), on JAX's default device, float64 unless
``--f32``. Rows:

* one joint, ``jax.lax.scan`` of the kind's own ``update`` (what every consumer runs), and the
  same update in a plain numpy loop (the same-run reference, with the largest difference);
* six joints (one effect each) through ``urhrc.model.effects.torque`` in one scan;
* the whole recording through ``urhrc.model.effects.recording_currents`` (six memory effects,
  with the measurement stage), as identification and diagnosis evaluate a model;
* the gradient of a squared error w.r.t. the six effects' parameters (reverse mode through
  the scan), as a fit needs it.

    python benchmarks/bench_memory.py [--repeats 5] [--f32]
"""
from __future__ import annotations

import argparse
import os
import platform
import time

import jax
import jax.numpy as jnp
import numpy as np


def _best(f, *a, repeats=5):
    jax.block_until_ready(f(*a))                          # compile
    ts = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(f(*a))
        ts.append(time.perf_counter() - t0)
    return min(ts)


def _numpy_dahl(p, q, qd, K):
    """The ``memory_friction`` torque (N,) [N m] of one joint by a plain Python/numpy loop: the
    exact travel-domain Dahl update of ``urhrc.model.memory`` written out, a reference in time
    and in value."""
    m = np.tanh(0.5 * p["alpha"] * qd)
    w, out = m[0], np.empty_like(q)
    for k in range(len(q)):
        dq = q[k] - q[k - 1] if k else 0.0
        s = np.sign(dq)
        w = s + (w - s) * np.exp(-abs(dq) / p["delta"])
        out[k] = K * p["fh"] * (w - m[k])
    return out


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--f32", action="store_true")
    a = ap.parse_args(argv)
    if not a.f32:
        jax.config.update("jax_enable_x64", True)
    import urhrc
    from urhrc.model import effects as fx
    from urhrc.model.effects import REGISTRY, EffectInput, make

    dt, n = 0.002, 25_000                                  # 50 s at 500 Hz
    rng = np.random.default_rng(0)
    t = np.arange(n) * dt
    q = (0.3 * np.sin(2 * np.pi * 0.2 * t)[:, None] * np.linspace(0.5, 1.5, 6)     # reversals every 2.5 s
         + np.cumsum(rng.normal(0, 1e-4, (n, 6)), 0))
    q[5000:7500] = q[5000]                                 # a hold
    qd = np.gradient(q, dt, axis=0)
    fdt = jnp.zeros(()).dtype
    rob = urhrc.ur10()
    K = jnp.asarray(rob.drive_gain, fdt)
    xs = EffectInput(q=jnp.asarray(q, fdt), qd=jnp.asarray(qd, fdt), qdd=jnp.zeros((n, 6), fdt),
                     t=jnp.asarray(t, fdt), tau=jnp.zeros((n, 6), fdt), drive_gain=jnp.broadcast_to(K, (n, 6)))
    print(f"stateful effects over 50 s at 500 Hz ({n} samples), {'float32' if a.f32 else 'float64'}, "
          f"jax {jax.__version__} on {jax.devices()[0].device_kind} ({jax.default_backend()}), "
          f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores, load {os.getloadavg()[0]:.1f}")
    print("| case | time after compilation [ms] |\n|---|---|", flush=True)

    class Rows(list):
        """Each row printed (flushed) as it is measured: a run cut off by a time limit still reports."""
        def append(self, row):
            super().append(row)
            print(f"| {row[0]} | {row[1] * 1e3:.1f} |", flush=True)
    rows = Rows()
    for kind, p in (("memory_friction", dict(fh=0.3, delta=1e-3, alpha=45.0)),
                    ("backlash", dict(fb=0.3, beta=2e-3, alpha=45.0))):
        tp = REGISTRY[kind]
        pj = {k: jnp.asarray(v, fdt) for k, v in p.items()}
        x1 = jax.tree_util.tree_map(lambda v: v[:, 1] if v.ndim == 2 else v, xs)

        @jax.jit
        def one(pj, x1, tp=tp):
            s0 = tp.init(pj, jax.tree_util.tree_map(lambda v: v[0], x1))
            return jax.lax.scan(lambda s, x: tp.update(pj, s, x, dt), s0, x1)[1]
        rows.append((f"{kind}, 1 joint, lax.scan of update", _best(one, pj, x1, repeats=a.repeats)))
        if kind == "memory_friction":          # the same-run reference: the same update in a numpy loop
            ref = _numpy_dahl(p, np.asarray(x1.q), np.asarray(x1.qd), float(K[1]))   # value and warm-up
            got = np.asarray(one(pj, x1))
            err = float(np.max(np.abs(got - ref)))
            t0 = time.perf_counter()
            _numpy_dahl(p, np.asarray(x1.q), np.asarray(x1.qd), float(K[1]))
            rows.append((f"{kind}, 1 joint, numpy loop of the same update "
                         f"(reference; largest difference {err:.1e} N m)", time.perf_counter() - t0))
        robk = rob.with_effects(*[make(kind, j, **p) for j in range(6)])

        @jax.jit
        def six(r, xs):
            s0 = fx.init_state(r, jax.tree_util.tree_map(lambda v: v[0], xs))
            return jax.lax.scan(lambda s, x: fx.torque(r, x, s, dt)[::-1], s0, xs)[1]
        rows.append((f"{kind}, 6 joints, effects.torque scan", _best(six, robk, xs, repeats=a.repeats)))
        i_rigid = jnp.asarray(rng.normal(0, 1, (n, 6)), fdt)
        rec = jax.jit(lambda r, xs, i: fx.recording_currents(r, xs.t, xs.q, xs.qd, xs.qdd, i))
        rows.append((f"{kind}, 6 joints, recording_currents", _best(rec, robk, xs, i_rigid, repeats=a.repeats)))
        target = rec(robk, xs, i_rigid) + 0.01

        def loss(r):
            return jnp.sum((fx.recording_currents(r, xs.t, xs.q, xs.qd, xs.qdd, i_rigid) - target) ** 2)
        g = jax.jit(jax.grad(loss))
        rows.append((f"{kind}, 6 joints, grad of a squared error", _best(g, robk, repeats=a.repeats)))


if __name__ == "__main__":
    main()
