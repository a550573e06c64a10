"""What the simulated "real" robot is: true parameters, extra effects, sensor models.

A :class:`Truth` differs from the nominal model the way a real UR differs from
the manufacturer's data: other drive gains, other first moments, friction of
eq. (23) and possibly more effects (see :mod:`urhrc.model.effects`). The effects are the
true robot's own (``truth.robot.effects``: one model type for truth and model alike). Truths
compose: ``truth.with_effects(make("stribeck", 2, fs=3.0))``.
"""
from __future__ import annotations

import dataclasses
from typing import Any

import jax
import numpy as np

from ..model.catalog import PAPER_DRIVE_GAINS, ur10
from ..model.effects import Effect
from ..model.robot import Friction, Payload, Robot, validate
from .errors import ModelErrors


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class Sensors:
    """Sensor noise and quantisation, as a UR and an ATI Mini45 report them.

    Attributes:
      q_std: joint position noise (6,) [rad] (encoders: tiny).
      qd_std: joint velocity noise (6,) [rad/s].
      current_std: motor current noise (6,) [A].
      current_lsb: current quantisation step () [A] (0: none).
      ft_force_std: F/T force noise () [N]; ft_torque_std: () [N m].
      ft_bias: F/T sensor bias (6,) [N, N m] (removed by taring in the residual step).
    """

    q_std: Any
    qd_std: Any
    current_std: Any
    current_lsb: Any
    ft_force_std: Any
    ft_torque_std: Any
    ft_bias: Any

    @staticmethod
    def ur10(noise: float = 1.0) -> "Sensors":
        """Typical noise levels scaled by ``noise`` (0 gives a noise-free plant)."""
        s = float(noise)
        return Sensors(q_std=np.full(6, 1e-5 * s), qd_std=np.full(6, 2e-4 * s),
                       current_std=np.array([0.05, 0.08, 0.06, 0.03, 0.03, 0.03]) * s,
                       current_lsb=np.asarray(1e-3 if s > 0 else 0.0),
                       ft_force_std=np.asarray(0.1 * s), ft_torque_std=np.asarray(0.005 * s),
                       ft_bias=np.array([1.5, -0.8, 2.0, 0.05, -0.03, 0.02]) * (1.0 if s > 0 else 0.0))


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class Truth:
    """The plant's parameters.

    Attributes:
      robot: the true arm *without* the tool: rigid body, drive gains K, friction of eq. (23)
        and its ``effects`` (the :class:`~urhrc.model.effects.Effect` the nominal model may
        lack; :meth:`with_effects` appends to them). Its ``payload`` is what an experiment
        attaches, e.g. ``robot.with_payload(4.002)``; none by default.
      sensors: :class:`Sensors`.
      tool: :class:`~urhrc.model.robot.Payload` (mass (), com (3,) [m] and inertia, flange
        frame) of the tool / part holder mounted behind the F/T sensor. It loads the joints
        (the plant simulates :meth:`loaded_robot`, ``robot`` with the tool merged into its
        payload) *and* the F/T sensor feels its weight. The model-side counterpart is
        ``nominal.with_payload(tool.mass, tool.com)`` (as :func:`urhrc.hrc.hrc_step` uses).
      servo_gain: (6,) natural frequency ``w`` [rad/s] of the UR's joint position/velocity
        cascade (critically damped: ``kp = w^2``, ``kv = 2 w``; see :func:`urhrc.sim.plant.servo`).
      servo_ff: feed-forward of the servo's model-based torque, 0..1.
      servo_windup: () anti-windup bound [rad] on the servo's position error ``q_ref - q`` and on
        its integral state.
      servo_ki: (6,) integral gain [1/s] of the servo's position loop (0: none, a PD cascade; see
        :func:`urhrc.sim.plant.servo`). Stable for ``0 <= ki < 2 w``.
      servo_ff_friction: () fraction 0..1 of the eq. (23) friction ``tau_f`` the servo feeds forward
        (1: the servo knows the true friction; 0: it knows none and its feedback holds it). The
        effects' torques (friction with memory, ...) are never fed forward.
      errors: None (default: none) or :class:`~urhrc.sim.errors.ModelErrors`, the model-error
        processes (held static friction, release, speed-dependent error and wander) the plant
        applies as a joint torque no model knows (:func:`ur10e_real_truth` with ``matched=True``).
    """

    robot: Robot
    sensors: Sensors = dataclasses.field(default_factory=Sensors.ur10)
    tool: Payload = dataclasses.field(default_factory=Payload.none)
    servo_gain: Any = dataclasses.field(default_factory=lambda: SERVO_W.copy())
    servo_ff: Any = dataclasses.field(default_factory=lambda: np.asarray(1.0))
    servo_windup: Any = dataclasses.field(default_factory=lambda: np.asarray(0.05))
    servo_ki: Any = dataclasses.field(default_factory=lambda: np.zeros(6))
    servo_ff_friction: Any = dataclasses.field(default_factory=lambda: np.asarray(1.0))
    errors: Any = None

    def loaded_robot(self) -> Robot:
        """``robot`` with ``tool`` merged into its payload: the rigid body the plant simulates.

        With no payload on ``robot`` this is ``robot.with_payload(tool.mass, tool.com, tool.inertia)``;
        otherwise the two are combined into one rigid payload (total mass, common COM, inertia
        about it by the parallel-axis theorem). Call on concrete (not traced) truths.
        """
        return validate(self.robot.replace(payload=merge_payloads(self.robot.payload, self.tool)))

    def with_effects(self, *effects: Effect) -> "Truth":
        """A copy whose ``robot`` has ``effects`` appended (``robot.with_effects``, validated)."""
        return dataclasses.replace(self, robot=self.robot.with_effects(*effects))

    def replace(self, **kw) -> "Truth":
        return dataclasses.replace(self, **kw)


