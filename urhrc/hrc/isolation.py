"""Contact isolation from the whole residual vector (least squares over contact Jacobians).

The paper's rule (Section 4.5, :func:`urhrc.hrc.detection.isolate`) takes the largest joint whose
residual exceeds its threshold. A force ``F`` (3,) at a point of link ``j`` gives the torque
``tau_c = J_c^T F`` (eq. (2)) with ``J_c`` the point's linear Jacobian (3, n), zero past column
``j``. :func:`isolate_ls` asks which link's contact Jacobian, at candidate points on each link,
best explains the residual ``r`` (n,) in least squares:

    s_jk = min_F || W (r - J_jk^T F) ||^2,   W = diag(1 / sigma)

with ``sigma`` (n,) the residual's noise per joint (a misfit in units of the noise: about
``n - 3`` for the true link, chi-square),
and returns the **lowest** link whose best score is within ``tol`` of the least score
over all links (a lower link's Jacobians are a subset of what a higher link can explain: a
contact on link 2 is fitted as well from a point on link 6 whose Jacobian happens to span it, so
ties go to the lower link). Pure and jittable: the candidate points are an array, usable inside
the step.

In the step (``isolation = "least_squares"`` in the gains, :func:`urhrc.hrc.gains.build_step`)
the rule runs on the detector's ``e = r - b`` (the residual less its baseline, frozen during a
contact) with ``sigma = iso_sigma`` and ``tol = iso_tol`` of
:class:`~urhrc.hrc.detection.DetectionParams`, at the points :func:`link_points` (on each link's
capsule, the geometry the simulated contacts are drawn on). An episode keeps the link found at
its tick of largest whitened residual ``||W e||^2`` (:func:`latch_link`), the highest signal-to-noise
tick; the last-joint rule keeps the largest link seen instead. The pieces split into the
candidate-free kinematics (:func:`link_frames`, of ``q`` only) and the gains-dependent fit
(:func:`link_misfits`), so a replay over many gain sets computes the kinematics once per tick; the
fit runs only on ticks that can change the episode's link (a ``lax.cond`` in the step).
"""
from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from ..model.kinematics import dh_transform, dh_transform_np
from ..model.mujoco_model import LINK_RADIUS
from ..model.small import mm, mv

#: isolation rules of the step (the gains key ``isolation``)
RULES = ("last_joint", "least_squares")


def candidate_points(n_links: int = 6, per_link=((0.0, 0.0, 0.0),), dtype=jnp.float32):
    """(n_links, K, 3) candidate points [m] in each link's DH frame (the same K points per link)."""
    p = jnp.asarray(per_link, dtype)
    return jnp.broadcast_to(p[None], (n_links,) + p.shape)


