"""Rigid-body algorithms in closed form (pure JAX): the kernels behind ``urhrc.model.dynamics``.

Each kernel takes a :class:`Geometry` (the arrays of a robot that the rigid-body dynamics
read: DH table, base and flange frames, link parameters, gravity, armature) and states
``q, qd, qdd`` with any leading batch axes ``(..., n)``; outputs carry the same leading axes.
No autodiff inside: composite-rigid-body M (CRBA), composite-COM gravity, momentum-based
``C^T qd = dT/dq``, the Christoffel-consistent Coriolis matrix of Echeandia & Wensing (2021)
(the algorithm of pinocchio's ``computeCoriolisMatrix``), recursive Newton-Euler and its
regressor.

:func:`evaluate` is how the public functions call a kernel: it keeps them pure and
jit/vmap/grad-able, and makes ``jax.vmap`` of them run natively batched:

* a constant robot's geometry is evaluated at trace time (numpy) and its numbers are folded
  into the program (:class:`_F`: a UR's alpha in {0, +-pi/2} makes every ``Rx(alpha)`` a
  permutation with sign flips, ``a = 0`` or ``d = 0`` drops terms, the first joint's
  velocity terms vanish);
* one evaluation with a constant robot uses the scalar-unrolled closed form (:func:`terms`,
  the lowest latency);
* under ``jax.vmap`` a ``custom_vmap`` evaluates the whole batch at once instead of vmapping
  the per-sample trace: M, g, C^T qd, C, J by the same scalar-unrolled closed form, every
  scalar an array over the batch (structure of arrays: each operation is one wide elementwise
  op, :func:`barrier` between the stages), RNEA and its regressor vectorised over the links
  (:func:`rnea`, :func:`rnea_regressor`);
* a ``custom_jvp`` differentiates the vectorised form with ordinary autodiff (``custom_vmap``
  is not differentiable), so ``jax.grad``/``jax.jacfwd`` work w.r.t. states, link parameters
  and a traced robot;
* a traced robot or traced parameters become operands; a robot batched under ``vmap`` falls
  back to plain vmap; an eager call (nothing traced) runs one jitted program.

Conventions (every kernel): spatial quantities in world axes about the world origin O,
angular part first: a motion is ``(w, v_O)``, a momentum ``(L_O, p)``. Joint j's unit motion
``S_j = (z_j, o_j x z_j)`` (axis ``z_j`` through the origin ``o_j`` of DH frame j-1). A link's
inertia about O is ``(m, h_O = m c, I_O)`` and its momentum for a motion ``(w, v)`` is
``(I_O w + h x v, m v - h x w)``.
"""
from __future__ import annotations

from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from .kinematics import dh_rows


class Geometry(NamedTuple):
    """What the rigid-body kernels read of a robot (all one dtype).

    Attributes:
      dh: (n, 4) ``[a, alpha, d, theta_offset]``; base: (4, 4) DH frame 0 in the world;
      flange: (4, 4) flange in DH frame n; pi: (n, 10) link parameters (payload merged);
      gravity: (3,) [m/s^2] world frame; armature: (n,) [kg m^2].
    """

    dh: Any
    base: Any
    flange: Any
    pi: Any
    gravity: Any
    armature: Any


# ---------------------------------------------------------------------------------- dispatch

def _is_concrete(tree):
    return not any(isinstance(x, jax.core.Tracer) for x in jax.tree_util.tree_leaves(tree))


def evaluate(kernel, robot, params, make_geometry, *xs):
    """``kernel(geometry, *xs, form)`` for a robot, natively batched under ``jax.vmap``.

    Args:
      kernel: a module-level kernel ``(geo, *xs, form) -> pytree of arrays``; ``form``: ``"one"``
        (one evaluation of a constant robot: the lowest-latency form), ``"batch"`` (under
        ``jax.vmap``: the structure-of-arrays closed form, a constant robot's numbers folded in),
        ``"vec"`` (derivatives, one evaluation with a traced robot: vectorised over the links).
      robot: the :class:`~urhrc.model.robot.Robot`; params: (n, 10) link parameters or None.
      make_geometry: ``(robot, params, dtype) -> Geometry``.
      xs: state arrays (n,) (one dtype; the first one's is used).
    """
    dt = xs[0].dtype
    if _is_concrete((robot, params)):
        if _is_concrete(xs):         # an eager call: one compiled program, not op-by-op dispatch
            return _eager(kernel)(make_geometry(robot, params, dt), *xs)
        return _closed(kernel, lambda: make_geometry(robot, params, dt))(*xs)
    return _operand(kernel)(make_geometry(robot, params, dt), *xs)


_EAGER = {}


def _eager(kernel):
    if kernel not in _EAGER:
        _EAGER[kernel] = jax.jit(_operand(kernel))
    return _EAGER[kernel]


def _broadcast(axis_size, in_batched, xs):
    return [x if b else jnp.broadcast_to(x, (axis_size,) + x.shape) for x, b in zip(xs, in_batched)]


