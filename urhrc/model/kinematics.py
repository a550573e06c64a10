"""DH forward kinematics and geometric Jacobians (pure JAX).

All functions take a :class:`~urhrc.model.robot.Robot` and joint positions
``q`` of shape (n,) [rad]; they are jittable, vmappable and differentiable.
Jacobians are geometric, expressed in the base frame, linear rows first:
``J = [J_p; J_o]`` (6, n), as in the paper's Section 3.
"""
from __future__ import annotations

import jax.numpy as jnp
import numpy as np

from .robot import Robot


def _check_q(robot: Robot, q, name="q"):
    q = jnp.asarray(q)
    n = robot.n
    if q.shape != (n,):
        raise ValueError(f"{name} has shape {q.shape}; expected ({n},) for the {n}-joint robot "
                         f"'{robot.name}' (use jax.vmap for batches)")
    return q


def dh_transform_np(a, alpha, d, theta):
    """:func:`dh_transform` of four numbers, in numpy float64 (4, 4): for the host-side builders
    (the pinocchio, MuJoCo and URDF models)."""
    return dh_transform(float(a), float(alpha), float(d), float(theta), xp=np)


def dh_rows(ct, st, ca, sa, a, d):
    """The top three rows of the classical DH transform ``Rz(theta) Tz(d) Tx(a) Rx(alpha)``.

    The one place the DH matrix is written (the fast kernels of :mod:`urhrc.model.rbd` use the
    entries as scalars, :func:`dh_transform` stacks them). Works on numbers, numpy or jax arrays.

    Args:
      ct, st: cos and sin of ``theta``; ca, sa: cos and sin of ``alpha``; a, d: [m].

    Returns:
      3 rows of 4 entries (tuples): rotation columns then translation.
    """
    zero = ct * 0
    return ((ct, -st * ca, st * sa, a * ct),
            (st, ct * ca, -ct * sa, a * st),
            (zero, sa + zero, ca + zero, d + zero))


def dh_transform(a, alpha, d, theta, xp=jnp):
    """Classical DH link transform ``Rz(theta) Tz(d) Tx(a) Rx(alpha)``, (4, 4).

    ``xp`` is the array module (``numpy`` for host-side builders such as the pinocchio and
    MuJoCo models, ``jax.numpy`` by default).
    """
    ct, st = xp.cos(theta), xp.sin(theta)
    rows = dh_rows(ct, st, xp.cos(alpha), xp.sin(alpha), a, d)
    z, o = xp.zeros_like(ct), xp.ones_like(ct)
    return xp.stack([xp.stack([e + z for e in r]) for r in rows] + [xp.stack([z, z, z, o])])


def frame_poses(robot: Robot, q):
    """Poses of all DH frames 0..n in the base frame.

    Args:
      robot: the robot.
      q: joint positions (n,) [rad].

    Returns:
      (n + 1, 4, 4) homogeneous transforms in the world frame; index 0 is DH
      frame 0 (``robot.base``), index i is DH frame i (fixed to link i).
    """
    q = _check_q(robot, q)
    dh = jnp.asarray(robot.dh, dtype=q.dtype)
    T = jnp.asarray(robot.base, dtype=q.dtype)
    out = [T]
    for i in range(robot.n):
        a, alpha, d, off = dh[i, 0], dh[i, 1], dh[i, 2], dh[i, 3]
        T = T @ dh_transform(a, alpha, d, q[i] + off)
        out.append(T)
    return jnp.stack(out)


def flange_pose(robot: Robot, q):
    """Pose of the tool flange in the base frame, (4, 4)."""
    return frame_poses(robot, q)[-1] @ jnp.asarray(robot.flange, dtype=jnp.asarray(q).dtype)


def sensor_pose(robot: Robot, q):
    """Pose of the F/T sensor's measurement frame in the base frame, (4, 4)."""
    dt = jnp.asarray(q).dtype
    return flange_pose(robot, q) @ jnp.asarray(robot.sensor, dtype=dt)


def jacobian_at(poses, link, point, n):
    """Geometric Jacobian (6, n) of a base-frame ``point`` (3,) moving with ``link``, from the frame
    poses ``poses`` (n + 1, 4, 4) of :func:`frame_poses` (reused across points of one configuration).

    ``link`` may be a traced integer in 0..n; columns j > link are zero.
    """
    z = poses[:-1, :3, 2]          # (n, 3) joint axes z_0..z_{n-1}
    o = poses[:-1, :3, 3]          # (n, 3) their origins
    jp = jnp.cross(z, point[None, :] - o)      # (n, 3)
    mask = (jnp.arange(1, n + 1) <= link).astype(point.dtype)[:, None]
    return jnp.concatenate([(jp * mask).T, (z * mask).T], axis=0)