def link_points(robot, along=(0.2, 0.5, 0.8), angles: int = 4, link_radius=LINK_RADIUS) -> np.ndarray:
    """(n, K, 3) candidate points [m] of each link in its DH frame, on the capsules of
    :mod:`urhrc.model.mujoco_model` on which :func:`urhrc.sim.scenarios` draws its contacts: at the
    fractions ``along`` of the link's longest segment (the ``d`` offset along the joint axis or the
    ``a`` offset to the next frame; radius 0.8 r) and at the middle of the joint housing (radius r),
    ``angles`` points around each; K = (len(along) + 1) * angles. Off the axis on purpose: a force
    at a point on joint j's own axis gives joint j no torque, so points on the axis cannot tell
    link j from link j - 1. numpy float64."""
    dh = np.asarray(robot.dh, float)
    th = 2.0 * np.pi * np.arange(angles) / angles
    out = []
    for i in range(robot.n):
        X = dh_transform_np(*dh[i])
        R, p = X[:3, :3], X[:3, 3]
        r = float(link_radius[i % len(link_radius)])
        segs = [(np.zeros(3), np.array([0.0, 0.0, X[2, 3]])), (np.array([0.0, 0.0, X[2, 3]]), p)]
        a0, a1 = max(segs, key=lambda s: np.linalg.norm(s[1] - s[0]))
        rings = [(np.zeros(3), np.array([0.0, 0.0, 1.0]), r)]                    # the joint housing
        if np.linalg.norm(a1 - a0) > 1e-3:
            rings += [(a0 + s * (a1 - a0), a1 - a0, 0.8 * r) for s in along]
        else:                                      # no link segment: more rings on the housing
            rings += [(np.array([0.0, 0.0, z * r]), np.array([0.0, 0.0, 1.0]), r) for z in np.linspace(-0.8, 0.8, len(along))]
        body = []
        for c, ax, rad in rings:
            ax = ax / np.linalg.norm(ax)
            h = np.array([1.0, 0.0, 0.0]) if abs(ax[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
            u = np.cross(ax, h)
            u /= np.linalg.norm(u)
            v = np.cross(ax, u)
            body += [c + rad * (np.cos(a) * u + np.sin(a) * v) for a in th]
        out.append([R.T @ (b - p) for b in body])                               # body frame -> DH frame i
    return np.asarray(out)


def link_frames(robot, q):
    """What the least-squares fit needs of the configuration ``q`` (n,) [rad] (no gains): the joint
    axes ``z`` (n, 3) and origins ``o`` (n, 3) of DH frames 0..n-1 and the rotations ``R`` (n, 3, 3)
    and origins ``t`` (n, 3) of DH frames 1..n (link j's frame at index j - 1), base axes [m].

    The chain of :func:`~urhrc.model.kinematics.frame_poses`, written as fused element-wise
    products (:mod:`urhrc.model.small`): a dot per frame, or any buffer over 512 bytes, would cost
    the step several times its own time on a CPU (benchmarks/RESULTS.md, "Latency work")."""
    dh = jnp.asarray(robot.dh, q.dtype)
    base = jnp.asarray(robot.base, q.dtype)
    Rk, tk = base[:3, :3], base[:3, 3]
    z, o, R, t = [], [], [], []
    for i in range(robot.n):
        z.append(Rk[:, 2])
        o.append(tk)
        X = dh_transform(dh[i, 0], dh[i, 1], dh[i, 2], q[i] + dh[i, 3])
        tk = tk + mv(Rk, X[:3, 3])
        Rk = mm(Rk, X[:3, :3])
        R.append(Rk)
        t.append(tk)
    return jnp.stack(z), jnp.stack(o), jnp.stack(R), jnp.stack(t)


def link_misfits(frames, r, points, sigma=1.0, rel_eps: float = 1e-5):
    """(n_links,) best whitened misfit ``min_k s_jk`` of ``r`` (n,) [N m] by a force at the candidate
    ``points`` (n_links, K, 3) [m, DH frame of each link] of each link, from the
    :func:`link_frames` of this tick; ``sigma`` (n,) or scalar [N m].

    A force ``F`` at the point ``x`` of link j loads joint ``i <= j`` with ``v_i . F``, ``v_i = z_i x
    (x - o_i)`` (eq. (2)); with ``W = diag(1 / sigma)``: ``s = ||W r||^2 - b^T A^-1 b``, ``A = sum_i
    v_i v_i^T / sigma_i^2``, ``b = sum_i v_i r_i / sigma_i^2``, the 3x3 solve written out (adjugate
    over determinant, ``A`` regularised by ``rel_eps`` times its trace: links 1 and 2 span fewer than
    3 directions). Element-wise over the K points of a link: every buffer stays small."""
    z, o, R, t = frames
    dtype = r.dtype
    n = r.shape[-1]
    w2 = 1.0 / jnp.broadcast_to(jnp.asarray(sigma, dtype), (n,)) ** 2
    a = r * w2
    rr = jnp.sum(r * r * w2)
    c = jnp.cross(z, o)                                     # z_i x o_i (n, 3)
    pts = points if isinstance(points, jnp.ndarray) else np.asarray(points, float)
    out = []
    for j in range(pts.shape[0]):
        P = [jnp.asarray(pts[j, :, k], dtype) for k in range(3)]                 # (K,) each
        x = [R[j, m, 0] * P[0] + R[j, m, 1] * P[1] + R[j, m, 2] * P[2] + t[j, m] for m in range(3)]
        A = [0.0] * 6                                       # a00 a01 a02 a11 a12 a22
        b = [0.0] * 3
        for i in range(min(j + 1, n)):
            v = (z[i, 1] * x[2] - z[i, 2] * x[1] - c[i, 0], z[i, 2] * x[0] - z[i, 0] * x[2] - c[i, 1],
                 z[i, 0] * x[1] - z[i, 1] * x[0] - c[i, 2])
            A = [A[0] + w2[i] * v[0] * v[0], A[1] + w2[i] * v[0] * v[1], A[2] + w2[i] * v[0] * v[2],
                 A[3] + w2[i] * v[1] * v[1], A[4] + w2[i] * v[1] * v[2], A[5] + w2[i] * v[2] * v[2]]
            b = [b[0] + a[i] * v[0], b[1] + a[i] * v[1], b[2] + a[i] * v[2]]
        e = rel_eps * (A[0] + A[3] + A[5]) + 1e-30
        a00, a01, a02, a11, a12, a22 = A[0] + e, A[1], A[2], A[3] + e, A[4], A[5] + e
        c00, c01, c02 = a11 * a22 - a12 * a12, a02 * a12 - a01 * a22, a01 * a12 - a02 * a11
        c11, c12, c22 = a00 * a22 - a02 * a02, a01 * a02 - a00 * a12, a00 * a11 - a01 * a01
        det = a00 * c00 + a01 * c01 + a02 * c02
        quad = (c00 * b[0] * b[0] + c11 * b[1] * b[1] + c22 * b[2] * b[2]
                + 2.0 * (c01 * b[0] * b[1] + c02 * b[0] * b[2] + c12 * b[1] * b[2]))
        out.append(jnp.min(rr - quad / det))
    return jnp.stack(out)


def link_scores(robot, q, r, points, sigma=1.0, eps: float = 1e-5):
    """(n_links,) best weighted least-squares misfit ``min_k s_jk`` of ``r`` (n,) [N m] by a force on
    link j (1-based link j at index j - 1) at the candidate ``points`` (n_links, K, 3) [m] at ``q`` (n,);
    ``sigma`` (n,) or scalar [N m]: the residual's noise (:func:`link_misfits`)."""
    return link_misfits(link_frames(robot, q), r, points, sigma, eps)


def pick_link(s, tol):
    """The lowest 1-based link whose misfit ``s`` (n_links,) is within ``tol`` of the least, int32."""
    ok = s <= jnp.min(s) + tol
    return (jnp.argmax(ok) + 1).astype(jnp.int32)


def isolate_ls(robot, q, r, points, sigma=1.0, tol: float = 6.0, eps: float = 1e-5):
    """The isolated link 1..n_links of residual ``r`` (n,) [N m] at ``q`` (n,) (module docstring);
    ``points`` (n_links, K, 3) [m]; ``sigma`` (n,) [N m] the residual's noise; ``tol``: a link whose
    misfit is within it of the best (in units of the noise, squared) counts as a tie."""
    return pick_link(link_scores(robot, q, r, points, sigma, eps), tol)


def latch_peak(link_prev, peak_prev, contact, e, sigma):
    """The peak tracking of :func:`latch_link` without the fit: ``(take () bool, peak ())``.

    ``take``: this tick is the episode's highest whitened ``||e / sigma||^2`` so far (or its first),
    so the episode's link is the fit of this tick's ``e``; ``peak``: the episode's largest
    ``||e / sigma||^2`` after the tick (0 off contact). Arguments as :func:`latch_link`'s."""
    sig = jnp.broadcast_to(jnp.asarray(sigma, e.dtype), e.shape)
    strength = jnp.sum((e / sig) ** 2)
    take = contact & ((link_prev == 0) | (strength >= peak_prev))
    peak = jnp.where(contact, jnp.where(take, strength, peak_prev), 0.0).astype(e.dtype)
    return take, peak


def episode_link(frames, e, points, sigma, tol):
    """The link 1..n_links :func:`latch_link` gives an episode whose peak tick (``take``) had the
    residual ``e`` (n,) and the :func:`link_frames` ``frames``: one fit, int32."""
    sig = jnp.broadcast_to(jnp.asarray(sigma, e.dtype), e.shape)
    return pick_link(link_misfits(frames, e, points, sig), tol)


def latch_link(link_prev, peak_prev, contact, e, frames, points, sigma, tol):
    """One tick of the least-squares isolation of an episode: ``(link () int32, peak ())``.

    Args:
      link_prev: () int32, the episode's link so far (0: none). peak_prev: () its ``||e / sigma||^2``.
      contact: () bool, the debounced contact flag of this tick.
      e: (n,) residual less its baseline [N m]. frames: :func:`link_frames` of this tick's ``q``,
        or a function of no argument that returns them (evaluated only on ticks that need them).
      points: (n_links, K, 3) [m] candidate points (:func:`link_points`).
      sigma: (n,) [N m]. tol: () [-] (see :func:`isolate_ls`).

    While ``contact``: the link of :func:`isolate_ls` at the tick of the largest whitened
    ``||e / sigma||^2`` so far in the episode (the highest signal-to-noise tick); else 0.
    """
    take, peak = latch_peak(link_prev, peak_prev, contact, e, sigma)

    def fit(_):        # only on ticks that can change the link (a branch in the step; a select under vmap)
        return episode_link(frames() if callable(frames) else frames, e, points, sigma, tol)
    now = jax.lax.cond(take, fit, lambda _: jnp.zeros((), jnp.int32), None)
    link = jnp.where(contact, jnp.where(take, now, link_prev), 0).astype(jnp.int32)
    return link, peak
