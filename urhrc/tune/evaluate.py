"""The exact evaluator: P candidate gain sets scored over R rows in one jitted program.

:func:`evaluate` runs the hard HRC step (:func:`urhrc.hrc.gains.build_step`, the one ``urhrc
export`` compiles and ``urhrc detect`` replays; no surrogate) for every candidate on every row,
and scores its contact flag with :mod:`urhrc.hrc.scoring`, the definitions ``urhrc detect``
prints. Each row is a recording (real or simulated): initialised on its first tick (tare on that
tick's wrench when ``ft_bias`` is null, like ``urhrc run`` and ``urhrc detect``), updated on the
others.

The program: the candidate-free terms of every tick (``M qd``, ``beta`` of eq. (3) with the
model's stateless effects, ``tau_e``, the load ``K i``, and for the admittance figures ``p``,
``J_p``, its damped pseudoinverse and ``J_w``; ``vmap`` over R and T, once for all candidates, in
blocks of ticks when R x T exceeds :data:`TERM_ROW_TICKS`); then a ``lax.scan`` over time whose
carry holds every candidate x row (``vmap`` over P x R inside the scan): the input checks, the
residual recursion, stateful effects (friction with memory, backlash), the detector and the admittance law of eq. (5) with its limits; then the scoring.

The admittance figures of a replay are those of the **commanded** motion (the rows are replayed
open loop, as ``urhrc detect`` does; a closed-loop rollout is :func:`urhrc.tune.closed_loop`):

* ``polish_speed_rms_mm_s`` / ``polish_speed_max_mm_s``: ``||J_p qd_cmd||`` [mm/s] on polishing
  ticks of holding rows outside every event (the end effector should not move);
* ``reorient_deg_per_s``: the median of ``||J_w qd_cmd||`` [deg/s] over the ticks of the events
  marked ``push`` on holding rows (a push should reorient the part).

Examples:
  >>> rows = rows_from_recordings([dataset_arrays(ds)], [events])
  >>> batch = stack_gains([g0, g1, g2])                      # HRCParams, leading axis P = 3
  >>> m = evaluate(model, batch, rows, rate=500.0)
  >>> m.detection_rate, m.false_alarm_fraction                # (3,) each
"""
from __future__ import annotations

from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ..hrc import Measurement
from ..hrc.admittance import damped_pinv, deadzone_residual, limit_positions, uniform_scale
from ..hrc import replay
from ..hrc.gains import build_step, step_params, validate
from ..hrc.isolation import episode_link, link_frames, link_points
from ..hrc.scoring import PRE, pool, row_weights, score_row
from ..hrc.step import OK, step_kinematics
from ..model.small import mv
from ..model.store import model_hash

__all__ = ["Rows", "Metrics", "evaluate", "evaluator", "stack_gains", "rows_from_recordings"]


class Rows(NamedTuple):
    """R rows to score, padded to T ticks and E events (a pytree; every field has the leading R axis).

    Attributes:
      t: (R, T) time [s] (increasing; padding continues it).
      q, qd, current: (R, T, n) [rad, rad/s, A]. wrench: (R, T, 6) raw F/T [N, N m] (zeros: none).
      mask: (R, T) bool, real ticks (a prefix of each row; padding is scanned and not scored).
      ev_start, ev_end: (R, E) labelled contacts [s] (padding: anything, with ``ev_valid`` False).
      ev_link: (R, E) int32 labelled link (1..n; 0: none). ev_valid: (R, E) bool.
      ev_push: (R, E) bool, the event is a push whose reorientation is scored.
      polishing: (R, T) bool, a polishing wrench is on. hold: (R,) bool, the row holds a pose.
    """

    t: Any
    q: Any
    qd: Any
    current: Any
    wrench: Any
    mask: Any
    ev_start: Any
    ev_end: Any
    ev_link: Any
    ev_valid: Any
    ev_push: Any
    polishing: Any
    hold: Any


