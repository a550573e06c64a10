"""Adding an effect: refit, save the new model (robot + effects), compare before and after.

A *model* is a :class:`Model`: a :class:`urhrc.Robot` plus a tuple of
:class:`~urhrc.model.effects.Effect`. It is saved as the identify module's robot file
(``robot.json``, written by ``urhrc.identify.robot_file.save_robot``) extended with an
``"effects"`` section (outside the robot's hash); without that module, a JSON file of the same
layout is written. :func:`load_model` reads either, and a plain robot file as a model with no
effects.
"""
from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np

from ..model.effects import REGISTRY, Effect, make
from .candidates import Candidate, fit_candidate, polish
from .compare import context, noise_floor


@dataclasses.dataclass(frozen=True)
class Model:
    """A robot description with its effects list."""

    robot: object
    effects: tuple = ()

    def describe(self):
        return [e.describe() for e in self.effects]


def as_model(model, effects=None) -> Model:
    if isinstance(model, Model):
        return model if effects is None else Model(model.robot, tuple(effects))
    return Model(model, tuple(effects or ()))


def add_effect(model, data, what, joint: int | None = None, **params) -> Model:
    """The model with one more effect, fitted to what the model leaves unexplained in ``data``.

    Args:
      model: a :class:`Model` or a :class:`urhrc.Robot`.
      data: the recording (:class:`urhrc.io.Dataset`) to fit on.
      what: an effect kind (``"stribeck"``), a finding of a report
        (``report.findings[0]``), a :class:`~.candidates.Candidate`, or a ready
        :class:`~urhrc.model.effects.Effect` (appended as is, not refitted).
      joint: 0-based joint for a kind (``joint=2`` is "joint 3" of the report; omit for
        coupled kinds: payload, tilt, delay).
      params: fixed starting values are not needed; any given are kept fixed (not fitted).

    Returns:
      a new :class:`Model` with the fitted effect appended.
    """
    m = as_model(model)
    if isinstance(what, Effect):
        return Model(m.robot, m.effects + (what,))
    if hasattr(what, "candidate"):
        what = what.candidate
    if isinstance(what, dict) and "kind" in what:
        what = Candidate(what["kind"], int(what.get("joint", -1)))
    if isinstance(what, str):
        if what not in REGISTRY:
            raise KeyError(f"unknown effect kind {what!r}; known: {sorted(REGISTRY)}")
        j = -1 if REGISTRY[what].coupled else joint
        if j is None:
            raise ValueError(f"effect {what!r} acts on one joint: pass joint= (0-based)")
        what = Candidate(what, int(j))
    c = what
    ctx = context(m.robot, m.effects, data)
    r = ctx.r
    sigma = noise_floor(r)
    f = fit_candidate(c, ctx, r, sigma)
    p = dict(f.params)
    p = polish(c, ctx, r, p, sigma)
    p.update({k: float(v) for k, v in params.items()})
    return Model(m.robot, m.effects + (make(c.kind, c.joint, **p),))


# ------------------------------------------------------------------ files


def _effects_to_json(effects):
    return [{"kind": e.kind, "joint": int(e.joint),
             "params": {k: float(np.asarray(v)) for k, v in e.params.items()},
             "description": e.type.description} for e in effects]


def _effects_from_json(items):
    return tuple(make(d["kind"], int(d["joint"]), **d["params"]) for d in items)


def save_model(model, path, provenance: dict | None = None) -> Path:
    """Write ``model`` (robot + effects) to ``path`` (a folder: ``<path>/robot.json``)."""
    m = as_model(model)
    try:
        from ..identify.robot_file import save_robot
    except ImportError:       # pragma: no cover - identify not there yet
        save_robot = None
    if save_robot is not None:
        f = save_robot(m.robot, path, provenance=provenance)
        doc = json.loads(f.read_text(encoding="utf-8"))
    else:                     # pragma: no cover
        p = Path(path)
        f = p / "robot.json" if p.suffix == "" else p
        f.parent.mkdir(parents=True, exist_ok=True)
        from ..io.dataset import _jsonable
        doc = {"format": "urhrc-model", "version": 1,
               "robot": _jsonable({k: np.asarray(getattr(m.robot, k)) for k in (
                   "dh", "mass", "com", "inertia", "drive_gain", "armature", "gravity", "base",
                   "flange", "sensor", "q_min", "q_max", "qd_max", "qdd_max", "tau_max")}, "robot"),
               "provenance": provenance or {}}
        doc["robot"]["friction"] = {k: np.asarray(getattr(m.robot.friction, k)).tolist() for k in ("a", "b", "S", "alpha", "nu")}
        doc["robot"]["payload"] = {k: np.asarray(getattr(m.robot.payload, k)).tolist() for k in ("mass", "com", "inertia")}
        doc["robot"]["name"] = m.robot.name
    doc["effects"] = _effects_to_json(m.effects)
    f.write_text(json.dumps(doc, indent=1) + "\n", encoding="utf-8")
    return f


def load_model(path) -> Model:
    """Read a model written by :func:`save_model` (or a plain robot file: no effects)."""
    p = Path(path)
    f = p / "robot.json" if (p.is_dir() or p.suffix == "") else p
    if not f.exists():
        raise FileNotFoundError(f"no model at '{f}'; fix: pass a folder written by `urhrc identify --out` "
                                "or `urhrc diagnose --add ... --out`")
    doc = json.loads(f.read_text(encoding="utf-8"))
    try:
        from ..identify.robot_file import robot_from_dict
        robot = robot_from_dict(doc["robot"])
    except ImportError:       # pragma: no cover
        raise
    return Model(robot, _effects_from_json(doc.get("effects", [])))


# ------------------------------------------------------------------ before / after


def before_after(before, after, data) -> dict:
    """Per-joint RMS error [A] of two models on ``data``, and its drop.

    Returns ``{"rms_before": [...], "rms_after": [...], "drop": [...] (fraction), "noise": [...],
    "r_before": (N, n), "r_after": (N, n), "t": (N,)}``.
    """
    cb = context(as_model(before).robot, as_model(before).effects, data)
    ca = context(as_model(after).robot, as_model(after).effects, data)
    rb, ra = cb.r, ca.r
    sb, sa = np.sqrt(np.mean(rb ** 2, 0)), np.sqrt(np.mean(ra ** 2, 0))
    return {"rms_before": sb.tolist(), "rms_after": sa.tolist(),
            "drop": (1 - sa / np.maximum(sb, 1e-12)).tolist(), "noise": noise_floor(rb).tolist(),
            "r_before": rb, "r_after": ra, "t": cb.t}
