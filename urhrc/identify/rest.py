"""eq. (23)'s value at rest: which point of the Coulomb band a memoryless model predicts there.

eq. (23) is ``a qd + b + S sigmoid(alpha (qd + nu))``. While a joint moves it is ``a qd + b`` (in
-q) or ``a qd + b + S`` (in +q); at ``qd = 0`` it is ``b + S sigmoid(alpha nu)``, a point that the
full identification sets through ``nu``, i.e. through the *shape of the transition* on the slow
samples of the fit data, not through the rest samples. At rest the joint is stuck: the friction
holds whatever torque the position controller was left with when it stopped (anywhere in the
static band ``[b, b + S]``, relaxing), so nothing in ``qd`` fixes it. A memoryless model should
predict there what the joint holds *on average* over the ways it comes to rest; friction with
memory (:mod:`urhrc.model.memory`) then explains what depends on the last motion.

:func:`fit_rest` chooses, per joint, between five eq. (23) parameter sets (so that the residual,
the plant and the exported step see the choice: it lives in ``Robot.friction``, no side channel):

* ``"fitted"``: as the identification left it (today's model);
* ``"centre"``: a symmetric transition, ``nu = 0`` (the value at rest is the band's centre
  ``b + S / 2``), ``a, b, S, alpha`` as identified;
* ``"centre-refit"``: the same with ``a, b, S`` refitted by linear least squares on the moving
  samples (``|qd| > MOVING``) at the joint's ``alpha`` (kept as identified where the runs have
  fewer than :data:`MIN_MOVING` moving samples of the joint);
* ``"rest"``: ``nu`` chosen on the rest samples of the fit data (``|qd| < REST``, each recording
  weighted equally: a joint resting through a whole single-joint run is one stop, not 6000) over
  a grid of ``alpha nu`` in [-4, 4] (the value at rest anywhere in the band), ``a, b, S`` as
  identified;
* ``"rest-refit"``: the same with ``a, b, S`` refitted on the moving samples for each ``nu`` (a profile).

Each is scored, with friction with memory (:func:`~urhrc.identify.workflow.fit_memory_friction`)
refitted on top, by leave-one-recording-out over the fit recordings: fitted on all but one,
scored on the slow and rest samples (``|qd| <= MOVING``) of the one left out that come after the
joint first moved in it (mean square per recording, summed over recordings). Before its first
motion a joint holds what a motion nobody recorded left it with: no model, memoryless or not, can
be judged there (the memory stage fits on the same samples); on the real UR10e these are most of
the rest samples of the single-joint runs (the other five joints rest throughout), and scoring
them kept ``"fitted"`` where the unfitted recordings favour the band's centre. Of the choices that do not raise the left-out moving score
(the same on the moving samples) by more than ``max_moving`` (relative), the one with the lowest
score is taken if it lowers the ``"fitted"`` score by more than ``min_gain`` (relative); else the
joint keeps ``"fitted"``. The held-out recordings play no part.

Arrays in, arrays out; velocities are the filtered ones of the prepared recordings.
"""
from __future__ import annotations

import dataclasses

import numpy as np

from ._common import x64
from ..model.robot import Friction
from .workflow import MEMORY, predict
from .workflow import MOVING
from .workflow import REST
from .workflow import MEMORY, MOVING, fit_memory_friction, moved_before, predict

__all__ = ["CHOICES", "RestFit", "fit_rest", "friction_profile", "rest_residuals", "rest_stage"]

#: the per-joint choices, in the order they are reported
CHOICES = ("fitted", "centre", "centre-refit", "rest", "rest-refit")
#: grid of ``alpha nu`` (the sigmoid's argument at rest) for the ``"rest"`` choice
Z_GRID = np.linspace(-4.0, 4.0, 81)
#: fewer moving samples of a joint than this: its ``a, b, S`` are kept as given (not refitted)
MIN_MOVING = 1000


@dataclasses.dataclass
class RestFit:
    """The value at rest chosen per joint (:func:`fit_rest`).

    Attributes:
      robot: the model with the chosen eq. (23) (``robot.friction``; effects as given).
      choice: tuple of 6 names of :data:`CHOICES`.
      score: (5, 6) leave-one-recording-out score per choice (sum over left-out recordings of the
        mean square error [A^2] on their slow and rest samples after the joint first moved, with
        memory friction refitted).
      moving: (5, 6) the same for the moving samples.
      rest_value: (5, 6) eq. (23) at ``qd = 0`` [A] per choice (fitted on all recordings).
    """

    robot: object
    choice: tuple
    score: np.ndarray
    moving: np.ndarray
    rest_value: np.ndarray


