"""``transfer.score`` (stacked normal equations, Gram matrices kept across calls) against the
plain definition: for every held-out unit and grid point, least squares on the rows of the other
units (built from the rows, not by subtracting Gram matrices), the grid point with the smallest
training error, then its error on the held-out unit."""
import sys
from types import SimpleNamespace

import numpy as np
import pytest

import urhrc.diagnose  # noqa: F401

T = sys.modules["urhrc.diagnose.transfer"]


def _reference(bases, J, rs, sigmas, us, ridge=1e-9):
    out = []
    G = len(bases[0])
    for i, u in enumerate(us):
        best = None
        for g in range(G):
            X, y = [], []
            for k2, v in enumerate(us):
                if k2 == i:
                    continue
                sg = sigmas[v.k][J]
                _, Phi, off = bases[v.k][g]
                X.append((Phi[v.sl] / sg[None, :, None]).reshape(-1, Phi.shape[-1]))
                y.append(((rs[v.k][v.sl][:, J] - off[v.sl]) / sg).reshape(-1))
            X, y = np.concatenate(X), np.concatenate(y)
            A = X.T @ X
            th = np.linalg.solve(A + ridge * (np.trace(A) / A.shape[0] + 1e-12) * np.eye(A.shape[0]), X.T @ y)
            sse = float(np.sum((y - X @ th) ** 2))
            if best is None or sse < best[0]:
                best = (sse, g, th)
        _, g, th = best
        sg = sigmas[u.k][J]
        _, Phi, off = bases[u.k][g]
        e = (rs[u.k][u.sl][:, J] - off[u.sl] - Phi[u.sl] @ th) / sg
        out.append((float(np.sum(e ** 2)), g))
    return out


@pytest.mark.parametrize("n_rec", [1, 3])
def test_score_matches_plain_least_squares(n_rec):
    rng = np.random.default_rng(n_rec)
    n, J, p, G = 4, [1, 3], 3, 5
    Ns = [400, 350, 500][:n_rec]
    bases, rs, sigmas = [], [], []
    for N in Ns:
        bk = [({"g": g}, rng.normal(size=(N, len(J), p)), 0.1 * g * rng.normal(size=(N, len(J)))) for g in range(G)]
        bases.append(bk)
        truth = bk[2][2] + bk[2][1] @ np.array([0.5, -1.0, 0.2])          # grid point 2 is the planted one
        r = rng.normal(scale=0.05, size=(N, n))
        r[:, J] += truth
        rs.append(r)
        sigmas.append(np.full(n, 0.05))
    ctxs = [SimpleNamespace(N=N) for N in Ns]
    us = T.units(ctxs, None, 4)
    ref = _reference(bases, J, rs, sigmas, us)
    cache = {}
    for r_scale in (1.0, 0.5):                       # a second call reuses the cached Gram matrices
        rs2 = [r * r_scale for r in rs]
        held, (nl, th) = T.score(bases, J, ctxs, rs2, sigmas, us, p, cache)
        ref = _reference(bases, J, rs2, sigmas, us)
        assert [h.name for h in held] == [u.name for u in us]
        for h, (sse1, g) in zip(held, ref):
            assert h.sse1 == pytest.approx(sse1, rel=1e-9)
        assert "A" in cache
    assert nl == {"g": 2}
    assert th == pytest.approx(0.5 * np.array([0.5, -1.0, 0.2]), abs=0.02)


def test_score_without_linear_parameters():
    rng = np.random.default_rng(0)
    N, J, G = 600, [0], 4
    bases = [[({"g": g}, np.zeros((N, 1, 0)), g * 0.1 * np.ones((N, 1))) for g in range(G)]]
    r = np.full((N, 2), 0.2) + rng.normal(scale=0.01, size=(N, 2))    # offset 0.2: grid point 2
    held, (nl, th) = T.score(bases, J, [SimpleNamespace(N=N)], [r], [np.full(2, 0.01)],
                             T.units([SimpleNamespace(N=N)], None, 3), 0)
    assert nl == {"g": 2} and th.shape == (0,)
    for h in held:
        assert h.sse1 < 0.01 * h.sse0