def _all_true(out):
    return jax.tree_util.tree_map(lambda _: True, out)


def _closed(kernel, geo):
    """``(*xs) -> kernel(geo(), *xs)`` with the geometry closed over (constants).

    The geometry is evaluated once, at trace time, to numpy: the kernels then fold its numbers
    into the program (:class:`_F`: the zeros and ones of the DH table cost nothing).
    """
    cache = []

    def const():
        if not cache:
            with jax.ensure_compile_time_eval():
                cache.append(Geometry(*(np.asarray(x) for x in geo())))
        return cache[0]

    @jax.custom_batching.custom_vmap
    def core(*xs):
        return kernel(const(), *xs, "one")

    @core.def_vmap
    def _core_vmap(axis_size, in_batched, *xs):
        out = kernel(const(), *_broadcast(axis_size, in_batched, xs), "batch")
        return out, _all_true(out)

    @jax.custom_jvp
    def ad(*xs):
        return core(*xs)

    @ad.defjvp
    def _ad_jvp(primals, tangents):
        return jax.jvp(lambda *a: kernel(const(), *a, "vec"), primals, tangents)

    return ad


_OPERAND = {}


def _operand(kernel):
    """``(geo, *xs) -> kernel(geo, *xs)`` with the geometry an operand (traced robot/params)."""
    if kernel in _OPERAND:
        return _OPERAND[kernel]

    @jax.custom_batching.custom_vmap
    def core(geo, *xs):
        return kernel(geo, *xs, "vec")

    @core.def_vmap
    def _core_vmap(axis_size, in_batched, geo, *xs):
        gb, xb = in_batched[0], in_batched[1:]
        if any(jax.tree_util.tree_leaves(gb)):        # a batch of robots: plain vmap
            axes = (jax.tree_util.tree_map(lambda b: 0 if b else None, gb),) + tuple(0 if b else None for b in xb)
            out = jax.vmap(lambda g, *a: kernel(g, *a, "vec"), in_axes=axes)(geo, *xs)
        else:
            out = kernel(geo, *_broadcast(axis_size, xb, xs), "batch")
        return out, _all_true(out)

    @jax.custom_jvp
    def ad(geo, *xs):
        return core(geo, *xs)

    @ad.defjvp
    def _ad_jvp(primals, tangents):
        return jax.jvp(lambda g, *a: kernel(g, *a, "vec"), primals, tangents)

    _OPERAND[kernel] = ad
    return ad


# ---------------------------------------------------------------------------------- folded constants

class _F:
    """An array in a closed form whose other operands may be Python floats (a constant robot).

    The operators fold the constants: ``0 * x = 0``, ``1 * x = x``, ``x + 0 = x``, and floats
    combine as floats, so the zeros and ones of a DH table (alpha in {0, +-pi/2}, a or d = 0,
    an identity base) and the products of constants cost no operation at run time. Plain
    arrays would not fold: XLA keeps ``x * 0.0`` (it is NaN for x = inf).
    """

    __slots__ = ("a",)

    def __init__(self, a):
        self.a = a

    def __add__(self, o):
        if isinstance(o, _F):
            return _F(self.a + o.a)
        return self if o == 0 else _F(self.a + o)

    __radd__ = __add__

    def __sub__(self, o):
        if isinstance(o, _F):
            return _F(self.a - o.a)
        return self if o == 0 else _F(self.a - o)

    def __rsub__(self, o):
        return _F(-self.a) if o == 0 else _F(o - self.a)

    def __mul__(self, o):
        if isinstance(o, _F):
            return _F(self.a * o.a)
        if o == 0:
            return 0.0
        if o == 1:
            return self
        return _F(-self.a) if o == -1 else _F(self.a * o)

    __rmul__ = __mul__

    def __neg__(self):
        return _F(-self.a)


def _is_const(geo):
    """A geometry of numpy arrays (a constant robot, see :func:`_closed`): fold its numbers."""
    return isinstance(geo.dh, np.ndarray)


def _snap(x, tol):
    """A constant to a Python float, with ``|x| < tol`` -> 0 and ``||x| - 1| < tol`` -> +-1 (the
    cos/sin of alpha = +-pi/2 are ~1e-17 (float64) or ~4e-8 (float32 alpha) instead of 0)."""
    x = float(x)
    if abs(x) < tol:
        return 0.0
    return float(np.sign(x)) if abs(abs(x) - 1.0) < tol else x


def _rows(x):
    """A constant array as nested Python floats."""
    return np.asarray(x, np.float64).tolist()


def _arr(v, shape, dtype):
    """A value of a closed form (array, :class:`_F` or float) as an array of ``shape``."""
    v = v.a if isinstance(v, _F) else v
    return jnp.broadcast_to(jnp.asarray(v, dtype), shape)


