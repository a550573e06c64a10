"""Exact scores of many candidate gain sets on many recorded rows (the hard detector, no surrogate).

:func:`evaluate` runs P candidates over R rows of one :class:`Rows` group in one jitted program:
the step of :func:`urhrc.detect.core.replay_function` (the one ``urhrc detect`` runs), vmapped
over the rows and over the candidates (only the residual gain G and the detector's parameters
vary per candidate; the step's state-free terms are the rows' alone), then the scores of
:mod:`urhrc.detect.score` on the device:

* an event is **detected** when a contact episode begins in ``[t_start - PRE, t_end]``; its
  **delay** is ``max(0, onset - t_start)`` of the first such onset;
* **false-alarm time**: time flagged outside every event / time outside every event (each row
  stands for the interval to the next row, the last one for the median step);
* **false episodes**: episodes with no row inside an event.

Same numbers as :func:`urhrc.detect.score.score_events` on the flags of ``urhrc detect``
(``tests/tune/test_search.py``). A stand-in with the signature of the evaluator of issue 24
item 1 (``urhrc.tune.evaluate.evaluate``); switching is one import.
"""
from __future__ import annotations

import warnings
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ..detect import core
from ..detect.score import PRE, row_durations


class Rows(NamedTuple):
    """R recordings of one padded length T (a pytree of arrays; ``names`` and ``events`` static).

    Attributes:
      q, qd, current, wrench: (R, T, n) / (R, T, 6) measurements (padded: last row repeated).
      t: (R, T) [s] (padded: going on at the median step).
      w: (R, T) the interval each row stands for [s] (0 on padding).
      inside: (R, T) bool, the row lies inside a labelled or planted event.
      ev_row: (E,) int, the row of each event; ev_win: (E, T) bool, rows whose time lies in
        ``[t_start - PRE, t_end]``; ev_t0: (E,) t_start [s].
    """

    q: Any
    qd: Any
    current: Any
    wrench: Any
    t: Any
    w: Any
    inside: Any
    ev_row: Any
    ev_win: Any
    ev_t0: Any


class Metrics(NamedTuple):
    """Scores per candidate (P,) (pooled over the rows given), as ``urhrc detect`` scores them.

    Attributes:
      n_events: () events. detections: (P,) detected events. detection_rate: (P,).
      delays: (P, E) [s] per event (NaN: missed). delay_median, delay_p95: (P,) [s] (NaN: none).
      false_time, free_time: (P,) flagged time outside events, time outside events [s].
      false_alarm_time: (P,) the fraction. false_episodes: (P,).
      row_false_time: (P, R) flagged time outside events per row [s]; row_free_time: (R,) time
        outside events per row [s]; row_false_alarm_time: (P, R) their ratio.
    """

    n_events: Any
    detections: Any
    detection_rate: Any
    delays: Any
    delay_median: Any
    delay_p95: Any
    false_time: Any
    free_time: Any
    false_alarm_time: Any
    false_episodes: Any
    row_false_time: Any
    row_free_time: Any = None
    row_false_alarm_time: Any = None


def make_rows(arrays: list[dict], events: list[list[dict]], block: int = 1024, dtype=np.float64) -> Rows:
    """A :class:`Rows` group from per-recording arrays (:func:`urhrc.detect.core.dataset_arrays`,
    times from 0 or not) and their events (``t_start``, ``t_end`` [s], in the recording's time)."""
    T = block
    while T < max(len(a["t"]) for a in arrays):
        T *= 2
    cols = {k: [] for k in ("q", "qd", "current", "wrench", "t", "w", "inside")}
    ev_row, ev_win, ev_t0 = [], [], []
    for r, (a, evs) in enumerate(zip(arrays, events)):
        N = len(a["t"])
        p, _ = core.padded({k: np.asarray(v) for k, v in a.items()}, block=T) if N < T else (a, N)
        for k in ("q", "qd", "current", "wrench", "t"):
            cols[k].append(np.asarray(p[k], dtype))
        w = np.zeros(T)
        w[:N] = row_durations(a["t"])
        t = np.asarray(p["t"], float)
        ins = np.zeros(T, bool)
        for ev in evs:
            ins |= (t >= ev["t_start"]) & (t < ev["t_end"])
            win = (t >= ev["t_start"] - PRE) & (t <= ev["t_end"])
            win[N:] = False
            ev_row.append(r)
            ev_win.append(win)
            ev_t0.append(ev["t_start"])
        ins[N:] = False
        cols["w"].append(w)
        cols["inside"].append(ins)
    out = {k: np.stack(v) for k, v in cols.items()}
    E = len(ev_row)
    return Rows(q=out["q"], qd=out["qd"], current=out["current"], wrench=out["wrench"], t=out["t"],
                w=out["w"].astype(dtype), inside=out["inside"], ev_row=np.asarray(ev_row, np.int32).reshape(E),
                ev_win=np.asarray(ev_win, bool).reshape(E, T), ev_t0=np.asarray(ev_t0, dtype).reshape(E))