#: natural frequency [rad/s] of the joint servo (the UR's position+velocity cascade under speedj)
SERVO_W = np.full(6, 150.0)


def merge_payloads(a: Payload, b: Payload) -> Payload:
    """One rigid payload equivalent to ``a`` and ``b`` both fixed to the flange (flange frame)."""
    ma, mb = float(np.asarray(a.mass)), float(np.asarray(b.mass))
    ca, cb = np.asarray(a.com, float), np.asarray(b.com, float)
    Ia, Ib = np.asarray(a.inertia, float), np.asarray(b.inertia, float)
    m = ma + mb
    if m <= 0:
        return Payload(mass=np.zeros(()), com=np.zeros(3), inertia=np.zeros((3, 3)))
    c = (ma * ca + mb * cb) / m
    shift = lambda mi, d: mi * (np.dot(d, d) * np.eye(3) - np.outer(d, d))  # noqa: E731
    return Payload(mass=np.asarray(m), com=c, inertia=Ia + Ib + shift(ma, ca - c) + shift(mb, cb - c))


#: friction of eq. (23) of the size the paper saw (0.4-1.4 A at the speeds of Fig. 7)
PAPER_FRICTION = Friction(
    a=np.array([0.90, 1.20, 0.80, 0.70, 0.65, 0.60]),          # [A s/rad]
    b=np.array([-0.45, -0.60, -0.50, -0.30, -0.28, -0.25]),    # [A]
    S=np.array([0.90, 1.25, 1.00, 0.62, 0.55, 0.50]),          # [A]
    alpha=np.array([45.0, 40.0, 42.0, 50.0, 55.0, 60.0]),       # [s/rad]
    nu=np.array([0.002, -0.001, 0.001, 0.0, -0.002, 0.001]),   # [rad/s]
)