# ---------------------------------------------------------------------------------- scalar algebra
# Every quantity is a tuple of arrays with the batch shape, so under the batched evaluation each
# operation is one elementwise op over the batch and XLA fuses the computation into a few loop
# kernels (no small batched matmuls).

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
    A = [[R[r][0] * cols[c][0] + R[r][1] * cols[c][1] + R[r][2] * cols[c][2] for c in range(3)]
         for r in range(3)]

    def e(r, c):
        return A[r][0] * R[c][0] + A[r][1] * R[c][1] + A[r][2] * R[c][2]
    return (e(0, 0), e(0, 1), e(1, 1), e(0, 2), e(1, 2), e(2, 2))


def _m_dot(a, b):
    """Pairing of a motion (w, v) with a force (n, f): ``w.n + v.f``."""
    return _v_dot(a[0], b[0]) + _v_dot(a[1], b[1])


def _crm(V, U):
    """Motion cross product ``V x U`` of motions (w, v)."""
    return _v_cross(V[0], U[0]), _v_add(_v_cross(V[0], U[1]), _v_cross(V[1], U[0]))


def _crf(V, F):
    """Force cross product ``V x* F`` of a motion (w, v) and a force (n, f)."""
    return _v_add(_v_cross(V[0], F[0]), _v_cross(V[1], F[1])), _v_cross(V[0], F[1])


def barrier(x, chunk=6):
    """Materialise the array leaves of ``x`` (numerically the identity; floats stay floats).

    Without it XLA's CPU loop fusion re-computes whole upstream expression trees inside every
    consumer kernel (the serial chain makes that blow up). The leaves are stacked in groups of
    ``chunk`` and each group goes through ``optimization_barrier``, so it is computed once, by
    one kernel. (A barrier on the separate leaves did not stop the re-computation on XLA:CPU,
    jax 0.10; a product with an identity matrix, used before, also works but costs a dot:
    at batch 4096 float32 M + g + C^T qd ran 1.7e6 evals/s with it, 2.1e6 with this.)
    """
    leaves, tree = jax.tree_util.tree_flatten(x)
    idx = [i for i, lf in enumerate(leaves) if not isinstance(lf, float)]
    if not idx:
        return x
    vals = [leaves[i].a if isinstance(leaves[i], _F) else leaves[i] for i in idx]
    shape = jnp.broadcast_shapes(*(jnp.shape(v) for v in vals))
    out = []
    for s in range(0, len(vals), chunk):
        X = jax.lax.optimization_barrier(jnp.stack([jnp.broadcast_to(v, shape) for v in vals[s:s + chunk]]))
        out.extend(list(X))
    leaves = list(leaves)
    for i, v in zip(idx, out):
        leaves[i] = _F(v) if isinstance(leaves[i], _F) else v
    return jax.tree_util.tree_unflatten(tree, leaves)


def _ident(x):
    return x


def _stack_last(vals, batch, dtype):
    return jnp.stack([_arr(v, batch, dtype) for v in vals], -1)


# ---------------------------------------------------------------------------------- kinematics

def kinematics(geo: Geometry, q, bar=_ident):
    """World rotations and origins of DH frames 0..n as scalar tuples (q: (..., n)).

    With a constant geometry (numpy) the entries are :class:`_F` or Python floats: a DH
    rotation ``Rx(alpha)`` with alpha in {0, +-pi/2} is then a permutation with sign flips.
    """
    dh, B = geo.dh, geo.base
    th = jnp.moveaxis(q + jnp.asarray(dh[:, 3], q.dtype), -1, 0)
    if _is_const(geo):
        tol = 8 * float(np.finfo(dh.dtype).eps)
        R = tuple(tuple(_snap(v, tol) for v in row[:3]) for row in _rows(B)[:3])
        p = tuple(_snap(row[3], tol) for row in _rows(B)[:3])
        if not np.any(dh[:, 3]):
            th = jnp.moveaxis(q, -1, 0)
        cth, sth = bar((jnp.cos(th), jnp.sin(th)))
        cth, sth = [_F(c) for c in cth], [_F(c) for c in sth]
        al = np.asarray(dh[:, 1], np.float64)
        cal, sal = [_snap(v, tol) for v in np.cos(al)], [_snap(v, tol) for v in np.sin(al)]
        a, d = [float(v) for v in dh[:, 0]], [float(v) for v in dh[:, 2]]
    else:
        R = tuple(tuple(B[r, c] for c in range(3)) for r in range(3))
        p = (B[0, 3], B[1, 3], B[2, 3])
        cth, sth = bar((jnp.cos(th), jnp.sin(th)))      # once, not inside every consumer
        cal, sal = jnp.cos(dh[:, 1]), jnp.sin(dh[:, 1])
        a, d = dh[:, 0], dh[:, 2]
    Rs, ps = [R], [p]
    for i in range(dh.shape[0]):
        A = dh_rows(cth[i], sth[i], cal[i], sal[i], a[i], d[i])     # DH frame i-1 -> i
        p = _v_add(p, _m_vec(R, tuple(A[r][3] for r in range(3))))
        R = _m_mul(R, tuple(tuple(A[r][c] for c in range(3)) for r in range(3)))
        R, p = bar((R, p))
        Rs.append(R)
        ps.append(p)
    return Rs, ps


