"""Rigid-body dynamics, friction and motor currents (pure JAX).

The model is eq. (1) of the paper,
``M(q) qdd + C(q, qd) qd + g(q) + tau_f(qd) = tau + tau_ext``, with
``tau = K i`` (eq. (6)), friction of eq. (23) and currents of eq. (24).

Everything is computed from the *dynamic parameters* of each link in the
pinocchio convention, ``pi_i = [m, m c_x, m c_y, m c_z, I_xx, I_xy, I_yy, I_xz,
I_yz, I_zz]`` (first moment and inertia about the DH frame origin, DH axes), so
every dynamic quantity is linear in them and the regressor of eq. (6) is exact.
A payload is merged into link n's parameters.
"""
from __future__ import annotations

import jax
import jax.numpy as jnp

from .kinematics import _check_q, frame_poses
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

    Returns:
      (n, 10) pinocchio-convention parameters (see module docstring); units
      ``[kg, kg m, kg m^2]``.
    """
    pi = inertia_to_params(robot.mass, robot.com, robot.inertia)
    if include_payload:
        pi = pi.at[-1].add(payload_params(robot))
    return pi


def payload_params(robot: Robot):
    """The payload's dynamic parameters (10,) expressed in DH frame n."""
    F = jnp.asarray(robot.flange)
    R, p = F[:3, :3], F[:3, 3]
    pl = robot.payload
    com_n = R @ jnp.asarray(pl.com) + p
    I_n = R @ jnp.asarray(pl.inertia) @ R.T
    return inertia_to_params(jnp.asarray(pl.mass), com_n, I_n)


def _origin_jacobians(poses, n):
    """Jacobians of every link frame origin: Jv, Jw of shape (n, 3, n)."""
    z = poses[:-1, :3, 2]                      # (n, 3): z_{j-1}, j = 1..n
    o = poses[:-1, :3, 3]                      # (n, 3): o_{j-1}
    oi = poses[1:, :3, 3]                      # (n, 3): o_i, i = 1..n
    mask = (jnp.arange(n)[None, :] <= jnp.arange(n)[:, None]).astype(poses.dtype)  # [i, j]: j <= i
    Jv = jnp.cross(z[None, :, :], oi[:, None, :] - o[None, :, :])                # (i, j, 3)
    Jv = jnp.swapaxes(Jv * mask[..., None], 1, 2)                                 # (i, 3, j)
    Jw = jnp.swapaxes(jnp.broadcast_to(z[None], (n, n, 3)) * mask[..., None], 1, 2)
    return Jv, Jw


def _mass_matrix_pi(poses, pi, n):
    Jv, Jw = _origin_jacobians(poses, n)
    R = poses[1:, :3, :3]
    m = pi[:, 0]
    h = jnp.einsum("iab,ib->ia", R, pi[:, 1:4])                 # R_i (m c)_i, base axes
    Iw = R @ _sym(pi[:, 4:10]) @ jnp.swapaxes(R, 1, 2)          # R I_o R^T
    S = _skew(h)
    SJw = S @ Jw
    cross = jnp.sum(jnp.swapaxes(Jv, 1, 2) @ SJw, 0)            # sum_i Jv^T S(R h) Jw
    # T_i = m|v|^2/2 + v.(w x R h) + w^T R I_o R^T w / 2, and v.(w x Rh) = -v^T S(Rh) w
    M = (jnp.einsum("i,iaj,iak->jk", m, Jv, Jv) - cross - cross.T
         + jnp.einsum("iaj,iab,ibk->jk", Jw, Iw, Jw))
    return M


def _gravity_pi(poses, pi, gvec, n):
    Jv, Jw = _origin_jacobians(poses, n)
    R = poses[1:, :3, :3]
    h = jnp.einsum("iab,ib->ia", R, pi[:, 1:4])
    # U = -sum_i gamma . (m_i o_i + R_i h_i); g = dU/dq.
    return -(jnp.einsum("i,iaj,a->j", pi[:, 0], Jv, gvec) + jnp.einsum("iaj,ia->j", Jw, jnp.cross(h, gvec)))