def score(contact, rows: Rows):
    """Scores of flags ``contact`` (P, R, T) bool on ``rows`` (jittable): a dict of (P, ...) arrays
    (delays (P, E), false_time (P, R), false_episodes (P,))."""
    c = contact & (rows.w > 0)
    prev = jnp.concatenate([jnp.zeros_like(c[..., :1]), c[..., :-1]], -1)
    onset = c & ~prev
    # events: the first onset in the window
    on_ev = onset[:, rows.ev_row, :] & rows.ev_win[None]                 # (P, E, T)
    hit = on_ev.any(-1)
    k = jnp.argmax(on_ev, -1)
    t_on = jnp.take_along_axis(jnp.broadcast_to(rows.t[rows.ev_row][None], on_ev.shape), k[..., None], -1)[..., 0]
    delays = jnp.where(hit, jnp.maximum(t_on - rows.ev_t0[None], 0.0), jnp.nan)
    # false-alarm time
    outside = ~rows.inside & (rows.w > 0)
    false_time = jnp.sum(jnp.where(c & outside[None], rows.w[None], 0.0), -1)          # (P, R)
    # false episodes: episodes with no row inside an event
    T = c.shape[-1]
    ep = jnp.cumsum(onset, -1) * c                                          # episode id per row (0: none)
    touch = jax.vmap(jax.vmap(lambda e, m: jnp.zeros(T + 1, bool).at[e].max(m)))(ep, c & rows.inside[None])
    n_ep = jnp.sum(onset, -1)
    n_touch = jnp.sum(touch[..., 1:], -1)
    return dict(delays=delays, false_time=false_time, free_time=jnp.sum(jnp.where(outside, rows.w, 0.0), -1),
                false_episodes=jnp.sum(n_ep - n_touch, -1))


def pool(parts: list[dict]) -> Metrics:
    """:class:`Metrics` from the :func:`score` dicts of several row groups (same candidates)."""
    delays = jnp.concatenate([p["delays"] for p in parts], -1)
    rft = jnp.concatenate([p["false_time"] for p in parts], -1)
    rfree = jnp.concatenate([p["free_time"] for p in parts], -1)
    free = jnp.sum(rfree)
    E = delays.shape[-1]
    det = jnp.sum(jnp.isfinite(delays), -1)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        med = jnp.nanmedian(delays, -1) if E else jnp.full(rft.shape[:1], jnp.nan)
        p95 = jnp.nanpercentile(delays, 95, axis=-1) if E else jnp.full(rft.shape[:1], jnp.nan)
    ft = jnp.sum(rft, -1)
    return Metrics(n_events=E, detections=det, detection_rate=det / max(E, 1), delays=delays, delay_median=med,
                   delay_p95=p95, false_time=ft, free_time=free, false_alarm_time=ft / jnp.maximum(free, 1e-12),
                   false_episodes=sum(p["false_episodes"] for p in parts), row_false_time=rft,
                   row_free_time=rfree, row_false_alarm_time=rft / jnp.maximum(rfree, 1e-12))


def flags_function(model, gains: dict, rate: float, extra: dict | None = None):
    """``flags(gain (P, n), detection (P-batched DetectionParams), rows) -> contact (P, R, T)``: the
    step of :func:`urhrc.detect.core.replay_function` with G and the detector's parameters per
    candidate (jittable)."""
    run = core.replay_function(model, gains, rate, extra)
    params0 = core.params_for(model, gains, rate, extra)

    def one(gain, det, q, qd, cur, wr, t):
        p = params0._replace(residual=params0.residual._replace(gain=gain.astype(q.dtype)),
                             detection=jax.tree_util.tree_map(lambda x: x.astype(q.dtype), det))
        return run(q, qd, cur, wr, t, p)["contact"]

    over_rows = jax.vmap(one, in_axes=(None, None, 0, 0, 0, 0, 0))
    return jax.vmap(over_rows, in_axes=(0, 0, None, None, None, None, None))


_FLAGS: dict = {}


def evaluate(model, gains_batch, rows, *, rate: float, base: dict | None = None, extra: dict | None = None) -> Metrics:
    """Scores (:class:`Metrics`) of P candidates over the row group(s) ``rows``.

    Args:
      model: :class:`urhrc.Robot` of the step (the recordings' model).
      gains_batch: ``(gain (P, n) [1/s], DetectionParams with a leading P axis)``.
      rows: a :class:`Rows` group or a list of them (scores pooled).
      rate: control rate [Hz]. base: resolved gains giving the step's structure (default the
        paper's); extra: detector keys of the structure (any values: the batch replaces them).
    """
    from ..runtime.export import resolve_gains
    groups = [rows] if isinstance(rows, Rows) else list(rows)
    base = resolve_gains({} if base is None else base, model.n)
    key = (core._structure_key(model, base, rate),)
    f = _FLAGS.get(key)
    if f is None:
        flags = flags_function(model, base, rate, extra)
        f = _FLAGS[key] = jax.jit(lambda g, d, r: score(flags(g, d, r.q, r.qd, r.current, r.wrench, r.t), r))
    gain, det = gains_batch
    return pool([f(gain, det, jax.tree_util.tree_map(jnp.asarray, g)) for g in groups])


def residual_flags(det, r, qd, dt: float):
    """The hard detector alone over residual streams: ``det`` P-batched
    :class:`~urhrc.hrc.detection.DetectionParams`, ``r``, ``qd`` (R, T, n) [N m], [rad/s], ``dt``
    [s]; returns contact (P, R, T) bool (jittable). For streams made without a robot model (tests
    with planted truth); the recorded path is :func:`flags_function`."""
    from ..hrc.detection import detection_init, detection_update
    n = r.shape[-1]

    def one(p, rr, vv):
        def body(s, x):
            s, d = detection_update(s, x[0], x[1], jnp.asarray(dt, rr.dtype), p)
            return s, d.contact
        return jax.lax.scan(body, detection_init(n, rr.dtype), (rr, vv))[1]
    return jax.vmap(jax.vmap(one, in_axes=(None, 0, 0)), in_axes=(0, None, None))(det, r, qd)