def inertia_about_origin(R, p, pi):
    """(m, h_O, I_O) about the world origin, world axes, of link parameters ``pi`` (..., 10)
    given in a frame at ``p`` with axes ``R`` (scalar tuples, or per-link vectors)."""
    pi = [pi[..., k] for k in range(10)] if hasattr(pi, "shape") else pi     # array or 10 floats
    m = pi[0]
    hw = _m_vec(R, (pi[1], pi[2], pi[3]))
    Ip = _s_rot(R, tuple(pi[4:10]))
    s = m * _v_dot(p, p) + 2.0 * _v_dot(p, hw)
    mp = _v_scale(m, p)

    def sh(r, c):
        return mp[r] * p[c] + p[r] * hw[c] + hw[r] * p[c]
    IO = (Ip[0] + s - sh(0, 0), Ip[1] - sh(0, 1), Ip[2] + s - sh(1, 1),
          Ip[3] - sh(0, 2), Ip[4] - sh(1, 2), Ip[5] + s - sh(2, 2))
    return m, _v_add(mp, hw), IO


def _i_add(A, B):
    return (A[0] + B[0], _v_add(A[1], B[1]), tuple(a + b for a, b in zip(A[2], B[2])))


def _i_apply(Ib, w, v):
    m, h, I = Ib
    return _v_add(_s_vec(I, w), _v_cross(h, v)), _v_sub(_v_scale(m, v), _v_cross(h, w))


def _i_dot(Ib, w, v):
    """Time derivative ``(h', I_O')`` of a link inertia about O moving with motion (w, v).

    ``h' = m v + w x h``, ``I_O' = S(w) I_O - I_O S(w) + 2 (h.v) 1 - v h^T - h v^T``.
    """
    m, h, I = Ib
    hd = _v_add(_v_scale(m, v), _v_cross(w, h))
    xx, xy, yy, xz, yz, zz = I
    cols = ((xx, xy, xz), (xy, yy, yz), (xz, yz, zz))
    A = [_v_cross(w, cols[c]) for c in range(3)]          # A[c][r] = (S(w) I)[r, c]
    hv2 = 2.0 * _v_dot(h, v)

    def e(r, c):
        return A[c][r] + A[r][c] - v[r] * h[c] - h[r] * v[c] + (hv2 if r == c else 0.0)
    return hd, (e(0, 0), e(0, 1), e(1, 1), e(0, 2), e(1, 2), e(2, 2))


# ---------------------------------------------------------------------------------- M, g, C