def _sig(z):
    return 0.5 * (1.0 + np.tanh(0.5 * z))


@x64
def rest_residuals(robot, prepared):
    """Per recording, what eq. (23) must explain: ``current - (rigid body + other effects)`` (N, 6) [A].

    ``robot``'s effects other than ``memory_friction`` are part of the model the residual is taken of.
    """
    n = len(np.asarray(robot.friction.a))
    base = robot.replace(friction=Friction.zeros(n), effects=tuple(e for e in robot.effects if e.kind != MEMORY))
    return [np.asarray(p.current) - predict(base, p) for p in prepared]


def friction_profile(e, qd, alpha, nus, moving: float | None = None):
    """``(a, b, S)`` (G,) by least squares on the moving samples of one joint, for each ``nu`` of ``nus`` (G,).

    Args:
      e: list of (N,) residuals [A] of the joint (:func:`rest_residuals`), one per recording.
      qd: list of (N,) filtered velocities [rad/s]; alpha: the joint's eq. (23) ``alpha`` [s/rad].
      nus: (G,) [rad/s]; moving: the speed above which a sample is moving [rad/s] (default MOVING).
    """
    moving = MOVING if moving is None else moving
    E = np.concatenate(e)
    V = np.concatenate(qd)
    m = np.abs(V) > moving
    E, V = E[m], V[m]
    out = np.full((len(nus), 3), np.nan)
    if m.sum() < MIN_MOVING:                       # the joint does not move in these recordings
        return out[:, 0], out[:, 1], out[:, 2]
    for g, nu in enumerate(nus):
        A = np.stack([V, np.ones_like(V), _sig(alpha * (V + nu))], 1)
        out[g] = np.linalg.lstsq(A, E, rcond=None)[0]
    return out[:, 0], out[:, 1], out[:, 2]


def _eq23(p, qd):
    a, b, S, al, nu = p
    return a * qd + b + S * _sig(al * (qd + nu))


def _candidates(fr, e, qd, j):
    """The eq. (23) parameter tuples ``(a, b, S, alpha, nu)`` of joint ``j`` for each of
    :data:`CHOICES`, fitted on the given recordings (``e``, ``qd``: lists of (N, 6))."""
    al = float(fr.alpha[j])
    fitted = tuple(float(np.asarray(getattr(fr, k))[j]) for k in ("a", "b", "S", "alpha", "nu"))
    ej, vj = [x[:, j] for x in e], [x[:, j] for x in qd]
    nus = Z_GRID / al
    A, B, S = friction_profile(ej, vj, al, np.concatenate([[0.0], nus]))
    if np.isnan(A[0]):                             # no moving sample to refit on: a, b, S as given
        A, B, S = (np.full(len(nus) + 1, v) for v in fitted[:3])
    centre_refit = (float(A[0]), float(B[0]), float(S[0]), al, 0.0)
    A, B, S = A[1:], B[1:], S[1:]

    def best_nu(A, B, S):
        cost = np.zeros(len(nus))
        for x, v in zip(ej, vj):                   # each recording's rest samples weigh equally
            r = np.abs(v) < REST
            if r.sum() < 10:
                continue
            pred = A[:, None] * v[r][None] + B[:, None] + S[:, None] * _sig(al * (v[r][None] + nus[:, None]))
            cost += np.mean((x[r][None] - pred) ** 2, 1)
        return int(np.argmin(cost))
    g = best_nu(A, B, S)
    rest_refit = (float(A[g]), float(B[g]), float(S[g]), al, float(nus[g]))
    one = np.ones(len(nus))
    g0 = best_nu(fitted[0] * one, fitted[1] * one, fitted[2] * one)
    rest = fitted[:4] + (float(nus[g0]),)
    centre = fitted[:4] + (0.0,)
    return fitted, centre, centre_refit, rest, rest_refit


def _with_friction(robot, params):
    """``robot`` with eq. (23) of each joint from ``params`` (6 tuples ``(a, b, S, alpha, nu)``)."""
    P = np.asarray(params, float)                                        # (6, 5)
    return robot.replace(friction=Friction(*(P[:, k].copy() for k in range(5))))


