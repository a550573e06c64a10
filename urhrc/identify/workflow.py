"""Identification from the recordings users have (what ``urhrc identify`` runs).

A user has some mix of excitation runs (several joints moving), single-joint runs and static
poses, perhaps with a payload twin of some of them. :func:`classify` sorts a recording by its
motion; :func:`choose_method` picks the paper's procedure (Gaz, Magrini, De Luca 2018, Sec. 4:
:func:`~urhrc.identify.paper.identify_paper`) when static poses with and without the payload
are there, and the full identification (:func:`~urhrc.identify.full.identify_full`) otherwise;
:func:`fit_memory_friction` fits friction with memory (the ``memory_friction`` kind of
:mod:`urhrc.model.memory`) on what eq. (23) leaves at rest, as a second stage on the residual;
:func:`effect_plan` and :func:`fit_effects` refit the effects a nominal model carries
(``Robot.effects``) on what the re-identified rigid body and eq. (23) leave unexplained, with
diagnosis's fitter (:func:`urhrc.diagnose.refit.fit_fixed`), and :func:`effect_currents` gives
what they add to the current, so that the rigid-body fit is run on data without them;
:func:`regime_errors` scores a model on a recording per joint in three regimes (moving, slow, at
rest). Arrays in, arrays out: no file is touched here (the CLI does that, through ``urhrc.io``).
"""
from __future__ import annotations

import dataclasses
import functools

import jax
import jax.numpy as jnp
import numpy as np

from ..model import effects as fx
from ..model.evaluate import model_currents
from ..model.memory import dahl_step
from ._common import rms, x64
from .errors import IdentificationError
from .filtering import prepare

__all__ = ["MOVING", "REST", "classify", "pose_set", "choose_method", "fit_memory_friction", "predict",
           "regime_errors", "moved_before", "MemoryFit", "effect_plan", "effect_currents", "fit_effects",
           "EffectsFit", "MEMORY"]

#: a joint is moving above this speed [rad/s] (the issue's threshold)
MOVING = 0.05
#: ... and at rest below this one [rad/s] (the controller reports 0 or encoder noise)
REST = 2e-3


def classify(ds, moving: float = MOVING):
    """How a recording moves: ``("static", ())``, ``("single", (j,))`` or ``("excitation", joints)``.

    A joint moves if more than 5 % of its samples are faster than ``moving`` [rad/s] (controller
    velocities ``ds.qd``) and its range exceeds 0.05 rad. A pose set (rows about a second or
    more apart, one row per pose as ``urhrc.sim`` writes them) is static. Joints are 0-based here.
    """
    if _is_pose_set(ds):
        return "static", ()
    qd = np.abs(np.asarray(ds.qd))
    rng = np.ptp(np.asarray(ds.q), axis=0) if ds.n_samples > 1 else np.zeros(ds.n_joints)
    frac = np.mean(qd > moving, axis=0)
    joints = tuple(int(j) for j in np.nonzero((frac > 0.05) & (rng > 0.05))[0])
    if not joints:
        return "static", ()
    return ("single" if len(joints) == 1 else "excitation"), joints


def _is_pose_set(ds):
    return ds.n_samples >= 2 and float(np.median(np.diff(ds.t))) > 0.1


def pose_set(datasets, max_speed: float = 0.05, tol: float = 1e-3):
    """Static recordings as one pose set: a Dataset with one row per pose (mean q and current).

    Rows at rest (|qd| <= ``max_speed`` [rad/s] on every joint) are grouped into poses: a new
    pose starts where ``q`` jumps by more than ``tol`` [rad] from the previous row. So a
    recording may hold one row per pose (``urhrc.sim`` static poses), one pose held for a while
    (the UR10e ``p1``..``p7``), or a positioning program that rests in each pose.
    """
    from ..io import Dataset
    Q, I = [], []
    for d in datasets:
        still = np.all(np.abs(d.qd) <= max_speed, axis=1) | _is_pose_set(d)
        q, c = np.asarray(d.q)[still], np.asarray(d.current)[still]
        if not len(q):
            continue
        new = np.concatenate([[True], np.max(np.abs(np.diff(q, axis=0)), axis=1) > tol])
        ids = np.cumsum(new) - 1
        cnt = np.bincount(ids)
        Q.append(np.stack([np.bincount(ids, q[:, j]) / cnt for j in range(q.shape[1])], 1))
        I.append(np.stack([np.bincount(ids, c[:, j]) / cnt for j in range(c.shape[1])], 1))
    if not Q:
        raise IdentificationError("the static recordings have no sample at rest; fix: record the currents "
                                  "after each pose is reached")
    Q, I = np.concatenate(Q), np.concatenate(I)
    return Dataset(t=np.arange(len(Q), dtype=float), q=Q, qd=np.zeros_like(Q), current=I,
                   robot=datasets[0].robot, meta={"source": "static poses", "n_poses": len(Q)})


