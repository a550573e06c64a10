"""A small MuJoCo C plant for closed-loop tests of the HRC step (and a pure-JAX one for gradients).

:class:`Harness` simulates the "real" UR10 of :func:`urhrc.sim.truth.paper_truth`:

* rigid body from ``build_mjmodel(truth robot + tool payload)``, physics step ``dt / substeps``;
* a stiff joint velocity servo like the UR's ``speedj``: the command is integrated into a
  position reference and tracked by computed torque,
  ``tau = M (kq (q_ref - q) + kv (qd_cmd - qd)) + C qd + g + tau_f(qd)``, clipped to ``tau_max``;
* friction of eq. (23) acting on the joints (``qfrc_applied = -tau_f(qd)``);
* external wrenches at points on links 1..6 or on the tool (link 0), through ``mj_applyFT``;
* an F/T model (quasi-static): the environment wrench on the tool plus the tool weight,
  about the sensor origin, in sensor axes, plus bias and noise;
* currents ``i = tau / K`` (mean over the cycle) plus noise and quantisation; noisy q, qd.

Units: m, rad, s, N, N m, A.
"""

import jax.numpy as jnp
import numpy as np

from urhrc.hrc.types import Measurement
from urhrc.model.dynamics import dynamics_terms, friction_torque
from urhrc.model.kinematics import frame_poses
# The MuJoCo C plant with the stiff UR-like servo lives in the library (the runtime's sim backend).
from urhrc.runtime.simbackend import (PAPER_PD, PUSH_POINT, SEED_Q, TOOL_POINT, Contact, Fig14,  # noqa: F401
                                      Harness, contact_torque, ik_position, plant_robot, rotation_angle,
                                      simulate, smooth_window)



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