def _terms(robot: Robot, q, pi=None):
    q = _check_q(robot, q)
    pi = link_params(robot).astype(q.dtype) if pi is None else jnp.asarray(pi, q.dtype)
    return q, pi


def mass_matrix(robot: Robot, q, params=None):
    """Joint-space inertia matrix M(q) of eq. (1), including armature.

    Args:
      robot: the robot.
      q: joint positions (n,) [rad].
      params: optional (n, 10) link parameters replacing the robot's (for regressors/identification).

    Returns:
      (n, n) symmetric positive definite [kg m^2].
    """
    q, pi = _terms(robot, q, params)
    M = _mass_matrix_pi(frame_poses(robot, q), pi, robot.n)
    return M + jnp.diag(jnp.asarray(robot.armature, q.dtype))


def gravity(robot: Robot, q, params=None):
    """Gravity torques g(q) of eq. (1), (n,) [N m]."""
    q, pi = _terms(robot, q, params)
    return _gravity_pi(frame_poses(robot, q), pi, jnp.asarray(robot.gravity, q.dtype), robot.n)


def kinetic_energy(robot: Robot, q, qd, params=None):
    """Kinetic energy ``qd^T M(q) qd / 2`` [J]."""
    qd = _check_q(robot, qd, "qd")
    return 0.5 * qd @ mass_matrix(robot, q, params) @ qd


def coriolis_transpose_qd(robot: Robot, q, qd, params=None):
    """``C^T(q, qd) qd`` (n,) [N m], the term the residual of eq. (3) needs.

    With the Christoffel factorisation ``dM/dt = C + C^T``, so
    ``C^T qd = dM/dt qd - C qd = d/dq (qd^T M qd / 2)``: the gradient of the
    kinetic energy with respect to q.
    """
    return jax.grad(kinetic_energy, argnums=1)(robot, q, qd, params)


def mass_matrix_dot(robot: Robot, q, qd, params=None):
    """Time derivative dM/dt (n, n) [kg m^2/s] along qd."""
    qd = _check_q(robot, qd, "qd")
    return jax.jvp(lambda x: mass_matrix(robot, x, params), (jnp.asarray(q),), (qd,))[1]


def coriolis_matrix(robot: Robot, q, qd, params=None):
    """Coriolis/centrifugal matrix C(q, qd) (n, n) [N m s] by Christoffel symbols.

    ``C_ij = sum_k c_ijk qd_k``, ``c_ijk = (dM_ij/dq_k + dM_ik/dq_j - dM_jk/dq_i) / 2``,
    so ``dM/dt - 2C`` is skew-symmetric (the property eq. (4) relies on).
    """
    qd = _check_q(robot, qd, "qd")
    dM = jax.jacfwd(lambda x: mass_matrix(robot, x, params))(jnp.asarray(q))   # [i, j, k] = dM_ij/dq_k
    c = 0.5 * (dM + jnp.swapaxes(dM, 1, 2) - jnp.transpose(dM, (2, 0, 1)))      # c_ijk
    return jnp.einsum("ijk,k->ij", c, qd)


def coriolis_qd(robot: Robot, q, qd, params=None):
    """Velocity terms ``C(q, qd) qd`` (n,) [N m]."""
    qd = _check_q(robot, qd, "qd")
    return mass_matrix_dot(robot, q, qd, params) @ qd - coriolis_transpose_qd(robot, q, qd, params)


def friction_current(robot: Robot, qd):
    """Friction of eq. (23) in current units, ``tau_f / K`` (n,) [A]."""
    qd = _check_q(robot, qd, "qd")
    f = robot.friction
    a, b, S, al, nu = (jnp.asarray(x, qd.dtype) for x in (f.a, f.b, f.S, f.alpha, f.nu))
    return (a * qd + b) + S * jax.nn.sigmoid(al * (qd + nu))      # eq. (23)


def friction_torque(robot: Robot, qd):
    """Friction torque ``tau_f(qd) = K * eq. (23)`` (n,) [N m]."""
    qd = jnp.asarray(qd)
    return jnp.asarray(robot.drive_gain, qd.dtype) * friction_current(robot, qd)


