"""A control process: load a model folder and gains, build the HRC step in-process, tick it at 500 Hz.

This is what your own process does around a robot interface: one :class:`urhrc.runtime.Loop`,
``loop.start(first_measurement)`` once, then ``loop.tick(measurement)`` every cycle, sending
``result.cmd`` (joint velocities [rad/s], already clamped by the safety layer) back. Here the robot
is the simulated UR10e (``urhrc.sim.Plant`` with ``ur10e_real_truth()``, MuJoCo C, stepped one
control period per tick by ``urhrc.sim.CSim``), so it runs anywhere; with a real robot the two
lines marked ``# robot`` are your ur_rtde calls (or ``urhrc.runtime.RTDEBackend``).

Dtype: the step is float64, so JAX must run with ``jax_enable_x64`` before anything is traced
(``export_step(..., dtype="float32")`` is the alternative). Measurements are
:class:`urhrc.Measurement` (t [s], q [rad], qd [rad/s], current [A], raw F/T wrench [N, N m],
wrench_valid); :class:`urhrc.TickResult` gives ``cmd``, ``info`` (residual ``r``, ``contact``,
``link``, ...), ``reason`` (0 ok, see ``urhrc.runtime.REASONS``), ``stopped`` and the cycle's
``compute_us`` / ``step_us``.

Run: ``python examples/control_process.py [--seconds 3] [--model data/models/ur10e_full]
[--gains data/gains/ur10e_rest.json]`` (the first seconds compile the step and the plant). It
prints the compute latency of the cycles (p50 / p99 [us]) and how many cycles were late.
"""
from __future__ import annotations

import argparse
import os
import time

import jax

jax.config.update("jax_enable_x64", True)          # the step is float64: before anything is traced

import numpy as np  # noqa: E402

import urhrc  # noqa: E402
from urhrc.runtime import Loop, export_step, precise_sleep_until  # noqa: E402
from urhrc.sim import CSim, Plant  # noqa: E402
from urhrc.sim.truth import ur10e_real_truth  # noqa: E402

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
RATE = 500.0                                         # [Hz] the UR e-Series control rate
Q0 = np.array([-0.28, -1.95, -1.67, -1.53, 0.99, 0.39])   # [rad] a pose of the real recordings


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--model", default=os.path.join(ROOT, "data", "models", "ur10e_full"), help="model folder")
    ap.add_argument("--gains", default=os.path.join(ROOT, "data", "gains", "ur10e_rest.json"), help="gains JSON")
    ap.add_argument("--seconds", type=float, default=3.0, help="how long to run [s]")
    a = ap.parse_args(argv)

    robot = urhrc.load_model(a.model)                # the model folder (urhrc identify --out)
    t0 = time.perf_counter()
    step = export_step(robot, a.gains, RATE)         # the compiled step, in-process (no file)
    print(f"step of '{robot.name}' at {RATE:g} Hz built in {time.perf_counter() - t0:.1f} s")

    plant = CSim(Plant(urhrc.ur10e(), ur10e_real_truth()), 1.0 / RATE, 1, seed=0)
    m0 = jax.tree_util.tree_map(lambda x: np.asarray(x)[0], plant.reset(Q0)[0])   # robot: first reading
    loop = Loop(step, rate=RATE)
    loop.start(m0)                                   # initialise the step (tare on this reading)
    cmd = np.zeros(6)
    n = int(round(a.seconds * RATE))
    late, t_next = 0, time.perf_counter()
    compute, step_us = [], []
    for _ in range(n):
        m, _ = plant.step(cmd)                       # robot: send the command, read the next sample
        res = loop.tick(m)
        cmd = res.cmd
        compute.append(res.compute_us)
        step_us.append(res.step_us)
        t_next += 1.0 / RATE
        if time.perf_counter() > t_next:
            late += 1
            t_next = time.perf_counter()             # no catching up: a late cycle starts the next period
        precise_sleep_until(t_next)
        if res.stopped:
            break
    c, s = np.asarray(compute[1:]), np.asarray(step_us[1:])     # the first call of the step warms it
    print(f"{loop.cycles} cycles at {RATE:g} Hz: tick p50 {np.percentile(c, 50):.0f} us, p99 "
          f"{np.percentile(c, 99):.0f} us (step alone p50 {np.percentile(s, 50):.0f} us); "
          f"{late} late; stop reason {loop.stop_reason}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