def terms(geo: Geometry, q, qd=None, want=("M", "c", "g", "J"), materialize=False):
    """Closed-form ``M``, ``C^T qd``, ``C``, ``g``, ``dg/dgamma``, flange Jacobian and pose.

    ``want`` picks among ``"M"`` (n, n) with armature, ``"c"`` ``C^T qd`` (n,), ``"C"`` the
    Coriolis matrix (n, n), ``"g"`` (n,), ``"gJ"`` ``dg/dgravity`` (n, 3), ``"J"`` the flange
    Jacobian (6, n), ``"T"`` the flange pose (4, 4); returns a dict of those.

    * M (CRBA): ``M_kj = S_k . (Ic_j S_j)`` for k <= j, ``Ic_j`` the composite inertia of links j..n.
    * ``g_j = -z_j . ((hc_j - mc_j o_j) x gamma)`` (gradient of the potential energy).
    * ``C^T qd = dT/dq``: ``(C^T qd)_j = (V_{j-1} x S_j) . P_j``, ``V_{j-1}`` the spatial velocity
      of link j-1 and ``P_j`` the momentum of links j..n.
    * C (Echeandia & Wensing 2021, pinocchio's ``computeCoriolisMatrix``):
      ``C = sum_k J_k^T (I_k dJ_k/dt + B_k J_k)``, ``B = (V x* I - I V x + (I V) xbar*) / 2``;
      with ``dS_j/dt = V_{j-1} x S_j`` and composite sums: ``C_ij = S_i . F_j`` (i <= j),
      ``C_ij = dS_j . Ic_i S_i + S_j . G_i`` (i > j), ``F_j = Ic_j dS_j + (dIc_j S_j + S_j x* Pc_j) / 2``,
      ``G_j = (dIc_j S_j - S_j x* Pc_j) / 2`` (``dIc_j`` the time derivative of ``Ic_j``). It is
      the Christoffel-symbol C: ``dM/dt - 2C`` is skew-symmetric.

    A :class:`Geometry` of numpy arrays (a constant robot) is folded in (:class:`_F`); the
    batch axes of ``q`` may be any (structure of arrays: every scalar is an array over them).

    ``materialize`` inserts :func:`barrier` between all stages (fast for large batches: M + g +
    C^T qd at batch 4096 float32 ran about 1.5x faster than with the three barriers below). A
    single evaluation gets three barriers only (after the kinematics, the composite inertias
    and the link velocities/momenta): each is one more kernel, and these three are where
    XLA's per-element re-computation cost most (one jitted call: 28.6 -> 15.7 us p50 on one
    core of the development machine; more or wider barriers were slower).
    """
    n = geo.dh.shape[0]
    batch = q.shape[:-1]
    bar = barrier if materialize else _ident
    stage = _ident if materialize else (lambda x: barrier(x, chunk=8))
    dt = q.dtype
    const = _is_const(geo)
    pi = _rows(geo.pi) if const else geo.pi
    Rs, ps = stage(kinematics(geo, q, bar))
    z = [tuple(Rs[j][r][2] for r in range(3)) for j in range(n)]
    o = [ps[j] for j in range(n)]
    S = [(z[j], _v_cross(o[j], z[j])) for j in range(n)]
    out = {}
    need_links = any(k in want for k in ("M", "g", "gJ", "c", "C"))
    need_comp = any(k in want for k in ("M", "g", "gJ", "C"))
    need_vel = "c" in want or "C" in want
    if need_links:
        links = bar([inertia_about_origin(Rs[i + 1], ps[i + 1], pi[i]) for i in range(n)])
    if need_comp:
        comp = [None] * n
        acc = links[-1]
        comp[-1] = acc
        for i in range(n - 2, -1, -1):
            acc = _i_add(links[i], acc)
            comp[i] = acc
        comp = stage(bar(comp))
    if "M" in want or "C" in want:
        IcS = [_i_apply(comp[j], *S[j]) for j in range(n)]
    if "M" in want:
        arm = _rows(geo.armature) if const else geo.armature
        Mrows = [[None] * n for _ in range(n)]
        for j in range(n):
            for k in range(j + 1):
                v = _m_dot(S[k], IcS[j])
                Mrows[k][j] = v
                Mrows[j][k] = v
            Mrows[j][j] = Mrows[j][j] + arm[j]
        Mrows = [[_arr(v, batch, dt) for v in r] for r in Mrows]
        out["M"] = jnp.stack([jnp.stack(r, -1) for r in Mrows], -2)
    if "g" in want or "gJ" in want:
        u = [_v_sub(comp[j][1], _v_scale(comp[j][0], o[j])) for j in range(n)]
    if "g" in want:
        gam = tuple(_rows(geo.gravity)) if const else (geo.gravity[0], geo.gravity[1], geo.gravity[2])
        out["g"] = _stack_last([-_v_dot(z[j], _v_cross(u[j], gam)) for j in range(n)], batch, dt)
    if "gJ" in want:
        uz = [_v_cross(u[j], z[j]) for j in range(n)]
        out["gJ"] = jnp.stack([_stack_last(list(uz[j]), batch, dt) for j in range(n)], -2)
    if need_vel:
        qdv = jnp.moveaxis(qd, -1, 0)
        zero = 0.0 if const else jnp.zeros_like(qdv[0])
        qdv = [_F(v) for v in qdv] if const else qdv
        Vw, Vv = (zero, zero, zero), (zero, zero, zero)
        Vprev, mom, Vs = [], [], []
        for j in range(n):
            Vprev.append((Vw, Vv))
            Vw = _v_add(Vw, _v_scale(qdv[j], S[j][0]))
            Vv = _v_add(Vv, _v_scale(qdv[j], S[j][1]))
            Vw, Vv = bar((Vw, Vv))
            Vs.append((Vw, Vv))
            mom.append(_i_apply(links[j], Vw, Vv))
        Vprev, mom = stage((Vprev, mom))
        Pc = [None] * n                           # momentum of links j..n
        acc = mom[-1]
        Pc[-1] = acc
        for j in range(n - 2, -1, -1):
            acc = bar((_v_add(mom[j][0], acc[0]), _v_add(mom[j][1], acc[1])))
            Pc[j] = acc
        Sd = [_crm(Vprev[j], S[j]) for j in range(n)]          # dS_j/dt = V_{j-1} x S_j
    if "c" in want:
        out["c"] = _stack_last([_m_dot(Sd[j], Pc[j]) for j in range(n)], batch, dt)
    if "C" in want:
        Id = [_i_dot(links[k], *Vs[k]) for k in range(n)]
        Idc = [None] * n
        acc = Id[-1]
        Idc[-1] = acc
        for j in range(n - 2, -1, -1):
            acc = bar((_v_add(Id[j][0], acc[0]), tuple(a + b for a, b in zip(Id[j][1], acc[1]))))
            Idc[j] = acc
        F, G = [], []
        for j in range(n):
            IdS = _i_apply((0.0, Idc[j][0], Idc[j][1]), *S[j])
            X = _crf(S[j], Pc[j])
            IcSd = _i_apply(comp[j], *Sd[j])
            F.append(tuple(_v_add(a, _v_scale(0.5, _v_add(b, c))) for a, b, c in zip(IcSd, IdS, X)))
            G.append(tuple(_v_scale(0.5, _v_sub(b, c)) for b, c in zip(IdS, X)))
        F, G = bar((F, G))
        rows = [[None] * n for _ in range(n)]
        for i in range(n):
            for j in range(n):
                rows[i][j] = _m_dot(S[i], F[j]) if i <= j else _m_dot(Sd[j], IcS[i]) + _m_dot(S[j], G[i])
        out["C"] = jnp.stack([_stack_last(r, batch, dt) for r in rows], -2)
    if "J" in want or "T" in want:
        Fl = _rows(geo.flange) if const else geo.flange
        pf = _v_add(ps[n], _m_vec(Rs[n], (Fl[0][3], Fl[1][3], Fl[2][3])))
    if "T" in want:
        Rf = _m_mul(Rs[n], tuple(tuple(Fl[r][c] for c in range(3)) for r in range(3)))
        zero, one = jnp.zeros(batch, q.dtype), jnp.ones(batch, q.dtype)
        rows = [_stack_last(list(Rf[r]) + [pf[r]], batch, dt) for r in range(3)]
        out["T"] = jnp.stack(rows + [jnp.stack([zero, zero, zero, one], -1)], -2)
    if "J" in want:
        cols = [(_v_cross(z[j], _v_sub(pf, o[j])), z[j]) for j in range(n)]
        rows = ([_stack_last([cols[j][0][r] for j in range(n)], batch, dt) for r in range(3)]
                + [_stack_last([cols[j][1][r] for j in range(n)], batch, dt) for r in range(3)])
        out["J"] = jnp.stack(rows, -2)
    return out


