"""Robot description: a frozen pytree holding everything the models need.

A :class:`Robot` is constant data, like ``mjx.Model``: the DH table, the link
inertials, the friction parameters of eq. (23), the drive gains ``K`` of
eq. (6), the gravity vector, the flange and F/T-sensor frames, joint limits and
an optional payload.  Algorithms are free functions over it
(``urhrc.mass_matrix(robot, q)``), so a robot can be passed through
``jax.jit``/``jax.vmap``/``jax.grad`` like any other pytree.

Conventions (used by every module):

* Classical (distal) Denavit-Hartenberg, as in the paper's Fig. 3:
  ``T_{i-1,i} = Rz(theta_i) Tz(d_i) Tx(a_i) Rx(alpha_i)`` with
  ``theta_i = q_i + theta_offset_i``. Frame ``i`` is fixed to link ``i``; joint
  ``i`` turns about ``z_{i-1}``. Frame 0 is the robot base frame.
* Link ``i``'s centre of mass ``com[i-1]`` and its inertia tensor about the
  centre of mass ``inertia[i-1]`` are expressed in DH frame ``i``.
* A payload is given in the flange frame and is rigidly attached to link n.
* Units: metres, kilograms, radians, seconds, newtons, amperes.
"""
from __future__ import annotations

import dataclasses
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from .registry import REGISTRY, Effect


class RobotDescriptionError(ValueError):
    """A robot description is malformed (shape, joint count, non-finite value)."""


def _field_names(cls):
    return [f.name for f in dataclasses.fields(cls)]


def _pytree(meta=()):
    def wrap(cls):
        data = [n for n in _field_names(cls) if n not in meta]
        return jax.tree_util.register_dataclass(cls, data_fields=data, meta_fields=list(meta))
    return wrap


@_pytree()
@dataclasses.dataclass(frozen=True)
class Friction:
    """Friction of eq. (23), per joint, in current units (it models tau_f / K).

    ``tau_f,j / K_j = (a_j qd_j + b_j) + S_j / (1 + exp(-alpha_j (qd_j + nu_j)))``

    Attributes:
      a: viscous coefficient (n,) [A s/rad].
      b: offset (n,) [A].
      S: sigmoid height (n,) [A].
      alpha: sigmoid steepness (n,) [s/rad].
      nu: sigmoid velocity shift (n,) [rad/s].
    """

    a: Any
    b: Any
    S: Any
    alpha: Any
    nu: Any

    @staticmethod
    def zeros(n: int = 6) -> "Friction":
        z = np.zeros(n)
        return Friction(a=z, b=z.copy(), S=z.copy(), alpha=np.full(n, 1.0), nu=z.copy())


@_pytree()
@dataclasses.dataclass(frozen=True)
class Payload:
    """A rigid payload fixed to the flange.

    Attributes:
      mass: () [kg]; 0 means no payload.
      com: (3,) [m] centre of mass in the flange frame.
      inertia: (3, 3) [kg m^2] about the centre of mass, flange axes.
    """

    mass: Any
    com: Any
    inertia: Any

    @staticmethod
    def none() -> "Payload":
        return Payload(mass=np.zeros(()), com=np.zeros(3), inertia=np.zeros((3, 3)))


