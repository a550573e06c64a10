"""Real recordings in the tuner's replay (``urhrc tune --real RECORDINGS.json``).

The simulated robot is quieter after a contact than a real one (docs/tuning.md), so gains tuned
on simulation alone lower thresholds the real robot crosses. ``--real`` adds the robot's own
contact-free recordings to the loss: each recording of the file (the ``urhrc regress
--recordings`` format, :mod:`urhrc.tune.gate`; its model and the tuned gains) is replayed
through a step of its own model with the same gains, and the surrogate terms ``miss`` and
``false`` of :mod:`urhrc.tune.objective` are computed on it:

* ``false`` on every tick outside a push (after a 0.3 s warm-up): these recordings have no
  contact, so every flag is a false alarm, as ``urhrc detect`` counts it;
* ``miss`` on pushes **planted** into the recordings at rest
  (:func:`urhrc.sim.recordings.plant_push`, drawn by :func:`urhrc.sim.recordings.draw_push`):
  ``pushes`` per recording, a hand push as :data:`urhrc.sim.recordings.HUMAN_PUSH` describes it,
  with its sources (none of them the labelled push recording): force 20-70 N in a uniform
  direction at a uniform point (+-0.3 m) of link 2-6 (the paper's polishing and reorienting
  forces, ISO/TS 15066's hand limit), **rise 0.05-0.20 s** (fast voluntary arm contractions
  peak in ~0.1 s whatever their force, Freund & Buedingen 1978; a deliberate push up to 2x
  slower; the hand-arm filters no slower than ~20 ms, ISO/TS 15066 Annex A), hold 0.3-1.5 s
  (a nudge to a quasi-static push), fall 0.05-0.20 s, 5 % tremor; after the release (the
  procedure by which ``data/gains/ur10e_rest.json`` was chosen, docs/detection_ur10e.md) a held
  friction torque of up to +-0.5 of the static band ``K S / 2`` per joint (time constant
  0.2-1.5 s), a spring-back of 0-30 % of the peak (0.08-0.3 s) and a yield of up to 0.01 rad/s.
  Until 2026-12-22 05:15 UTC the profile was rise 0.15-0.35 s, hold 0.3-0.8 s, fall 0.08-0.2 s:
  slower than a hand, and its delays did not rank the real push's (docs/tuning.md).

Labelled entries of the file (``events``) are **not** used: they are what ``--check`` scores.
Every recording must be at the tuning's control rate (within 5 %).
"""
from __future__ import annotations

import types
import warnings
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ..sim.recordings import draw_push, plant_push
from .. import io
from ..detect import core
from ..hrc import Measurement, ft_calibration
from ..model.kinematics import flange_pose
from ..model.robot import static_band
from ..model.store import resolve_model
from .objective import ReplayData, TickWeights, counts_of, tuning_step, term_sums, WEIGHTS
from .gains import params_from_theta


class RealData(NamedTuple):
    """The real rows of the replay: the step of their model and its :class:`~urhrc.tune.objective.ReplayData`."""

    step: Any
    data: Any
    counts: Any
    names: tuple
    n_pushes: int


def _rest(ds) -> bool:
    return float(np.abs(np.asarray(ds.qd)).max()) < 0.005


def _pushes(arrays, robot, n, rng):
    """``arrays`` with ``n`` planted pushes (spaced over the recording) and their events."""
    t = np.asarray(arrays["t"])
    T = t[-1] - t[0]
    band = np.asarray(static_band(robot))                           # K S / 2 [N m]
    events = []
    for k in range(n):
        t0 = t[0] + 0.6 + k * (T - 1.2) / n
        p = draw_push(rng, band)
        arrays, ev = plant_push(arrays, robot, float(t0), p["link"], p["point"], p["force"], **p["kw"])
        events.append(ev)
    return arrays, events


