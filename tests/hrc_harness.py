"""The HRC tests' plant (the library's :class:`urhrc.sim.Plant`) and a pure-JAX one for gradients.

:func:`Harness` is the plant ``urhrc run`` drives: a :class:`urhrc.runtime.simbackend.PlantDriver`
around ``urhrc.sim.Plant(truth=paper_truth(noise))`` (the UR-like servo, friction of eq. (23),
the true robot's effects, the F/T sensor with the tool's weight and bias), stepped once per
2 ms control period under lists of ``Contact`` (a force on links 1..6, or a wrench on the
held part, link 0).

Units: m, rad, s, N, N m, A.
"""

import jax.numpy as jnp
import numpy as np

from urhrc.hrc.types import Measurement
from urhrc.model.dynamics import dynamics_terms, friction_torque
from urhrc.model.kinematics import frame_poses
# One plant: urhrc.sim.Plant, driven per control period by the runtime's sim backend helpers.
from urhrc.runtime.simbackend import (PAPER_PD, PUSH_POINT, SEED_Q, TOOL_POINT, Contact, Fig14,  # noqa: F401
                                      PlantDriver, ik_position, plant_robot, rotation_angle,
                                      simulate, smooth_window)


def Harness(noise=1.0, servo_w=150.0, seed=0):
    """The plant of ``paper_truth(noise)`` with servo frequency ``servo_w`` [rad/s], 500 Hz control."""
    return PlantDriver(noise=noise, seed=seed, servo_w=servo_w, rate=500.0)



def jax_plant_measurement(robot, q, qd, p_prev, t, dt, tau_c):
    """A perfect-servo kinematic plant in JAX (cheap to differentiate): the joints follow the
    command, and the currents are those that make the momentum balance of eq. (1) hold exactly
    in discrete time with the external torque ``tau_c`` (6,) [N m]:
    ``tau = (p - p_prev) / dt - C^T qd + g + tau_f - tau_c`` with ``p = M(q) qd``.

    Returns:
      ``(Measurement, p)``; carry ``p`` [kg m^2/s] into the next call as ``p_prev``.
    """
    M, ctq, g, _ = dynamics_terms(robot, q, qd)
    p = M @ qd
    tau = (p - p_prev) / dt - ctq + g + friction_torque(robot, qd) - tau_c
    z = jnp.zeros(6, q.dtype)
    return Measurement(t=t, q=q, qd=qd, current=tau / jnp.asarray(robot.drive_gain, q.dtype),
                       wrench=z, wrench_valid=jnp.asarray(True)), p


def frame_origin(robot, q, i):
    return np.asarray(frame_poses(robot, jnp.asarray(q))[i, :3, 3])
