"""Per-cycle cost of the exported HRC step in the runtime loop, and the loop's timing jitter.

Rows (CPU, float64, one robot):

* ``exported step, in Loop.run (sim backend)``: the step's own time per cycle
  (:attr:`TickResult.step_us`) while ``Loop.run`` drives the MuJoCo-simulated UR10 through the
  scripted session, unpaced; ``whole Loop.tick`` the same run's tick time;
* ``floor: a trivial jitted call, same loop``: a jitted call of the step's signature that does
  almost nothing, timed between the same plant steps: what the machine's cold caches cost any
  jitted call in that loop;
* ``exported step, Loop.run paced at 500 Hz``: the same, paced in real time (sleep + spin to
  each period), with the loop's pre-warm call 150 us before each sample and without it;
* ``exported step (bare call)``: ``CompiledStep.update(state, flat)`` + reading the output back;
* ``Loop.tick`` (no log / with the CSV log): pack, exported step, safety checks, final clamp;
* ``pinocchio+numpy step``: the same computation written with pinocchio and numpy
  (imported from benchmarks/bench_step.py);
* ``noise reference``: a fixed numpy workload as long as the bare call's p50, timed the same
  way: its p99 is what the machine itself adds to a cycle of that length;
* ``500 Hz loop jitter``: lateness of ``precise_sleep_until`` (time.sleep + perf_counter spin)
  over consecutive 2 ms periods.

p50 / p99 / max over 100,000 cycles (``--quick``: 10,000; the paced rows 20,000 / 5,000; the
jitter run: 10,000 / 2,000 periods). ``--results`` writes the table into the ``bench_runtime`` section of
benchmarks/RESULTS.md (other sections kept). Pin to one core for steadier numbers:
``taskset -c 1 python benchmarks/bench_runtime.py``. Asynchronous CPU dispatch is off, as in
``urhrc run`` (:func:`urhrc.runtime.low_latency_jax`).

Like ``urhrc run``, the script re-executes itself with a fast allocator preloaded
(:mod:`urhrc.runtime.malloc`, mimalloc from the cmeel-mimalloc wheel), and runs the first seven
rows again in a child process with glibc's malloc, for the comparison on the same machine in the
same run. ``URHRC_MALLOC=system`` keeps glibc's malloc in the main run too.
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import tempfile
import time

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.join(HERE, ".."))
if __name__ == "__main__":
    from urhrc.runtime.malloc import reexec_with_fast_malloc
    reexec_with_fast_malloc()          # before JAX starts: the allocator is chosen at process start

import jax  # noqa: E402

jax.config.update("jax_enable_x64", True)
jax.config.update("jax_cpu_enable_async_dispatch", False)      # = urhrc.runtime.low_latency_jax()

import numpy as np  # noqa: E402

sys.path.insert(0, HERE)

from urhrc.runtime import Loop, SimBackend, export_step, load_step, precise_sleep_until, save_step  # noqa: E402
from urhrc.runtime.malloc import describe, run_with_system_malloc  # noqa: E402


def stats(ts_s):
    ts = np.asarray(ts_s) * 1e6
    return float(np.percentile(ts, 50)), float(np.percentile(ts, 99)), float(ts.max())


def make_step(tmp):
    be = SimBackend(rate=500.0, duration=1.0)
    st = export_step(be.robot, be.default_gains(), 500.0)
    path = os.path.join(tmp, "bench.urhrc")
    save_step(st, path)
    st = load_step(path)
    m0 = be.start()
    return st, be, m0


def bench_bare(st, m0, n):
    s = st.init(np.asarray(m0.q), np.asarray(m0.qd), np.asarray(m0.wrench), float(m0.t))
    flat = st.pack(m0)
    tl = st.layout["meas"]
    ts = np.empty(n)
    pc = time.perf_counter
    s, o = st.update(s, flat)
    np.asarray(o)
    t = float(m0.t)
    for i in range(n):
        t += st.dt
        flat[tl["t"][0]] = t
        flat[tl["now"][0]] = t
        t0 = pc()
        s, o = st.update(s, flat)
        o = np.asarray(o)
        ts[i] = pc() - t0
    return stats(ts)


def bench_noise_reference(n, target_us):
    """A fixed numpy workload of about ``target_us`` per call, timed the same way: its p99/p50
    is what this machine (scheduler, interrupts, a shared VM) adds to any cycle of that length."""
    a, x = np.random.default_rng(0).random((6, 6)), np.ones(6)
    pc = time.perf_counter
    t0 = pc()
    for _ in range(2000):
        a @ x
    reps = max(1, int(round(target_us * 1e-6 / ((pc() - t0) / 2000))))
    ts = np.empty(n)
    for i in range(n):
        t0 = pc()
        for _ in range(reps):
            a @ x
        ts[i] = pc() - t0
    return stats(ts)


def bench_tick(st, m0, n, log=None):
    loop = Loop(st, None, log=log, fsync_every=50)
    loop.start(m0)
    ts = np.empty(n)
    pc = time.perf_counter
    t = float(m0.t)
    for i in range(n):
        t += st.dt
        m = m0._replace(t=np.asarray(t))
        t0 = pc()
        res = loop.tick(m)
        ts[i] = pc() - t0
        if res.stopped:
            raise RuntimeError(f"bench: the loop stopped (reason {res.reason})")
    loop.close()
    return stats(ts)


def bench_in_loop(st, n):
    """``Loop.run`` over the simulated UR10 (MuJoCo C plant, scripted polishing and pushing, 500 Hz
    session, not paced): the exported step's own time per cycle and the whole tick's, with the
    plant's work between the calls (as in a real loop, the caches are not warm for the step)."""
    be = SimBackend(rate=st.rate, duration=n / st.rate + 0.5 / st.rate, realtime=False)
    s = Loop(st, be, realtime=False).run(max_cycles=n)
    if s.stop_reason:
        raise RuntimeError(f"bench: the sim loop stopped ({s.stop_text})")
    return stats(np.asarray(s.step_us[10:]) * 1e-6), stats(np.asarray(s.compute_us[10:]) * 1e-6), s.cycles


