"""Isolation from the whole residual (urhrc.hrc.isolation) against planted contacts.

Planted truth: a force of 20-70 N at a known candidate point of a known link of the UR10e, at a
random configuration, gives the residual ``r = J_c^T F`` exactly (eq. (2)) plus noise of the
real residual at rest (0.2-1 N m). The least-squares rule must name the true link; the paper's
last-joint rule (largest joint over its threshold, ur10e_rest's th_on) is scored on the same
contacts for comparison, per link.
"""
import numpy as np
import jax
import jax.numpy as jnp

from urhrc.hrc.detection import isolate
from urhrc.hrc.isolation import isolate_ls
from urhrc.model.catalog import ur10e
from urhrc.model.kinematics import point_jacobian

TH = np.array([6.0, 6.0, 4.0, 2.5, 1.6, 1.3])          # ur10e_rest th_on [N m]
SIGMA = np.array([0.99, 0.85, 0.17, 0.41, 0.26, 0.21])  # residual noise at rest [N m]


def test_least_squares_isolation_names_the_planted_link():
    robot = ur10e()
    rng = np.random.default_rng(0)
    K = 4
    pts = rng.uniform(-0.15, 0.15, (6, K, 3))
    f = jax.jit(lambda q, r: isolate_ls(robot, q, r, jnp.asarray(pts), sigma=jnp.asarray(SIGMA)))
    hits = {j: [0, 0, 0] for j in range(2, 7)}            # n, least squares right, paper right
    for trial in range(60):
        j = 2 + trial % 5
        q = rng.uniform(-np.pi, np.pi, 6)
        k = rng.integers(K)
        F = rng.standard_normal(3)
        F *= rng.uniform(20.0, 70.0) / np.linalg.norm(F)
        tau = np.asarray(point_jacobian(robot, jnp.asarray(q), j, jnp.asarray(pts[j - 1, k]))[:3].T @ F)
        if np.abs(tau).max() < 3.0:                       # below every threshold: no contact to isolate
            continue
        r = tau + SIGMA * rng.standard_normal(6)
        hits[j][0] += 1
        hits[j][1] += int(f(jnp.asarray(q), jnp.asarray(r)) == j)
        hits[j][2] += int(isolate(jnp.asarray(np.abs(r) > TH)) == j)
    n = sum(h[0] for h in hits.values())
    ls = sum(h[1] for h in hits.values()) / n
    paper = sum(h[2] for h in hits.values()) / n
    print({j: (h[0], h[1] / max(h[0], 1), h[2] / max(h[0], 1)) for j, h in hits.items()}, ls, paper)
    assert n >= 40
    assert ls >= 0.8
    assert ls >= paper + 0.15