def inverse_dynamics(robot: Robot, q, qd, qdd, params=None):
    """Rigid-body inverse dynamics ``M qdd + C qd + g`` (n,) [N m] (no friction).

    Equals pinocchio's RNEA on the same description.
    """
    qdd = _check_q(robot, qdd, "qdd")
    q = jnp.asarray(q)
    qd = _check_q(robot, qd, "qd")
    M, Mdot = jax.jvp(lambda x: mass_matrix(robot, x, params), (q,), (qd,))
    return M @ qdd + Mdot @ qd - coriolis_transpose_qd(robot, q, qd, params) + gravity(robot, q, params)


def motor_torque(robot: Robot, q, qd, qdd, params=None):
    """Motor torque needed for a motion, with friction: eq. (1) with tau_ext = 0, (n,) [N m]."""
    return inverse_dynamics(robot, q, qd, qdd, params) + friction_torque(robot, qd)


def motor_currents(robot: Robot, q, qd, qdd, params=None):
    """Motor currents of eq. (24): ``(M qdd + C qd + g + tau_f) / K`` (n,) [A]."""
    tau = inverse_dynamics(robot, q, qd, qdd, params)
    return tau / jnp.asarray(robot.drive_gain, tau.dtype) + friction_current(robot, qd)   # eq. (24)


def forward_dynamics(robot: Robot, q, qd, tau, tau_ext=None, friction: bool = True):
    """Joint accelerations from eq. (1): ``M^-1 (tau + tau_ext - C qd - g - tau_f)``.

    Args:
      robot: the robot; q, qd: (n,) [rad], [rad/s]; tau: motor torques (n,) [N m];
      tau_ext: external joint torques (n,) [N m] or None; friction: include eq. (23).

    Returns:
      qdd (n,) [rad/s^2].
    """
    q = _check_q(robot, q)
    qd = _check_q(robot, qd, "qd")
    tau = _check_q(robot, tau, "tau")
    M, Mdot = jax.jvp(lambda x: mass_matrix(robot, x), (q,), (qd,))
    h = Mdot @ qd - coriolis_transpose_qd(robot, q, qd) + gravity(robot, q)
    rhs = tau - h
    if tau_ext is not None:
        rhs = rhs + _check_q(robot, tau_ext, "tau_ext")
    if friction:
        rhs = rhs - friction_torque(robot, qd)
    return jax.scipy.linalg.cho_solve(jax.scipy.linalg.cho_factor(M), rhs)


def dynamics_terms(robot: Robot, q, qd, *, flange_pose: bool = False):
    """What one residual step needs: ``M``, ``C^T qd``, ``g`` and the flange Jacobian.

    Same results as :func:`mass_matrix`, :func:`coriolis_transpose_qd`, :func:`gravity` and
    ``jacobian(robot, q, "flange")`` (to rounding). Under ``jax.vmap`` it switches to a
    closed form (composite-rigid-body M, momentum-based ``C^T qd``, composite-COM gravity),
    scalar-unrolled and evaluated natively batched, which is several times faster for large
    batches. For a constant robot a single call uses the same closed form (lowest latency);
    for a traced robot it uses the vectorised functions above; derivatives always use them.

    Args:
      flange_pose: also return the flange pose (4, 4) (same as
        :func:`~urhrc.model.kinematics.flange_pose`), from the same forward kinematics: a
        step that needs both saves a second kinematic chain.

    Returns:
      ``(M (n, n), C^T qd (n,), g (n,), J_flange (6, n))``, then ``T_flange (4, 4)`` if asked.
    """
    q = _check_q(robot, q)
    qd = _check_q(robot, qd, "qd")
    if not any(isinstance(x, jax.core.Tracer) for x in jax.tree_util.tree_leaves(robot)):
        # A constant robot is closed over, so XLA folds its numbers into the kernels (passing it
        # as an operand of the custom_vmap primitive made a single call ~3x slower).
        return _closed_terms(robot, flange_pose)(q, qd)
    out = _dynamics_terms_ad(robot, q, qd)
    if flange_pose:
        from .kinematics import flange_pose as _fp
        out = tuple(out) + (_fp(robot, q),)
    return out


