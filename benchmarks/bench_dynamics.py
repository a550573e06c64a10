"""Throughput and latency of the model terms a residual step needs: M, C^T qd, g (and J).

Times, for the UR10, on this machine:

* the public functions ``jax.jit(jax.vmap(lambda q, qd: (mass_matrix(r, q), gravity(r, q),
  coriolis_transpose_qd(r, q, qd))))`` at batch 4096 (65536 on GPU), float32 and float64;
* ``urhrc.model.dynamics.dynamics_terms`` (M, C^T qd, g, flange Jacobian in one call), batched
  the same way, and the latency of one jitted unbatched call (median and p99 over 10k calls,
  ``block_until_ready``), in this process (JAX's defaults) and in a child process with
  asynchronous CPU dispatch off (:func:`urhrc.runtime.low_latency_jax`, as a control loop runs
  it; the switch must precede JAX's first computation, and it costs batched throughput, so the
  batched rows keep the default);
* pinocchio on the same machine in a Python loop, float64: ``crba + computeGeneralizedGravity +
  computeCoriolisMatrix.T @ qd`` (the same three terms as the public row). Skipped, with a note,
  where pinocchio is not installed.

Prints one table, a row as soon as it is measured. ``--quick`` runs a short version.

    python benchmarks/bench_dynamics.py [--quick] [--no-latency]
"""
from __future__ import annotations

import argparse
import os
import sys
import time

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))
from _util import ratio as _x  # noqa: E402

import jax  # noqa: E402

jax.config.update("jax_enable_x64", True)
if "--latency-child" in sys.argv:        # must precede JAX's first computation
    jax.config.update("jax_cpu_enable_async_dispatch", False)      # = urhrc.runtime.low_latency_jax()
    jax.config.update("jax_platforms", "cpu")   # CPU rows only; on a GPU machine the parent holds the GPU
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

import urhrc  # noqa: E402
from urhrc.model.dynamics import coriolis_transpose_qd, dynamics_terms, gravity, mass_matrix  # noqa: E402


def _states(robot, B, dtype, seed=0):
    rng = np.random.default_rng(seed)
    q = rng.uniform(-np.pi, np.pi, (B, robot.n))
    qd = rng.uniform(-1, 1, (B, robot.n)) * np.asarray(robot.qd_max)
    return jnp.asarray(q, dtype), jnp.asarray(qd, dtype)


def _public(r):
    return lambda q, qd: (mass_matrix(r, q), gravity(r, q), coriolis_transpose_qd(r, q, qd))


def _terms(r):
    return lambda q, qd: dynamics_terms(r, q, qd)


def bench_batched(robot, make, B, dtype, reps, device):
    r = robot.astype(dtype)
    f = jax.jit(jax.vmap(make(r)))
    q, qd = _states(robot, B, dtype)
    q, qd = jax.device_put(q, device), jax.device_put(qd, device)
    jax.block_until_ready(f(q, qd))
    ts = []
    for _ in range(reps):
        t = time.perf_counter()
        jax.block_until_ready(f(q, qd))
        ts.append(time.perf_counter() - t)
    return B / float(np.median(ts))


def bench_latency(robot, dtype, n_calls, device):
    r = robot.astype(dtype)
    f = jax.jit(lambda q, qd: dynamics_terms(r, q, qd))
    q, qd = _states(robot, 1, dtype)
    q, qd = jax.device_put(q[0], device), jax.device_put(qd[0], device)
    for _ in range(100):
        jax.block_until_ready(f(q, qd))
    ts = np.empty(n_calls)
    for i in range(n_calls):
        t = time.perf_counter()
        jax.block_until_ready(f(q, qd))
        ts[i] = time.perf_counter() - t
    return float(np.median(ts)), float(np.percentile(ts, 99))


def bench_pinocchio(robot, n_calls):
    """crba + computeGeneralizedGravity + computeCoriolisMatrix.T @ qd in a Python loop [evals/s]."""
    import pinocchio as pin

    from urhrc.model.pinocchio_bridge import to_pinocchio
    model = to_pinocchio(robot)
    data = model.createData()
    q, qd = (np.asarray(x, float) for x in _states(robot, n_calls, jnp.float64, seed=1))
    t = time.perf_counter()
    for i in range(n_calls):
        M = pin.crba(model, data, q[i])
        g = pin.computeGeneralizedGravity(model, data, q[i])
        CTqd = pin.computeCoriolisMatrix(model, data, q[i], qd[i]).T @ qd[i]
    dt = time.perf_counter() - t
    del M, CTqd, g
    return n_calls / dt