def choose_method(n_static, n_static_payload, n_moving, n_moving_payload, min_poses: int = 20):
    """``("paper" | "full", why)`` from what the recordings are (counts of poses / recordings)."""
    if n_static >= min_poses and n_static_payload >= min_poses:
        return "paper", (f"static poses with ({n_static_payload}) and without ({n_static}) the payload are "
                         "given: the paper's procedure (Sec. 4: gravity, eqs. 12-14; drive gains, eqs. 15-18; "
                         "friction, eqs. 22-23)")
    if n_moving == 0 and n_static >= min_poses:
        return "paper", (f"only static poses ({n_static}) and no moving run: the paper's gravity fit with the "
                         "nominal drive gains (no payload twin: the gains are not identified)")
    if n_moving == 0:
        raise IdentificationError(
            f"nothing to identify from: {n_static} static pose(s) and no moving recording; fix: give "
            f"excitation or single-joint runs, or at least {min_poses} static poses (with a payload twin "
            "for the drive gains)")
    why = []
    if n_static or n_static_payload:
        why.append(f"the static poses ({n_static} without, {n_static_payload} with the payload) do not make a "
                   f"paired set of >= {min_poses}")
    else:
        why.append("no static poses")
    scale = ("the payload runs fix the gains' scale" if n_moving_payload
             else "no payload run: K_1 is held at its nominal value to fix the gains' scale")
    return "full", (f"{'; '.join(why)}: the full identification (all inertials, gains, eq. (23) and rotor "
                    f"inertias, by Levenberg-Marquardt) on {n_moving + n_moving_payload} moving run(s); {scale}")


# ------------------------------------------------------------------ prediction
@x64
def predict(robot, prep, memory: bool = True, segments=None):
    """Model currents (N, 6) [A] on a prepared recording (:class:`~urhrc.identify.filtering.Prepared`).

    Rigid body and eq. (23) (:func:`urhrc.model.evaluate.model_currents` without the effects), then the robot's
    effects along the recording (:func:`urhrc.model.effects.recording_currents`: stateful kinds by
    ``lax.scan``, the first sample initialising them). ``memory=False`` drops the effects.
    ``segments``: start rows of the separate runs in ``prep`` (``meta['segments']`` of a
    concatenation): each run starts its effects' state afresh.
    """
    i = model_currents(robot.replace(effects=()), prep.t, prep.q, prep.qd, prep.qdd)
    if not memory or not robot.effects:
        return i
    if segments is not None and len(segments) > 1:
        b = list(segments) + [len(prep.t)]
        return np.concatenate([predict(robot, prep.select(slice(b[k], b[k + 1])), memory)
                               for k in range(len(segments))])
    # the effects see the motor torque K i of the rigid body and eq. (23) as their load, as the
    # residual does (tau = K i, eq. (6)), and a state that starts at rest (_rest_start)
    out = fx.recording_currents(robot, jnp.asarray(prep.t), jnp.asarray(prep.q), jnp.asarray(_rest_start(prep.qd)),
                                jnp.asarray(prep.qdd), jnp.asarray(i))
    return np.asarray(out)


def _rest_start(qd):
    """``qd`` with the first sample's velocity zeroed where it is below :data:`MOVING`: the effects'
    state starts from the first sample, and a recording that begins at rest (or creeping: the
    zero-phase filter's edge) begins with an unknown held torque, i.e. the state of no memory."""
    qd = np.array(qd, dtype=float, copy=True)
    qd[0] = np.where(np.abs(qd[0]) < MOVING, 0.0, qd[0])
    return qd