def _closed_terms(robot, pose=False):
    """``(q, qd) -> terms`` for a constant robot: scalar closed form unbatched and batched."""
    k = 5 if pose else 4

    @jax.custom_batching.custom_vmap
    def core(q, qd):
        return _terms_tuple(robot, q, qd, False, pose)

    @core.def_vmap
    def _core_vmap(axis_size, in_batched, q, qd):
        qb, qdb = in_batched
        q = q if qb else jnp.broadcast_to(q, (axis_size,) + q.shape)
        qd = qd if qdb else jnp.broadcast_to(qd, (axis_size,) + qd.shape)
        return _terms_tuple(robot, q, qd, True, pose), (True,) * k

    @jax.custom_jvp
    def ad(q, qd):
        return core(q, qd)

    @ad.defjvp
    def _ad_jvp(primals, tangents):
        # custom_vmap is not differentiable: differentiate the vectorised reference instead.
        return jax.jvp(lambda a, b: _terms_reference(robot, a, b, pose), primals, tangents)

    return ad


def _terms_tuple(robot, q, qd, materialize, pose=False):
    o = _fast_terms(robot, q, qd, materialize=materialize,
                    want=("M", "c", "g", "J", "T") if pose else ("M", "c", "g", "J"))
    return (o["M"], o["c"], o["g"], o["J"]) + ((o["T"],) if pose else ())


def _terms_reference(robot, q, qd, pose=False):
    from .kinematics import flange_pose, jacobian
    out = (mass_matrix(robot, q), coriolis_transpose_qd(robot, q, qd), gravity(robot, q),
           jacobian(robot, q, "flange"))
    return out + ((flange_pose(robot, q),) if pose else ())


@jax.custom_batching.custom_vmap
def _dynamics_terms_core(robot, q, qd):
    return _terms_reference(robot, q, qd)


@jax.custom_jvp
def _dynamics_terms_ad(robot, q, qd):
    return _dynamics_terms_core(robot, q, qd)


@_dynamics_terms_ad.defjvp
def _dynamics_terms_ad_jvp(primals, tangents):
    # custom_vmap is not differentiable: differentiate the vectorised reference instead.
    return jax.jvp(_terms_reference, primals, tangents)


@_dynamics_terms_core.def_vmap
def _dynamics_terms_core_vmap(axis_size, in_batched, robot, q, qd):
    # Under vmap, evaluate natively batched (one elementwise op per batch, intermediates
    # materialised between stages) instead of vmapping the per-sample trace.
    rb, qb, qdb = in_batched
    if any(jax.tree_util.tree_leaves(rb)):
        out = jax.vmap(_terms_reference,
                       in_axes=(jax.tree_util.tree_map(lambda x: 0 if x else None, rb),
                                0 if qb else None, 0 if qdb else None))(robot, q, qd)
        return out, (True,) * 4
    q = q if qb else jnp.broadcast_to(q, (axis_size,) + q.shape)
    qd = qd if qdb else jnp.broadcast_to(qd, (axis_size,) + qd.shape)
    return _terms_tuple(robot, q, qd, True), (True,) * 4


# ----------------------------------------------------------------------------------------------
# Closed-form fast path (scalar-unrolled).
#
# Every quantity below is a tuple of jnp scalars, so under ``jax.vmap`` each operation is one
# elementwise op over the batch and XLA fuses the whole computation into a few loop kernels
# (no small batched matmuls, no autodiff). Spatial quantities are expressed in world axes about
# the world origin O, angular part first: a motion is (w, v_O), a momentum (L_O, p).
#
# * Joint j's unit motion: S_j = (z_j, o_j x z_j) (axis z_j through the origin o_j of DH frame j-1).
# * Link inertia about O: (m, h_O = m c, I_O); momentum of a motion (w, v): (I_O w + h x v, m v - h x w).
# * M (CRBA): M_kj = S_k . (Ic_j S_j) for k <= j, Ic_j the composite inertia of links j..n.
# * g_j = -z_j . ((hc_j - mc_j o_j) x gamma)   (gradient of the potential energy).
# * C^T qd = dT/dq:  (C^T qd)_j = (V_{j-1} x S_j) . P_j with V_{j-1} the spatial velocity of
#   link j-1 and P_j the total momentum of links j..n (rotating the subtree about joint j).
# ----------------------------------------------------------------------------------------------

