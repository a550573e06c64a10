"""Shared by ``fit_ur10e_errors.py`` and ``sim_vs_real_ur10e.py``: the real UR10e's contact-free
recordings (``data/regress/recordings.json`` without its labelled entry: p1-p7, the six jointwise
runs, the 15-harmonic run; never ``collision/push_pose_1.csv``), their pushes as ``urhrc tune --real``
plants them, the same trajectories replayed in the plant, and ``urhrc detect`` on both."""
from __future__ import annotations

import warnings

import numpy as np

from urhrc import io
from urhrc.detect import core
from urhrc.hrc import scoring as score
from urhrc.tune import gate
from urhrc.sim.recordings import plant_push
from urhrc.io.gains import load as load_gains
from urhrc.model.catalog import ur10e
from urhrc.model.store import resolve_model
from urhrc.sim import Plant
from urhrc.sim import match
from urhrc.sim.truth import ur10e_real_truth

RECORDINGS = "data/regress/recordings.json"
MODEL = "data/models/ur10e_full"
GAINS = {"paper": None, "ur10e_rest": "data/gains/ur10e_rest.json", "sim-tuned": "data/gains/ur10e_sim_tuned.json",
         "ur10e_tuned": "data/gains/ur10e_tuned.json"}


#: seconds kept of each recording: its last ``LAST`` s (the moving runs end with a stop and a rest;
#: the validation poses are shorter and kept whole). Keeps the CPU replay short.
LAST = 14.0


def real_rows(pushes: int = 3, seed: int = 0, last: float | None = LAST):
    """``(names, rows, events)``: the contact-free real recordings (arrays of ``dataset_arrays``,
    their last ``last`` s if given, time from 0) and per row the pushes ``urhrc tune --real`` plants
    (at rest only; the same stream ``default_rng(seed)``, in the file's order)."""
    doc = gate.load(RECORDINGS)
    robot = resolve_model(MODEL)
    rng = np.random.default_rng(seed)
    names, rows, events = [], [], []
    for e in doc["recordings"]:
        if e.get("events"):
            continue                       # push_pose_1: the held-out judge, never used here
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            ds = io.load(e["recording"])
        a = {k: np.asarray(v) for k, v in core.dataset_arrays(ds).items()}
        if last is not None:
            keep = a["t"] >= a["t"][-1] - last
            a = {k: v[keep] for k, v in a.items()}
        a["t"] = a["t"] - a["t"][0]
        rest = float(np.abs(a["qd"]).max()) < 0.005
        evs = match.push_events(a, robot, pushes, rng) if (pushes and rest) else []
        names.append(e["name"])
        rows.append(a)
        events.append(evs)
    return names, rows, events


def sim_rows(rows, events, matched, truth_seed: int = 0, seed: int = 0, servo_w: float | None = None):
    """The same trajectories tracked by the plant ``ur10e_real_truth(truth_seed, matched=...)``
    (MuJoCo C, 2 ms physics, the recordings' 100 Hz control), the pushes applied as forces.
    ``matched="base"``: the matched truth without its processes (what the fit starts from)."""
    truth = ur10e_real_truth(truth_seed, matched=bool(matched))
    if matched == "base":
        truth = truth.replace(errors=None)
    if servo_w is not None:                 # a softer joint servo (the arm yields more under a push)
        truth = truth.replace(servo_gain=np.full(6, float(servo_w)))
    plant = Plant(ur10e(), truth=truth)
    return match.replay(plant, rows, events, dt=0.002, decimation=5, seed=seed)


def detect(rows, gains_name: str):
    """``urhrc detect``'s residual and flags of each row under one gains set (model ``MODEL``)."""
    path = GAINS[gains_name]
    g = {} if path is None else load_gains(path)
    robot, gs = core.resolve(MODEL, g)
    return [core.run_detection(robot, gs, 100.0, {k: r[k] for k in ("t", "q", "qd", "current", "wrench")})
            for r in rows]


def false_alarm(rows, results, events):
    """Pooled false-alarm time (flagged time outside every push / time outside every push), as
    ``urhrc detect`` scores it, over ``rows``; and its sum of flagged and free seconds."""
    fa = free = 0.0
    for r, res, evs in zip(rows, results, events):
        m = score.score_events(r["t"], res["contact"], res["link"], [{k: ev[k] for k in ("t_start", "t_end", "link")}
                                                                     for ev in evs])
        fa += m["false_alarm_time_s"]
        free += m["time_without_event_s"]
    return fa / free, fa, free


def planted(rows, events):
    """The real rows with their pushes planted by :func:`urhrc.sim.recordings.plant_push`, with
    the after-release physics ``urhrc tune --real`` gives them."""
    robot = resolve_model(MODEL)
    out = []
    for a, evs in zip(rows, events):
        for ev in evs:
            a, _ = plant_push(a, robot, ev["t0"], ev["link"], ev["point"], ev["force"], **ev["kw"])
        out.append(a)
    return out
