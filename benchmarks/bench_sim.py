"""Closed-loop scenario throughput of the simulator: MJX rollout vs MuJoCo C.

Measures robot-steps/s (physics steps x robots per wall second) and simulated seconds per
wall second of

* ``urhrc.sim.rollout(..., backend="mjx")``: random contact scenarios, reference tracker,
  jitted once (compile time reported apart), at several batch sizes;
* MuJoCo C's threaded ``mujoco.rollout`` on the same machine's CPUs, open loop on the same
  model (a lower bound on what any closed-loop C simulator can do: no controller, no servo);
* the closed-loop MuJoCo C backend of ``urhrc.sim.rollout`` (python-stepped, small batch).

Usage::

    python benchmarks/bench_sim.py            # GPU: batch 1024, 8192, 65536; CPU: 64, 256
    python benchmarks/bench_sim.py --quick    # small batches, short horizon
"""
from __future__ import annotations

import argparse
import os
import sys
import time

import jax
import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(__file__), ".."))
from _util import missing as _missing, ratio as _x  # noqa: E402
import urhrc  # noqa: E402
from urhrc import sim  # noqa: E402


def _mjx(plant, batch, duration, dt):
    scen = sim.scenarios(jax.random.key(batch), n=batch, duration=duration)
    t0 = time.perf_counter()
    tr = sim.rollout(plant, scen, None, dt, backend="mjx")
    jax.block_until_ready(tr.state.q)
    t_first = time.perf_counter() - t0
    scen = sim.scenarios(jax.random.key(batch + 1), n=batch, duration=duration)
    t0 = time.perf_counter()
    tr = sim.rollout(plant, scen, None, dt, backend="mjx")
    jax.block_until_ready(tr.state.q)
    wall = time.perf_counter() - t0
    ok = bool(np.all(np.isfinite(np.asarray(tr.state.q))))
    return wall, t_first - wall, ok


def _c_open_loop(plant, batch, duration, dt, threads):
    import mujoco
    from mujoco import rollout as mjr
    m = plant.mjmodel(dt)
    nstep = int(round(duration / dt))
    datas = [mujoco.MjData(m) for _ in range(threads)]
    d = datas[0]
    state0 = np.zeros((batch, mujoco.mj_stateSize(m, mujoco.mjtState.mjSTATE_FULLPHYSICS)))
    rng = np.random.default_rng(0)
    for b in range(batch):
        d.qpos[:] = rng.uniform(-1, 1, 6)
        mujoco.mj_getState(m, d, state0[b], mujoco.mjtState.mjSTATE_FULLPHYSICS)
    ctrl = np.zeros((batch, nstep, m.nu))
    with mjr.Rollout(nthread=threads) as r:
        r.rollout(m, datas, state0, ctrl[:, :2])                # warm up
        t0 = time.perf_counter()
        r.rollout(m, datas, state0, ctrl)
        wall = time.perf_counter() - t0
    return wall


def _c_closed(plant, batch, duration, dt):
    scen = sim.scenarios(jax.random.key(7), n=batch, duration=duration)
    sim.rollout(plant, scen[:batch], None, dt, backend="mujoco")      # compile
    t0 = time.perf_counter()
    sim.rollout(plant, scen, None, dt, backend="mujoco")
    return time.perf_counter() - t0


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="small batches, short horizon")
    ap.add_argument("--x64", action="store_true", help="float64 (default float32)")
    ap.add_argument("--batches", type=int, nargs="*", default=None)
    ap.add_argument("--duration", type=float, default=None, help="simulated seconds per scenario")
    args = ap.parse_args(argv)
    why_c = _missing("mujoco")
    if why_c:                           # the plant is a MuJoCo model: nothing runs without it
        print(f"bench_sim: needs mujoco ({why_c}); fix: pip install mujoco mujoco-mjx", file=sys.stderr)
        return 2
    if args.x64:
        jax.config.update("jax_enable_x64", True)
    gpu = jax.default_backend() == "gpu"
    if args.batches:
        batches = args.batches
    elif gpu:
        batches = [1024, 8192] if args.quick else [1024, 8192, 65536]
    else:
        batches = [16] if args.quick else [64, 256]
    duration = args.duration or ((0.2 if not gpu else 1.0) if args.quick else (0.5 if not gpu else 2.0))
    dt = 0.002
    dtype = "float64" if args.x64 else "float32"
    device = jax.devices()[0].device_kind if gpu else f"cpu x{os.cpu_count()}"
    threads = os.cpu_count() or 1
    plant = sim.Plant(urhrc.ur10(), truth=sim.paper_truth())
    steps = lambda b: b * int(round(duration / dt))  # noqa: E731
    head = f"{'engine':36s} {'device':22s} {'batch':>7s} {'dtype':8s} {'steps/s':>12s} {'sim s/s':>10s}  comparison"
    print(f"bench_sim: horizon {duration:g} s, physics dt {dt:g} s, control every step", flush=True)
    print(head)
    print("-" * len(head), flush=True)

    def emit(row):                      # each row as it completes: a run cut off still reports
        e, dev, b, dt_, sps, sss, cmp = row
        print(f"{e:36s} {dev:22s} {b:7d} {dt_:8s} {sps:12.0f} {sss:10.2f}  {cmp}", flush=True)

    def skip(engine, why):
        print(f"{engine:36s} skipped: {why}", flush=True)
    why_mjx, why_roll = _missing("mujoco.mjx"), _missing("mujoco.rollout")
    for b in batches:
        wall = None
        if not why_mjx:
            _say(f"mjx rollout, batch {b}: compiling ({int(round(duration / dt))} steps), then timing a second call")
            wall, compile_s, ok = _mjx(plant, b, duration, dt)
            emit(("mjx rollout (closed loop)", device, b, dtype, steps(b) / wall, b * duration / wall,
                  f"compile {compile_s:.1f} s" + ("" if ok else " NON-FINITE")))
        else:
            skip("mjx rollout (closed loop)", f"mujoco.mjx does not import ({why_mjx}; pip install mujoco-mjx)")
        if not why_roll:
            _say(f"mujoco.rollout (open loop), batch {b}, {threads} threads")
            wall_c = _c_open_loop(plant, b, duration, dt, threads)
            emit(("mujoco.rollout (open loop)", f"cpu x{threads} threads", b, "float64",
                  steps(b) / wall_c, b * duration / wall_c, "" if wall is None else _ratio(wall_c, wall)))
        else:
            skip("mujoco.rollout (open loop)", f"mujoco.rollout does not import ({why_roll})")
    bc = min(8, batches[0])
    _say(f"urhrc mujoco backend, batch {bc}: compiling the controller, then timing")
    wall = _c_closed(plant, bc, duration, dt)
    emit(("urhrc mujoco backend (closed loop)", "cpu, python-stepped", bc, str(jax.numpy.zeros(()).dtype),
          steps(bc) / wall, bc * duration / wall, ""))
    return 0


def _ratio(wall_c, wall_mjx):
    """Throughput of mjx relative to MuJoCo C open loop on the same batch, e.g. ``mjx = 4.4x C``."""
    r = wall_c / wall_mjx
    return f"mjx = {_x(r)} C open loop" if r >= 1 else f"C open loop = {_x(1 / r)} mjx"


def _say(msg):
    """Progress on stderr (flushed): what is compiled or run next."""
    print(f"bench_sim: {msg}", file=sys.stderr, flush=True)



if __name__ == "__main__":
    sys.exit(main())