def regimes(qd):
    """Boolean masks (N, 6) ``moving``, ``slow``, ``rest`` from controller velocities [rad/s]."""
    a = np.abs(np.asarray(qd))
    return {"moving": a > MOVING, "slow": (a >= REST) & (a <= MOVING), "rest": a < REST}


def moved_before(moving, segments=None):
    """(N, 6) bool: the joint has moved (``moving``, (N, 6) bool) at or before each sample, counted
    afresh from each start row in ``segments`` (the runs of a concatenation)."""
    moving = np.asarray(moving, bool)
    out = np.zeros_like(moving)
    b = sorted({0, *(int(s) for s in (segments or []))}) + [len(moving)]
    for a, e in zip(b[:-1], b[1:]):
        out[a:e] = np.cumsum(moving[a:e], axis=0) > 0
    return out


def _prepare_eval(ds, spec):
    """:func:`prepare` without trimming; a pose set (rows ~1 s apart, or few rows) unfiltered, at rest."""
    from .filtering import Prepared
    dt = np.diff(ds.t)
    if ds.n_samples < 30 or np.median(dt) > 0.1:
        z = np.zeros_like(ds.q)
        c = np.asarray(ds.current, float)
        return Prepared(np.asarray(ds.t), np.asarray(ds.q), z, z, c, c)
    return prepare(ds, spec, trim=0.0)


def regime_errors(ds, models: dict, spec):
    """Per-joint RMS current error [A] of each model on a recording, per regime.

    The measured current is filtered like the fit data (``spec``, zero-phase); regimes come from
    the controller's velocities ``ds.qd`` of the joint itself. ``noise`` is the RMS of what the
    filter cannot remove: the current's own noise at rest, from sample-to-sample differences.

    ``rest_after_motion`` is the part of ``rest`` after the joint's first motion in the recording
    (in each run of a concatenation): before it, a joint holds what a motion nobody recorded left
    it with, which no model of the recording can know; after it, friction with memory is judged.

    Returns:
      ``{"n": {regime: (6,) sample counts}, "noise": (6,), model: {regime: (6,) or NaN}}``, regimes
      ``moving``, ``slow``, ``rest``, ``rest_after_motion``.
    """
    p = _prepare_eval(ds, spec)
    m = regimes(np.zeros_like(ds.qd) if _is_pose_set(ds) else np.asarray(ds.qd))
    m["rest_after_motion"] = m["rest"] & moved_before(m["moving"], ds.meta.get("segments"))
    out = {"n": {k: v.sum(0).tolist() for k, v in m.items()}}
    # noise: from consecutive samples both at rest, |i_k - i_(k-1)| / sqrt(2) (white noise)
    d = np.diff(p.current_raw, axis=0) / np.sqrt(2)
    both = m["rest"][1:] & m["rest"][:-1]
    for s in ds.meta.get("segments", [])[1:]:            # not across the joints of a concatenation
        both[int(s) - 1] = False
    out["noise"] = [float(rms(d[both[:, j], j])) if both[:, j].sum() > 10 else float("nan") for j in range(6)]
    for name, robot in models.items():
        e = predict(robot, p, segments=ds.meta.get("segments")) - p.current
        out[name] = {k: [float(rms(e[v[:, j], j])) if v[:, j].any() else float("nan") for j in range(6)]
                     for k, v in m.items()}
        out[name]["all"] = rms(e).tolist()
    return out


# ------------------------------------------------------------------ memory friction, second stage
@dataclasses.dataclass
class MemoryFit:
    """Friction with memory fitted per joint on the residual of eq. (23) (second stage).

    Attributes:
      fh (6,) [A], delta (6,) [rad], alpha (6,) [s/rad]: ``memory_friction`` parameters (fh 0 where
        not accepted); accepted (6,) bool; rms_before / rms_after (6,) [A]: the residual RMS on
        the fit data's slow and rest samples without / with it; effects: the accepted effects.
    """

    fh: np.ndarray
    delta: np.ndarray
    alpha: np.ndarray
    accepted: np.ndarray
    rms_before: np.ndarray
    rms_after: np.ndarray
    effects: tuple