def _v_add(a, b):
    return (a[0] + b[0], a[1] + b[1], a[2] + b[2])


def _v_sub(a, b):
    return (a[0] - b[0], a[1] - b[1], a[2] - b[2])


def _v_scale(s, a):
    return (s * a[0], s * a[1], s * a[2])


def _v_cross(a, b):
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


def _v_dot(a, b):
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def _m_vec(R, v):
    return tuple(R[r][0] * v[0] + R[r][1] * v[1] + R[r][2] * v[2] for r in range(3))


def _m_mul(A, B):
    return tuple(tuple(A[r][0] * B[0][c] + A[r][1] * B[1][c] + A[r][2] * B[2][c] for c in range(3))
                 for r in range(3))


def _s_vec(I, v):
    """Symmetric 3x3 stored as (xx, xy, yy, xz, yz, zz) times a vector."""
    xx, xy, yy, xz, yz, zz = I
    return (xx * v[0] + xy * v[1] + xz * v[2], xy * v[0] + yy * v[1] + yz * v[2],
            xz * v[0] + yz * v[1] + zz * v[2])


def _s_rot(R, I):
    """R I R^T for a symmetric I (6-tuple), result as a 6-tuple."""
    xx, xy, yy, xz, yz, zz = I
    cols = [(xx, xy, xz), (xy, yy, yz), (xz, yz, zz)]
    # A = R I  (rows of R dotted with columns of I)
    A = [[R[r][0] * cols[c][0] + R[r][1] * cols[c][1] + R[r][2] * cols[c][2] for c in range(3)]
         for r in range(3)]

    def e(r, c):
        return A[r][0] * R[c][0] + A[r][1] * R[c][1] + A[r][2] * R[c][2]
    return (e(0, 0), e(0, 1), e(1, 1), e(0, 2), e(1, 2), e(2, 2))


def _barrier(x, chunk=12):
    """Materialise the scalar leaves of ``x`` (numerically the identity).

    Without it XLA's CPU loop fusion re-computes whole upstream expression trees inside every
    consumer kernel (the serial chain makes that blow up), and ``optimization_barrier`` is
    expanded away on CPU before fusion. A product with an identity matrix is a dot, which XLA
    does not fuse into its consumers, so the values are computed once per stage.
    """
    leaves, tree = jax.tree_util.tree_flatten(x)
    shape = jnp.broadcast_shapes(*(jnp.shape(l) for l in leaves))
    out = []
    for s in range(0, len(leaves), chunk):
        part = leaves[s:s + chunk]
        X = jnp.stack([jnp.broadcast_to(l, shape) for l in part])
        X = jnp.eye(len(part), dtype=X.dtype) @ X.reshape(len(part), -1)
        out.extend(list(X.reshape((len(part),) + shape)))
    return jax.tree_util.tree_unflatten(tree, out)


def _fast_kinematics(robot: Robot, q, bar):
    """World rotations/origins of DH frames 0..n as scalar tuples (q: (..., n))."""
    dt = q.dtype
    dh = jnp.asarray(robot.dh, dt)
    B = jnp.asarray(robot.base, dt)
    R = tuple(tuple(B[r, c] for c in range(3)) for r in range(3))
    p = (B[0, 3], B[1, 3], B[2, 3])
    Rs, ps = [R], [p]
    th = jnp.moveaxis(q + dh[:, 3], -1, 0)
    cth, sth = bar((jnp.cos(th), jnp.sin(th)))      # once, not inside every consumer
    cal, sal = jnp.cos(dh[:, 1]), jnp.sin(dh[:, 1])
    for i in range(robot.n):
        a, d = dh[i, 0], dh[i, 2]
        ct, st, ca, sa = cth[i], sth[i], cal[i], sal[i]
        p = _v_add(p, _m_vec(R, (a * ct, a * st, d)))
        zero = jnp.zeros_like(ct)
        A = ((ct, -st * ca, st * sa), (st, ct * ca, -ct * sa), (zero, sa + zero, ca + zero))
        R = _m_mul(R, A)
        R, p = bar((R, p))
        Rs.append(R)
        ps.append(p)
    return Rs, ps