def real_data(doc: dict, prob, rate: float, *, pushes: int = 3, seed: int = 0, grace: float = 0.0,
              detector: dict | None = None, dtype=None) -> RealData:
    """Build the real rows (see the module docstring) for the problem ``prob`` at ``rate`` [Hz].

    Raises:
      ValueError: no usable entry, a recording at another rate, or entries of different models.
    """
    dtype = jnp.zeros(()).dtype if dtype is None else dtype
    entries = [e for e in doc["recordings"] if not e.get("events")]
    if not entries:
        raise ValueError(f"--real {doc['path']}: no entry without 'events' (labelled ones are for --check); "
                         "fix: list contact-free recordings")
    models = {e["robot"] for e in entries}
    if len(models) > 1:
        raise ValueError(f"--real {doc['path']}: the entries name {len(models)} models; fix: one robot's recordings")
    robot = resolve_model(entries[0]["robot"])
    rng = np.random.default_rng(seed)
    rows, names, n_push = [], [], 0
    for e in entries:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            ds = io.load(e["recording"])
        r = core.recording_rate(ds.t, None, name=f"'{e['recording']}'")
        if abs(r / rate - 1.0) > 0.05:
            raise ValueError(f"--real: '{e['name']}' is recorded at {r:.4g} Hz, the tuning runs at {rate:g} Hz; "
                             f"fix: --rate {r:.4g}")
        a = core.dataset_arrays(ds)
        a = {k: np.asarray(v) for k, v in a.items()}
        events = []
        if pushes and _rest(ds):
            a, events = _pushes(a, robot, pushes, rng)
            n_push += len(events)
        t = a["t"] - a["t"][0]
        det = np.zeros(len(t), bool)
        link = np.zeros(len(t), np.int32)
        busy = np.zeros(len(t), bool)
        for ev in events:
            on = (t >= ev["t_start"] - a["t"][0]) & (t <= ev["t_end"] - a["t"][0])
            det |= on
            link[on] = ev["link"]
            busy |= on | ((t > ev["t_end"] - a["t"][0]) & (t <= ev["t_end"] - a["t"][0] + grace))
        free = ~busy & (t > 0.3)
        rows.append((a, det, free, link))
        names.append(e["name"])
    T = max(len(r[0]["t"]) for r in rows)

    def pad(x, fill_last=True):
        x = np.asarray(x)
        if len(x) == T:
            return x
        tail = np.repeat(x[-1:], T - len(x), 0) if fill_last else np.zeros((T - len(x),) + x.shape[1:], x.dtype)
        return np.concatenate([x, tail], 0)
    meas, W = [], []
    for a, det, free, link in rows:
        N = len(a["t"])
        tt = a["t"] - a["t"][0]
        tt = np.concatenate([tt, tt[-1] + (np.arange(1, T - N + 1) / rate)]) if T > N else tt
        meas.append(Measurement(t=tt, q=pad(a["q"]), qd=pad(a["qd"]), current=pad(a["current"]),
                                wrench=np.zeros((T, 6)), wrench_valid=np.ones(T, bool)))
        W.append((pad(det.astype(float), False), pad(free.astype(float), False), pad(link, False)))
    meas = jax.tree_util.tree_map(lambda *x: jnp.asarray(np.stack(x), dtype if np.asarray(x[0]).dtype.kind == "f"
                                                             else None), *meas)
    z = jnp.zeros((len(rows), T), dtype)
    w = TickWeights(det=jnp.asarray(np.stack([x[0] for x in W]), dtype), free=jnp.asarray(np.stack([x[1] for x in W]), dtype),
                    push=z, still=z, link=jnp.asarray(np.stack([x[2] for x in W]), jnp.int32))
    q0 = jnp.asarray(np.stack([r[0]["q"][0] for r in rows]), dtype)
    qd0 = jnp.asarray(np.stack([r[0]["qd"][0] for r in rows]), dtype)
    p_d = jax.vmap(lambda q: flange_pose(robot, q)[:3, 3])(q0).astype(dtype)
    step = tuning_step(robot, ft_calibration(0.0, np.zeros(3), bias=None), prob.dt * prob.decimation, detector)
    data = ReplayData(meas=meas, q0=q0, qd0=qd0, w=w, p_d=p_d, w0=jnp.zeros((len(rows), 6), dtype))
    return RealData(step=step, data=data, counts=jnp.asarray(counts_of(w), dtype), names=tuple(names),
                    n_pushes=n_push)


def real_terms(prob, base: dict, real: RealData):
    """``terms(theta, data) -> (5,)``: the surrogate's per-term means on the real rows
    ([miss, false, iso, push, still], each sum over its weight total; the same theta -> gains map
    as the simulated replay)."""
    shim = types.SimpleNamespace(step=real.step)

    def terms(theta, data):
        params = params_from_theta(shim, theta, base)
        B = data.q0.shape[0]
        pb = jax.tree_util.tree_map(lambda x: jnp.broadcast_to(x, (B,) + jnp.shape(x)), params)
        pb = pb._replace(admittance=pb.admittance._replace(p_d=data.p_d))
        sums = term_sums(real.step, pb, data.meas, data.q0, data.qd0, data.w, prob.v_push, w0=data.w0)
        return sums / jnp.maximum(real.counts, 1.0)
    return terms


def real_loss(prob, base: dict, real: RealData, weights=None):
    """``loss(theta, data) -> scalar``: the surrogate's ``miss`` and ``false`` terms of
    :func:`real_terms` weighted as the simulated replay's (iso/push/still weighted 0)."""
    w = dict(WEIGHTS if weights is None else weights)
    lam = jnp.asarray([w["miss"], w["false"], 0.0, 0.0, 0.0])
    terms = real_terms(prob, base, real)
    return lambda theta, data: jnp.sum(lam.astype(real.counts.dtype) * terms(theta, data))