def _frame_index(robot: Robot, frame):
    if isinstance(frame, str):
        if frame in ("flange", "ee", "sensor", "ft"):
            return robot.n
        raise ValueError(f"unknown frame {frame!r}; use 'flange', 'sensor', or a DH frame index 0..{robot.n}")
    return frame


def jacobian(robot: Robot, q, frame="flange"):
    """Geometric Jacobian of a frame's origin, linear rows first.

    Args:
      robot: the robot.
      q: joint positions (n,) [rad].
      frame: ``"flange"``, ``"sensor"`` (F/T frame origin) or a DH frame index
        0..n (an int, possibly traced).

    Returns:
      (6, n) ``[J_p; J_o]``: ``v = J_p qd`` [m/s], ``omega = J_o qd`` [rad/s].
    """
    q = _check_q(robot, q)
    poses = frame_poses(robot, q)
    if isinstance(frame, str) and frame in ("flange", "ee"):
        p = flange_pose(robot, q)[:3, 3]
    elif isinstance(frame, str) and frame in ("sensor", "ft"):
        p = sensor_pose(robot, q)[:3, 3]
    elif isinstance(frame, str):
        _frame_index(robot, frame)
        raise AssertionError
    else:
        p = poses[frame, :3, 3]
    return jacobian_at(poses, _frame_index(robot, frame), p, robot.n)


def linear_jacobian(robot: Robot, q, frame="flange"):
    """Linear part ``J_p`` (3, n) of :func:`jacobian` [m/rad]."""
    return jacobian(robot, q, frame)[:3]


def point_jacobian(robot: Robot, q, link, point):
    """Geometric Jacobian of a point fixed to a link (a contact point, eq. (2)).

    Args:
      robot: the robot.
      q: joint positions (n,) [rad].
      link: link index 1..n (int, may be traced: batches of contacts on different links).
      point: (3,) point coordinates in DH frame ``link`` [m].

    Returns:
      (6, n) Jacobian; ``tau_c = J^T F_c`` maps a wrench applied at the point
      (force [N], moment [N m], base axes) to joint torques.
    """
    q = _check_q(robot, q)
    poses = frame_poses(robot, q)
    T = poses[link]
    p = T[:3, :3] @ jnp.asarray(point, q.dtype) + T[:3, 3]
    return jacobian_at(poses, link, p, robot.n)


def contact_torque(robot: Robot, q, link, point, force, moment=None):
    """Joint torque of a contact, eq. (2): ``tau_c = J_c^T [F; M]`` (n,) [N m].

    Args:
      robot: the robot; q: (n,) joint positions [rad].
      link: link 1..n the contact is on (int, may be traced).
      point: (3,) contact point in DH frame ``link`` [m].
      force: (3,) contact force, base axes [N]; moment: (3,) moment about the point, base axes
        [N m], or None (a point contact).

    The one contact torque of the library: the plant's ground truth, the runtime's simulated
    contacts and the pushes planted into recordings use it.
    """
    q = _check_q(robot, q)
    if not jnp.issubdtype(q.dtype, jnp.floating):
        q = q.astype(jnp.result_type(float))
    J = point_jacobian(robot, q, link, point)
    tau = J[:3].T @ jnp.asarray(force, q.dtype)
    return tau if moment is None else tau + J[3:].T @ jnp.asarray(moment, q.dtype)


def point_position(robot: Robot, q, link, point):
    """Base-frame position (3,) [m] of a point given in DH frame ``link``."""
    T = frame_poses(robot, q)[link]
    return T[:3, :3] @ jnp.asarray(point, T.dtype) + T[:3, 3]


def rotation_error(R, R_d):
    """Orientation error (3,): ``sin(angle) * axis`` of ``R_d R^T`` (small-angle: rotation vector) [rad]."""
    Re = R_d @ R.T
    return 0.5 * jnp.stack([Re[2, 1] - Re[1, 2], Re[0, 2] - Re[2, 0], Re[1, 0] - Re[0, 1]])
