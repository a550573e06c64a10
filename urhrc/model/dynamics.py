"""Rigid-body dynamics, friction and motor currents (pure JAX).

The model is eq. (1) of the paper,
``M(q) qdd + C(q, qd) qd + g(q) + tau_f(qd) = tau + tau_ext``, with
``tau = K i`` (eq. (6)), friction of eq. (23) and currents of eq. (24).

Everything is computed from the *dynamic parameters* of each link in the
pinocchio convention, ``pi_i = [m, m c_x, m c_y, m c_z, I_xx, I_xy, I_yy, I_xz,
I_yz, I_zz]`` (first moment and inertia about the DH frame origin, DH axes), so
every dynamic quantity is linear in them and the regressor of eq. (6) is exact.
A payload is merged into link n's parameters, and so are the robot's ``payload`` effects;
its ``tilt`` effects turn gravity and its ``armature`` effects add to diag(M)
(:mod:`urhrc.model.effects`).

The rigid-body functions are closed-form or recursive algorithms (:mod:`urhrc.model.rbd`:
CRBA, RNEA, the Coriolis-matrix algorithm of pinocchio), no autodiff of M; under ``jax.vmap``
they evaluate natively batched, and they stay ``jax.grad``-able in the states, in ``params``
and in the robot.
"""
from __future__ import annotations

import jax
import jax.numpy as jnp

from . import rbd
from . import effects as fx
from .kinematics import _check_q
from .robot import Robot
from .rigid import (  # noqa: F401 (the rigid body, re-exported)
    _skew, inertia_to_params, params_to_inertia, _sym, link_params, payload_params, geometry, _state,
    mass_matrix, gravity, gravity_jacobian, kinetic_energy, coriolis_transpose_qd, mass_matrix_dot,
    coriolis_matrix, coriolis_qd, eq23, friction_current, friction_torque, inverse_dynamics)


def _effect_torque(robot: Robot, q, qd, qdd, tau, t=0.0, tau_dd=None):
    """Torque (n,) [N m] of the robot's torque-stage effects at one sample (rigid kinds are in M, C, g)."""
    if not getattr(robot, "effects", ()):
        return jnp.zeros_like(qd), None
    fx.check(robot, "dynamics")
    if tau_dd is None and any("tau_dd" in e.type.needs for e in robot.effects):
        raise fx.EffectNotSupported("effect 'joint_elasticity' needs tau_dd (d2tau/dt2 along the motion): pass "
                                    "tau_dd=, or evaluate the recording with urhrc.model.effects.recording_currents")
    x = fx.EffectInput(q=q, qd=qd, qdd=qdd, t=jnp.asarray(t, qd.dtype), tau=tau,
                       drive_gain=jnp.asarray(robot.drive_gain, qd.dtype), robot=robot.replace(effects=()),
                       tau_dd=tau_dd)
    return fx.torque(robot, x)[0], x


def motor_torque(robot: Robot, q, qd, qdd, params=None, t=0.0, tau_dd=None):
    """Motor torque needed for a motion: eq. (1) with tau_ext = 0, friction of eq. (23) and the
    robot's torque effects, (n,) [N m].

    Args:
      robot: the model (its ``effects`` are applied; stateful ones need a whole recording:
        :func:`urhrc.model.effects.recording_currents`); q, qd, qdd: (n,).
      params: optional (n, 10) link parameters. t: () time [s] (time-dependent effects).
      tau_dd: (n,) d2tau/dt2 [N m/s^2] for ``joint_elasticity``.
    """
    qd = _check_q(robot, qd, "qd")
    tau = inverse_dynamics(robot, q, qd, qdd, params)
    tau_fx, _ = _effect_torque(robot, jnp.asarray(q), qd, jnp.asarray(qdd), tau, t, tau_dd)
    return tau + friction_torque(robot, qd) + tau_fx


def motor_currents(robot: Robot, q, qd, qdd, params=None, t=0.0, tau_dd=None):
    """Motor currents of eq. (24) as the sensor reports them: ``(M qdd + C qd + g + tau_f +
    tau_effects) / K``, through the robot's measurement effects (n,) [A]."""
    qd = _check_q(robot, qd, "qd")
    tau = inverse_dynamics(robot, q, qd, qdd, params)
    tau_fx, x = _effect_torque(robot, jnp.asarray(q), qd, jnp.asarray(qdd), tau, t, tau_dd)
    i = (tau + tau_fx) / jnp.asarray(robot.drive_gain, tau.dtype) + friction_current(robot, qd)   # eq. (24)
    return i if x is None else fx.measured_current(robot, x, i)


