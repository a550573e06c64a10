"""The registry of effect kinds and the effect types, and what the rigid kinds change in the rigid body.

The lowest piece of the effects (:mod:`urhrc.model.effects` registers the built-in kinds and
evaluates them): :class:`EffectInput`, :class:`EffectType`, :func:`register`, :data:`REGISTRY`,
:class:`Effect`, and :func:`effective_gravity` / :func:`effective_armature` /
:func:`link_params_extra` (the ``tilt``, ``armature`` and ``payload`` kinds enter ``M, C, g``),
which :mod:`urhrc.model.dynamics` reads. It imports nothing of the model, so the robot
description and the dynamics can use it while the effects use the dynamics.
"""
from __future__ import annotations

import dataclasses
from typing import Any, Callable, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

#: payload parameters: pinocchio-convention (mass, first moment, inertia about the origin) of
#: the unknown load, in DH frame n: [kg, kg m x3, kg m^2 x6]
PAYLOAD_PARAMS = ("m", "mx", "my", "mz", "Ixx", "Ixy", "Iyy", "Ixz", "Iyz", "Izz")


class EffectInput(NamedTuple):
    """One sample seen by an effect (all (n,) arrays unless noted).

    Attributes:
      q [rad], qd [rad/s], qdd [rad/s^2]; t: () [s]; tau: (n,) rigid-body torque
      M qdd + C qd + g [N m] (the load the joint carries); drive_gain: (n,) [N m/A].
    """

    q: Any
    qd: Any
    qdd: Any
    t: Any
    tau: Any
    drive_gain: Any
    robot: Any = None      # the model's Robot (coupled effects: payload, tilted base); not batched
    tau_dd: Any = None     # (n,) second time derivative of ``tau`` [N m/s^2] (trajectory-level;
                           # needed by ``joint_elasticity`` only)


@dataclasses.dataclass(frozen=True)
class EffectType:
    """A registered kind of effect.

    Attributes:
      kind: registry key, e.g. ``"stribeck"``.
      description: one line of physics, shown by diagnosis.
      param_names: names of the parameters (each a scalar per joint).
      defaults: initial values for fitting / zero-effect values.
      stage: ``"torque"`` or ``"measurement"``.
      fn: per-joint function ``fn(p, x_j) -> scalar`` where ``p`` maps names to
        scalars and ``x_j`` is the :class:`EffectInput` restricted to the joint
        (scalars) plus the full vectors in ``x_j.q_all`` style is not needed;
        for measurement effects ``fn(p, x_j, i_j) -> i_measured_j``.
      linear: True if the term is linear in its parameters (fit by least squares).
      coupled: True if it needs the other joints (fn then gets full vectors and returns (n,)).
      lin: names of the parameters the term is linear in, given the others (None: all of
        them if ``linear`` else none). Diagnosis fits these by least squares ...
      grid: ... and searches the others over ``grid[name]`` (a tuple of values; a parameter in
        neither is held at its default).
      signature: what the model error looks like when this effect is missing (plain words).
      hint: the motion that makes the effect visible (``{j}`` is the 1-based joint).
      trajectory: for trajectory-level effects (a time delay) ``fn_traj(p, t (N,), current
        (N, n)) -> current (N, n)``; the per-sample ``fn`` is then the identity.
      rigid: ``"payload"``, ``"armature"`` or ``"tilt"`` for effects that are part of the rigid
        body: every consumer folds them into ``M``, ``C``, ``g`` (:func:`link_params_extra`,
        :func:`effective_armature`, :func:`effective_gravity`) instead of adding ``fn``.
      needs: inputs ``fn`` reads beyond ``q, qd, t`` and ``drive_gain``: a subset of
        ``("qdd", "tau", "tau_dd")``. A consumer that lacks one refuses the effect
        (:func:`check`); the residual step passes its measured torque ``K i`` as ``tau``.
      inverse: measurement effects: ``inverse(p, x_j, i_measured_j) -> i_true_j`` (the residual
        needs the true current); None: the residual refuses the kind.
      init, update: stateful effects (friction with memory, backlash): ``init(p, x_j) -> state``
        (a pytree of scalars) and ``update(p, state, x_j, dt) -> (state, value)``, where ``value``
        is the torque [N m] (torque stage) of the sample ``x_j`` after a step of ``dt`` [s]
        (the state before it). Evaluated with ``jax.lax.scan`` over a recording; the state
        lives in the plant's state and in the residual step's state. ``fn`` is unused then.
    """

    kind: str
    description: str
    param_names: tuple
    defaults: dict
    stage: str
    fn: Callable
    linear: bool = False
    coupled: bool = False
    lin: tuple | None = None
    grid: dict | None = None
    signature: str = ""
    hint: str = ""
    trajectory: Callable | None = None
    rigid: str | None = None
    needs: tuple = ()
    inverse: Callable | None = None
    init: Callable | None = None
    update: Callable | None = None

    @property
    def stateful(self) -> bool:
        return self.update is not None

    @property
    def lin_params(self) -> tuple:
        if self.lin is not None:
            return tuple(self.lin)
        return tuple(self.param_names) if self.linear else ()


