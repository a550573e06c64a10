"""Scoring of a contact flag against labelled events: the one definition (``urhrc detect``'s).

An *episode* is a maximal run of rows with the contact flag set: ``t_start`` = time of its
first row, ``t_end`` = time of the first row after it (the last row's time if it lasts to the
end), ``link`` = the isolated link at its last row (1..n): the link the step has latched for the
episode (the last-joint rule latches the largest link seen, so this is the largest; the
least-squares rule latches the link of the episode's strongest tick).

An *event* is a labelled contact ``(t_start, t_end[, link])`` [s]. It is **detected** when an
episode begins inside ``[t_start - pre, t_end]`` (``pre`` covers the uncertainty of a label's
onset); its **delay** is ``max(0, onset - t_start)`` of the first such episode. An event during
which the flag was already on from an earlier episode counts as missed (a latched detector has
not seen it). **False-alarm time** is the time with the flag on outside every event, as a
fraction of the time outside every event (each row stands for the interval to the next row; the
last row for the median interval). **False episodes**: episodes that overlap no event.
**Isolation accuracy**: among detected events with a labelled link, the fraction whose episode
link equals the label. **Coverage**: the flagged time inside the events as a fraction of the
time inside them (a flag that drops and returns within a push, or comes late, covers less of
it; the admittance of eq. (5) acts only while the flag holds). Pooled over recordings: counts and times summed, delays concatenated
(median and 95th percentile, numpy's linear interpolation).

Two implementations of the same definitions:

* :func:`score_row`: jax, fixed shapes (events as padded arrays, rows padded with a mask),
  traceable and vmappable: what :func:`urhrc.tune.evaluate.evaluate` runs for P candidates x R
  rows in one program; :func:`pool` pools its per-row results.
* :func:`score_events` / :func:`pooled` (numpy, lists of dicts): what ``urhrc detect``, the
  recordings gate and ``urhrc tune --check`` print.

``tests/hrc/test_scoring.py`` checks that both give the same numbers.
"""
from __future__ import annotations

from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

PRE = 0.1  # [s] an episode may begin this long before a labelled onset and still count


class RowScore(NamedTuple):
    """Per-row result of :func:`score_row` (leading batch axes as the inputs').

    Attributes:
      n_events: () int32, labelled events of the row. detected: (E,) bool (padding False).
      delays: (E,) [s], NaN where missed or padding. links: (E,) int32 episode link (0: missed).
      iso_hit, iso_checked: () int32 isolation hits among detected events with a labelled link.
      false_alarm_time: () [s] flagged time outside every event. time_without_event: () [s].
      false_episodes: () int32. contact_time: () [s] flagged time. time: () [s] the row's time.
      event_time: () [s] time inside the events. event_contact_time: () [s] flagged time inside them.
    """

    n_events: Any
    detected: Any
    delays: Any
    links: Any
    iso_hit: Any
    iso_checked: Any
    false_alarm_time: Any
    time_without_event: Any
    false_episodes: Any
    contact_time: Any
    time: Any
    event_time: Any
    event_contact_time: Any


def row_weights(t, mask):
    """(T,) the interval each real row stands for [s] (to the next row; the last real row gets the
    median interval; padding 0). ``t`` (T,) [s], ``mask`` (T,) bool, real rows a prefix."""
    n_real = jnp.sum(mask)
    dt = jnp.diff(t)
    real_dt = mask[1:] & mask[:-1]
    med = jnp.nanmedian(jnp.where(real_dt, dt, jnp.nan))
    med = jnp.where(jnp.isfinite(med), med, 0.0)
    idx = jnp.arange(t.shape[0])
    w = jnp.concatenate([dt, jnp.zeros((1,), t.dtype)])
    w = jnp.where(idx == n_real - 1, med, w)
    return jnp.where(mask & (n_real >= 2), w, 0.0)