def _fast_link_inertias(Rs, ps, pi, n, bar):
    """Per-link (m, h_O, I_O) about the world origin, world axes."""
    out = []
    for i in range(n):
        out.append(_inertia_about_origin(Rs[i + 1], ps[i + 1], pi[i]))
    return bar(out)


def _inertia_about_origin(R, p, pi):
    """(m, h_O, I_O) about the world origin, world axes, of link parameters ``pi`` (..., 10)
    given in a frame at ``p`` with axes ``R`` (scalar tuples, or per-link vectors)."""
    m = pi[..., 0]
    hw = _m_vec(R, (pi[..., 1], pi[..., 2], pi[..., 3]))
    Ip = _s_rot(R, tuple(pi[..., 4 + k] for k in range(6)))
    s = m * _v_dot(p, p) + 2.0 * _v_dot(p, hw)
    mp = _v_scale(m, p)

    def sh(r, c):
        return mp[r] * p[c] + p[r] * hw[c] + hw[r] * p[c]
    IO = (Ip[0] + s - sh(0, 0), Ip[1] - sh(0, 1), Ip[2] + s - sh(1, 1),
          Ip[3] - sh(0, 2), Ip[4] - sh(1, 2), Ip[5] + s - sh(2, 2))
    return m, _v_add(mp, hw), IO


def _stack_last(vals, batch):
    return jnp.stack([jnp.broadcast_to(v, batch) for v in vals], -1)


def _i_add(A, B):
    return (A[0] + B[0], _v_add(A[1], B[1]), tuple(a + b for a, b in zip(A[2], B[2])))


def _i_apply(Ib, w, v):
    m, h, I = Ib
    return _v_add(_s_vec(I, w), _v_cross(h, v)), _v_sub(_v_scale(m, v), _v_cross(h, w))


