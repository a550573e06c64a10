"""The null-space admittance law of eq. (5), with singularity damping and joint limits.

    qd_cmd = J_p^#(q) K_p (p_d - p(q)) + (I - J_p^#(q) J_p(q)) K_r r,          (5)

``J_p`` (3, n) the linear Jacobian of the end-effector (flange) point, ``p`` its position,
``r`` the residual of eq. (3), zeroed when ``||r|| <= r_th`` (Section 5). The end-effector
position is held stiffly while the residual drives self-motions that reorient the part.

Beyond the paper:

* Damped pseudoinverse ``J^# = J^T (J J^T + lambda^2 I)^-1``; ``lambda^2`` rises from 0 as
  the manipulability ``w = sqrt(det(J J^T))`` drops below ``w0``:
  ``lambda^2 = lambda_max^2 (1 - w / w0)^2`` (Nakamura-style), exact pseudoinverse elsewhere.
* Joint position limits: a component that would move past ``q_min``/``q_max`` within one
  cycle is clipped to land on the limit (0 if already there; moving back is allowed).
* Velocity / acceleration limits by one uniform scale ``s`` in [0, 1] of the whole command,
  so its direction is kept: the largest ``s`` with ``|s qd_j| <= qd_max_j`` and
  ``|s qd_j - qd_prev_j| <= qdd_max_j dt``. If no such ``s`` exists (the previous command is
  too fast to stop in one cycle), the change ``qd - qd_prev`` is scaled uniformly instead.
* ``deadzone="smooth"`` replaces the hard ``||r|| <= r_th`` switch by a sigmoid gate of
  width ``dz_temperature`` so that gradients w.r.t. ``r_th`` exist (for tuning).
"""
from __future__ import annotations

from typing import Any, Callable, NamedTuple

import jax
import jax.numpy as jnp

from ..model.small import mm, mv
from .detection import safe_norm


class AdmittanceParams(NamedTuple):
    """Gains of eq. (5) (pytree leaves).

    Attributes:
      kp: (3,) diagonal of K_p [1/s]. kr: (n,) diagonal of K_r [rad/(s N m)].
      r_th: () residual dead zone [N m]. p_d: (3,) desired end-effector position, base frame [m].
      w0: () manipulability below which damping starts [m^3]. lam_max: () max damping [m].
      dz_temperature: () width of the smooth dead zone [N m] (``deadzone="smooth"`` only).
    """

    kp: Any
    kr: Any
    r_th: Any
    p_d: Any
    w0: Any
    lam_max: Any
    dz_temperature: Any


class Admittance(NamedTuple):
    """The controller: ``command(q, p, J_p, r, qd_prev, dt, robot, params) -> (qd_cmd, info)``."""

    command: Callable
    params: AdmittanceParams
    deadzone: str


def admittance_params(kp=2.3, kr=0.16, r_th=10.0, p_d=(-0.07, 0.89, 0.31), w0=0.01, lam_max=0.05,
                      dz_temperature=1.0, n: int = 6) -> AdmittanceParams:
    """:class:`AdmittanceParams` with the paper's Section 5 values as defaults."""
    f = lambda v: jnp.asarray(v, float)
    return AdmittanceParams(kp=jnp.broadcast_to(f(kp), (3,)), kr=jnp.broadcast_to(f(kr), (n,)),
                            r_th=f(r_th), p_d=f(p_d), w0=f(w0), lam_max=f(lam_max),
                            dz_temperature=f(dz_temperature))


def _det3(A):
    return (A[0, 0] * (A[1, 1] * A[2, 2] - A[1, 2] * A[2, 1])
            - A[0, 1] * (A[1, 0] * A[2, 2] - A[1, 2] * A[2, 0])
            + A[0, 2] * (A[1, 0] * A[2, 1] - A[1, 1] * A[2, 0]))


def _inv3_sym(A):
    """Inverse of a symmetric positive definite 3x3 by its adjugate."""
    c00 = A[1, 1] * A[2, 2] - A[1, 2] * A[1, 2]
    c01 = A[0, 2] * A[1, 2] - A[0, 1] * A[2, 2]
    c02 = A[0, 1] * A[1, 2] - A[0, 2] * A[1, 1]
    c11 = A[0, 0] * A[2, 2] - A[0, 2] * A[0, 2]
    c12 = A[0, 1] * A[0, 2] - A[0, 0] * A[1, 2]
    c22 = A[0, 0] * A[1, 1] - A[0, 1] * A[0, 1]
    det = A[0, 0] * c00 + A[0, 1] * c01 + A[0, 2] * c02
    adj = jnp.stack([jnp.stack([c00, c01, c02]), jnp.stack([c01, c11, c12]), jnp.stack([c02, c12, c22])])
    return adj / det


def damped_pinv(J, w0, lam_max):
    """Damped pseudoinverse (n, 3) of J (3, n) and the manipulability ``w`` [m^3] (module docstring)."""
    JJt = mm(J, J.T)
    det = _det3(JJt)
    w = jnp.sqrt(jnp.maximum(det, 0.0) + 1e-30)
    lam2 = jnp.where(w < w0, (lam_max * (1.0 - w / w0)) ** 2, 0.0)
    A = JJt + lam2 * jnp.eye(3, dtype=J.dtype)
    return mm(J.T, _inv3_sym(A)), w


def deadzone_residual(r, r_th, mode: str = "hard", temperature=1.0):
    """``r`` if ``||r|| > r_th`` else 0 (Section 5); ``mode="smooth"``: ``r * sigmoid((||r|| - r_th) / T)``."""
    nr = safe_norm(r)
    if mode == "hard":
        return jnp.where(nr > r_th, r, 0.0)
    if mode == "smooth":
        return r * jax.nn.sigmoid((nr - r_th) / temperature)
    raise ValueError(f"deadzone must be 'hard' or 'smooth', got {mode!r}")