def _links(vals, batch, dtype):
    """List over frames of values with shape ``batch`` -> one array (*batch, n)."""
    return jnp.stack([_arr(v, batch, dtype) for v in vals], -1)


def _frames(geo: Geometry, q):
    """Joint axes z, their origins o, link rotations R and origins p as 3-tuples of (..., n)."""
    n = geo.dh.shape[0]
    batch = q.shape[:-1]
    Rs, ps = kinematics(geo, q, barrier)
    dt = q.dtype
    z = tuple(_links([Rs[j][r][2] for j in range(n)], batch, dt) for r in range(3))
    o = tuple(_links([ps[j][r] for j in range(n)], batch, dt) for r in range(3))
    R = tuple(tuple(_links([Rs[j + 1][r][c] for j in range(n)], batch, dt) for c in range(3)) for r in range(3))
    p = tuple(_links([ps[j + 1][r] for j in range(n)], batch, dt) for r in range(3))
    Rn = tuple(tuple(_arr(v, batch, dt) for v in row) for row in Rs[n])
    return barrier((z, o, R, p), chunk=18), (Rn, tuple(_arr(v, batch, dt) for v in ps[n]))


def _pair(A, B):
    """``X[..., i, j] = A_i . B_j`` for motions/forces stored as pairs of 3-tuples of (..., n)."""
    return sum(a[..., :, None] * b[..., None, :] for u, v in zip(A, B) for a, b in zip(u, v))