@functools.partial(jax.jit, static_argnames=())
def _memory_columns(q, qd, deltas, alphas):
    """``w - tanh(alpha qd / 2)`` (N, G, 6) of the Dahl model along a recording, for each grid
    point ``(deltas[g], alphas[g, j])`` (``urhrc.model.memory``'s update, exactly)."""
    w0 = jnp.tanh(0.5 * alphas * qd[0][None, :])                                    # (G, 6)

    def body(carry, inp):
        w, qp = carry
        qk, qdk = inp
        w = dahl_step(w, (qk - qp)[None, :], deltas[:, None])
        return (w, qk), w - jnp.tanh(0.5 * alphas * qdk[None, :])
    _, cols = jax.lax.scan(body, (w0, q[0]), (q, qd))
    return cols


@x64
def fit_memory_friction(robot, prepared, min_gain: float = 0.1, deltas=None, alphas=None, keep=()) -> MemoryFit:
    """Fit ``memory_friction`` (Dahl) per joint on what ``robot`` leaves unexplained.

    Second stage on the residual ``i - i_hat`` of the fit recordings (``prepared``: a list of
    :class:`~urhrc.identify.filtering.Prepared` of unloaded runs, whole, not strided: the state
    follows the joint's travel), the rigid body and eq. (23) held as identified. For each joint,
    ``delta`` [rad] and ``alpha`` [s/rad] are searched over a grid and ``fh`` [A] (linear) is
    solved by least squares on the samples after the joint first moved in each recording (before
    that its state, the way it came to rest, is unknown: the term is 0 there), with
    ``0 <= fh <= max(S/2, 0)`` of the joint's eq. (23) (beyond S/2 the sum with eq. (23) stops
    being dissipative, see :mod:`urhrc.model.memory`).

    A joint's effect is kept only if it lowers the RMS of its slow and rest samples (|qd| <= 0.05
    rad/s) by more than ``min_gain`` (relative) over all fit recordings, and lowers it in every
    fit recording with at least 100 such samples of that joint (a transfer check across runs).
    Joints in ``keep`` (0-based: those where the nominal model carries the effect) keep it
    whatever the gain, with their refitted parameters. ``robot``'s other effects (not
    ``memory_friction``) are part of the model the residual is taken of.
    """
    deltas = np.geomspace(2e-4, 1e-2, 8) if deltas is None else np.asarray(deltas, float)
    S = np.asarray(robot.friction.S, float)
    a23 = np.asarray(robot.friction.alpha, float)
    alist = [a23] + [np.full(6, v) for v in ((20.0, 45.0, 100.0) if alphas is None else alphas)]
    D = np.repeat(deltas, len(alist))
    A = np.tile(np.stack(alist), (len(deltas), 1))                                   # (G, 6)
    stats = []          # per recording: fit num/den (G, 6); slow/rest num, den (G, 6), ee, n (6,)
    base = robot.replace(effects=tuple(e for e in robot.effects if e.kind != MEMORY))
    for p in prepared:
        e = p.current - predict(base, p)
        moved = moved_before(np.abs(p.qd) > MOVING)
        sr = (np.abs(p.qd) <= MOVING) & moved
        c = np.asarray(_memory_columns(jnp.asarray(p.q), jnp.asarray(_rest_start(p.qd)), jnp.asarray(D),
                                       jnp.asarray(A)))
        cf, cs = c * moved[:, None, :], c * sr[:, None, :]
        stats.append((np.einsum("ngj,nj->gj", cf, e), np.einsum("ngj,ngj->gj", cf, cf),
                      np.einsum("ngj,nj->gj", cs, e), np.einsum("ngj,ngj->gj", cs, cs),
                      np.sum((e * sr) ** 2, 0), sr.sum(0)))
    num, den = sum(s[0] for s in stats), sum(s[1] for s in stats)
    fh = np.clip(num / np.maximum(den, 1e-300), 0.0, np.maximum(S / 2, 0.0)[None, :])
    sse = sum(s[1] for s in stats) * 0                                               # (G, 6)
    for s in stats:                                                                  # fit SSE change
        sse = sse - 2 * fh * s[0] + fh ** 2 * s[1]
    g = np.argmin(sse, 0)
    J = np.arange(6)
    f = fh[g, J]

    def sr_sse(s):
        return s[4], s[4] - 2 * f * s[2][g, J] + f ** 2 * s[3][g, J]
    ee = sum(s[4] for s in stats)
    ea = sum(sr_sse(s)[1] for s in stats)
    n = np.maximum(sum(s[5] for s in stats), 1)
    before, after = np.sqrt(ee / n), np.sqrt(np.maximum(ea, 0) / n)
    each = np.all([(sr_sse(s)[1] <= sr_sse(s)[0]) | (s[5] < 100) for s in stats], axis=0)
    acc = ((after < (1 - min_gain) * before) & (f > 0) & each) | np.isin(J, list(keep))
    fhj = np.where(acc, f, 0.0)
    dj, aj = D[g], A[g, J]
    eff = tuple(fx.make("memory_friction", j, fh=float(fhj[j]), delta=float(dj[j]), alpha=float(aj[j]))
                for j in range(6) if acc[j])
    return MemoryFit(fhj, dj, aj, acc, before, np.where(acc, after, before), eff)