class Metrics(NamedTuple):
    """Per candidate (leading axis P), as ``urhrc detect`` scores them (:mod:`urhrc.hrc.scoring`).

    Attributes:
      detection_rate: (P,) detected / labelled events (NaN without events).
      delay_median_s, delay_p95_s: (P,) [s] over detected events (NaN without).
      false_alarm_fraction: (P,) flagged time outside every event / time outside every event.
      false_episodes: (P,) int32, episodes overlapping no event.
      isolation_accuracy: (P,) over detected events with a labelled link (NaN without).
      polish_speed_rms_mm_s, polish_speed_max_mm_s: (P,) [mm/s] commanded end-effector speed on
        polishing ticks of holding rows outside events (NaN without such ticks).
      reorient_deg_per_s: (P,) median commanded flange rotation speed in pushes [deg/s] (NaN without).
      detections: (P,) int32. n_events: (P,) int32 (the same for all).
      false_alarm_time_s: (P, R) [s] per row. time_without_event_s: (P, R) [s] per row.
      delays_s: (P, R, E) [s] per event, NaN where missed or padding.
      event_links: (P, R, E) int32 the isolated link of the episode that detected each event (0:
        missed or padding; compare with ``rows.ev_link`` for isolation per link).
      row_false_episodes: (P, R) int32 false episodes per row.
      coverage: (P,) flagged time inside the events / time inside them (NaN without events).
      event_time_s, event_contact_time_s: (P, R) [s] per row: time inside the events, flagged time
        inside them.
    """

    detection_rate: Any
    delay_median_s: Any
    delay_p95_s: Any
    false_alarm_fraction: Any
    false_episodes: Any
    isolation_accuracy: Any
    polish_speed_rms_mm_s: Any
    polish_speed_max_mm_s: Any
    reorient_deg_per_s: Any
    detections: Any
    n_events: Any
    false_alarm_time_s: Any
    time_without_event_s: Any
    delays_s: Any
    event_links: Any = None
    row_false_episodes: Any = None
    coverage: Any = None
    event_time_s: Any = None
    event_contact_time_s: Any = None


def stack_gains(gains_list, n: int = 6):
    """:class:`~urhrc.hrc.step.HRCParams` with a leading axis P from P gains dicts (the one mapping,
    :func:`urhrc.hrc.gains.step_params`)."""
    ps = [step_params(g, n) for g in gains_list]
    return jax.tree_util.tree_map(lambda *x: jnp.stack([jnp.asarray(v) for v in x]), *ps)


def rows_from_recordings(recordings, events=None, *, polishing=None, hold=None, push=None, dtype=None,
                         n_ticks: int | None = None, n_events: int | None = None) -> Rows:
    """:class:`Rows` from recordings as ``urhrc detect`` reads them.

    Args:
      recordings: list of dicts with ``t`` (N,), ``q``, ``qd``, ``current`` (N, n) and optionally
        ``wrench`` (N, 6) (:func:`urhrc.detect.core.dataset_arrays`).
      events: per recording a list of ``{"t_start", "t_end"[, "link"]}`` (:func:`urhrc.io.events.read_events`);
        None: none.
      polishing: per recording (N,) bool or None. hold: (R,) bool (default: a row holds when it
        never moves faster than 0.005 rad/s). push: per recording (E_r,) bool (default: every event).
      dtype: float dtype (default: float64 when x64 is on). n_ticks, n_events: pad to at least these.

    Padding repeats a row's last tick with time going on at its median step (the scan is causal).
    """
    dtype = jnp.zeros(()).dtype if dtype is None else np.dtype(dtype)
    R = len(recordings)
    events = [[] for _ in range(R)] if events is None else events
    T = max([len(r["t"]) for r in recordings] + [n_ticks or 0])
    E = max([len(e) for e in events] + [n_events or 0, 1])
    n = np.asarray(recordings[0]["q"]).shape[1]
    out = {k: [] for k in Rows._fields}
    for i, rec in enumerate(recordings):
        t = np.asarray(rec["t"], float)
        N = len(t)
        dt = float(np.median(np.diff(t))) if N > 1 else 0.002
        pad = T - N
        tt = np.concatenate([t, t[-1] + dt * np.arange(1, pad + 1)])
        rep = lambda x: np.concatenate([np.asarray(x, float), np.repeat(np.asarray(x, float)[-1:], pad, 0)])  # noqa: E731
        w = rec.get("wrench")
        out["t"].append(tt)
        for k in ("q", "qd", "current"):
            out[k].append(rep(rec[k]))
        out["wrench"].append(rep(np.zeros((N, 6)) if w is None else w))
        out["mask"].append(np.arange(T) < N)
        ev = events[i]
        m = len(ev)
        out["ev_start"].append(np.array([e["t_start"] for e in ev] + [0.0] * (E - m), float))
        out["ev_end"].append(np.array([e["t_end"] for e in ev] + [0.0] * (E - m), float))
        out["ev_link"].append(np.array([int(e.get("link") or 0) for e in ev] + [0] * (E - m), np.int32))
        out["ev_valid"].append(np.arange(E) < m)
        pu = np.ones(m, bool) if push is None else np.asarray(push[i], bool)
        out["ev_push"].append(np.concatenate([pu, np.zeros(E - m, bool)]))
        pol = np.zeros(N, bool) if polishing is None or polishing[i] is None else np.asarray(polishing[i], bool)
        out["polishing"].append(np.concatenate([pol, np.zeros(pad, bool)]))
        out["hold"].append(bool(np.abs(np.asarray(rec["qd"])).max() < 0.005) if hold is None else bool(hold[i]))
    f = {k: np.stack(v) for k, v in out.items()}
    fl = ("t", "q", "qd", "current", "wrench", "ev_start", "ev_end")
    return Rows(**{k: jnp.asarray(v, dtype) if k in fl else jnp.asarray(v) for k, v in f.items()})


