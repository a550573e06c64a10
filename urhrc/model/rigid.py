"""The rigid body of eq. (1): ``M(q)``, ``C(q, qd)``, ``g(q)``, inverse dynamics and eq. (23) friction.

No effects beyond the rigid kinds (``tilt``, ``armature``, ``payload``, read through
:mod:`urhrc.model.registry`); :mod:`urhrc.model.dynamics` adds the torque and measurement
effects and re-exports everything here. The effects that need the rigid body (payload, tilt)
call it from here, so the dynamics and the effects do not import each other.
"""
from __future__ import annotations

import jax
import jax.numpy as jnp

from . import rbd
from .registry import effective_armature, effective_gravity, link_params_extra
from .kinematics import _check_q
from .robot import Robot


def _skew(v):
    x, y, z = v[..., 0], v[..., 1], v[..., 2]
    o = jnp.zeros_like(x)
    return jnp.stack([jnp.stack([o, -z, y], -1), jnp.stack([z, o, -x], -1),
                      jnp.stack([-y, x, o], -1)], -2)


def inertia_to_params(mass, com, inertia_c):
    """Pinocchio-convention parameters (..., 10) from mass, COM and COM inertia.

    Args:
      mass: (...) [kg]; com: (..., 3) [m]; inertia_c: (..., 3, 3) about the COM [kg m^2].
    Returns:
      (..., 10) ``[m, m c, I_o (xx, xy, yy, xz, yz, zz)]`` with ``I_o`` about the frame origin.
    """
    mass = jnp.asarray(mass)
    com = jnp.asarray(com)
    c2 = jnp.sum(com * com, -1)
    Io = jnp.asarray(inertia_c) + mass[..., None, None] * (
        c2[..., None, None] * jnp.eye(3) - com[..., :, None] * com[..., None, :])
    return jnp.concatenate([mass[..., None], mass[..., None] * com,
                            jnp.stack([Io[..., 0, 0], Io[..., 0, 1], Io[..., 1, 1], Io[..., 0, 2],
                                       Io[..., 1, 2], Io[..., 2, 2]], -1)], -1)


def params_to_inertia(pi):
    """Inverse of :func:`inertia_to_params`: ``(mass, com, inertia about COM)``."""
    pi = jnp.asarray(pi)
    m = pi[..., 0]
    safe = jnp.where(m > 0, m, 1.0)
    com = jnp.where((m > 0)[..., None], pi[..., 1:4] / safe[..., None], 0.0)
    Io = _sym(pi[..., 4:10])
    c2 = jnp.sum(com * com, -1)
    Ic = Io - m[..., None, None] * (c2[..., None, None] * jnp.eye(3) - com[..., :, None] * com[..., None, :])
    return m, com, Ic


def _sym(I6):
    xx, xy, yy, xz, yz, zz = (I6[..., k] for k in range(6))
    return jnp.stack([jnp.stack([xx, xy, xz], -1), jnp.stack([xy, yy, yz], -1),
                      jnp.stack([xz, yz, zz], -1)], -2)


def link_params(robot: Robot, include_payload: bool = True):
    """Dynamic parameters (n, 10) of every link, payload merged into link n.

    With ``include_payload`` (default) link n also carries ``robot.payload`` and the robot's
    ``payload`` effects.

    Returns:
      (n, 10) pinocchio-convention parameters (see module docstring); units
      ``[kg, kg m, kg m^2]``.
    """
    pi = inertia_to_params(robot.mass, robot.com, robot.inertia)
    if include_payload:
        pi = pi.at[-1].add(payload_params(robot))
        extra = link_params_extra(robot, pi.dtype)
        if extra is not None:
            pi = pi + extra
    return pi


def payload_params(robot: Robot):
    """The payload's dynamic parameters (10,) expressed in DH frame n."""
    F = jnp.asarray(robot.flange)
    R, p = F[:3, :3], F[:3, 3]
    pl = robot.payload
    com_n = R @ jnp.asarray(pl.com) + p
    I_n = R @ jnp.asarray(pl.inertia) @ R.T
    return inertia_to_params(jnp.asarray(pl.mass), com_n, I_n)


def geometry(robot: Robot, params=None, dtype=None) -> rbd.Geometry:
    """What the rigid-body kernels read of ``robot`` (:class:`urhrc.model.rbd.Geometry`), in ``dtype``.

    The one place gravity, armature and link parameters are taken from a robot: gravity turned
    by its ``tilt`` effects, armature plus its ``armature`` effects, link parameters with payload
    and ``payload`` effects (or ``params`` (n, 10) instead).
    """
    pi = link_params(robot) if params is None else params
    return rbd.Geometry(dh=jnp.asarray(robot.dh, dtype), base=jnp.asarray(robot.base, dtype),
                        flange=jnp.asarray(robot.flange, dtype), pi=jnp.asarray(pi, dtype),
                        gravity=effective_gravity(robot, dtype), armature=effective_armature(robot, dtype))


def _state(robot: Robot, x, name="q", dtype=None):
    x = _check_q(robot, x, name)
    if dtype is not None:
        return x.astype(dtype)
    return x if jnp.issubdtype(x.dtype, jnp.floating) else x.astype(jnp.result_type(float))


def mass_matrix(robot: Robot, q, params=None):
    """Joint-space inertia matrix M(q) of eq. (1), including armature.

    Composite-rigid-body algorithm (closed form).

    Args:
      robot: the robot.
      q: joint positions (n,) [rad].
      params: optional (n, 10) link parameters replacing the robot's (for regressors/identification).

    Returns:
      (n, n) symmetric positive definite [kg m^2].
    """
    q = _state(robot, q)
    return rbd.evaluate(rbd.k_mass_matrix, robot, params, geometry, q)