def score_row(t, mask, contact, link, ev_start, ev_end, ev_link, ev_valid, pre: float = PRE,
              weights=None) -> RowScore:
    """The metrics of one row (see the module docstring), traceable.

    Args:
      t: (T,) [s]. mask: (T,) bool, the real rows (a prefix; padding after them is ignored).
      contact: (T,) bool detector flag. link: (T,) int isolated link (1..n, 0: none).
      ev_start, ev_end: (E,) [s] labelled events. ev_link: (E,) int (0: no label).
      ev_valid: (E,) bool (False: padding). pre: [s].
      weights: (T,) :func:`row_weights` of ``(t, mask)`` (computed if None; pass it to share it).

    Returns:
      :class:`RowScore`.
    """
    T = t.shape[0]
    dtype = t.dtype
    w = row_weights(t, mask) if weights is None else weights
    c = jnp.asarray(contact, bool) & mask
    lk = jnp.where(c, jnp.asarray(link, jnp.int32), 0)
    idx = jnp.arange(T)
    n_real = jnp.sum(mask)
    t_last = t[jnp.maximum(n_real - 1, 0)]
    onset = c & ~jnp.concatenate([jnp.zeros((1,), bool), c[:-1]])
    # the episode that begins at k ends at the first row j >= k with the flag off (t_end = t[j]; the
    # last real row's time when it lasts to the end)
    off_idx = jax.lax.cummin(jnp.where(c, T, idx), reverse=True)
    t_end = jnp.where(off_idx < n_real, t[jnp.minimum(off_idx, T - 1)], t_last)

    # the link at the episode's last row, carried back to its first row (a reverse scan that restarts
    # off contact)
    def back(carry, x):
        m, nxt = carry
        ck, lkk = x
        m = jnp.where(ck, jnp.where(nxt, m, lkk), 0)
        return (m, ck), m
    _, ep_link = jax.lax.scan(back, (jnp.zeros((), jnp.int32), jnp.zeros((), bool)), (c, lk), reverse=True)
    # events: the first episode that begins in [t_start - pre, t_end]
    a, b = ev_start[:, None], ev_end[:, None]
    win = onset[None, :] & (t[None, :] >= a - pre) & (t[None, :] <= b) & ev_valid[:, None]   # (E, T)
    found = jnp.any(win, axis=1)
    k = jnp.argmax(win, axis=1)
    delays = jnp.where(found, jnp.maximum(0.0, t[k] - ev_start), jnp.nan).astype(dtype)
    links = jnp.where(found, ep_link[k], 0)
    checked = found & (ev_link > 0)
    iso_hit = jnp.sum(checked & (links == ev_link)).astype(jnp.int32)
    # false-alarm time and false episodes
    inside = jnp.any((t[None, :] >= a) & (t[None, :] < b) & ev_valid[:, None], axis=0)
    overl = jnp.any((t[None, :] < b) & (t_end[None, :] > a) & ev_valid[:, None], axis=0)
    return RowScore(n_events=jnp.sum(ev_valid).astype(jnp.int32), detected=found, delays=delays,
                    links=links.astype(jnp.int32), iso_hit=iso_hit,
                    iso_checked=jnp.sum(checked).astype(jnp.int32),
                    false_alarm_time=jnp.sum(jnp.where(c & ~inside, w, 0.0)),
                    time_without_event=jnp.sum(jnp.where(~inside, w, 0.0)),
                    false_episodes=jnp.sum(onset & ~overl).astype(jnp.int32),
                    contact_time=jnp.sum(jnp.where(c, w, 0.0)), time=jnp.sum(w),
                    event_time=jnp.sum(jnp.where(inside, w, 0.0)),
                    event_contact_time=jnp.sum(jnp.where(c & inside, w, 0.0)))


class Pooled(NamedTuple):
    """:func:`pool` of :class:`RowScore` over the row axis (the last batch axis).

    Attributes (leading batch axes of the input less the row axis):
      n_events, detections: int32. detection_rate: NaN without events. delay_median_s,
      delay_p95_s: [s] NaN without detections. false_alarm_fraction: (0 without event-free time).
      false_alarm_time_s, time_without_event_s: [s]. false_episodes: int32.
      isolation_accuracy: NaN when no detected event has a labelled link. isolation_checked: int32.
      coverage: flagged time inside the events / time inside them (NaN without events): how much of
        a contact the flag holds (the admittance of eq. (5) acts only while it does).
    """

    n_events: Any
    detections: Any
    detection_rate: Any
    delay_median_s: Any
    delay_p95_s: Any
    false_alarm_fraction: Any
    false_alarm_time_s: Any
    time_without_event_s: Any
    false_episodes: Any
    isolation_accuracy: Any
    isolation_checked: Any
    coverage: Any