#: reflected rotor inertia (rotor inertia x gear ratio^2, harmonic drives ~1:101) [kg m^2]. Not in the
#: paper's model (negligible at its accelerations); without it M_66 ~ 6e-4 kg m^2 and the
#: servo's stiffness ``M kp`` on the wrist would be unrealistically low.
ROTOR_ARMATURE = np.array([1.2, 1.2, 0.5, 0.15, 0.15, 0.15])


def paper_truth(robot: Robot | None = None, noise: float = 1.0, seed: int = 0) -> Truth:
    """A plant like the paper's UR10 against the manufacturer's data.

    The true drive gains are the paper's eqs. (19)-(20), friction is of the
    paper's size (:data:`PAPER_FRICTION`), and the link masses and centres of
    mass differ from the nominal ones by a few percent / centimetres (drawn
    with ``seed``), as the paper found for the gravity coefficients. The joints carry the
    reflected rotor inertia :data:`ROTOR_ARMATURE` (the nominal model has none). ``tool`` is a
    0.45 kg part holder (COM 4 cm out of the flange): it loads the joints and the F/T sensor;
    ``robot`` stays the bare arm (see :class:`Truth`).

    Args:
      robot: nominal robot to start from (default ``urhrc.ur10()``).
      noise: scale of the sensor noise (0: noise-free).
      seed: seed of the inertial perturbation.
    """
    nominal = ur10() if robot is None else robot
    rng = np.random.default_rng(seed)
    mass = np.asarray(nominal.mass) * (1 + 0.05 * rng.uniform(-1, 1, 6))
    com = np.asarray(nominal.com) + 0.01 * rng.uniform(-1, 1, (6, 3))
    true = nominal.replace(mass=mass, com=com, drive_gain=PAPER_DRIVE_GAINS.copy(),
                           friction=PAPER_FRICTION, armature=ROTOR_ARMATURE.copy(),
                           name=nominal.name)
    return Truth(robot=validate(true), sensors=Sensors.ur10(noise),
                 tool=Payload(mass=np.asarray(0.45), com=np.array([0.0, 0.0, 0.04]), inertia=np.zeros((3, 3))))