def _fast_terms(robot: Robot, q, qd=None, pi=None, want=("M", "c", "g", "J"), materialize=False):
    """Closed-form ``M``, ``C^T qd``, ``g`` and the flange Jacobian (see the block comment).

    ``q``, ``qd`` may carry leading batch axes (..., n); outputs then carry them too.
    ``materialize`` inserts :func:`_barrier` between all stages (fast for large batches). A
    single evaluation gets three barriers only (after the kinematics, the composite inertias
    and the link velocities/momenta): each is one more kernel, and these three are where
    XLA's per-element re-computation cost most (one jitted call: 28.6 -> 15.7 us p50 on one
    core of the development machine; more or wider barriers were slower).
    """
    n = robot.n
    dt = q.dtype
    bar = _barrier if materialize else (lambda x: x)
    stage = (lambda x: x) if materialize else (lambda x: _barrier(x, chunk=8))
    pi = link_params(robot).astype(dt) if pi is None else jnp.asarray(pi, dt)
    qdv = None if qd is None else jnp.moveaxis(qd, -1, 0)
    Rs, ps = stage(_fast_kinematics(robot, q, bar))
    z = [tuple(Rs[j][r][2] for r in range(3)) for j in range(n)]
    o = [ps[j] for j in range(n)]
    S = [(z[j], _v_cross(o[j], z[j])) for j in range(n)]
    out = {}
    if "M" in want or "g" in want or "c" in want:
        links = _fast_link_inertias(Rs, ps, pi, n, bar)
    if "M" in want or "g" in want:
        comp = [None] * n
        acc = links[-1]
        comp[-1] = acc
        for i in range(n - 2, -1, -1):
            acc = _i_add(links[i], acc)
            comp[i] = acc
        comp = stage(bar(comp))
    if "M" in want:
        arm = jnp.asarray(robot.armature, dt)
        Mrows = [[None] * n for _ in range(n)]
        for j in range(n):
            L, P = _i_apply(comp[j], *S[j])
            for k in range(j + 1):
                v = _v_dot(S[k][0], L) + _v_dot(S[k][1], P)
                Mrows[k][j] = v
                Mrows[j][k] = v
            Mrows[j][j] = Mrows[j][j] + arm[j]
        Mrows = [[jnp.broadcast_to(v, q.shape[:-1]) for v in r] for r in Mrows]
        out["M"] = jnp.stack([jnp.stack(r, -1) for r in Mrows], -2)
    if "g" in want:
        gam = jnp.asarray(robot.gravity, dt)
        gam = (gam[0], gam[1], gam[2])
        out["g"] = _stack_last([-_v_dot(z[j], _v_cross(_v_sub(comp[j][1], _v_scale(comp[j][0], o[j])), gam))
                                for j in range(n)], q.shape[:-1])
    if "c" in want:
        zero = jnp.zeros_like(qdv[0])
        Vw, Vv = (zero, zero, zero), (zero, zero, zero)
        Vprev, mom = [], []
        for j in range(n):
            Vprev.append((Vw, Vv))
            Vw = _v_add(Vw, _v_scale(qdv[j], S[j][0]))
            Vv = _v_add(Vv, _v_scale(qdv[j], S[j][1]))
            Vw, Vv = bar((Vw, Vv))
            mom.append(_i_apply(links[j], Vw, Vv))
        Vprev, mom = stage((Vprev, mom))
        Lacc, Pacc = mom[-1]
        c = [None] * n
        for j in range(n - 1, -1, -1):
            if j < n - 1:
                Lacc, Pacc = bar((_v_add(mom[j][0], Lacc), _v_add(mom[j][1], Pacc)))
            w1, v1 = Vprev[j]
            w2, v2 = S[j]
            xw = _v_cross(w1, w2)
            xv = _v_add(_v_cross(w1, v2), _v_cross(v1, w2))
            c[j] = _v_dot(xw, Lacc) + _v_dot(xv, Pacc)
        out["c"] = _stack_last(c, q.shape[:-1])
    if "J" in want or "T" in want:
        F = jnp.asarray(robot.flange, dt)
        pf = _v_add(ps[n], _m_vec(Rs[n], (F[0, 3], F[1, 3], F[2, 3])))
    if "T" in want:
        Rf = _m_mul(Rs[n], tuple(tuple(F[r, c] for c in range(3)) for r in range(3)))
        zero, one = jnp.zeros(q.shape[:-1], dt), jnp.ones(q.shape[:-1], dt)
        rows = [_stack_last(list(Rf[r]) + [pf[r]], q.shape[:-1]) for r in range(3)]
        out["T"] = jnp.stack(rows + [jnp.stack([zero, zero, zero, one], -1)], -2)
    if "J" in want:
        cols = [(_v_cross(z[j], _v_sub(pf, o[j])), z[j]) for j in range(n)]
        rows = ([_stack_last([cols[j][0][r] for j in range(n)], q.shape[:-1]) for r in range(3)]
                + [_stack_last([cols[j][1][r] for j in range(n)], q.shape[:-1]) for r in range(3)])
        out["J"] = jnp.stack(rows, -2)
    return out


# ----------------------------------------------------------------------------------------------
# Batched recursive Newton-Euler (vectorised over the links, conventions of the block above).
#
# Forward pass over the links (world axes, about the world origin O):
#   V_j = V_{j-1} + S_j qd_j,   A_j = A_{j-1} + S_j qdd_j + (V_{j-1} x S_j) qd_j,
#   A_0 = (0, -gamma) (gravity as a base acceleration);
# link force F_j = I_j A_j + V_j x* (I_j V_j); backward pass: tau_j = S_j . sum_{i >= j} F_i,
# plus the armature term.
# ----------------------------------------------------------------------------------------------