def pool(s: RowScore) -> Pooled:
    """Pool per-row scores over their last batch axis (rows): ``s`` fields (..., R[, E])."""
    n_ev = jnp.sum(s.n_events, -1)
    det = jnp.sum(jnp.sum(s.detected, -1), -1).astype(jnp.int32)
    d = s.delays.reshape(s.delays.shape[:-2] + (-1,))
    fa = jnp.sum(s.false_alarm_time, -1)
    free = jnp.sum(s.time_without_event, -1)
    chk = jnp.sum(s.iso_checked, -1)
    hit = jnp.sum(s.iso_hit, -1)
    nan = jnp.asarray(jnp.nan, fa.dtype)
    evt, evc = jnp.sum(s.event_time, -1), jnp.sum(s.event_contact_time, -1)
    return Pooled(n_events=n_ev, detections=det, detection_rate=jnp.where(n_ev > 0, det / jnp.maximum(n_ev, 1), nan),
                  delay_median_s=jnp.nanmedian(d, -1), delay_p95_s=jnp.nanpercentile(d, 95.0, axis=-1),
                  false_alarm_fraction=jnp.where(free > 0, fa / jnp.where(free > 0, free, 1.0), 0.0),
                  false_alarm_time_s=fa, time_without_event_s=free,
                  false_episodes=jnp.sum(s.false_episodes, -1).astype(jnp.int32),
                  isolation_accuracy=jnp.where(chk > 0, hit / jnp.maximum(chk, 1), nan), isolation_checked=chk,
                  coverage=jnp.where(evt > 0, evc / jnp.where(evt > 0, evt, 1.0), nan))


# ------------------------------------------------------------------ numpy: lists of episodes and events
def episodes(t, contact, link=None) -> list[dict]:
    """Episodes of ``contact`` (N,) bool over ``t`` (N,) [s]; ``link`` (N,) int (1..n, 0: none)."""
    t = np.asarray(t, float)
    c = np.asarray(contact, bool)
    lk = np.zeros(len(t), int) if link is None else np.asarray(link, int)
    d = np.diff(np.concatenate([[0], c.astype(np.int8), [0]]))
    starts, ends = np.flatnonzero(d == 1), np.flatnonzero(d == -1)
    out = []
    for a, b in zip(starts, ends):
        out.append({"t_start": float(t[a]), "t_end": float(t[b] if b < len(t) else t[-1]),
                    "link": int(lk[b - 1]) if b > a else 0})
    return out


def row_durations(t) -> np.ndarray:
    """(N,) the interval each row stands for [s]: to the next row; the last row gets the median."""
    t = np.asarray(t, float)
    if len(t) < 2:
        return np.zeros(len(t))
    dt = np.diff(t)
    return np.concatenate([dt, [np.median(dt)]])


def in_events(t, events) -> np.ndarray:
    """(N,) bool: the row's time lies inside some event ``[t_start, t_end)``."""
    t = np.asarray(t, float)
    m = np.zeros(len(t), bool)
    for ev in events:
        m |= (t >= ev["t_start"]) & (t < ev["t_end"])
    return m