# ------------------------------------------------------------------ the nominal model's effects
#: the kind refitted by its own second stage (:func:`fit_memory_friction`)
MEMORY = "memory_friction"
#: kinds the rigid-body fit estimates itself or applies: kept at the given values (why)
_HELD = {
    "payload": "its parameters add to those of link 6, which the rigid-body fit estimates: kept as given "
               "(subtracted from the fit data)",
    "armature": "the rigid-body fit identifies each joint's rotor inertia (robot.armature) itself: kept as given "
                "(subtracted from the fit data)",
    "tilt": "the base tilt turns the gravity of the rigid-body fit's regressor, where its angles trade against "
            "the link parameters: kept as given (applied in the fit)",
}
#: kinds the rigid-body fit applies itself (in its regressor): not subtracted from its data
LM_APPLIES = ("tilt",)


def effect_plan(effects) -> list:
    """What identification does with each of a nominal model's effects.

    Returns:
      one ``(action, why)`` per effect: ``"refit"`` (on the residual, :func:`fit_effects`),
      ``"memory"`` (:func:`fit_memory_friction`) or ``"held"`` (kept at the given values; ``why``
      says why).
    """
    out = []
    for e in effects:
        t = e.type
        if e.kind == MEMORY:
            out.append(("memory", "refitted by the friction-with-memory stage"))
        elif e.kind in _HELD:
            out.append(("held", _HELD[e.kind]))
        elif t.stateful:
            out.append(("held", f"a stateful kind: only {MEMORY} has a second stage; kept as given"))
        elif not (t.lin_params or t.grid):
            out.append(("held", "none of its parameters is fitted (no linear one, no search grid): kept as given"))
        else:
            out.append(("refit", ""))
    return out


def _with(robot, effects, extra=()):
    return robot.replace(effects=tuple(e for e in effects if e.kind != MEMORY) + tuple(extra))


@x64
def effect_currents(robot, datas, extras=None, exclude=LM_APPLIES):
    """What ``robot``'s effects (but ``memory_friction`` and the kinds in ``exclude``) add to the
    current along each recording: a list of (N, n) [A], one per Dataset of ``datas``.

    ``extras``: per recording, effects appended to the robot for it only (the payload of a
    loaded run). The model is evaluated as diagnosis does (:func:`urhrc.diagnose.compare.context`).
    """
    from ..diagnose.compare import context
    extras = extras or [()] * len(datas)
    keep = tuple(e for e in robot.effects if e.kind in exclude)
    out = []
    for d, ex in zip(datas, extras):
        full = context(_with(robot, robot.effects, ex), d).i_model
        base = context(_with(robot, keep, ex), d).i_model
        out.append(np.asarray(full - base))
    return out