def limit_positions(qd, q, q_min, q_max, dt):
    """Clip components that would cross a position limit within ``dt`` [s] (n,) [rad/s]."""
    hi = jnp.maximum((q_max - q) / dt, 0.0)
    lo = jnp.minimum((q_min - q) / dt, 0.0)
    return jnp.clip(qd, lo, hi)


def uniform_scale(qd, qd_prev, qd_max, qdd_max, dt):
    """Velocity and acceleration limits by one scale of the command (module docstring).

    Args:
      qd: (n,) desired command [rad/s]. qd_prev: (n,) last command sent [rad/s].
      qd_max: (n,) [rad/s]. qdd_max: (n,) [rad/s^2]. dt: () control period [s].

    Returns:
      ``(qd_limited (n,), s ())``.
    """
    A = qdd_max * dt
    nz = jnp.abs(qd) > 1e-12
    safe = jnp.where(nz, qd, 1.0)
    # |s qd_j| <= qd_max_j
    s_v = jnp.min(jnp.where(nz, qd_max / jnp.abs(safe), jnp.inf))
    # |s qd_j - prev_j| <= A_j  <=>  s in [lo_j, hi_j]
    b1, b2 = (qd_prev - A) / safe, (qd_prev + A) / safe
    lo = jnp.where(nz, jnp.minimum(b1, b2), jnp.where(jnp.abs(qd_prev) <= A, -jnp.inf, jnp.inf))
    hi = jnp.where(nz, jnp.maximum(b1, b2), jnp.where(jnp.abs(qd_prev) <= A, jnp.inf, -jnp.inf))
    s_lo = jnp.maximum(0.0, jnp.max(lo))
    s_hi = jnp.minimum(jnp.minimum(1.0, s_v), jnp.min(hi))
    feasible = s_lo <= s_hi
    s = jnp.where(feasible, s_hi, 0.0)
    # fallback: scale the change uniformly (keeps the direction of the change), then velocity
    d = qd - qd_prev
    ad = jnp.abs(d)
    s_d = jnp.minimum(1.0, jnp.min(jnp.where(ad > 1e-12, A / jnp.where(ad > 1e-12, ad, 1.0), jnp.inf)))
    fb = qd_prev + s_d * d
    fb = fb * jnp.minimum(1.0, jnp.min(qd_max / jnp.maximum(jnp.abs(fb), 1e-12)))
    return jnp.where(feasible, s * qd, fb), s


def admittance_command(q, p, Jp, r, qd_prev, dt, robot, params: AdmittanceParams, deadzone: str = "hard"):
    """Joint velocity command of eq. (5), limited.

    Args:
      q: (n,) [rad]. p: (3,) end-effector position [m]. Jp: (3, n) its linear Jacobian [m/rad].
      r: (n,) residual [N m]. qd_prev: (n,) last command [rad/s]. dt: () control period [s].
      robot: supplies q_min, q_max, qd_max, qdd_max. params: :class:`AdmittanceParams`.

    Returns:
      ``(qd_cmd (n,) [rad/s], info dict)`` with ``qd_task``, ``qd_null`` (unlimited parts),
      ``r_used`` (after the dead zone), ``manipulability``, ``scale``.
    """
    dt_ = q.dtype
    Jpinv, w = damped_pinv(Jp, params.w0, params.lam_max)
    r_used = deadzone_residual(r, params.r_th, deadzone, params.dz_temperature)
    qd_task = mv(Jpinv, params.kp * (params.p_d - p))                      # eq. (5), first term
    z = params.kr * r_used
    qd_null = z - mv(Jpinv, mv(Jp, z))                                     # eq. (5), (I - J^# J) K_r r
    qd = qd_task + qd_null
    qd = limit_positions(qd, q, jnp.asarray(robot.q_min, dt_), jnp.asarray(robot.q_max, dt_), dt)
    qd, s = uniform_scale(qd, qd_prev, jnp.asarray(robot.qd_max, dt_), jnp.asarray(robot.qdd_max, dt_), dt)
    return qd, dict(qd_task=qd_task, qd_null=qd_null, r_used=r_used, manipulability=w, scale=s)


def admittance(kp=2.3, kr=0.16, r_th=10.0, p_d=(-0.07, 0.89, 0.31), deadzone: str = "hard",
               n: int = 6, **kw) -> Admittance:
    """The eq. (5) controller with the paper's gains as defaults (``K_p = 2.3 I``, ``K_r = 0.16 I``,
    ``r_th = 10`` N m, ``p_d = (-0.07, 0.89, 0.31)`` m).

    Args:
      kp: scalar or (3,) [1/s]; kr: scalar or (n,) [rad/(s N m)]; r_th: [N m]; p_d: (3,) [m].
      deadzone: ``"hard"`` (paper) or ``"smooth"`` (static).
      kw: ``w0``, ``lam_max``, ``dz_temperature`` (see :class:`AdmittanceParams`).
    """
    if deadzone not in ("hard", "smooth"):
        raise ValueError(f"deadzone must be 'hard' or 'smooth', got {deadzone!r}")
    defaults = admittance_params(kp, kr, r_th, p_d, n=n, **kw)

    def command(q, p, Jp, r, qd_prev, dt, robot, params=None):
        return admittance_command(q, p, Jp, r, qd_prev, dt, robot, defaults if params is None else params,
                                  deadzone)

    return Admittance(command=command, params=defaults, deadzone=deadzone)