@_pytree(meta=("name",))
@dataclasses.dataclass(frozen=True)
class Robot:
    """A serial arm with n revolute joints (6 for the URs).

    Attributes:
      dh: (n, 4) classical DH table, columns ``[a [m], alpha [rad], d [m], theta_offset [rad]]``.
      mass: (n,) link masses [kg].
      com: (n, 3) centres of mass in the DH link frames [m].
      inertia: (n, 3, 3) inertia tensors about the centres of mass, DH link axes [kg m^2].
      friction: :class:`Friction` of eq. (23).
      drive_gain: (n,) current-to-torque gains K of eq. (6) [N m / A].
      armature: (n,) reflected rotor inertia added to diag(M) [kg m^2] (0 for the paper's model).
        An identified value may be negative (``data/models/ur10e_full``: -0.725 on joint 1): data
        fix only the sums on M's diagonal, armature plus the link inertias about that axis, so
        the fit may move inertia between them; what must hold is M(q) positive definite, which
        a negative mass breaks for every motion and a negative armature need not (checked for
        ur10e_full against pinocchio in tests/model/test_robot_armature.py). Not refused.
      gravity: (3,) gravity acceleration in the world frame [m/s^2], (0, 0, -9.81) on a table.
      base: (4, 4) pose of DH frame 0 in the world frame (identity for a UR on a table; a
        URDF's root frame can differ from DH frame 0 by a constant transform).
      flange: (4, 4) pose of the tool flange in DH frame n.
      sensor: (4, 4) pose of the F/T sensor's measurement frame in the flange frame.
      payload: :class:`Payload` attached at the flange.
      q_min, q_max: (n,) joint position limits [rad].
      qd_max: (n,) joint speed limits [rad/s].
      qdd_max: (n,) joint acceleration limits [rad/s^2].
      tau_max: (n,) joint torque limits [N m].
      name: robot model name (static metadata, e.g. ``"ur10"``).
      effects: tuple of :class:`~urhrc.model.effects.Effect`, the physical effects beyond the
        rigid body and eq. (23) that this model carries (a Stribeck term, a tilted base, a
        current offset, friction with memory...). Every consumer applies them: the dynamics
        and motor currents, the residual and the whole HRC step, the simulated plant,
        identification and the exported step (see :mod:`urhrc.model.effects`).
    """

    dh: Any
    mass: Any
    com: Any
    inertia: Any
    friction: Friction
    drive_gain: Any
    armature: Any
    gravity: Any
    base: Any
    flange: Any
    sensor: Any
    payload: Payload
    q_min: Any
    q_max: Any
    qd_max: Any
    qdd_max: Any
    tau_max: Any
    name: str = "robot"
    effects: tuple = ()

    @property
    def n(self) -> int:
        """Number of joints."""
        return int(np.shape(self.dh)[0])

    def replace(self, **changes) -> "Robot":
        """A copy with some fields changed (like ``mjx.Model.replace``)."""
        return dataclasses.replace(self, **changes)

    def with_payload(self, mass, com=(0.0, 0.0, 0.0), inertia=None) -> "Robot":
        """A copy carrying a payload of ``mass`` [kg] at ``com`` (3,) [m] in the flange frame."""
        inertia = np.zeros((3, 3)) if inertia is None else np.asarray(inertia, float)
        p = Payload(mass=np.asarray(mass, float), com=np.asarray(com, float), inertia=inertia)
        return validate(self.replace(payload=p))

    def with_effects(self, *effects) -> "Robot":
        """A copy with ``effects`` (:class:`~urhrc.model.effects.Effect`) appended (validated)."""
        return validate(self.replace(effects=tuple(self.effects) + tuple(effects)))

    def rigid(self) -> "Robot":
        """The same robot without its effects (rigid body, eq. (23) friction and K only)."""
        return self.replace(effects=())

    def astype(self, dtype) -> "Robot":
        """All array leaves cast to ``dtype`` (e.g. ``jnp.float32``)."""
        return jax.tree_util.tree_map(lambda x: np.asarray(x).astype(dtype), self)


def static_band(robot: Robot, dtype=None):
    """(n,) the static friction band ``K S / 2`` [N m] of eq. (23): at rest, static friction holds
    any joint torque within ``+-K S / 2`` without motion, so the current need not carry it (the
    Coulomb level ``S`` [A] of :class:`Friction`, the drive gains ``K`` [N m / A] of eq. (6))."""
    K = jnp.asarray(robot.drive_gain, dtype)
    return 0.5 * K * jnp.abs(jnp.asarray(robot.friction.S, K.dtype))


_SHAPES = {
    "dh": lambda n: (n, 4), "mass": lambda n: (n,), "com": lambda n: (n, 3),
    "inertia": lambda n: (n, 3, 3), "drive_gain": lambda n: (n,), "armature": lambda n: (n,),
    "gravity": lambda n: (3,), "base": lambda n: (4, 4), "flange": lambda n: (4, 4), "sensor": lambda n: (4, 4),
    "q_min": lambda n: (n,), "q_max": lambda n: (n,), "qd_max": lambda n: (n,),
    "qdd_max": lambda n: (n,), "tau_max": lambda n: (n,),
}