def gravity(robot: Robot, q, params=None):
    """Gravity torques g(q) of eq. (1), (n,) [N m] (composite centres of mass, closed form)."""
    q = _state(robot, q)
    return rbd.evaluate(rbd.k_gravity, robot, params, geometry, q)


def gravity_jacobian(robot: Robot, q, params=None):
    """``d g(q) / d gravity`` (n, 3) [N m / (m/s^2)]: g is linear in the gravity vector.

    ``gravity(robot, q) == gravity_jacobian(robot, q) @ effective_gravity(robot)``.
    """
    q = _state(robot, q)
    return rbd.evaluate(rbd.k_gravity_jacobian, robot, params, geometry, q)


def kinetic_energy(robot: Robot, q, qd, params=None):
    """Kinetic energy ``qd^T M(q) qd / 2`` [J]."""
    q = _state(robot, q)
    qd = _state(robot, qd, "qd", q.dtype)
    return 0.5 * qd @ mass_matrix(robot, q, params) @ qd


def coriolis_transpose_qd(robot: Robot, q, qd, params=None):
    """``C^T(q, qd) qd`` (n,) [N m], the term the residual of eq. (3) needs.

    With the Christoffel factorisation ``dM/dt = C + C^T``, so
    ``C^T qd = dM/dt qd - C qd = d/dq (qd^T M qd / 2)``: evaluated in closed form as
    ``(C^T qd)_j = (V_{j-1} x S_j) . P_j`` (the momentum ``P_j`` of links j..n).
    """
    q = _state(robot, q)
    qd = _state(robot, qd, "qd", q.dtype)
    return rbd.evaluate(rbd.k_coriolis_transpose_qd, robot, params, geometry, q, qd)


def mass_matrix_dot(robot: Robot, q, qd, params=None):
    """Time derivative dM/dt (n, n) [kg m^2/s] along qd (``C + C^T``)."""
    q = _state(robot, q)
    qd = _state(robot, qd, "qd", q.dtype)
    return rbd.evaluate(rbd.k_mass_matrix_dot, robot, params, geometry, q, qd)


def coriolis_matrix(robot: Robot, q, qd, params=None):
    """Coriolis/centrifugal matrix C(q, qd) (n, n) [N m s] of the Christoffel symbols.

    ``C_ij = sum_k c_ijk qd_k``, ``c_ijk = (dM_ij/dq_k + dM_ik/dq_j - dM_jk/dq_i) / 2``,
    so ``dM/dt - 2C`` is skew-symmetric (the property eq. (4) relies on). Computed without
    derivatives of M by the algorithm of pinocchio's ``computeCoriolisMatrix`` (Echeandia and
    Wensing 2021; see :func:`urhrc.model.rbd.terms`).
    """
    q = _state(robot, q)
    qd = _state(robot, qd, "qd", q.dtype)
    return rbd.evaluate(rbd.k_coriolis_matrix, robot, params, geometry, q, qd)


def coriolis_qd(robot: Robot, q, qd, params=None):
    """Velocity terms ``C(q, qd) qd`` (n,) [N m] (Newton-Euler with zero acceleration and gravity)."""
    q = _state(robot, q)
    qd = _state(robot, qd, "qd", q.dtype)
    return rbd.evaluate(rbd.k_coriolis_qd, robot, params, geometry, q, qd)


def eq23(a, b, S, alpha, nu, qd, xp=jnp):
    """Friction of eq. (23) on raw parameter arrays (broadcasting), in current units [A].

    ``a qd + b + S / (1 + exp(-alpha (qd + nu)))``: ``a`` [A s/rad], ``b`` [A], ``S`` [A],
    ``alpha`` [s/rad], ``nu`` [rad/s], ``qd`` [rad/s]. The one implementation of eq. (23):
    :func:`friction_current`, identification and diagnosis call it. ``xp``: ``jax.numpy``
    (default) or ``numpy`` (host-side fits); the sigmoid is evaluated as
    ``(1 + tanh(z / 2)) / 2``, which does not overflow.
    """
    return (a * qd + b) + S * (0.5 * (1.0 + xp.tanh(0.5 * alpha * (qd + nu))))      # eq. (23)


def friction_current(robot: Robot, qd):
    """Friction of eq. (23) in current units, ``tau_f / K`` (n,) [A]."""
    qd = _check_q(robot, qd, "qd")
    f = robot.friction
    return eq23(*(jnp.asarray(x, qd.dtype) for x in (f.a, f.b, f.S, f.alpha, f.nu)), qd)      # eq. (23)


def friction_torque(robot: Robot, qd):
    """Friction torque ``tau_f(qd) = K * eq. (23)`` (n,) [N m]."""
    qd = jnp.asarray(qd)
    return jnp.asarray(robot.drive_gain, qd.dtype) * friction_current(robot, qd)


def inverse_dynamics(robot: Robot, q, qd, qdd, params=None):
    """Rigid-body inverse dynamics ``M qdd + C qd + g`` (n,) [N m] (no friction).

    Recursive Newton-Euler; equals pinocchio's RNEA on the same description.
    """
    q = _state(robot, q)
    qd = _state(robot, qd, "qd", q.dtype)
    qdd = _state(robot, qdd, "qdd", q.dtype)
    return rbd.evaluate(rbd.k_inverse_dynamics, robot, params, geometry, q, qd, qdd)
