"""Wrist F/T sensor calibration: bias (tare), tool weight, and the wrench in the base frame.

The sensor sits between the flange and the tool / part holder. Its raw reading is the
wrench the tool transmits to the robot, in the sensor frame, about the sensor origin:

    w_raw = bias + F_env + W_tool(q)

where ``F_env`` is the wrench the environment (the operator polishing the part) exerts on
the tool, moved to the sensor origin, and ``W_tool(q)`` is the weight of the tool
(mass m, centre of mass c) as seen in the sensor frame,
``W_tool = (R_s^T m gamma, c_s x R_s^T m gamma)`` (gamma the gravity vector, world frame).
The tool's inertial forces are neglected (quasi-static; they are ``m |a|`` ~ 0.5 N for
the paper's 0.45 kg holder at 1 m/s^2).

With this convention ``F_env`` acts on the robot like a force applied at the sensor
origin, so eq. (2)'s ``tau_e = J_s^T F_e`` with ``F_e`` rotated into base axes and
``J_s`` the geometric Jacobian of the sensor frame origin. Because the tool weight is
removed here, the robot model used for ``M, C, g`` must carry the tool as its payload
(``robot.with_payload(tool_mass, tool_com)``).
"""
from __future__ import annotations

from typing import Any, NamedTuple

import jax.numpy as jnp

from ..model.small import mtv, mv


class FTCalibration(NamedTuple):
    """F/T calibration (a pytree; every leaf may be traced).

    Attributes:
      bias: (6,) sensor bias in the sensor frame [N, N m] (used when no tare samples are given).
      tool_mass: () mass of tool + part holder behind the sensor [kg].
      tool_com: (3,) its centre of mass in the *flange* frame [m] (like ``Truth.tool``).
    """

    bias: Any
    tool_mass: Any
    tool_com: Any


def ft_calibration(tool_mass=0.0, tool_com=(0.0, 0.0, 0.0), bias=None) -> FTCalibration:
    """An :class:`FTCalibration`; ``bias`` (6,) [N, N m] defaults to zeros (tare at init)."""
    b = jnp.zeros(6) if bias is None else jnp.asarray(bias, float)
    return FTCalibration(bias=b, tool_mass=jnp.asarray(tool_mass, float),
                         tool_com=jnp.asarray(tool_com, float))


def tool_wrench(robot, R_sensor, cal: FTCalibration):
    """Weight of the tool as the sensor feels it, (6,) sensor frame, about the sensor origin.

    Args:
      robot: the robot (its ``gravity`` (3,) [m/s^2] and ``sensor`` (4, 4) frame in the flange).
      R_sensor: (3, 3) orientation of the sensor frame in the base frame.
      cal: :class:`FTCalibration`.

    Returns:
      (6,) ``[f (N), m (N m)]`` in sensor axes.
    """
    dt = R_sensor.dtype
    S = jnp.asarray(robot.sensor, dt)
    # tool COM in the sensor frame: S^-1 c_flange
    c_s = mtv(S[:3, :3], jnp.asarray(cal.tool_com, dt) - S[:3, 3])
    f = mtv(R_sensor, jnp.asarray(cal.tool_mass, dt) * jnp.asarray(robot.gravity, dt))
    return jnp.concatenate([f, jnp.cross(c_s, f)])


def compensate(raw, robot, R_sensor, cal: FTCalibration, bias=None):
    """Environment wrench on the tool, sensor frame: ``raw - bias - W_tool(q)`` (6,) [N, N m].

    Args:
      raw: (6,) raw reading, sensor frame. R_sensor: (3, 3) sensor orientation (base frame).
      cal: calibration; ``bias`` (6,) overrides ``cal.bias`` (e.g. a tared bias kept in a state).
    """
    b = cal.bias if bias is None else bias
    return raw - b - tool_wrench(robot, R_sensor, cal)


def to_base(w_sensor, R_sensor):
    """Rotate a sensor-frame wrench (6,) into base axes (same reference point, the sensor origin)."""
    return jnp.concatenate([mv(R_sensor, w_sensor[:3]), mv(R_sensor, w_sensor[3:])])


def tare(raw_samples, robot, R_sensor, cal: FTCalibration):
    """Bias estimate from readings taken with nothing touching the tool.

    Args:
      raw_samples: (k, 6) raw readings [N, N m] (a few, e.g. k = 10..100, at one pose).
      R_sensor: (3, 3) sensor orientation at that pose.

    Returns:
      (6,) bias: mean of the readings minus the tool weight.
    """
    raw = jnp.atleast_2d(raw_samples)
    return jnp.mean(raw, 0) - tool_wrench(robot, R_sensor, cal)


def sensor_jacobian(J_flange, T_flange, robot):
    """Geometric Jacobian (6, n) of the sensor origin from the flange's (shifts the linear rows).

    ``v_s = v_f + omega x (p_s - p_f)``, so ``J_p,s = J_p,f - [p_s - p_f]_x J_o``.
    """
    dt = J_flange.dtype
    S = jnp.asarray(robot.sensor, dt)
    d = mv(T_flange[:3, :3], S[:3, 3])            # p_s - p_f, base axes [m]
    Jo = J_flange[3:]
    Jp = J_flange[:3] - jnp.cross(d[:, None], Jo, axis=0)
    return jnp.concatenate([Jp, Jo], 0)