def terms_vec(geo: Geometry, q, qd=None, want=("M", "c", "g", "J")):
    """The quantities of :func:`terms`, vectorised over the links instead of scalar-unrolled.

    Same formulas; every quantity is an array (..., n) over the joints and the sums over the
    chain are products with triangular matrices, so the program is a few dozen large operations
    (quick to compile, fast under ``jax.vmap`` and autodiff).
    """
    n = geo.dh.shape[0]
    dt = q.dtype
    batch = q.shape[:-1]
    (z, o, R, p), (Rn, pn) = _frames(geo, q)
    up = jnp.triu(jnp.ones((n, n), dt))        # x @ up: cumulative sum from the base
    low = up.T                                 # x @ low: sum over the links from j to the tip

    def tip(v):
        return tuple(c @ low for c in v)
    S = (z, _v_cross(o, z))
    out = {}
    if any(k in want for k in ("M", "g", "gJ", "c", "C")):
        Ib = inertia_about_origin(R, p, geo.pi)
    if any(k in want for k in ("M", "g", "gJ", "C")):
        comp = (Ib[0] @ low, tip(Ib[1]), tuple(c @ low for c in Ib[2]))
    if "M" in want or "C" in want:
        IcS = _i_apply(comp, *S)
    upper = jnp.arange(n)[:, None] <= jnp.arange(n)[None, :]          # [i, j]: i <= j
    if "M" in want:
        X = _pair(S, IcS)
        out["M"] = jnp.where(upper, X, jnp.swapaxes(X, -1, -2)) + jnp.diag(geo.armature)
    if "g" in want or "gJ" in want:
        u = _v_sub(comp[1], _v_scale(comp[0], o))
    if "g" in want:
        gam = (geo.gravity[0], geo.gravity[1], geo.gravity[2])
        out["g"] = jnp.broadcast_to(-_v_dot(z, _v_cross(u, gam)), batch + (n,))
    if "gJ" in want:
        out["gJ"] = jnp.stack(_v_cross(u, z), -1)
    if "c" in want or "C" in want:
        V = (tuple(c @ up for c in _v_scale(qd, S[0])), tuple(c @ up for c in _v_scale(qd, S[1])))
        Vprev = (_v_sub(V[0], _v_scale(qd, S[0])), _v_sub(V[1], _v_scale(qd, S[1])))
        mom = _i_apply(Ib, *V)
        Pc = (tip(mom[0]), tip(mom[1]))
        Sd = _crm(Vprev, S)                                            # dS_j/dt = V_{j-1} x S_j
    if "c" in want:
        out["c"] = _m_dot(Sd, Pc)
    if "C" in want:
        hd, Id = _i_dot(Ib, *V)
        IdS = _i_apply((0.0, tip(hd), tuple(c @ low for c in Id)), *S)
        Xf = _crf(S, Pc)
        IcSd = _i_apply(comp, *Sd)
        F = tuple(_v_add(a, _v_scale(0.5, _v_add(b, c))) for a, b, c in zip(IcSd, IdS, Xf))
        G = tuple(_v_scale(0.5, _v_sub(b, c)) for b, c in zip(IdS, Xf))
        lower = jnp.swapaxes(_pair(Sd, IcS), -1, -2) + jnp.swapaxes(_pair(S, G), -1, -2)
        out["C"] = jnp.where(upper, _pair(S, F), lower)
    if "J" in want or "T" in want:
        Fl = geo.flange
        pf = _v_add(pn, _m_vec(Rn, (Fl[0, 3], Fl[1, 3], Fl[2, 3])))
    if "T" in want:
        Rf = _m_mul(Rn, tuple(tuple(Fl[r, c] for c in range(3)) for r in range(3)))
        zero, one = jnp.zeros(batch, dt), jnp.ones(batch, dt)
        rows = [_stack_last(list(Rf[r]) + [pf[r]], batch, dt) for r in range(3)]
        out["T"] = jnp.stack(rows + [jnp.stack([zero, zero, zero, one], -1)], -2)
    if "J" in want:
        pfn = tuple(jnp.asarray(c)[..., None] for c in pf)
        out["J"] = jnp.stack(_v_cross(z, _v_sub(pfn, o)) + z, -2)
    return out


# Kernels for :func:`evaluate`: ``kernel(geo, *states, form)``. ``form`` "one" (one evaluation,
# constant robot) and "batch" (``jax.vmap``; a traced robot too, unless it is batched) use the
# scalar closed form of :func:`terms` (a constant robot's numbers folded in); "vec" (derivatives,
# one evaluation with a traced robot) uses :func:`terms_vec` (quick to compile, differentiable in
# the geometry). At batch 4096 float32 with the robot a jit argument, "batch" ran 2x "vec"
# (1.06e6 vs 5.1e5 evals/s of ``dynamics_terms`` at load 8) for ~1.3 cpu-s more compilation.

def _t(geo, q, qd, want, form):
    if form == "vec":
        return terms_vec(geo, q, qd, want)
    return terms(geo, q, qd, want, materialize=form == "batch")


def k_mass_matrix(geo, q, form):
    return _t(geo, q, None, ("M",), form)["M"]


def k_gravity(geo, q, form):
    return _t(geo, q, None, ("g",), form)["g"]


def k_gravity_jacobian(geo, q, form):
    return _t(geo, q, None, ("gJ",), form)["gJ"]


def k_coriolis_transpose_qd(geo, q, qd, form):
    return _t(geo, q, qd, ("c",), form)["c"]


def k_coriolis_matrix(geo, q, qd, form):
    return _t(geo, q, qd, ("C",), form)["C"]


def k_mass_matrix_dot(geo, q, qd, form):
    C = _t(geo, q, qd, ("C",), form)["C"]
    return C + jnp.swapaxes(C, -1, -2)                  # dM/dt = C + C^T


def k_step_terms(geo, q, qd, form):
    o = _t(geo, q, qd, ("M", "c", "g", "J"), form)
    return o["M"], o["c"], o["g"], o["J"]


def k_step_terms_pose(geo, q, qd, form):
    o = _t(geo, q, qd, ("M", "c", "g", "J", "T"), form)
    return o["M"], o["c"], o["g"], o["J"], o["T"]


# ---------------------------------------------------------------------------------- RNEA
# Vectorised over the links (conventions above). Forward pass:
#   V_j = V_{j-1} + S_j qd_j,   A_j = A_{j-1} + S_j qdd_j + (V_{j-1} x S_j) qd_j,
#   A_0 = (0, -gamma) (gravity as a base acceleration);
# link force F_j = I_j A_j + V_j x* (I_j V_j); backward pass: tau_j = S_j . sum_{i >= j} F_i,
# plus the armature term. The recursions are sums over the chain, so they are products with
# triangular (n, n) matrices: few, large, fusible operations.

