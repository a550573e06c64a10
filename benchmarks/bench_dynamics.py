"""Throughput and latency of one residual step's model terms: M, C^T qd, g, flange Jacobian.

Times ``urhrc.model.dynamics.dynamics_terms`` (UR10):

* batched throughput, ``jax.jit(jax.vmap(...))``, batch 4096 on CPU (65536 on GPU), float32/64;
* latency of one jitted unbatched call (median and p99 over 10k calls, ``block_until_ready``),
  in this process (JAX's defaults) and in a child process with asynchronous CPU dispatch off
  (:func:`urhrc.runtime.low_latency_jax`, as a control loop runs it; the switch must precede
  JAX's first computation, and it costs batched throughput, so the batched rows keep the
  default);
* pinocchio 3 on the same machine in a Python loop (crba + computeCoriolisMatrix-based
  C^T qd + computeGeneralizedGravity + computeFrameJacobian), float64.

Prints one table. ``--quick`` runs a short version.

    python benchmarks/bench_dynamics.py [--quick]
"""
from __future__ import annotations

import argparse
import os
import sys
import time

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))

import jax  # noqa: E402

jax.config.update("jax_enable_x64", True)
if "--latency-child" in sys.argv:        # must precede JAX's first computation
    jax.config.update("jax_cpu_enable_async_dispatch", False)      # = urhrc.runtime.low_latency_jax()
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

import urhrc  # noqa: E402
from urhrc.model.dynamics import dynamics_terms  # noqa: E402
from urhrc.model.pinocchio_bridge import to_pinocchio  # noqa: E402


def _states(robot, B, dtype, seed=0):
    rng = np.random.default_rng(seed)
    q = rng.uniform(-np.pi, np.pi, (B, robot.n))
    qd = rng.uniform(-1, 1, (B, robot.n)) * np.asarray(robot.qd_max)
    return jnp.asarray(q, dtype), jnp.asarray(qd, dtype)


def bench_batched(robot, B, dtype, reps, device):
    r = robot.astype(dtype)
    f = jax.jit(jax.vmap(lambda q, qd: dynamics_terms(r, q, qd)))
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
    import pinocchio as pin

    model = to_pinocchio(robot)
    data = model.createData()
    fid = model.getFrameId("flange")
    q, qd = (np.asarray(x, float) for x in _states(robot, n_calls, jnp.float64, seed=1))
    t = time.perf_counter()
    for i in range(n_calls):
        M = pin.crba(model, data, q[i])
        C = pin.computeCoriolisMatrix(model, data, q[i], qd[i])
        CTqd = C.T @ qd[i]
        g = pin.computeGeneralizedGravity(model, data, q[i])
        J = pin.computeFrameJacobian(model, data, q[i], fid, pin.LOCAL_WORLD_ALIGNED)
    dt = time.perf_counter() - t
    del M, CTqd, g, J
    return n_calls / dt


def _latency_child(quick):
    """Latency rows measured in a fresh process with async CPU dispatch off."""
    import json
    import subprocess
    cmd = [sys.executable, os.path.abspath(__file__), "--latency-child"] + (["--quick"] if quick else [])
    out = subprocess.run(cmd, capture_output=True, text=True, check=True).stdout
    return json.loads(out.strip().splitlines()[-1])


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="short run (fewer repetitions/calls)")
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
    sync = _latency_child(args.quick)
    pin_rate = bench_pinocchio(robot, n_pin)
    rows = []
    for dtype in (jnp.float32, jnp.float64):
        rate = bench_batched(robot, 4096, dtype, reps, cpu)
        med, p99 = bench_latency(robot, dtype, n_lat, cpu)
        rows.append(("cpu", 4096, jnp.dtype(dtype).name, rate, med, p99, *sync[jnp.dtype(dtype).name]))
    if jax.devices()[0].platform == "gpu":
        gpu = jax.devices()[0]
        for dtype in (jnp.float32, jnp.float64):
            rate = bench_batched(robot, 65536, dtype, reps, gpu)
            med, p99 = bench_latency(robot, dtype, n_lat, gpu)
            rows.append((f"gpu ({gpu.device_kind})", 65536, jnp.dtype(dtype).name, rate, med, p99, np.nan, np.nan))
    hdr = ("device", "batch", "dtype", "evals/s", "latency med / p99 [us]", "latency, async off [us]",
           "pinocchio evals/s", "ratio")
    print(f"# dynamics_terms (M, C^T qd, g, J_flange), UR10; jax {jax.__version__}, "
          f"{os.cpu_count()} CPU cores, quick={args.quick}")
    print("| " + " | ".join(hdr) + " |")
    print("|" + "---|" * len(hdr))
    for dev, B, dt, rate, med, p99, smed, sp99 in rows:
        lat_s = "-" if smed != smed else f"{smed * 1e6:.1f} / {sp99 * 1e6:.1f}"
        print(f"| {dev} | {B} | {dt} | {rate:,.0f} | {med * 1e6:.1f} / {p99 * 1e6:.1f} | {lat_s} | "
              f"{pin_rate:,.0f} | {rate / pin_rate:.1f}x |")


if __name__ == "__main__":
    main()
