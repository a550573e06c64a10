"""The gains file: every tunable number of the HRC step, one schema for every command.

``urhrc tune`` and ``urhrc sweep`` write it, ``urhrc regress``, ``urhrc export``, ``urhrc run``
and ``urhrc detect`` read it. A JSON object with ``"format": "urhrc-gains"``, ``"version": 1``
and the keys of :data:`SCHEMA` (a missing key takes its default; an unknown key is refused, so
a typo never silently becomes a default). Scalars broadcast where the schema says so.

Paper defaults (Section 5): ``G = 3.6 I``, ``K_r = 0.16 I``, ``r_th = 10`` N m, ``K_p = 2.3 I``.

Only numpy and the standard library are imported here.
"""
from __future__ import annotations

import datetime as _dt
from pathlib import Path

import numpy as np

from .documents import DocumentError, jsonable, read_json, write_json

__all__ = ["SCHEMA", "META", "GainsError", "validate", "load", "save", "resolve", "paper", "FORMAT", "VERSION"]

FORMAT = "urhrc-gains"
VERSION = 1


class GainsError(DocumentError):
    """A gains file or dict is malformed; the message names the field and the fix."""


# key -> (default, kind, meaning). kind: "n" a per-joint vector (scalar broadcast), "3" / "6" a
# fixed-length vector (scalar broadcast), "num" a number, "str:<a>|<b>" one of the words;
# a default of None means the meaning given ("null: ...").
SCHEMA = {
    "G": (3.6, "n", "residual gain per joint, diag(G) of eq. (3) [1/s]"),
    "kr": (0.16, "n", "null-space admittance gain K_r of eq. (5) [rad/(s N m)]"),
    "kp": (2.3, "3", "task-space position gain K_p of eq. (5) [1/s]"),
    "r_th": (10.0, "num", "residual dead zone of eq. (5) on ||r|| [N m]"),
    "p_d": (None, "3", "desired end-effector position [m]; null: hold the start position"),
    "th_on": ([6.0, 6.0, 4.0, 1.5, 1.5, 1.0], "n", "per-joint contact thresholds on |r_j| [N m]"),
    "th_off": (None, "n", "per-joint release thresholds [N m]; null: 0.7 th_on"),
    "norm_on": (10.0, "num", "contact threshold on ||r|| [N m]"),
    "norm_off": (None, "num", "release threshold on ||r|| [N m]; null: 0.7 norm_on"),
    "min_on": (0.02, "num", "minimum duration before a contact is declared [s]"),
    "min_off": (0.1, "num", "minimum duration before a contact is cleared [s]"),
    "v_moving": (0.05, "num", "joint speed norm above which a contact counts as a collision [rad/s]"),
    "th_vel": (0.0, "n", "detection threshold growth with the fastest joint's speed [N m s/rad]"),
    "th_move": (0.0, "n", "threshold added while the robot moves, times min(1, |qd|_max / v_rest) [N m]"),
    "th_load": (0.0, "n", "threshold growth with the measured load |K i| [-]"),
    "v_rest": (0.005, "num", "speed at which the motion term saturates [rad/s]; at rest below a tenth of it"),
    "move_hold": (0.3, "num", "decay time of the motion term after the joint stops [s]"),
    "base_rate": (0.0, "num", "rate of the residual's baseline at rest [1/s] (0: no baseline)"),
    "rest_band": (0.0, "n", "static friction band: a settled offset within it releases a contact [N m]"),
    "th_steady": (1.0, "n", "the residual counts as settled while within this of itself [N m]"),
    "settle_time": (None, "num", "how long the residual must be settled to release a contact [s]; null: never"),
    "max_contact": (None, "num", "a longer contact is re-armed on the current residual [s]; null: never"),
    "warmup": (0.0, "num", "after start no contact for this long; the baseline follows the residual [s]"),
    "temperature": (0.5, "num", "width of the smooth detection surrogates used in tuning [N m]"),
    "dz_temperature": (0.25, "num", "width of the smooth dead zone used in tuning [N m]"),
    "tool_mass": (0.0, "num", "mass of the tool / part holder behind the F/T sensor [kg]"),
    "tool_com": ([0.0, 0.0, 0.0], "3", "its centre of mass, flange frame [m]"),
    "ft_bias": (None, "6", "F/T bias [N, N m]; null: tare at start"),
    "method": ("exact", "str:exact|euler", "residual discretisation of eq. (3)"),
    "max_age": (0.05, "num", "a measurement older than this is rejected [s]"),
    "max_gap": (0.1, "num", "a longer gap resynchronises the residual [s]"),
}
#: keys that describe the file, not the step
META = {
    "format": "\"urhrc-gains\"", "version": "1", "seed": "int, seed of the scenario set tuned on",
    "scenario_set": "how that set was drawn {n, duration, rate, ...}",
    "robot": "{name, hash}: the model the gains were tuned for", "created": "ISO time",
    "metrics": "{...} measured with these gains", "notes": "free text",
}
_POSITIVE = {"G", "th_on", "norm_on", "temperature", "dz_temperature", "v_rest", "th_steady"}
_SIGNED = {"p_d", "tool_com", "ft_bias"}