REGISTRY: dict[str, EffectType] = {}


def register(t: EffectType) -> EffectType:
    """Add a kind of effect to :data:`REGISTRY` (overwrites one of the same name)."""
    if t.stage not in ("torque", "measurement"):
        raise ValueError(f"effect stage must be 'torque' or 'measurement', got {t.stage!r}")
    if t.rigid not in (None, "payload", "armature", "tilt"):
        raise ValueError(f"effect rigid must be None, 'payload', 'armature' or 'tilt', got {t.rigid!r}")
    bad = set(t.needs) - {"qdd", "tau", "tau_dd"}
    if bad:
        raise ValueError(f"effect {t.kind!r}: unknown needs {sorted(bad)}; use 'qdd', 'tau', 'tau_dd'")
    if (t.init is None) != (t.update is None):
        raise ValueError(f"effect {t.kind!r}: a stateful effect needs both init and update")
    REGISTRY[t.kind] = t
    return t


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class Effect:
    """One effect instance: a kind, the joint it acts on, its parameters.

    Attributes:
      kind: registry key (static).
      joint: 0-based joint index it acts on (static).
      params: dict name -> scalar array (the pytree leaves).
    """

    kind: str = dataclasses.field(metadata=dict(static=True))
    joint: int = dataclasses.field(metadata=dict(static=True))
    params: dict = dataclasses.field(default_factory=dict)

    @property
    def type(self) -> EffectType:
        return REGISTRY[self.kind]

    def describe(self) -> str:
        vals = ", ".join(f"{k}={float(np.asarray(v)):.4g}" for k, v in self.params.items())
        where = "all joints" if self.joint < 0 else f"joint {self.joint + 1}"
        return f"{self.kind} on {where} ({vals}): {self.type.description}"


def make(kind: str, joint: int = -1, **params) -> Effect:
    """Create an effect of a registered kind on ``joint`` (0-based; -1 = all joints, for coupled
    kinds like ``payload``, ``tilt``, ``delay``), unset params at defaults.

    Raises:
      KeyError / ValueError naming the unknown kind or parameter.
    """
    if kind not in REGISTRY:
        raise KeyError(f"unknown effect kind {kind!r}; known: {sorted(REGISTRY)}")
    t = REGISTRY[kind]
    bad = set(params) - set(t.param_names)
    if bad:
        raise ValueError(f"effect {kind!r} has no parameter(s) {sorted(bad)}; it has {t.param_names}")
    p = {k: jnp.asarray(params.get(k, t.defaults[k]), dtype=float) for k in t.param_names}
    return Effect(kind=kind, joint=int(joint), params=p)


def _of_kind(robot, rigid):
    return [e for e in getattr(robot, "effects", ()) if e.type.rigid == rigid]


def tilt_rotation(rx, ry):
    """Rotation (3, 3) of a base tilted by ``rx`` about x, then ``ry`` about y [rad]."""
    cx, sx, cy, sy = jnp.cos(rx), jnp.sin(rx), jnp.cos(ry), jnp.sin(ry)
    o, l = jnp.zeros_like(cx), jnp.ones_like(cx)
    Rx = jnp.stack([jnp.stack([l, o, o]), jnp.stack([o, cx, -sx]), jnp.stack([o, sx, cx])])
    Ry = jnp.stack([jnp.stack([cy, o, sy]), jnp.stack([o, l, o]), jnp.stack([-sy, o, cy])])
    return Rx @ Ry


def effective_gravity(robot, dtype=None):
    """Gravity (3,) [m/s^2] in the base frame, turned by the robot's ``tilt`` effects."""
    g = jnp.asarray(robot.gravity, dtype)
    for e in _of_kind(robot, "tilt"):
        g = tilt_rotation(jnp.asarray(e.params["rx"], g.dtype), jnp.asarray(e.params["ry"], g.dtype)) @ g
    return g


def effective_armature(robot, dtype=None):
    """Reflected rotor inertia (n,) [kg m^2]: ``robot.armature`` plus its ``armature`` effects."""
    a = jnp.asarray(robot.armature, dtype)
    for e in _of_kind(robot, "armature"):
        a = a.at[e.joint].add(jnp.asarray(e.params["Ia"], a.dtype))
    return a


def link_params_extra(robot, dtype=None):
    """Dynamic parameters (n, 10) the robot's ``payload`` effects add (to link n), or None."""
    pl = _of_kind(robot, "payload")
    if not pl:
        return None
    n = int(np.shape(robot.dh)[0])
    vec = sum(jnp.stack([jnp.asarray(e.params[k], dtype) for k in PAYLOAD_PARAMS]) for e in pl)
    return jnp.zeros((n, 10), vec.dtype).at[-1].set(vec)
