"""Attribution: fit every candidate to the remaining error, score it on data it was not fitted on.

Each candidate is fitted (conditionally linear least squares, see :mod:`.candidates`) on all but
one held-out unit and predicts that unit (:mod:`.transfer`: one unit per recording when there are
several, so transfer between recordings is checked; contiguous time blocks of one recording
otherwise). The held-out drop of ``sum((error / noise)^2)`` is its gain, its score
``gain - p log(n_obs)`` (BIC-like) ranks it. It becomes a finding only if it passes the tests of
:mod:`.transfer`: no held-out recording made worse by more than its noise, significant against
the effective number of independent held-out samples, above :data:`MIN_EXPLAINED` of the error,
above re-fitting the model's own parameters, and revealed by the motion. Effects are found one
at a time: the best one is taken out of the error (of every recording) and the ranking repeated.
"""
from __future__ import annotations

import numpy as np

from .candidates import candidates, effect_current, fitted_effect, grid_bases, polish, candidate_params, Fit
from .transfer import MIN_EXPLAINED, moving_joints, refit_gains, score, summary, units, worse

AT_NOISE = 1.1           # the error must be above 1.1 x the noise floor somewhere


def fit_candidate_multi(c, ctxs, rs, sigmas, us, refit=None, moving=None, cache=None) -> Fit:
    """Fit candidate ``c`` and score it on the held-out units ``us`` (see :mod:`.transfer`).

    ``cache``: optional dict of :func:`.transfer.score`'s caches per candidate, valid while
    ``sigmas`` and ``us`` stay the same (the greedy steps of :func:`attribute`)."""
    n = ctxs[0].n
    J = list(range(n)) if c.joints is None else c.joints
    p = c.n_params
    held, (nl, th) = score([grid_bases(c, cx) for cx in ctxs], J, ctxs, rs, sigmas, us, p,
                           None if cache is None else cache.setdefault(c.label(), {}))
    gain, sse0, sse1, n_obs, n_eff, sc, F, sig = summary(held, p)
    moving = set(range(n)) if moving is None else moving
    ref = 0.0 if refit is None else (refit[1] if c.joint < 0 else float(refit[0][c.joint]))
    return Fit(candidate=c, params=candidate_params(c, nl, th), n_params=p, gain_cv=gain, sse0=sse0, sse_cv=sse1,
               n_obs=n_obs, score=sc, F=F, significant=sig, held=held, rejected=worse(held, p, len(ctxs) > 1),
               beats_refit=bool(gain > max(ref, 0.0)),
               revealed=any(j in moving for j in J), n_eff=n_eff)


def eligible(f: Fit) -> bool:
    """Whether a fitted candidate may be reported as a finding (all tests of :mod:`.transfer`)."""
    return (f.significant and f.explained >= MIN_EXPLAINED and not f.rejected and f.beats_refit
            and f.revealed)


def rank(ctxs, rs, sigmas, us, kinds=None, exclude=(), refit=None, moving=None, cache=None):
    """All candidates fitted and sorted by held-out score (best first): list of :class:`Fit`.

    Parsimony: among candidates within ``2 log(n_obs)`` of the best score (a difference the
    held-out noise alone makes), the one with the fewest parameters is put first.
    """
    fits = [fit_candidate_multi(c, ctxs, rs, sigmas, us, refit, moving, cache)
            for c in candidates(ctxs[0].n, kinds, exclude)]
    fits.sort(key=lambda f: -f.score)
    if fits:
        tol = 2 * np.log(max(fits[0].n_obs, 2))
        close = [f for f in fits if f.score >= fits[0].score - tol and eligible(f) == eligible(fits[0])]
        simplest = min(close, key=lambda f: (f.n_params, -f.score))
        fits.remove(simplest)
        fits.insert(0, simplest)
    return fits


def confidence(fits, best=None):
    """``(level, margin)``: how far ``best`` (default the first) is ahead of the best other
    candidate that is not rejected for transfer.

    ``margin`` is the score difference in log-likelihood units (half the chi^2 difference):
    > 10 "high", > 3 "medium", else "low" (the two are hard to tell apart on these recordings).
    """
    best = fits[0] if best is None and fits else best
    others = [f for f in fits if f is not best and not f.rejected]
    if best is None or not others:
        return "high", float("inf")
    m = 0.5 * (best.score - others[0].score)
    return ("high" if m > 10 else "medium" if m > 3 else "low"), float(m)


def collinearity(ctx, a, b):
    """|correlation| of two fitted candidates' contributions (1: indistinguishable here)."""
    x = a.contribution.ravel()
    y = b.contribution.ravel()
    den = np.linalg.norm(x) * np.linalg.norm(y)
    return float(abs(x @ y) / den) if den > 0 else 0.0


def attribute(ctxs, sigmas, max_effects=3, kinds=None, n_blocks=5, names=None):
    """Greedy attribution over one or several recordings: up to ``max_effects`` findings.

    Returns a list of steps, each ``{"fits": [...] (sorted), "best": Fit or None,
    "confidence": (level, margin), "refit": held-out gains of re-fitting the model's own
    parameters ((n,) per joint, all joints), "r_before": [(N, n)], "r_after": [(N, n)] or None}`` (per recording).
    """
    from .refit import fit_fixed
    if not isinstance(ctxs, (list, tuple)):
        ctxs, sigmas = [ctxs], [sigmas]
    us = units(ctxs, names, n_blocks)
    moving = moving_joints(ctxs)
    rs = [c.r.copy() for c in ctxs]
    steps = []
    taken = set()
    cache = {}           # stacked bases and Gram matrices: the steps change only the error rs
    for _ in range(max_effects):
        refit = refit_gains(ctxs, rs, sigmas, us, cache)
        fits = [f for f in rank(ctxs, rs, sigmas, us, kinds, refit=refit, moving=moving, cache=cache)
                if f.candidate.label() not in taken]
        above = any(np.any(np.sqrt(np.mean(r ** 2, 0)) / s > AT_NOISE) for r, s in zip(rs, sigmas))
        best = next((f for f in fits if eligible(f)), None) if above else None
        step = {"fits": fits, "best": best, "confidence": confidence(fits, best), "refit": refit,
                "r_before": [r.copy() for r in rs], "r_after": None}
        for f in fits[:2]:
            f.contribution = effect_current(fitted_effect(f), ctxs[0])
        steps.append(step)
        if best is None:
            break
        c = best.candidate
        if len(ctxs) == 1:
            best.params = polish(c, ctxs[0], rs[0], best.params, sigmas[0])
        else:
            best.params = fit_fixed(c, ctxs, rs, np.sqrt(np.mean(np.square(sigmas), 0)), {})
        e = fitted_effect(best)
        contrib = [effect_current(e, cx) for cx in ctxs]
        best.contribution = contrib[0]
        taken.add(c.label())
        rs = [r - d for r, d in zip(rs, contrib)]
        step["r_after"] = [r.copy() for r in rs]
    return steps