def bench_paced(st, n, prewarm_us):
    """``Loop.run`` paced at the step's rate (500 Hz: sleep, then spin, until each period) over
    the simulated UR10: the exported step's own time per cycle, with or without the pre-warm
    call ``prewarm_us`` before each sample (:class:`urhrc.runtime.Loop`)."""
    be = SimBackend(rate=st.rate, duration=n / st.rate + 0.5 / st.rate, realtime=True)
    s = Loop(st, be, realtime=True, prewarm_us=prewarm_us).run(max_cycles=n)
    if s.stop_reason:
        raise RuntimeError(f"bench: the paced loop stopped ({s.stop_text})")
    return stats(np.asarray(s.step_us[10:]) * 1e-6), s.cycles


def bench_floor_in_loop(st, n):
    """A trivial jitted call of the step's signature (two arrays in, two out), timed between the
    same plant steps as :func:`bench_in_loop`: what this machine's caches cost any jitted call
    in that loop (the step cannot be faster than this)."""
    import jax.numpy as jnp
    be = SimBackend(rate=st.rate, duration=n / st.rate + 1.0, realtime=False)
    m0 = be.start()
    k_out = st.layout["out_size"]
    f = jax.jit(lambda s, m: (s + 1.0, jnp.resize(m, k_out) * 2.0))
    s = jnp.zeros(st.layout["state_size"], st.dtype)
    flat = st.pack(m0)
    s, o = f(s, flat)
    ts = np.empty(n)
    pc = time.perf_counter
    z = np.zeros(st.robot.n)
    for i in range(n):
        be.send(z)
        flat = st.pack(be.read(), out=flat)
        t0 = pc()
        s, o = f(s, flat)
        o = np.asarray(o)
        ts[i] = pc() - t0
    return stats(ts[10:])