def _chain(geo: Geometry, q, qd, qdd, gravity=True):
    """Per-link geometry, velocities and accelerations as 3-tuples of arrays (..., n)."""
    n = geo.dh.shape[0]
    dt = q.dtype
    Rs, ps = kinematics(geo, q, barrier)
    batch = q.shape[:-1]

    def links(vals):            # list over frames -> array (..., n)
        return _links(vals, batch, dt)
    z = tuple(links([Rs[j][r][2] for j in range(n)]) for r in range(3))        # joint axes
    o = tuple(links([ps[j][r] for j in range(n)]) for r in range(3))           # their origins
    R = tuple(tuple(links([Rs[j + 1][r][c] for j in range(n)]) for c in range(3)) for r in range(3))
    p = tuple(links([ps[j + 1][r] for j in range(n)]) for r in range(3))       # link frame origins
    z, o, R, p = barrier((z, o, R, p), chunk=18)      # computed once, not in every consumer
    up = jnp.triu(jnp.ones((n, n), dt))        # x @ up: cumulative sum from the base

    def cum(v):
        return tuple(c @ up for c in v)
    Sw, Sv = z, _v_cross(o, z)
    Vw, Vv = cum(_v_scale(qd, Sw)), cum(_v_scale(qd, Sv))
    Pw, Pv = _v_sub(Vw, _v_scale(qd, Sw)), _v_sub(Vv, _v_scale(qd, Sv))      # V_{j-1}
    cw = _v_cross(Pw, Sw)
    cv = _v_add(_v_cross(Pw, Sv), _v_cross(Pv, Sw))
    Aw = _v_scale(qd, cw)
    Av = _v_scale(qd, cv)
    if qdd is not None:
        Aw, Av = _v_add(Aw, _v_scale(qdd, Sw)), _v_add(Av, _v_scale(qdd, Sv))
    Aw, Av = cum(Aw), cum(Av)
    if gravity:
        gam = geo.gravity
        Av = (Av[0] - gam[0], Av[1] - gam[1], Av[2] - gam[2])
    return dict(R=R, p=p, S=(Sw, Sv), V=(Vw, Vv), A=(Aw, Av), low=up.T)


def _link_forces(ch, pi):
    """Link forces ``F_i = I_i A_i + V_i x* (I_i V_i)`` (3-tuples of (..., n)) for params (n, 10)."""
    Ib = inertia_about_origin(ch["R"], ch["p"], pi)
    L, P = _i_apply(Ib, *ch["V"])
    fn, ff = _i_apply(Ib, *ch["A"])
    Fn, Ff = _crf(ch["V"], (L, P))
    return _v_add(fn, Fn), _v_add(ff, Ff)


def rnea(geo: Geometry, q, qd, qdd=None, gravity=True):
    """Inverse dynamics ``M qdd + C qd (+ g)`` (..., n) [N m] by recursive Newton-Euler."""
    ch = _chain(geo, q, qd, qdd, gravity)
    Fn, Ff = _link_forces(ch, geo.pi)
    low = ch["low"]                # x @ low: sum over the links from j to the tip
    Fn, Ff = tuple(c @ low for c in Fn), tuple(c @ low for c in Ff)
    tau = _m_dot(ch["S"], (Fn, Ff))
    if qdd is not None:
        tau = tau + geo.armature * qdd
    return jnp.broadcast_to(tau, q.shape)


def rnea_regressor(geo: Geometry, q, qd, qdd):
    """Joint-torque regressor (..., n, n, 10): ``tau_j = sum_ik Y[j, i, k] pi[i, k]`` (no armature).

    The link force is linear in the link's own parameters, so the forces of the unit
    parameter k on every link at once (``pi = e_k`` for all links) give all the columns:
    ``Y[j, i, k] = [j <= i] S_j . F_i(e_k)``.
    """
    n = geo.dh.shape[0]
    ch = _chain(geo, q, qd, qdd, True)
    Sw, Sv = ch["S"]
    mask = jnp.triu(jnp.ones((n, n), q.dtype))            # [j, i]: j <= i
    E = jnp.eye(10, dtype=q.dtype)
    cols = []
    for k in range(10):
        Fn, Ff = _link_forces(ch, jnp.broadcast_to(E[k], (n, 10)))
        Y = sum(Sw[c][..., :, None] * Fn[c][..., None, :] + Sv[c][..., :, None] * Ff[c][..., None, :]
                for c in range(3))
        cols.append(Y * mask)
    return jnp.stack(cols, -1)


def k_inverse_dynamics(geo, q, qd, qdd, form):
    return rnea(geo, q, qd, qdd)


def k_coriolis_qd(geo, q, qd, form):
    return rnea(geo, q, qd, None, gravity=False)


def k_regressor(geo, q, qd, qdd, form):
    return rnea_regressor(geo, q, qd, qdd)