def forward_dynamics(robot: Robot, q, qd, tau, tau_ext=None, friction: bool = True, t=0.0):
    """Joint accelerations from eq. (1): ``M^-1 (tau + tau_ext - C qd - g - tau_f - tau_effects)``.

    Args:
      robot: the robot (rigid-body effects are in M, C, g; with ``friction`` its torque effects
        act too: a load-dependent kind sees the rigid-body torque of a first solve without it);
      q, qd: (n,) [rad], [rad/s]; tau: motor torques (n,) [N m];
      tau_ext: external joint torques (n,) [N m] or None; friction: include eq. (23) and the
        torque effects; t: () time [s].

    Returns:
      qdd (n,) [rad/s^2].
    """
    q = _check_q(robot, q)
    qd = _check_q(robot, qd, "qd")
    tau = _check_q(robot, tau, "tau")
    M = mass_matrix(robot, q)
    h = inverse_dynamics(robot, q, qd, jnp.zeros_like(qd))           # C qd + g
    rhs = tau - h
    if tau_ext is not None:
        rhs = rhs + _check_q(robot, tau_ext, "tau_ext")
    solve = lambda b: jax.scipy.linalg.cho_solve(jax.scipy.linalg.cho_factor(M), b)  # noqa: E731
    if not friction:
        return solve(rhs)
    rhs = rhs - friction_torque(robot, qd)
    if not getattr(robot, "effects", ()):
        return solve(rhs)
    qdd0 = solve(rhs)
    tau_fx, _ = _effect_torque(robot, q, qd, qdd0, M @ qdd0 + h, t)
    return solve(rhs - tau_fx)


def dynamics_terms(robot: Robot, q, qd, *, flange_pose: bool = False):
    """What one residual step needs: ``M``, ``C^T qd``, ``g`` and the flange Jacobian.

    Same results as :func:`mass_matrix`, :func:`coriolis_transpose_qd`, :func:`gravity` and
    ``jacobian(robot, q, "flange")`` (to rounding), from one kinematic chain: the closed forms
    of :func:`urhrc.model.rbd.terms`, natively batched under ``jax.vmap``; derivatives by
    autodiff of the same closed form.

    Args:
      flange_pose: also return the flange pose (4, 4) (same as
        :func:`~urhrc.model.kinematics.flange_pose`), from the same forward kinematics: a
        step that needs both saves a second kinematic chain.

    Returns:
      ``(M (n, n), C^T qd (n,), g (n,), J_flange (6, n))``, then ``T_flange (4, 4)`` if asked.
    """
    q = _state(robot, q)
    qd = _state(robot, qd, "qd", q.dtype)
    kernel = rbd.k_step_terms_pose if flange_pose else rbd.k_step_terms
    return rbd.evaluate(kernel, robot, None, geometry, q, qd)


def rnea_batch(robot: Robot, q, qd, qdd, params=None):
    """Batched inverse dynamics by recursive Newton-Euler: :func:`inverse_dynamics` on (..., n).

    Same result as ``jax.vmap(inverse_dynamics)`` (to rounding), evaluated natively batched
    (vectorised over the links, the recursions as triangular sums). Jit-, grad- and
    jacfwd-able (linear in ``params``).

    Args:
      robot: the robot; q, qd, qdd: (..., n) [rad], [rad/s], [rad/s^2] with common leading axes.
      params: optional (n, 10) link parameters replacing the robot's (payload included).

    Returns:
      (..., n) joint torques ``M qdd + C qd + g`` [N m] (no friction).
    """
    q = jnp.asarray(q)
    if not jnp.issubdtype(q.dtype, jnp.floating):
        q = q.astype(jnp.result_type(float))
    n = robot.n
    shapes = [jnp.shape(x) for x in (q, qd, qdd)]
    if any(len(s) < 1 or s[-1] != n for s in shapes):
        raise ValueError(f"q, qd, qdd have shapes {shapes}; expected (..., {n}) for the {n}-joint "
                         f"robot '{robot.name}'")
    batch = jnp.broadcast_shapes(*(s[:-1] for s in shapes))
    q, qd, qdd = (jnp.broadcast_to(jnp.asarray(x, q.dtype), batch + (n,)) for x in (q, qd, qdd))
    return rbd.rnea(geometry(robot, params, q.dtype), q, qd, qdd)