def bench_jitter(n, rate=500.0):
    dt = 1.0 / rate
    late = np.empty(n)
    pc = time.perf_counter
    t_next = pc() + dt
    for i in range(n):
        precise_sleep_until(t_next)
        late[i] = pc() - t_next
        t_next += dt
    return stats(late)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="10,000 cycles (default 100,000)")
    ap.add_argument("--results", action="store_true", help="write the bench_runtime section of RESULTS.md")
    ap.add_argument("--rows-json", action="store_true", help=argparse.SUPPRESS)   # the glibc child
    args = ap.parse_args(argv)
    n = 10_000 if args.quick else 100_000
    nj = 2_000 if args.quick else 10_000
    dev = f"cpu ({platform.processor() or platform.machine()}, {os.cpu_count()} cores)"
    alloc = describe()
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.time()
        st, be, m0 = make_step(tmp)
        if not args.rows_json:
            print(f"export + load + compile: {time.time() - t0:.1f} s; allocator: {alloc}")
        step_in, tick_in, k = bench_in_loop(st, n)
        rows.append((f"exported step, in Loop.run (sim backend), {alloc}", "float64", k - 10) + step_in)
        rows.append((f"whole Loop.tick, in Loop.run (sim backend), {alloc}", "float64", k - 10) + tick_in)
        rows.append((f"floor: a trivial jitted call, same loop, {alloc}", "float64", n - 10)
                    + bench_floor_in_loop(st, n))
        npaced = 5_000 if args.quick else 20_000
        for pw in (150.0, 0.0):
            r, k = bench_paced(st, npaced, pw)
            rows.append((f"exported step, Loop.run paced at {st.rate:g} Hz (sim), pre-warm "
                         f"{'%g us' % pw if pw else 'off'}, {alloc}", "float64", k - 10) + r)
        rows.append((f"exported step (bare call), {alloc}", "float64", n) + bench_bare(st, m0, n))
        rows.append((f"Loop.tick, no log, {alloc}", "float64", n) + bench_tick(st, m0, n))
        if args.rows_json:
            print("ROWS " + json.dumps(rows))
            return
        rows.append(("Loop.tick + CSV log (fsync/50)", "float64", n) + bench_tick(st, m0, n, os.path.join(tmp, "b.csv")))
    if alloc != "glibc malloc":
        rows[7:7] = _glibc_rows(args.quick)
    from bench_step import bench_pinocchio
    rows.append(("pinocchio+numpy step", "float64", n) + bench_pinocchio(n))
    rows.append(("noise reference: fixed numpy work of the bare call's p50", "float64", n)
                 + bench_noise_reference(n, rows[5][3]))
    rows.append(("500 Hz loop jitter (lateness)", "-", nj) + bench_jitter(nj))
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    head = "| what | device | dtype | cycles | p50 [us] | p99 [us] | max [us] |\n|---|---|---|---:|---:|---:|---:|"
    lines = [f"| {w} | cpu | {d} | {k:,} | {a:,.1f} | {b:,.1f} | {c:,.1f} |" for w, d, k, a, b, c in rows]
    table = head + "\n" + "\n".join(lines)
    print(f"\ndevice: {dev}; jax {jax.__version__}; load average {load:.1f}; allocator {alloc} "
          f"(glibc rows: a child process, same machine, same run)\n")
    print(table)
    p99, p99_tick = rows[0][4], rows[1][4]
    print(f"\ntarget p99 < 50 us for the exported step's compute time in the loop: "
          f"{'met' if p99 < 50 else 'NOT met'} ({p99:.0f} us); the whole tick (pack, step, Python safety "
          f"checks and clamp): p99 {p99_tick:.0f} us")
    if args.results:
        write_results(table, dev, load, n, p99, p99_tick)


def _glibc_rows(quick):
    """The in-loop, floor, bare-call and Loop.tick rows again, in a child process that keeps
    glibc's malloc."""
    argv = [os.path.abspath(__file__), "--rows-json"] + (["--quick"] if quick else [])
    return [tuple(r) for r in run_with_system_malloc(argv, "ROWS")]


def write_results(table, dev, load, n, p99, p99_tick):
    path = os.path.join(HERE, "RESULTS.md")
    text = open(path).read() if os.path.exists(path) else "# Benchmark results\n"
    sec = (f"## bench_runtime\n\n{time.strftime('%Y-%m-%d')}, {dev}, jax {jax.__version__}, "
           f"`python benchmarks/bench_runtime.py{' --quick' if n < 100_000 else ''}`, load average "
           f"{load:.1f} at the end of the run. The in-loop rows are set by cold caches on this shared VM "
           "(the floor row shows it for any jitted call): see the Allocator section at the top.\n\n" + table +
           f"\n\nTarget p99 < 50 us for the exported step's compute time in the loop (first row): "
           f"{'met' if p99 < 50 else '**not met**'} ({p99:.0f} us); the whole tick with the Python safety "
           f"layer: p99 {p99_tick:.0f} us (second row). The glibc rows come from a child process in the same "
           "run: the allocator is most of the difference (see urhrc/runtime/malloc.py).\n")
    key = "\n## bench_runtime\n"
    if key in "\n" + text:
        i = ("\n" + text).index(key)
        j = text.find("\n## ", i + 1)
        text = text[:i] + sec + ("" if j < 0 else text[j:])
    else:
        text = text.rstrip("\n") + "\n\n" + sec
    with open(path, "w") as fh:
        fh.write(text)
    print(f"wrote the bench_runtime section of {path}")


if __name__ == "__main__":
    main()