@dataclasses.dataclass
class EffectsFit:
    """The nominal model's effects refitted on the residual (:func:`fit_effects`).

    Attributes:
      effects: the effects, in the given order, with the refitted parameters (``memory_friction``
        ones as given: their stage is :func:`fit_memory_friction`).
      rows: one dict per effect: ``kind``, ``joint`` (0-based, -1 all joints), ``action``
        (``"refitted"``, ``"held"``, ``"memory"``), ``why`` (for held ones), ``before`` and
        ``after`` (parameters), ``se`` (standard errors of the refitted ones, from the
        Gauss-Newton covariance with eq. (23)'s linear terms of the joint free; white noise assumed).
      rms_before, rms_after: (n,) [A] RMS of the residual over the fit recordings with the effects
        at the given / the refitted values.
    """

    effects: tuple
    rows: list
    rms_before: np.ndarray
    rms_after: np.ndarray


def _params(e):
    return {k: float(np.asarray(v)) for k, v in e.params.items()}


def free_params(e) -> tuple:
    """The parameters of effect ``e`` that identification fits: those the kind is linear in and
    those diagnosis searches on a grid; the others (a spring's rest angle) are held as given."""
    t = e.type
    return tuple(n for n in t.param_names if n in t.lin_params or n in (t.grid or {}))


@x64
def residual_rms(robot, effects, datas, extras=None):
    """RMS (n,) [A] over all ``datas`` of the current the model ``robot`` with ``effects``
    (``memory_friction`` left out) does not explain; ``extras`` as in :func:`fit_effects`."""
    from ..diagnose.compare import context
    extras = extras or [()] * len(datas)
    return rms(np.concatenate([context(_with(robot, effects, ex), d).r for d, ex in zip(datas, extras)]))


#: a parameter whose current column is explained to within this fraction by eq. (23)'s terms
#: (a qd + b + S sigmoid, the joint's alpha) is not told apart from the rest of the model
CONFOUNDED = 0.03


def _identifiability(c, ctxs, rs, sigma, p, free, robot):
    """Sensitivity of the effect's current to its free parameters at ``p``: ``(why or None, se)``.

    ``why`` names a parameter the recordings do not excite (zero column), one that eq. (23)'s
    terms of the joint reproduce (:data:`CONFOUNDED`), or free parameters that trade against each
    other (condition number > 1e6); ``se`` the standard errors with those eq. (23) terms free.
    """
    from ..diagnose.candidates import effect_current
    from ..model.dynamics import eq23
    J = list(range(ctxs[0].n)) if c.joint < 0 else [c.joint]
    w = 1.0 / np.asarray(sigma)[J]

    def current(pp):
        e = fx.make(c.kind, c.joint, **pp)
        return np.concatenate([effect_current(e, cx)[:, J] for cx in ctxs]) * w
    cols = []
    for k in free:
        h = 1e-4 * max(abs(p[k]), 1e-2)
        cols.append(((current(dict(p, **{k: p[k] + h})) - current(dict(p, **{k: p[k] - h}))) / (2 * h)).ravel())
    A = np.stack(cols, -1)                                                       # (M |J|, p)
    qd = np.concatenate([cx.qd for cx in ctxs])[:, J]
    fr = robot.friction
    B = []
    for m, j in enumerate(J):                                  # eq. (23)'s linear terms of each joint
        sig = np.asarray(eq23(0.0, 0.0, 1.0, float(fr.alpha[j]), float(fr.nu[j]), qd[:, m], xp=np))
        for col in (qd[:, m], np.ones_like(qd[:, m]), sig):
            z = np.zeros_like(qd)
            z[:, m] = col * w[m]
            B.append(z.ravel())
    B = np.stack(B, -1)
    R = A - B @ np.linalg.lstsq(B, A, rcond=None)[0]
    na, nr = np.linalg.norm(A, axis=0), np.linalg.norm(R, axis=0)
    r = np.concatenate([x[:, J] for x in rs]) * w - current(p)
    s2 = float(np.mean(r ** 2))
    se = dict(zip(free, np.sqrt(np.maximum(np.diag(np.linalg.pinv(R.T @ R)) * s2, 0)).tolist()))
    for k, a_, r_ in zip(free, na, nr):
        if not a_ > 0:
            return f"the fit recordings do not excite its parameter {k}", se
        if r_ < CONFOUNDED * a_:
            return (f"eq. (23) of the joint reproduces its parameter {k}'s effect on these recordings "
                    f"({100 * (1 - r_ / a_):.1f} %)"), se
    Rn = R / np.maximum(nr, 1e-300)
    sv = np.linalg.svd(Rn, compute_uv=False)
    if len(free) > 1 and sv[-1] < 1e-6 * sv[0]:
        return f"its parameters {', '.join(free)} trade against each other on these recordings", se
    return None, se