def validate(robot: Robot, n_joints: int | None = None) -> Robot:
    """Check shapes, joint count and finiteness of a robot description.

    Call it on concrete (not traced) robots; constructors call it for you.

    Args:
      robot: the description to check.
      n_joints: required number of joints, or None for any.

    Returns:
      ``robot`` unchanged.

    Raises:
      RobotDescriptionError: naming the field, what is wrong and how to fix it.
    """
    dh = np.asarray(robot.dh)
    if dh.ndim != 2 or dh.shape[1] != 4:
        raise RobotDescriptionError(
            f"robot.dh has shape {dh.shape}; expected (n, 4) with columns [a, alpha, d, theta_offset]")
    n = dh.shape[0]
    if n_joints is not None and n != n_joints:
        raise RobotDescriptionError(f"robot has {n} joints, expected {n_joints}")
    for name, shape in _SHAPES.items():
        v = np.asarray(getattr(robot, name))
        if v.shape != shape(n):
            raise RobotDescriptionError(
                f"robot.{name} has shape {v.shape}; expected {shape(n)} for a {n}-joint robot")
        if not np.all(np.isfinite(v)):
            raise RobotDescriptionError(f"robot.{name} contains non-finite values: {v}")
    for name in ("a", "b", "S", "alpha", "nu"):
        v = np.asarray(getattr(robot.friction, name))
        if v.shape != (n,):
            raise RobotDescriptionError(f"robot.friction.{name} has shape {v.shape}; expected ({n},)")
        if not np.all(np.isfinite(v)):
            raise RobotDescriptionError(f"robot.friction.{name} contains non-finite values: {v}")
    p = robot.payload
    for name, shape in (("mass", ()), ("com", (3,)), ("inertia", (3, 3))):
        v = np.asarray(getattr(p, name))
        if v.shape != shape:
            raise RobotDescriptionError(f"robot.payload.{name} has shape {v.shape}; expected {shape}")
        if not np.all(np.isfinite(v)):
            raise RobotDescriptionError(f"robot.payload.{name} contains non-finite values: {v}")
    # (a negative armature is allowed: see the Robot docstring)
    if np.any(np.asarray(robot.mass) < 0) or float(np.asarray(p.mass)) < 0:
        raise RobotDescriptionError("link or payload masses must be >= 0 [kg]")
    if np.any(np.asarray(robot.drive_gain) <= 0):
        raise RobotDescriptionError(
            f"robot.drive_gain must be > 0 [N m/A]; got {np.asarray(robot.drive_gain)}")
    if np.any(np.asarray(robot.q_min) >= np.asarray(robot.q_max)):
        raise RobotDescriptionError("robot.q_min must be below robot.q_max on every joint")
    _validate_effects(robot, n)
    return robot


def _validate_effects(robot: Robot, n: int) -> None:
    effects = robot.effects
    if not isinstance(effects, tuple):
        raise RobotDescriptionError(f"robot.effects must be a tuple of urhrc.Effect, got {type(effects).__name__}")
    for k, e in enumerate(effects):
        if not isinstance(e, Effect):
            raise RobotDescriptionError(f"robot.effects[{k}] is a {type(e).__name__}, not a urhrc.Effect; "
                                        "fix: build it with urhrc.make_effect(kind, joint, **params)")
        if e.kind not in REGISTRY:
            raise RobotDescriptionError(f"robot.effects[{k}]: unknown kind {e.kind!r}; known: {sorted(REGISTRY)}")
        t = REGISTRY[e.kind]
        if t.coupled and e.joint != -1:
            raise RobotDescriptionError(f"robot.effects[{k}]: {e.kind!r} acts on all joints; give joint=-1")
        if not t.coupled and not 0 <= e.joint < n:
            raise RobotDescriptionError(f"robot.effects[{k}]: {e.kind!r} on joint index {e.joint} (0-based); "
                                        f"the robot has joints 1..{n}")
        missing = set(t.param_names) - set(e.params)
        if missing:
            raise RobotDescriptionError(f"robot.effects[{k}] ({e.kind}) lacks parameter(s) {sorted(missing)}")
        for name, v in e.params.items():
            if not np.all(np.isfinite(np.asarray(v))):
                raise RobotDescriptionError(f"robot.effects[{k}] ({e.kind}).{name} is not finite: {v}")