def score_events(t, contact, link, events: list[dict], pre: float = PRE) -> dict:
    """Metrics of one recording (see the module docstring).

    Args:
      t: (N,) [s]. contact: (N,) bool. link: (N,) int. events: list of dicts with
        ``t_start``, ``t_end`` [s] and optionally ``link`` (1..n).
      pre: [s] how early an episode may begin and still detect an event.

    Returns:
      dict: ``n_events``, ``detections``, ``misses``, ``detection_rate`` (None without events),
      ``delays_s`` (per event, None if missed), ``delay_max_s``, ``delay_median_s``, ``delay_p95_s``,
      ``false_alarm_time_s``, ``time_without_event_s``, ``false_alarm_fraction``,
      ``false_episodes`` (episodes that overlap no event), ``isolation_accuracy`` (None if no
      detected event has a link), ``isolated_links``, ``contact_fraction``, ``coverage`` (flagged
      time inside the events / time inside them; None without events) with ``event_time_s`` and
      ``event_contact_time_s``.
    """
    t = np.asarray(t, float)
    c = np.asarray(contact, bool)
    eps = episodes(t, c, link)
    w = row_durations(t)
    inside = in_events(t, events)
    delays, links_found, hits = [], [], []
    for ev in events:
        a, b = ev["t_start"], ev["t_end"]
        first = next((e for e in eps if a - pre <= e["t_start"] <= b), None)
        if first is None:
            delays.append(None)
            links_found.append(None)
            continue
        delays.append(max(0.0, first["t_start"] - a))
        links_found.append(first["link"])
        if ev.get("link") is not None:
            hits.append(int(first["link"]) == int(ev["link"]))
    det = [d for d in delays if d is not None]
    free_time = float(np.sum(w[~inside]))
    fa_time = float(np.sum(w[c & ~inside]))
    overlaps = lambda e: any(e["t_start"] < ev["t_end"] and e["t_end"] > ev["t_start"] for ev in events)  # noqa: E731
    return {
        "n_events": len(events),
        "detections": len(det),
        "misses": len(events) - len(det),
        "detection_rate": (len(det) / len(events)) if events else None,
        "delays_s": delays,
        "delay_max_s": max(det) if det else None,
        "delay_median_s": float(np.median(det)) if det else None,
        "delay_p95_s": float(np.percentile(det, 95)) if det else None,
        "false_alarm_time_s": fa_time,
        "time_without_event_s": free_time,
        "false_alarm_fraction": fa_time / free_time if free_time > 0 else 0.0,
        "false_episodes": sum(1 for e in eps if not overlaps(e)),
        "isolation_accuracy": (sum(hits) / len(hits)) if hits else None,
        "isolation_checked": len(hits),
        "isolated_links": links_found,
        "contact_fraction": float(np.sum(w[c]) / np.sum(w)) if np.sum(w) > 0 else 0.0,
        "coverage": float(np.sum(w[c & inside]) / np.sum(w[inside])) if np.sum(w[inside]) > 0 else None,
        "event_time_s": float(np.sum(w[inside])), "event_contact_time_s": float(np.sum(w[c & inside])),
    }


def pooled(results: list[dict]) -> dict:
    """Metrics over several recordings (sums of counts and times; delays concatenated)."""
    n_ev = sum(r["n_events"] for r in results)
    dets = sum(r["detections"] for r in results)
    delays = [d for r in results for d in r["delays_s"]]
    det = [d for d in delays if d is not None]
    free = sum(r["time_without_event_s"] for r in results)
    fa = sum(r["false_alarm_time_s"] for r in results)
    n_iso = sum(r["isolation_checked"] for r in results)
    ok_iso = sum(r["isolation_accuracy"] * r["isolation_checked"] for r in results if r["isolation_checked"])
    evt = sum(r["event_time_s"] for r in results)
    evc = sum(r["event_contact_time_s"] for r in results)
    return {
        "n_events": n_ev, "detections": dets, "misses": n_ev - dets,
        "detection_rate": dets / n_ev if n_ev else None, "delays_s": delays,
        "delay_max_s": max(det) if det else None, "delay_median_s": float(np.median(det)) if det else None,
        "delay_p95_s": float(np.percentile(det, 95)) if det else None,
        "false_alarm_time_s": fa, "time_without_event_s": free,
        "false_alarm_fraction": fa / free if free > 0 else 0.0,
        "false_episodes": sum(r["false_episodes"] for r in results),
        "isolation_accuracy": ok_iso / n_iso if n_iso else None, "isolation_checked": n_iso,
        "coverage": evc / evt if evt > 0 else None, "event_time_s": evt, "event_contact_time_s": evc,
    }


def check_bars(metrics: dict, min_detection: float | None, max_false: float | None) -> list[str]:
    """The bars ``metrics`` misses, as lines (empty: all met)."""
    out = []
    if min_detection is not None:
        rate = metrics["detection_rate"]
        if rate is None or rate < min_detection:
            out.append(f"detection rate {rate if rate is None else round(rate, 4)} < --min-detection {min_detection:g}")
    if max_false is not None and metrics["false_alarm_fraction"] > max_false:
        out.append(f"false-alarm fraction {metrics['false_alarm_fraction']:.4f} > --max-false {max_false:g}")
    return out
