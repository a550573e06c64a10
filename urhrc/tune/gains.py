"""Gains for tuning: the gains file of :mod:`urhrc.io.gains` (one schema for tune, sweep, regress,
export, run and detect) and its mapping onto the step's :class:`~urhrc.hrc.step.HRCParams`.

Paper defaults (Section 5): ``G = 3.6 I``, ``K_r = 0.16 I``, ``r_th = 10`` N m, ``K_p = 2.3 I``;
detection thresholds of :func:`urhrc.hrc.detection.detection_params`.
"""
from __future__ import annotations

import hashlib

import jax
import jax.numpy as jnp
import numpy as np


from ..io.gains import GainsError, SCHEMA, paper as _paper, validate as _validate, load as _load, save as _save

#: the paper's gains (Section 5) and the library's default detection thresholds
PAPER = {k: v for k, v in _paper().items() if k in SCHEMA}
#: vector fields and their lengths
_VEC = {k: (6 if kind == "n" else int(kind)) for k, (_, kind, _) in SCHEMA.items() if kind in ("n", "3", "6")}
_NUM = tuple(k for k, (_, kind, _) in SCHEMA.items() if kind == "num")
KEYS = tuple(SCHEMA)


def robot_hash(robot) -> str:
    """A short stable hash (sha256, 16 hex) of every numeric leaf of a robot description."""
    h = hashlib.sha256()
    h.update(str(getattr(robot, "name", "")).encode())
    for x in jax.tree_util.tree_leaves(robot):
        a = np.ascontiguousarray(np.asarray(x, np.float64))
        h.update(str(a.shape).encode())
        h.update(a.tobytes())
    return h.hexdigest()[:16]


def robot_id(robot) -> dict:
    return {"name": str(getattr(robot, "name", "robot")), "hash": robot_hash(robot)}


def validate_gains(g: dict) -> dict:
    """Check a gains dict and return it normalised (:func:`urhrc.io.gains.validate`)."""
    return _validate(g)


def paper_gains() -> dict:
    """The paper's gains as a validated gains dict."""
    return _paper()


def load_gains(path) -> dict:
    """Read and validate a gains file (:class:`GainsError` naming the field on bad input)."""
    return _load(path)


def save_gains(path, gains: dict) -> str:
    """Validate and write a gains file (``created`` filled in if absent); returns ``path``."""
    _save(path, gains)
    return str(path)


def apply_overrides(gains: dict, spec: str | None) -> dict:
    """``"G=1.8,kr=0.1"`` -> a copy with those fields set (a scalar fills a vector field)."""
    g = dict(gains)
    if not spec:
        return validate_gains(g)
    for item in spec.split(","):
        if "=" not in item:
            raise GainsError(f"override {item!r}: expected key=value")
        k, v = (s.strip() for s in item.split("=", 1))
        if k not in _VEC and k not in _NUM:
            raise GainsError(f"override: unknown gain {k!r}; known: {', '.join(list(_VEC) + list(_NUM))}")
        if k in _VEC:
            g[k] = [float(x) for x in np.broadcast_to(np.asarray(v.split(":"), float), (_VEC[k],))]
        else:
            g[k] = float(v)
        if k == "th_on" and "th_off" in gains:
            g["th_off"] = [0.7 * x for x in g["th_on"]]
        if k == "norm_on":
            g["norm_off"] = 0.7 * g["norm_on"]
    return validate_gains(g)


def to_params(gains: dict, defaults):
    """The gains dict onto an :class:`~urhrc.hrc.step.HRCParams` (``defaults``: the step's params)."""
    g = validate_gains(gains)
    f = lambda v, like: jnp.asarray(v, jnp.asarray(like).dtype)  # noqa: E731
    res = defaults.residual._replace(gain=f(g["G"], defaults.residual.gain))
    d = defaults.detection
    det = d._replace(th_on=f(g["th_on"], d.th_on), th_off=f(g["th_off"], d.th_off), norm_on=f(g["norm_on"], d.norm_on),
                     norm_off=f(g["norm_off"], d.norm_off), min_on=f(g["min_on"], d.min_on),
                     min_off=f(g["min_off"], d.min_off), v_moving=f(g["v_moving"], d.v_moving),
                     temperature=f(g["temperature"], d.temperature))
    a = defaults.admittance
    adm = a._replace(kp=f(g["kp"], a.kp), kr=f(g["kr"], a.kr), r_th=f(g["r_th"], a.r_th),
                     dz_temperature=f(g["dz_temperature"], a.dz_temperature))
    return defaults._replace(residual=res, detection=det, admittance=adm)


def from_params(params, **meta) -> dict:
    """An :class:`~urhrc.hrc.step.HRCParams` (unbatched) back to a gains dict (plus ``meta`` fields)."""
    v = lambda x: [float(y) for y in np.asarray(x).reshape(-1)]  # noqa: E731
    s = lambda x: float(np.asarray(x))  # noqa: E731
    d, a = params.detection, params.admittance
    g = {"G": v(params.residual.gain), "kr": v(a.kr), "kp": v(a.kp), "r_th": s(a.r_th),
         "th_on": v(d.th_on), "th_off": v(d.th_off), "norm_on": s(d.norm_on), "norm_off": s(d.norm_off),
         "min_on": s(d.min_on), "min_off": s(d.min_off), "v_moving": s(d.v_moving),
         "temperature": s(d.temperature), "dz_temperature": s(a.dz_temperature)}
    g.update(meta)
    return validate_gains(g)


def params_from_theta(prob, theta: dict, base: dict):
    """HRCParams with the tuned fields from ``theta`` (differentiable); release thresholds keep
    the base file's ratio to the on thresholds."""
    p = to_params(base, prob.step.params)
    e = {k: jnp.exp(v) for k, v in theta.items()}
    d, a = p.detection, p.admittance
    rat = jnp.asarray(d.th_off) / jnp.asarray(d.th_on)
    nrat = jnp.asarray(d.norm_off) / jnp.asarray(d.norm_on)
    det = d._replace(th_on=e["th_on"], th_off=rat * e["th_on"], norm_on=e["norm_on"], norm_off=nrat * e["norm_on"])
    adm = a._replace(kr=e["kr"], r_th=e["r_th"])
    return p._replace(residual=p.residual._replace(gain=e["G"]), detection=det, admittance=adm)
