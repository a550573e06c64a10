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
"""
from __future__ import annotations

import jax
import jax.numpy as jnp

from ..model.kinematics import frame_poses, jacobian_at


def candidate_points(n_links: int = 6, per_link=((0.0, 0.0, 0.0),), dtype=jnp.float32):
    """(n_links, K, 3) candidate points [m] in each link's DH frame (the same K points per link)."""
    p = jnp.asarray(per_link, dtype)
    return jnp.broadcast_to(p[None], (n_links,) + p.shape)


def link_scores(robot, q, r, points, sigma=1.0, eps: float = 1e-9):
    """(n_links,) best weighted least-squares misfit ``min_k s_jk`` of ``r`` (n,) [N m] by a force on
    link j (1-based link j at index j - 1) at the candidate ``points`` (n_links, K, 3) [m] at ``q`` (n,);
    ``sigma`` (n,) or scalar [N m]: the residual's noise."""
    poses = frame_poses(robot, q)
    n = robot.n
    w = 1.0 / jnp.broadcast_to(jnp.asarray(sigma, r.dtype), (n,))
    r = r * w

    def score(link, p):
        T = poses[link]
        x = T[:3, :3] @ p + T[:3, 3]
        J = jacobian_at(poses, link, x, n)[:3] * w[None, :]     # (3, n), whitened
        A = J @ J.T + eps * jnp.eye(3, dtype=J.dtype)
        b = J @ r
        return jnp.dot(r, r) - b @ jnp.linalg.solve(A, b)

    links = jnp.arange(1, points.shape[0] + 1)
    s = jax.vmap(lambda j, pts: jax.vmap(lambda p: score(j, p))(pts))(links, points)   # (n_links, K)
    return jnp.min(s, -1)


def isolate_ls(robot, q, r, points, sigma=1.0, tol: float = 6.0, eps: float = 1e-9):
    """The isolated link 1..n_links of residual ``r`` (n,) [N m] at ``q`` (n,) (module docstring);
    ``points`` (n_links, K, 3) [m]; ``sigma`` (n,) [N m] the residual's noise; ``tol``: a link whose
    misfit is within it of the best (in units of the noise, squared) counts as a tie."""
    s = link_scores(robot, q, r, points, sigma, eps)
    ok = s <= jnp.min(s) + tol
    return (jnp.argmax(ok) + 1).astype(jnp.int32)
