"""The paper's sinusoidal validation trajectory through the model, beside pinocchio.

``q_j(t) = -pi/2 + pi/4 sin(pi t / 20)`` for j = 2, 4 and ``pi/4 sin(pi t / 20)``
for j = 1, 3, 5, 6 (Section 4.4). Prints the motor currents of eq. (24) for the
nominal model and the largest difference from pinocchio's RNEA on the same
description.
"""
from __future__ import annotations

import time

import numpy as np


def sinusoid(t):
    """The paper's validation trajectory: q, qd, qdd of shape (N, 6) for times t (N,) [s]."""
    t = np.asarray(t, float)[:, None]
    w = np.pi / 20.0
    off = np.array([0.0, -np.pi / 2, 0.0, -np.pi / 2, 0.0, 0.0])
    q = off + np.pi / 4 * np.sin(w * t) * np.ones(6)
    qd = np.pi / 4 * w * np.cos(w * t) * np.ones(6)
    qdd = -np.pi / 4 * w * w * np.sin(w * t) * np.ones(6)
    return q, qd, qdd


def main(robot_name: str = "ur10", duration: float = 40.0, rate: float = 125.0, print_every: float = 5.0,
         quiet: bool = False):
    from urhrc._progress import Reporter
    rep = Reporter("urhrc demo", quiet=quiet)
    with rep:
        return _main(rep, robot_name, duration, rate, print_every)


def _main(rep, robot_name, duration, rate, print_every):
    import jax
    jax.config.update("jax_enable_x64", True)
    import jax.numpy as jnp
    import pinocchio as pin

    import urhrc
    from urhrc.model.pinocchio_bridge import to_pinocchio

    robot = {"ur10": urhrc.ur10, "ur10e": urhrc.ur10e}[robot_name]()
    t = np.arange(0.0, duration, 1.0 / rate)
    q, qd, qdd = sinusoid(t)
    f = jax.jit(jax.vmap(lambda a, b, c: urhrc.motor_currents(robot, a, b, c)))
    t0 = time.perf_counter()
    with rep.stage(f"the model's currents at {len(t)} samples (jit + vmap; the call compiles first)"):
        i_model = np.asarray(f(jnp.asarray(q), jnp.asarray(qd), jnp.asarray(qdd)))
    t_jax = time.perf_counter() - t0
    model = to_pinocchio(robot)
    data = model.createData()
    K = np.asarray(robot.drive_gain)
    t0 = time.perf_counter()
    with rep.stage("pinocchio's RNEA on the same samples"):
        i_pin = np.stack([pin.rnea(model, data, a, b, c) for a, b, c in zip(q, qd, qdd)]) / K
    t_pin = time.perf_counter() - t0
    print(f"urhrc {urhrc.__version__}: robot '{robot.name}', the paper's sinusoidal trajectory, "
          f"{len(t)} samples at {rate:g} Hz")
    print("motor currents of eq. (24) [A] (nominal model, no friction)")
    print("   t [s] " + " ".join(f"     i{j + 1}" for j in range(6)))
    step = int(round(print_every * rate))
    for k in range(0, len(t), step):
        print(f"{t[k]:8.2f} " + " ".join(f"{v:7.3f}" for v in i_model[k]))
    err = np.abs(i_model - i_pin).max()
    print(f"largest difference from pinocchio's RNEA / K: {err:.2e} A "
          f"(urhrc jit+vmap incl. compile {t_jax * 1e3:.0f} ms, pinocchio loop {t_pin * 1e3:.0f} ms)")
    return 0 if err < 1e-9 else 1


def main_cli(argv=None) -> int:
    """``urhrc demo [--robot ur10|ur10e] [--duration S]``."""
    from urhrc.commands._common import ArgumentParser, positive
    p = ArgumentParser(prog="urhrc demo", description=__doc__)
    p.add_argument("--robot", default="ur10", choices=["ur10", "ur10e"])
    p.add_argument("--duration", type=positive(float), default=40.0, help="trajectory length [s]")
    p.add_argument("--quiet", action="store_true", help="no progress messages on stderr")
    a = p.parse_args(argv)
    return main(robot_name=a.robot, duration=a.duration, quiet=a.quiet)