def _latency_child(quick):
    """Latency rows measured in a fresh process with async CPU dispatch off: {dtype: (med, p99)},
    or None (with a line on stderr) when the child fails."""
    import json
    import subprocess
    cmd = [sys.executable, os.path.abspath(__file__), "--latency-child"] + (["--quick"] if quick else [])
    res = subprocess.run(cmd, capture_output=True, text=True)
    try:
        return json.loads(res.stdout.strip().splitlines()[-1])
    except (IndexError, ValueError):
        last = (res.stderr.strip().splitlines() or ["no output"])[-1]
        _say(f"the latency child (async dispatch off) failed, exit {res.returncode}: {last}")
        return None


def _say(msg):
    """Progress on stderr (flushed), so the table on stdout stays one table."""
    print(f"bench_dynamics: {msg}", file=sys.stderr, flush=True)



def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="short run (fewer repetitions/calls)")
    ap.add_argument("--no-latency", action="store_true", help="batched rows and pinocchio only")
    ap.add_argument("--latency-child", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    robot = urhrc.ur10()
    reps = 5 if args.quick else 30
    n_lat = 1000 if args.quick else 10000
    n_pin = 2000 if args.quick else 20000
    cpu = jax.devices("cpu")[0]
    if args.latency_child:
        import json
        print(json.dumps({jnp.dtype(d).name: bench_latency(robot, d, n_lat, cpu) for d in (jnp.float32, jnp.float64)}))
        return
    print(f"# UR10; jax {jax.__version__}, {os.cpu_count()} CPU cores, quick={args.quick}", flush=True)
    try:
        import pinocchio
    except ImportError:
        pin_rate = float("nan")
        print("# pinocchio not installed: its columns are '-' (pip install pin)", flush=True)
    else:
        _say(f"timing pinocchio ({n_pin} calls in a Python loop)")
        pin_rate = bench_pinocchio(robot, n_pin)
        print(f"# pinocchio {pinocchio.__version__} Python loop (crba + computeGeneralizedGravity + "
              f"computeCoriolisMatrix.T @ qd), float64: {pin_rate:,.0f} evals/s", flush=True)
    hdr = ("device", "batch", "dtype", "public M+g+C^T qd evals/s", "dynamics_terms evals/s",
           "pinocchio loop evals/s", "public / pinocchio", "latency med / p99 [us]",
           "latency, async off [us]")
    print("| " + " | ".join(hdr) + " |")
    print("|" + "---|" * len(hdr), flush=True)
    devs = [("cpu", cpu, 4096)]
    if jax.devices()[0].platform == "gpu":       # GPU rows first: the figures a short lease is for
        devs.insert(0, (f"gpu ({jax.devices()[0].device_kind})", jax.devices()[0], 65536))
    sync = None
    for name, dev, B in devs:
        if name == "cpu" and not args.no_latency:
            _say("latency with async dispatch off, in a child process (compiles dynamics_terms in float32 and float64)")
            sync = _latency_child(args.quick)
        for dtype in (jnp.float32, jnp.float64):
            dn = jnp.dtype(dtype).name
            with jax.default_device(dev):         # constants and all, on the row's device
                _say(f"{name}, batch {B}, {dn}: compiling and timing the public functions, then dynamics_terms")
                pub = bench_batched(robot, _public, B, dtype, reps, dev)
                terms = bench_batched(robot, _terms, B, dtype, reps, dev)
                if args.no_latency:
                    lat = lat_s = "-"
                else:
                    _say(f"{name}, {dn}: latency of one unbatched call ({n_lat} calls)")
                    med, p99 = bench_latency(robot, dtype, n_lat, dev)
                    lat = f"{med * 1e6:.1f} / {p99 * 1e6:.1f}"
                    lat_s = ("failed" if sync is None else f"{sync[dn][0] * 1e6:.1f} / {sync[dn][1] * 1e6:.1f}") \
                        if name == "cpu" else "-"
            pin_s = "-" if pin_rate != pin_rate else f"{pin_rate:,.0f}"
            print(f"| {name} | {B} | {dn} | {pub:,.0f} | {terms:,.0f} | {pin_s} | {_x(pub / pin_rate)} | {lat} | {lat_s} |",
                  flush=True)


if __name__ == "__main__":
    main()