@x64
def fit_rest(robot, prepared, memory: bool = True, min_gain: float = 0.1, max_moving: float = 0.02) -> RestFit:
    """Choose eq. (23)'s value at rest per joint by leave-one-recording-out over the fit recordings.

    Args:
      robot: the identified model (rigid body, eq. (23); effects other than ``memory_friction``
        are kept and are part of the residual).
      prepared: the fit recordings (list of :class:`~urhrc.identify.filtering.Prepared`, unloaded,
        whole: the memory stage follows each joint's travel), at least 2.
      memory: refit friction with memory on top of each choice in every fold (as the model will
        have it); False scores eq. (23) alone.
      min_gain, max_moving: see the module docstring.

    Returns:
      :class:`RestFit` (its ``robot`` carries no ``memory_friction``: that stage runs next).
    """
    base = robot.replace(effects=tuple(x for x in robot.effects if x.kind != MEMORY))
    e = rest_residuals(base, prepared)
    qd = [np.asarray(p.qd) for p in prepared]
    fr = base.friction
    n = len(prepared)
    nc = len(CHOICES)
    score, mov = np.zeros((nc, 6)), np.zeros((nc, 6))
    if n >= 2:
        for k in range(n):
            tr = [i for i in range(n) if i != k]
            cands = [_candidates(fr, [e[i] for i in tr], [qd[i] for i in tr], j) for j in range(6)]
            p = prepared[k]
            moved = moved_before(np.abs(p.qd) > MOVING)         # the joint's history is in the run
            slow, fast = (np.abs(p.qd) <= MOVING) & moved, np.abs(p.qd) > MOVING
            for c in range(nc):
                rb = _with_friction(base, [cands[j][c] for j in range(6)])
                if memory:
                    mf = fit_memory_friction(rb, [prepared[i] for i in tr])
                    rb = rb.replace(effects=rb.effects + mf.effects)
                err = p.current - predict(rb, p)
                for j in range(6):
                    if slow[:, j].sum() >= 10:
                        score[c, j] += np.mean(err[slow[:, j], j] ** 2)
                    if fast[:, j].sum() >= 10:
                        mov[c, j] += np.mean(err[fast[:, j], j] ** 2)
    allc = [_candidates(fr, e, qd, j) for j in range(6)]
    choice = []
    for j in range(6):
        s = np.where(mov[1:, j] <= (1 + max_moving) * mov[0, j], score[1:, j], np.inf)   # moving no worse
        c = 1 + int(np.argmin(s))
        ok = s[c - 1] < (1 - min_gain) * score[0, j]
        choice.append(CHOICES[c] if (n >= 2 and ok) else "fitted")
    chosen = _with_friction(base, [allc[j][CHOICES.index(choice[j])] for j in range(6)])
    rv = np.array([[_eq23(allc[j][c], 0.0) for j in range(6)] for c in range(nc)])
    return RestFit(chosen.replace(effects=base.effects), tuple(choice), score, mov, rv)


def rest_stage(robot, prepared, prog, rec, memory: bool = True):
    """``urhrc identify --rest-value auto``: :func:`fit_rest` with a line on stderr; the model with
    the chosen eq. (23) (its effects as given). ``rec["rest"]`` gets the :class:`RestFit`."""
    prog.stage(f"eq. (23)'s value at rest (per joint, leave-one-run-out over {len(prepared)} fit run(s))")
    rf = fit_rest(robot, prepared, memory=memory)
    rec["rest"] = rf
    if len(prepared) < 2:
        prog.info("value at rest: fewer than 2 unloaded moving runs, no transfer check: eq. (23) kept as fitted")
        return rf.robot
    r = np.sqrt(rf.score / len(prepared))
    prog.info("value at rest (eq. (23) at qd = 0), leave-one-run-out RMS at low speed and rest: " + ", ".join(
        f"J{j + 1} {rf.choice[j]}" + ("" if rf.choice[j] == "fitted" else
                                      f" ({rf.rest_value[0, j]:.3f} -> {rf.rest_value[CHOICES.index(rf.choice[j]), j]:.3f} A; "
                                      f"{r[0, j]:.3f} -> {r[CHOICES.index(rf.choice[j]), j]:.3f} A)")
        for j in range(6)))
    return rf.robot