@x64
def fit_effects(robot, datas, plan=None, extras=None, sweeps: int = 2) -> EffectsFit:
    """Refit ``robot``'s effects on what its rigid body and eq. (23) leave unexplained in ``datas``.

    Each effect planned ``"refit"`` (:func:`effect_plan`) is fitted by diagnosis's fitter
    (:func:`urhrc.diagnose.refit.fit_fixed`: its linear parameters by least squares over the
    search grid of the others, then all of them refined) on the residual of the model with
    every other effect (``memory_friction`` excepted) at its latest values, over all recordings
    together; the parameters a kind has neither linear nor on a grid (a spring's rest angle
    ``q0``) are held at their given values. Several effects: Gauss-Seidel sweeps. An effect
    whose parameters the recordings cannot tell apart (:func:`_identifiability`), or whose
    refit fits worse than its given values, is kept at the given values (``action`` ``"held"``).

    Args:
      robot: the model (re-identified rigid body and eq. (23)) with the effects at their given values.
      datas: the fit recordings (:class:`urhrc.io.Dataset`); ``extras``: per recording, effects
        appended for it only (a loaded run's payload).
      plan: :func:`effect_plan` of ``robot.effects`` (default: computed).
    """
    from ..diagnose.candidates import Candidate, effect_current
    from ..diagnose.compare import context, noise_floor
    from ..diagnose.refit import fit_fixed
    effects = list(robot.effects)
    plan = effect_plan(effects) if plan is None else plan
    extras = extras or [()] * len(datas)
    given = [_params(e) for e in effects]
    rows = [{"kind": e.kind, "joint": int(e.joint), "action": {"refit": "refitted"}.get(a, a), "why": why,
             "before": given[k], "after": given[k], "se": {}} for k, (e, (a, why)) in enumerate(zip(effects, plan))]
    todo = [k for k, (a, _) in enumerate(plan) if a == "refit"]

    rms_before = residual_rms(robot, effects, datas, extras)
    for sweep in range(sweeps if len(todo) > 1 else 1):
        for k in todo:
            if rows[k]["action"] != "refitted":
                continue
            e, t = effects[k], effects[k].type
            others = effects[:k] + effects[k + 1:]
            ctxs = [context(_with(robot, others, ex), d) for d, ex in zip(datas, extras)]
            rs = [cx.r for cx in ctxs]
            sigma = noise_floor(np.concatenate(rs))
            free = list(free_params(e))
            fixed = {n: given[k][n] for n in t.param_names if n not in free}
            c = Candidate(e.kind, e.joint)
            p = {n: float(v) for n, v in fit_fixed(c, ctxs, rs, sigma, fixed).items()}
            why, se = _identifiability(c, ctxs, rs, sigma, p, free, robot)
            J = list(range(ctxs[0].n)) if e.joint < 0 else [e.joint]
            r = np.concatenate([x[:, J] for x in rs])

            def sse(pp):
                ee = fx.make(e.kind, e.joint, **pp)
                return float(np.sum(((r - np.concatenate([effect_current(ee, cx)[:, J] for cx in ctxs]))
                                     / np.asarray(sigma)[J]) ** 2))
            if why is None and sse(p) > sse(given[k]):
                why = "its refit fits the recordings worse than the given values"
            if why is not None:
                rows[k].update(action="held", why=why + "; kept as given", after=given[k], se={})
                effects[k] = fx.make(e.kind, e.joint, **given[k])
                continue
            effects[k] = fx.make(e.kind, e.joint, **p)
            rows[k].update(after=p, se=se)
    return EffectsFit(tuple(effects), rows, rms_before, residual_rms(robot, effects, datas, extras))