def paper() -> dict:
    """The paper's gains (Section 5) with the library's default thresholds, validated."""
    return validate({"notes": "Gaz, Magrini, De Luca 2018, Section 5"})


def _vector(k, v, w):
    try:
        a = np.asarray(v, float)
    except (TypeError, ValueError):
        raise GainsError(f"gains: '{k}' must be numbers, got {v!r}") from None
    if a.ndim == 0:
        a = np.full(w, float(a))
    if a.shape != (w,):
        raise GainsError(f"gains: '{k}' must have {w} values (or be one number), got {a.size}")
    return a


def validate(g: dict, n: int = 6) -> dict:
    """A gains dict checked and normalised: every key of :data:`SCHEMA` present (defaults
    filled, ``th_off`` / ``norm_off`` resolved), vectors as lists of floats.

    Args:
      g: the gains (a loaded file, or a dict); ``n``: the robot's joint count.

    Raises:
      GainsError naming the field: unknown key, wrong length, non-finite or negative value.
    """
    if not isinstance(g, dict):
        raise GainsError(f"gains must be a JSON object, got {type(g).__name__}")
    g = {k: v for k, v in g.items() if not str(k).startswith("_")}        # "_comment" etc.
    if g.get("format", FORMAT) != FORMAT:
        raise GainsError(f"gains: format is {g['format']!r}, not {FORMAT!r}; fix: pass a file written by "
                         "`urhrc tune --out` or `urhrc sweep`")
    unknown = sorted(set(g) - set(SCHEMA) - set(META))
    if unknown:
        raise GainsError(f"gains: unknown key(s) {unknown}; fix: use only {sorted(SCHEMA)} (and {sorted(META)})")
    out = {"format": FORMAT, "version": VERSION}
    for k, (default, kind, _) in SCHEMA.items():
        v = g.get(k, default)
        if v is None:
            out[k] = None
            continue
        if kind.startswith("str:"):
            allowed = kind[4:].split("|")
            if v not in allowed:
                raise GainsError(f"gains: '{k}' must be one of {allowed}, got {v!r}")
            out[k] = v
            continue
        if kind == "num":
            try:
                a = np.asarray([float(v)])
            except (TypeError, ValueError):
                raise GainsError(f"gains: '{k}' must be a number, got {v!r}") from None
        else:
            a = _vector(k, v, n if kind == "n" else int(kind))
        if not np.all(np.isfinite(a)):
            raise GainsError(f"gains: '{k}' must be finite, got {a.tolist()}")
        if k in _POSITIVE and np.any(a <= 0):
            raise GainsError(f"gains: '{k}' must be > 0, got {a.tolist()}")
        if k not in _SIGNED and np.any(a < 0):
            raise GainsError(f"gains: '{k}' must be >= 0, got {a.tolist()}")
        out[k] = float(a[0]) if kind == "num" else [float(x) for x in a]
    if out["th_off"] is None:
        out["th_off"] = [0.7 * x for x in out["th_on"]]
    if out["norm_off"] is None:
        out["norm_off"] = 0.7 * out["norm_on"]
    if any(a > b + 1e-12 for a, b in zip(out["th_off"], out["th_on"])):
        raise GainsError("gains: 'th_off' must be <= 'th_on' on every joint")
    if out["norm_off"] > out["norm_on"] + 1e-12:
        raise GainsError("gains: 'norm_off' must be <= 'norm_on'")
    for k in META:
        if k in g and k not in ("format", "version"):
            out[k] = g[k]
    if out.get("seed") is not None and not isinstance(out["seed"], (int, np.integer)):
        raise GainsError(f"gains: 'seed' must be an integer, got {out['seed']!r}")
    r = out.get("robot")
    if r is not None and (not isinstance(r, dict) or not {"name", "hash"} <= set(r)):
        raise GainsError(f"gains: 'robot' must be {{'name': ..., 'hash': ...}}, got {r!r}")
    return out


def load(path, n: int = 6) -> dict:
    """Read and validate a gains file. A path that does not exist is an error, never a default."""
    doc = read_json(path, "gains file", "pass a file written by `urhrc tune --out` (or leave --gains out "
                                        "for the paper's gains)")
    try:
        return validate(doc, n)
    except GainsError as exc:
        raise GainsError(f"gains file '{path}': {str(exc).removeprefix('gains: ')}") from None


def resolve(gains, n: int = 6) -> dict:
    """``None`` (the paper's gains), a dict, or a path to a gains file -> a validated gains dict."""
    if gains is None:
        return validate({}, n)
    if isinstance(gains, (str, Path)):
        return load(gains, n)
    return validate(dict(gains), n)


def save(path, gains: dict, n: int = 6) -> Path:
    """Validate and write a gains file (``created`` filled in if absent); returns the path."""
    g = validate(dict(gains), n)
    g.setdefault("created", _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"))
    return write_json(path, jsonable(g))