def _rnea_vec(robot: Robot, q, qd, qdd, pi):
    """RNEA with every vector a tuple of 3 arrays (..., n) over the links (see the block above).

    The recursions are sums over the kinematic chain, so they are products with triangular
    (n, n) matrices: few, large, fusible operations (fast to compile and to run batched).
    """
    n = robot.n
    dt = q.dtype
    Rs, ps = _fast_kinematics(robot, q, _barrier)
    bshape = q.shape[:-1] + (n,)

    def links(vals):            # list over frames -> array (..., n)
        return jnp.stack([jnp.broadcast_to(v, q.shape[:-1]) for v in vals], -1)
    z = tuple(links([Rs[j][r][2] for j in range(n)]) for r in range(3))        # joint axes
    o = tuple(links([ps[j][r] for j in range(n)]) for r in range(3))           # their origins
    R = tuple(tuple(links([Rs[j + 1][r][c] for j in range(n)]) for c in range(3)) for r in range(3))
    p = tuple(links([ps[j + 1][r] for j in range(n)]) for r in range(3))       # link frame origins
    z, o, R, p = _barrier((z, o, R, p), chunk=18)      # computed once, not in every consumer
    # link inertias about O, world axes (vectorised over the links)
    Ib = _inertia_about_origin(R, p, pi)
    up = jnp.triu(jnp.ones((n, n), dt))        # x @ up: cumulative sum from the base
    low = up.T                                 # x @ low: sum over the links from j to the tip
    cum = lambda v: tuple(c @ up for c in v)   # noqa: E731
    Sw, Sv = z, _v_cross(o, z)
    Vw, Vv = cum(_v_scale(qd, Sw)), cum(_v_scale(qd, Sv))
    Pw, Pv = _v_sub(Vw, _v_scale(qd, Sw)), _v_sub(Vv, _v_scale(qd, Sv))      # V_{j-1}
    cw = _v_cross(Pw, Sw)
    cv = _v_add(_v_cross(Pw, Sv), _v_cross(Pv, Sw))
    gam = jnp.asarray(robot.gravity, dt)
    Aw = cum(_v_add(_v_scale(qdd, Sw), _v_scale(qd, cw)))
    Av = cum(_v_add(_v_scale(qdd, Sv), _v_scale(qd, cv)))
    Av = (Av[0] - gam[0], Av[1] - gam[1], Av[2] - gam[2])
    L, P = _i_apply(Ib, Vw, Vv)
    fn, ff = _i_apply(Ib, Aw, Av)
    Fn = _v_add(fn, _v_add(_v_cross(Vw, L), _v_cross(Vv, P)))
    Ff = _v_add(ff, _v_cross(Vw, P))
    Fn, Ff = tuple(c @ low for c in Fn), tuple(c @ low for c in Ff)
    tau = _v_dot(Sw, Fn) + _v_dot(Sv, Ff) + jnp.asarray(robot.armature, dt) * qdd
    return jnp.broadcast_to(tau, bshape)


def rnea_batch(robot: Robot, q, qd, qdd, params=None):
    """Batched inverse dynamics by recursive Newton-Euler: :func:`inverse_dynamics` on (..., n).

    Same result as ``jax.vmap(inverse_dynamics)`` (to rounding), but evaluated natively batched
    (vectorised over the links, the recursions as triangular sums), which is many times
    faster for large batches. Jit-, grad- and jacfwd-able (linear in ``params``).

    Args:
      robot: the robot; q, qd, qdd: (..., n) [rad], [rad/s], [rad/s^2] with common leading axes.
      params: optional (n, 10) link parameters replacing the robot's (payload included).

    Returns:
      (..., n) joint torques ``M qdd + C qd + g`` [N m] (no friction).
    """
    q = jnp.asarray(q)
    n = robot.n
    shapes = [jnp.shape(x) for x in (q, qd, qdd)]
    if any(len(s) < 1 or s[-1] != n for s in shapes):
        raise ValueError(f"q, qd, qdd have shapes {shapes}; expected (..., {n}) for the {n}-joint "
                         f"robot '{robot.name}'")
    batch = jnp.broadcast_shapes(*(s[:-1] for s in shapes))
    q, qd, qdd = (jnp.broadcast_to(jnp.asarray(x, q.dtype), batch + (n,)) for x in (q, qd, qdd))
    pi = link_params(robot).astype(q.dtype) if params is None else jnp.asarray(params, q.dtype)
    return _rnea_vec(robot, q, qd, qdd, pi)