# ------------------------------------------------------------------ a truth around the real UR10e
def ur10e_real_truth(seed: int = 0, spread: float = 1.0, noise: float = 1.0, table: dict | None = None,
                     matched: bool = False) -> Truth:
    """A plant like the real UR10e of ``../shared/data/ur10e-real``, drawn around what was identified there.

    The parameters come from :data:`urhrc.sim.ur10e_real_table.UR10E_REAL` (identified once on the
    real 14-harmonic pair and jointwise runs; current noise measured on the static validation
    poses; see that module for the commands). Geometry and nominal inertials: :func:`urhrc.ur10e`.
    Each parameter is drawn around the table's value with ``seed`` (a different truth per seed):

    * drive gains K (6,) [N m/A]: ``K_tab exp(spread sK z)``;
    * eq. (23) friction a, b, S [A.., multiplicative: sign kept] and alpha [s/rad]:
      ``x_tab exp(spread s z)``; nu [rad/s]: ``nu_tab + spread s_nu z``;
    * memory friction (Dahl; ``memory_friction`` kind) per joint of the table: fh [A], delta [rad]
      and alpha [s/rad] multiplicative;
    * link masses x (1 + spread s_m u), COMs + spread s_c u [m] (u uniform in [-1, 1]);
    * rotor inertia (6,) [kg m^2] multiplicative;
    * sensors: current noise (6,) [A] and quantisation as measured, joint position / velocity noise
      as measured (velocity floored at 1e-5 rad/s: the UR reports 0 at rest); F/T noise and bias of
      :meth:`Sensors.ur10` (the real logs have no F/T sensor), the bias drawn per seed.

    ``z`` standard normal, relative sizes ``s`` in ``table['spread']``. ``spread = 0`` gives the
    table's values exactly (but the F/T bias still drawn). ``noise`` scales every sensor noise (0: none).
    The tool is the 0.45 kg part holder of :func:`paper_truth`.

    ``matched=True`` adds the model-error processes fitted to the real robot's residual
    (:class:`~urhrc.sim.errors.ModelErrors` from ``table['errors']``, stream ``seed``; their
    statistics and the script that fits them: :data:`urhrc.sim.ur10e_real_table.UR10E_ERRORS`).
    The matched truth has no memory friction: at 2 ms physics its Dahl elements make the plant's
    wrist chatter at rest (up to 0.03 rad/s on joint 5 where the real arm reads < 2e-4 rad/s, so a
    detector never sees the simulated arm at rest); the held level after a stop is the processes'
    instead. Off by default: the truth is then the one earlier tunings used, draw for draw.

    Returns:
      :class:`Truth` whose ``robot`` (named ``ur10e``) carries the memory-friction effects.
    """
    from ..model.catalog import ur10e
    from ..model.effects import make
    from .ur10e_real_table import UR10E_REAL
    tab = UR10E_REAL if table is None else table
    if not (np.isfinite(spread) and spread >= 0):
        raise ValueError(f"ur10e_real_truth: spread must be >= 0, got {spread!r}")
    sp = tab["spread"]
    rng = np.random.default_rng(seed)
    z = lambda shape=6: rng.standard_normal(shape)  # noqa: E731
    mul = lambda x, s: np.asarray(x, float) * np.exp(spread * s * z(np.shape(x)))  # noqa: E731
    nominal = ur10e()
    K = mul(tab["drive_gain"], sp["drive_gain"])
    fr = tab["friction"]
    alpha = mul(fr["alpha"], sp["alpha"])
    friction = Friction(a=mul(fr["a"], sp["a"]), b=mul(fr["b"], sp["b"]), S=mul(fr["S"], sp["S"]), alpha=alpha,
                        nu=np.asarray(fr["nu"], float) + spread * sp["nu"] * z())
    mass = np.asarray(nominal.mass) * (1 + spread * sp["mass"] * rng.uniform(-1, 1, 6))
    com = np.asarray(nominal.com) + spread * sp["com"] * rng.uniform(-1, 1, (6, 3))
    arm = mul(tab["armature"], sp["armature"])
    effects = []
    for j, p in sorted(tab["memory_friction"].items()):
        jj = int(j) - 1                               # the table numbers joints from 1
        e = make("memory_friction", jj, fh=float(mul(p["fh"], sp["fh"])),
                 delta=float(mul(p["delta"], sp["delta"])), alpha=float(mul(p["alpha"], sp["alpha"])))
        if not matched:                               # (drawn either way: the other draws stay the same)
            effects.append(e)
    true = nominal.replace(mass=mass, com=com, drive_gain=K, friction=friction, armature=arm, name=nominal.name)
    true = validate(true).with_effects(*effects)
    ns = tab["noise"]
    s = float(noise)
    base = Sensors.ur10(noise)
    sensors = Sensors(q_std=np.asarray(ns["q_std"], float) * s,
                      qd_std=np.maximum(np.asarray(ns["qd_std"], float), 1e-5) * s,
                      current_std=np.asarray(ns["current_std"], float) * s,
                      current_lsb=np.asarray(ns["current_lsb"] if s > 0 else 0.0),
                      ft_force_std=base.ft_force_std, ft_torque_std=base.ft_torque_std,
                      ft_bias=np.asarray(base.ft_bias) * (1 + 0.5 * rng.uniform(-1, 1, 6)))
    errors = None
    if matched:
        if "errors" not in tab:
            raise ValueError("ur10e_real_truth(matched=True): the table has no 'errors'; fix: add the fitted "
                             "processes (urhrc.sim.ur10e_real_table.UR10E_ERRORS['params'])")
        errors = ModelErrors.from_table(tab["errors"], seed=seed)
    return Truth(robot=true, sensors=sensors, errors=errors,
                 tool=Payload(mass=np.asarray(0.45), com=np.array([0.0, 0.0, 0.04]), inertia=np.zeros((3, 3))))