def evaluator(model, rate: float, base: dict | None = None, *, pre: float = PRE, admittance: bool = True):
    """The jitted ``f(gains_batch, rows) -> Metrics`` of :func:`evaluate` for this model, rate and
    step structure (build it once, call it for every population)."""
    g0 = validate(dict(base or {}), model.n)
    step = build_step(model, g0, rate)
    robot = step.robot
    has_bias = g0["ft_bias"] is not None
    s = replay.structure(robot, g0, rate)
    # least-squares isolation: only each episode's final link is scored, the fit of its last peak
    # tick; the scan tracks the peaks ("peak": no fit, no link frames per tick) and, per event, the
    # e and q of the episode that detects it; one fit per candidate x row x event after the scan
    deferred = s.isolation == "least_squares"
    if deferred:
        s = s._replace(isolation="peak")
    dt_nom = s.dt_nom
    ft0 = step.params.ft
    adm0 = step.params.admittance
    p_d_fixed = g0["p_d"]

    def run(gains_batch, rows: Rows) -> Metrics:
        dt_ = rows.q.dtype
        valid = jnp.ones((), bool)
        z_fx = jax.vmap(lambda q, qd, t: step.init(q, qd, t0=t).residual.effects)(rows.q[:, 0], rows.qd[:, 0], rows.t[:, 0])

        # 1. candidate-free terms of every tick (the F/T calibration and damping are the base gains')
        def tick(tk, qk, qdk, ik, wk, mk, bias, fx0):
            m = Measurement(t=tk, q=qk, qd=qdk, current=ik, wrench=wk, wrench_valid=valid)
            x, (qk, Jf, Tf) = replay.tick_terms(robot, m, dt_, ft0, bias, fx0, s)
            if deferred:                    # the recorded time (x["t"] is sanitised) and mask, as score_row's
                x.update(traw=tk, mask=mk)
            if admittance:
                Jp = Jf[:3]
                Jpinv, _ = damped_pinv(Jp, jnp.asarray(adm0.w0, dt_), jnp.asarray(adm0.lam_max, dt_))
                x.update(q=qk, pos=Tf[:3, 3], Jp=Jp, Jpinv=Jpinv, Jw=Jf[3:])
            return x

        def row_terms(bias, fx0, t, q, qd, i, w, mk):        # one row's ticks (B,): their candidate-free terms
            return jax.vmap(lambda *a: tick(*a, bias, fx0))(t, q, qd, i, w, mk)

        def terms_of(bias, raw_b):       # raw_b: (R, B, ...) -> the terms (B, R, ...)
            return jax.tree_util.tree_map(lambda v: jnp.swapaxes(v, 0, 1), jax.vmap(row_terms)(bias, z_fx, *raw_b))

        # each row's tare (its first tick's wrench where ft_bias is null, as the exported step's init)
        bias = jax.vmap(lambda t, q, qd, w: step.init(q[0], qd[0], t0=t[0],
                                                      wrench=None if has_bias else w[0][None, :]).ft_bias)(
            rows.t, rows.q, rows.qd, rows.wrench)                                              # (R, 6)
        # the terms of all ticks at once when R x T fits TERM_ROW_TICKS, else in blocks of B ticks,
        # each followed by its scan (the intermediates -- M, the Jacobians, the link rotations --
        # are ~2 kB a row-tick: all of 4096 rows x 10 s x 500 Hz at once was 42 GB on a GPU)
        R_, Tm = int(rows.q.shape[0]), int(rows.q.shape[1]) - 1
        B = max(1, min(Tm, TERM_ROW_TICKS // max(R_, 1)))
        nb = -(-Tm // B)
        raw = tuple(v[:, 1:] for v in (rows.t, rows.q, rows.qd, rows.current, rows.wrench, rows.mask))  # (R, T-1, ...)

        # 2. one scan over time; the carry holds every candidate x row
        def init(params, t, q, qd, w):
            st = step.init(q[0], qd[0], t0=t[0], wrench=None if has_bias else w[0][None, :], params=params)
            return (st.residual.r, st.residual.p, st.t, st.residual.effects, st.detection, st.qd_cmd)

        carry0 = jax.vmap(lambda p: jax.vmap(lambda *a: init(p, *a))(rows.t, rows.q, rows.qd, rows.wrench))(gains_batch)
        n, E = robot.n, rows.ev_start.shape[1]
        if deferred:        # + (e, q at the episode's last peak, per event: state, its e and q, the last flag)
            P0 = jax.tree_util.tree_leaves(gains_batch)[0].shape[0]
            z = lambda *sh, d=dt_: jnp.zeros((P0, R_) + sh, d)  # noqa: E731
            carry0 = carry0 + (z(n), z(n), z(E, d=jnp.int32), z(E, n), z(E, n), z(d=bool))

        def one(params, c, x, pd, ev):
            c, qd_prev, lk = c[:5], c[5], c[6:]
            if deferred:
                c, reason, (take, e) = replay.tick_update(robot, c, x, params, valid, s)
                e_pk, q_pk, st, se, sq, prev = lk
                e_pk = jnp.where(take, e, e_pk)
                q_pk = jnp.where(take, x["q"], q_pk)
                # the event's detecting episode, as score_row finds it: the first episode that begins
                # in [t_start - pre, t_end]; its e and q follow the peak until the episode ends
                cc = c[4].contact & x["mask"]
                ev_s, ev_e, ev_v = ev
                tt = x["traw"]
                win = (cc & ~prev) & (tt >= ev_s - pre) & (tt <= ev_e) & ev_v                   # (E,)
                st = jnp.where((st == 0) & win, 1, jnp.where((st == 1) & ~cc, 2, st)).astype(jnp.int32)
                cp = (st == 1)[:, None]
                lk = (e_pk, q_pk, st, jnp.where(cp, e_pk[None], se), jnp.where(cp, q_pk[None], sq), cc)
            else:
                c, reason = replay.tick_update(robot, c, x, params, valid, s)
            ok = reason == OK
            r, det = c[0], c[4]
            y = dict(contact=det.contact, link=det.link)
            if admittance:
                a = params.admittance
                r_used = deadzone_residual(r, a.r_th, "hard")
                z = a.kr * r_used
                qd = mv(x["Jpinv"], a.kp * (pd - x["pos"])) + z - mv(x["Jpinv"], mv(x["Jp"], z))
                qd = limit_positions(qd, x["q"], jnp.asarray(robot.q_min, dt_), jnp.asarray(robot.q_max, dt_), dt_nom)
                qd, _ = uniform_scale(qd, qd_prev, jnp.asarray(robot.qd_max, dt_), jnp.asarray(robot.qdd_max, dt_), dt_nom)
                qd = jnp.where(ok, qd, 0.0)
                y.update(v=jnp.sqrt(jnp.sum(mv(x["Jp"], qd) ** 2)), w=jnp.sqrt(jnp.sum(mv(x["Jw"], qd) ** 2)))
                qd_prev = qd
            return c + (qd_prev,) + tuple(lk), y

        # the candidate axis outside, rows inside; the tick's terms are shared by the candidates
        both = jax.vmap(jax.vmap(one, in_axes=(None, 0, 0, 0, 0)), in_axes=(0, 0, None, None, None))
        evw = (rows.ev_start, rows.ev_end, rows.ev_valid)
        if p_d_fixed is None:                # hold the pose of the row's first tick (as the exported step)
            pd = jax.vmap(lambda q, qd: step_kinematics(robot, q, qd)[4][:3, 3])(rows.q[:, 0], rows.qd[:, 0])
        else:
            pd = jnp.broadcast_to(jnp.asarray(p_d_fixed, dt_), (rows.q.shape[0], 3))

        def body(c, x):
            return both(gains_batch, c, x, pd, evw)

        if nb == 1:
            cN, ys = jax.lax.scan(body, carry0, terms_of(bias, raw))                                # (T-1, P, R)
        else:
            def blocks(v):               # (R, T-1, ...) -> (nb, R, B, ...), the last block padded by repetition
                v = jnp.concatenate([v, jnp.repeat(v[:, -1:], nb * B - Tm, 1)], 1)
                return jnp.swapaxes(v.reshape((R_, nb, B) + v.shape[2:]), 0, 1)
            cN, ys = jax.lax.scan(lambda c, raw_b: jax.lax.scan(body, c, terms_of(bias, raw_b)), carry0,
                                  tuple(blocks(v) for v in raw))                                  # (nb, B, P, R)
            ys = jax.tree_util.tree_map(lambda v: v.reshape((nb * B,) + v.shape[2:])[:Tm], ys)   # (T-1, P, R)
        ys = jax.tree_util.tree_map(lambda v: jnp.moveaxis(v, 0, -1), ys)                        # (P, R, T-1)
        first = lambda v, fill: jnp.concatenate([jnp.full(v.shape[:-1] + (1,), fill, v.dtype), v], -1)  # noqa: E731
        contact, link = first(ys["contact"], False), first(ys["link"], 0)

        # 3. scoring (urhrc detect's definitions)
        wts = jax.vmap(row_weights)(rows.t, rows.mask)
        sc_row = lambda c, lk, t, m, a, b, el, ev, w: score_row(t, m, c, lk, a, b, el, ev, pre, w)  # noqa: E731
        per = jax.vmap(jax.vmap(sc_row), in_axes=(0, 0) + (None,) * 7)(
            contact, link, rows.t, rows.mask, rows.ev_start, rows.ev_end, rows.ev_link, rows.ev_valid, wts)
        if deferred:        # each detected event's link: one fit of its episode's last peak
            _, _, st, se, sq, _ = cN[6:]                    # the slots one() carries after qd_prev
            pts = link_points(robot)

            def links_of(params, se_, sq_):             # (R, E, n) -> (R, E)
                d = params.detection
                f = lambda e, q: episode_link(link_frames(robot, q), e, pts, d.iso_sigma, d.iso_tol)  # noqa: E731
                return jax.vmap(jax.vmap(f))(se_, sq_)
            lks = jnp.where(per.detected & (st >= 1), jax.vmap(links_of)(gains_batch, se, sq), 0).astype(jnp.int32)
            checked = per.detected & (rows.ev_link > 0)[None]
            per = per._replace(links=lks, iso_hit=jnp.sum(checked & (lks == rows.ev_link[None]), -1).astype(jnp.int32))
        pooled = pool(per)
        nan = jnp.asarray(jnp.nan, dt_)
        if admittance:
            inside = jnp.any((rows.t[:, None, :] >= rows.ev_start[..., None]) & (rows.t[:, None, :] < rows.ev_end[..., None])
                             & rows.ev_valid[..., None], axis=1)                                     # (R, T)
            pushing = jnp.any((rows.t[:, None, :] >= rows.ev_start[..., None]) & (rows.t[:, None, :] < rows.ev_end[..., None])
                              & (rows.ev_valid & rows.ev_push)[..., None], axis=1)
            hold = rows.hold[:, None]
            pol = (rows.polishing & hold & ~inside & rows.mask)[:, 1:]
            push = (pushing & hold & rows.mask)[:, 1:]
            v = ys["v"] * 1e3
            cnt = jnp.sum(pol)
            rms = jnp.where(cnt > 0, jnp.sqrt(jnp.sum(jnp.where(pol, v * v, 0.0), (-2, -1)) / jnp.maximum(cnt, 1)), nan)
            vmax = jnp.where(cnt > 0, jnp.max(jnp.where(pol, v, 0.0), (-2, -1)), nan)
            wdeg = jnp.where(push, jnp.degrees(ys["w"]), jnp.nan).reshape(ys["w"].shape[0], -1)
            reo = jnp.nanmedian(wdeg, -1)
        else:
            P = contact.shape[0]
            rms = vmax = reo = jnp.full((P,), jnp.nan, dt_)
        return Metrics(detection_rate=pooled.detection_rate, delay_median_s=pooled.delay_median_s,
                       delay_p95_s=pooled.delay_p95_s, false_alarm_fraction=pooled.false_alarm_fraction,
                       false_episodes=pooled.false_episodes, isolation_accuracy=pooled.isolation_accuracy,
                       polish_speed_rms_mm_s=rms, polish_speed_max_mm_s=vmax, reorient_deg_per_s=reo,
                       detections=pooled.detections, n_events=pooled.n_events,
                       false_alarm_time_s=per.false_alarm_time, time_without_event_s=per.time_without_event,
                       delays_s=per.delays, event_links=per.links, row_false_episodes=per.false_episodes,
                       coverage=pooled.coverage, event_time_s=per.event_time,
                       event_contact_time_s=per.event_contact_time)

    return jax.jit(run)


_EVALUATORS: dict = {}

#: candidate x row x tick products per call of the compiled program (the per-tick outputs of every
#: candidate x row stay on the device until they are scored). A larger batch runs in chunks of candidates, each the same
#: program (the last chunk padded with copies of its last candidate), so the figures do not change.
MAX_CANDIDATE_ROW_TICKS = 150_000_000

#: row x tick products whose candidate-free terms one block computes at once (~2 kB each at the
#: peak: 1e6 is ~2 GB); a longer row x time runs in blocks of ticks (the same figures).
TERM_ROW_TICKS = 1_000_000


def evaluate(model, gains_batch, rows: Rows, *, rate: float, base: dict | None = None, pre: float = PRE,
             admittance: bool = True, max_candidate_row_ticks: int | None = None) -> Metrics:
    """Score P candidate gain sets over R rows with the hard step (see the module docstring).

    Args:
      model: the :class:`urhrc.Robot` the step runs (its effects applied by the residual).
      gains_batch: :class:`~urhrc.hrc.step.HRCParams` with a leading axis P (:func:`stack_gains`),
        or a list of P gains dicts. Every number of the step is per candidate, except the F/T
        calibration and the admittance's damping (``w0``, ``lam_max``), which are the ``base``
        gains' (one set of candidate-free terms per row).
      rows: :class:`Rows` (R rows of T ticks, E events; :func:`rows_from_recordings`).
      rate: control rate [Hz] (the step's nominal period, as ``urhrc detect``'s recording rate).
      base: the gains that fix the step's structure (``method``, ``max_age``, ``max_gap``, tool,
        ``ft_bias``: null tares on each row's first tick); default the paper's.
      pre: [s] how early an episode may begin and still detect an event.
      admittance: also run eq. (5) for the polishing and reorientation figures (else NaN; faster).
      max_candidate_row_ticks: the most P x R x T one call may hold (default
        :data:`MAX_CANDIDATE_ROW_TICKS`): above it the candidates run in equal chunks (the per-tick
        flags of every candidate x row stay on the device until they are scored).

    Returns:
      :class:`Metrics`, arrays with the leading axis P.
    """
    if isinstance(gains_batch, (list, tuple)) and not hasattr(gains_batch, "_fields"):   # not an HRCParams
        gains_batch = stack_gains(gains_batch, model.n)
    g0 = validate(dict(base or {}), model.n)
    key = (model_hash(model), float(rate), repr(sorted(g0.items())), float(pre), bool(admittance))
    f = _EVALUATORS.get(key)
    if f is None:
        f = _EVALUATORS[key] = evaluator(model, rate, base, pre=pre, admittance=admittance)
    dt_ = rows.q.dtype
    gains_batch = jax.tree_util.tree_map(
        lambda x: jnp.asarray(x, dt_) if jnp.issubdtype(jnp.asarray(x).dtype, jnp.floating) else jnp.asarray(x),
        gains_batch)
    return in_chunks(f, gains_batch, rows, max_candidate_row_ticks or MAX_CANDIDATE_ROW_TICKS)


def in_chunks(f, gains_batch, rows: Rows, budget: int):
    """``f(gains_batch, rows)`` (a program over P candidates with a leading axis P in and out), in
    equal chunks of at most ``budget // (R T)`` candidates, the last padded with copies of its last
    candidate (one compiled shape); the outputs concatenated along P."""
    P = int(jax.tree_util.tree_leaves(gains_batch)[0].shape[0])
    if int(budget) < 1:
        raise ValueError(f"max_candidate_row_ticks: {budget}; fix: a positive count")
    pc = max(1, int(budget) // max(1, int(rows.q.shape[0]) * int(rows.q.shape[1])))
    if pc >= P:
        return f(gains_batch, rows)
    n = -(-P // pc)
    padded = jax.tree_util.tree_map(
        lambda x: jnp.concatenate([x, jnp.repeat(x[-1:], n * pc - P, 0)]) if n * pc > P else x, gains_batch)
    parts = [f(jax.tree_util.tree_map(lambda x, k=k: x[k * pc:(k + 1) * pc], padded), rows) for k in range(n)]
    return jax.tree_util.tree_map(lambda *a: jnp.concatenate(a)[:P], *parts)
