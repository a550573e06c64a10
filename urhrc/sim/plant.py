"""The simulated "real" UR: MuJoCo rigid body of ``truth.robot``, a UR-like joint servo, UR-like sensors.

Physics (both backends, one physics step of length ``h``):

* Rigid body: the MuJoCo model :func:`urhrc.model.mujoco_model.build_mjmodel` of
  ``truth.loaded_robot()`` (``truth.robot`` with ``truth.tool`` merged into its payload: the
  tool loads the joints), no collisions.
* Joint servo (the UR's own controller under ``speedj``: the velocity command is integrated
  into a position reference and tracked by a position+velocity cascade with optional integral
  action), from the *true* robot, per physics step of length ``h``::

      e       = clip(q_ref_prev + h v_ref - q, +-servo_windup)        (6,) [rad]
      q_ref   = q + e
      z       = clip(z_prev + h ki e, +-servo_windup)                   (6,) [rad]
      tau_m   = clip(servo_ff (M a_ref + C qd + g + servo_ff_friction tau_f)
                     + M (w^2 (e + z) + 2 w (v_ref - qd)), +-tau_max)   (6,) [N m]

  ``w = truth.servo_gain`` (natural frequency per joint [rad/s], critically damped; M is
  MuJoCo's joint-space inertia incl. armature), ``ki = truth.servo_ki`` (6,) [1/s] and ``z``
  the integral state ``ki int e dt`` [rad] (an equivalent position offset; 0 at the start).
  With ``ki = 0`` (default) ``z`` stays 0 and each joint's error obeys
  ``e'' + 2 w e' + w^2 e = M^-1 tau_ext`` when nothing saturates: a held pose deflects by
  ``(w^2 M)^-1 tau_ext``. With ``ki > 0`` (stable for ``ki < 2 w``) it obeys
  ``e''' + 2 w e'' + w^2 e' + ki w^2 e = M^-1 d/dt tau_ext``: a constant load leaves no
  steady-state error, the integral holds it (``M w^2 z -> -tau_ext`` while
  ``|z| < servo_windup``). ``servo_ff_friction`` (0..1, default 1) is the fraction of the
  eq. (23) friction ``tau_f`` the servo knows and feeds forward; the rest (and all of the
  effects' torques) is left to the feedback. ``v_ref`` ramps linearly from the previous velocity command to
  the new one over the control period and ``a_ref`` is that ramp's slope; ``q_ref`` starts
  at ``q`` (at :meth:`Plant.c_reset` / rollout start) and integrates ``v_ref`` consistently
  with the semi-implicit integrator (perfect tracking keeps ``q = q_ref`` exactly). The clamps
  are the anti-windup: a blocked or saturated joint never stores more than ``servo_windup``
  in either. ``(q_ref, z)`` is the servo's state (:class:`ServoRef`), carried by both backends.
  The command takes effect one physics step after the controller sees the measurement (the
  step that starts at the measured state still runs on the previous ramp), so a measurement
  is an exact snapshot: its q, qd and current belong to the same instant.
* The effects are the true robot's own (``truth.robot.effects``, one model type for truth and
  model). Rigid-body kinds (payload, armature, tilt) are part of the MuJoCo body (folded in by
  :func:`~urhrc.model.mujoco_model.build_mjmodel`: extra link-n inertia, joint armature, turned
  ``opt.gravity``). Friction of eq. (23) (``truth.robot.friction``, times the true K) and the
  torque-stage kinds (:func:`urhrc.model.effects.torque`) act on the joints as
  ``qfrc_applied = -tau_f - tau_effects``; effects see the acceleration of the previous step
  (an algebraic loop otherwise) and ``tau = M qacc_prev + C qd + g``. Stateful kinds (friction
  with memory, backlash) keep their state in the plant's state: initialised by
  :func:`urhrc.model.effects.init_state` at the start, advanced once per physics step.
  Measurement kinds act on the reported current. Kinds the plant cannot simulate (a time
  delay, joint elasticity) are refused when the plant is built
  (:class:`~urhrc.model.effects.EffectNotSupported`).
* External loads (:class:`~urhrc.sim.scenarios.Load`): the body contact force at its
  point and the polishing wrench on the held part, through ``xfrc_applied`` of the
  body ``link{k}`` (at its COM ``xipos``, with the moment ``(p - xipos) x F``).

Measurements (:class:`~urhrc.hrc.types.Measurement`): q, qd (+ noise), motor currents
``i = tau_m / K_true`` through the measurement-stage effects, + noise, quantised; the F/T
wrench in the sensor frame = polishing wrench + weight of ``truth.tool`` + ``ft_bias`` +
noise (``truth.tool`` is behind the sensor, so it is in both the joint loads and the F/T
reading; whatever ``truth.robot.payload`` holds is in the joint loads only). Ground truth (:class:`Labels`) is computed with urhrc's own
kinematics (``tau_c = J_c^T F_c``, :func:`urhrc.model.kinematics.contact_torque`).
"""
from __future__ import annotations

from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ..hrc.types import Measurement
from ..model.catalog import ur10
from ..model.dynamics import friction_torque
from ..model import effects as fx
from . import errors as errs
from ..model.effects import EffectInput
from ..model.kinematics import contact_torque, frame_poses
from ..model.mujoco_model import build_mjmodel
from ..model.robot import Robot, validate
from .scenarios import Load
from .truth import Truth


class Labels(NamedTuple):
    """Ground truth of one sample (single robot; leading axes added by batching).

    Attributes:
      contact: () bool, body contact active; link: () int32 link 1..6 (0: none);
      point: (3,) contact point, DH frame ``link`` [m]; force: (3,) contact force, world [N];
      tau_c: (6,) ``J_c^T F_c`` [N m];
      polishing: () bool; ee_wrench: (6,) polishing force and moment (world, moment about
      the application point) [N, N m]; tau_e: (6,) its joint torques [N m];
      tau_ext: (6,) ``tau_c + tau_e``; wrench_true: (6,) noise- and bias-free F/T reading,
      sensor frame (polishing wrench + tool weight).
    """

    contact: Any
    link: Any
    point: Any
    force: Any
    tau_c: Any
    polishing: Any
    ee_wrench: Any
    tau_e: Any
    tau_ext: Any
    wrench_true: Any


class TrueState(NamedTuple):
    """True plant signals at a measurement instant.

    Attributes:
      q, qd: (6,) true joint positions / velocities; qacc: (6,) acceleration of the physics
      step starting at this instant; tau_motor: (6,) motor torque of that step [N m];
      tau_friction: (6,) eq. (23) torque; tau_effects: (6,) torque-stage effects;
      current: (6,) true motor current ``tau_motor / K`` [A].
    """

    q: Any
    qd: Any
    qacc: Any
    tau_motor: Any
    tau_friction: Any
    tau_effects: Any
    current: Any


class ServoRef(NamedTuple):
    """The joint servo's state between physics steps (single robot; leading axes added by batching).

    Attributes:
      q_ref: (6,) clamped position reference of the last step [rad];
      z: (6,) integral state ``ki int (q_ref - q) dt``, clamped [rad] (0 when ``servo_ki = 0``).
    """

    q_ref: Any
    z: Any


def servo_ref0(q_ref):
    """The servo's state before the first step (single or batched): reference ``q_ref`` (6,) [rad]
    (``q0 - h qd0``, so that the first step's reference is ``q0``), integral 0."""
    q_ref = jnp.asarray(q_ref)
    return ServoRef(q_ref=q_ref, z=jnp.zeros_like(q_ref))


class Kin(NamedTuple):
    """MuJoCo kinematics the applied forces need (single robot)."""

    xipos: Any        # (6, 3) COM of bodies link1..6
    site_pos: Any     # (6, 3) sites dh1..dh6
    site_mat: Any     # (6, 3, 3)
    flange_pos: Any   # (3,)
    flange_mat: Any   # (3, 3)


# ------------------------------------------------------------------------ pure functions
def effect_input(truth: Truth, q, qd, M, bias, qacc_prev, t) -> EffectInput:
    """What the plant's effects see at a physics step (single robot): ``qdd`` is the previous
    step's acceleration and ``tau = M qdd + C qd + g`` the rigid-body load [N m]."""
    return EffectInput(q=q, qd=qd, qdd=qacc_prev, t=t, tau=M @ qacc_prev + bias,
                       drive_gain=jnp.asarray(truth.robot.drive_gain, q.dtype))


def effect_init(truth: Truth, q, qd, bias, t=0.0):
    """Initial state of the true robot's effects at rest-or-moving start ``(q, qd)`` (single robot):
    :func:`urhrc.model.effects.init_state` with ``qdd = 0``, ``tau = bias`` (``C qd + g``).
    ``()`` per stateless effect."""
    x = EffectInput(q=q, qd=qd, qdd=jnp.zeros_like(q), t=jnp.asarray(t, q.dtype), tau=bias,
                    drive_gain=jnp.asarray(truth.robot.drive_gain, q.dtype), robot=truth.robot.rigid())
    s = fx.init_state(truth.robot, x)
    if truth.errors is None:
        return s
    band = 0.5 * jnp.asarray(truth.robot.drive_gain, q.dtype) * jnp.abs(jnp.asarray(truth.robot.friction.S, q.dtype))
    return s, errs.init(truth.errors, q, qd, band)    # the model-error processes' state beside the effects'


def servo(truth: Truth, q, qd, M, bias, qacc_prev, t, v_ref, a_ref, q_ref_prev, h, state=None, state_dt=None):
    """The UR joint servo and the joint friction/effects for one physics step (single robot).

    Args:
      q, qd: (6,) state at the step's start; M (6, 6), bias (6,): MuJoCo's inertia and
        ``C qd + g`` there; qacc_prev: (6,) acceleration of the previous step (for effects);
      t: time [s]; v_ref, a_ref: (6,) velocity reference of this step and its slope;
      q_ref_prev: :class:`ServoRef` of the previous step (or a bare (6,) position reference
        [rad]: integral state 0); h: physics step [s].
      state: the effects' state before this step (:func:`effect_init`; needed when the true
        robot has stateful effects, ignored otherwise); state_dt: () time since the instant
        the state belongs to [s] (``h`` between steps, 0 at the first step; default ``h``).

    Returns ``(tau_motor, qfrc_applied, current_true, tau_f, tau_eff, ref, state)`` (``ref``: the
    :class:`ServoRef` of this step (clamped reference, integral), to pass as ``q_ref_prev`` to the next;
    ``state``: the effects' state after this step).
    """
    r = truth.robot
    dt = q.dtype
    K = jnp.asarray(r.drive_gain, dt)
    tau_f = friction_torque(r, qd)
    x = effect_input(truth, q, qd, M, bias, qacc_prev, t)._replace(robot=r.rigid())
    sdt = jnp.asarray(h if state_dt is None else state_dt, dt)
    if (fx.has_state(r) or truth.errors is not None) and state is None:
        raise ValueError("servo: truth.robot has stateful effects or truth.errors is set; pass state= "
                         "(urhrc.sim.plant.effect_init)")
    es = None
    if truth.errors is not None:
        state, es = state
    tau_eff, state = fx.torque(r, x, state if fx.has_state(r) else None, sdt)
    if not isinstance(q_ref_prev, ServoRef):
        q_ref_prev = ServoRef(q_ref=q_ref_prev, z=jnp.zeros_like(q))
    cf = jnp.asarray(truth.servo_ff_friction, dt)     # (the where keeps the default's arithmetic to the bit)
    ff = jnp.asarray(truth.servo_ff, dt) * (M @ a_ref + bias + jnp.where(cf == 1.0, tau_f, cf * tau_f))
    w = jnp.asarray(truth.servo_gain, dt)
    lim = jnp.asarray(truth.servo_windup, dt)
    hh = jnp.asarray(h, dt)
    e = jnp.clip(q_ref_prev.q_ref + hh * v_ref - q, -lim, lim)
    z = jnp.clip(q_ref_prev.z + hh * jnp.asarray(truth.servo_ki, dt) * e, -lim, lim)   # integral action
    fb = M @ (w * w * (e + z) + 2.0 * w * (v_ref - qd))
    tmax = jnp.asarray(r.tau_max, dt)
    tau_m = jnp.clip(ff + fb, -tmax, tmax)
    ref = ServoRef(q_ref=q + e, z=z)
    if es is None:
        return tau_m, -tau_f - tau_eff, tau_m / K, tau_f, tau_eff, ref, state
    # the model-error processes: a torque on the joints no model knows; the load the servo holds
    # (an external torque's estimate, for the release) from its feedback, quasi-statically
    band = 0.5 * K * jnp.abs(jnp.asarray(r.friction.S, dt))
    load = -fb + tau_eff - (es.x + es.level + es.swing)
    tau_err, es = errs.step(truth.errors, es, qd, load, band, hh)
    tau_eff = tau_eff - tau_err
    return tau_m, -tau_f - tau_eff, tau_m / K, tau_f, tau_eff, ref, (state, es)


def applied_wrenches(load: Load, kin: Kin):
    """``xfrc_applied`` rows (6, 6) for bodies link1..6 (force, torque about xipos; world)."""
    dt = kin.xipos.dtype
    li = jnp.clip(load.link - 1, 0, 5)
    R, p = kin.site_mat[li], kin.site_pos[li]
    pw = R @ load.point.astype(dt) + p
    F = R @ load.force_local.astype(dt) + load.force_world.astype(dt)
    F = jnp.where(load.contact, F, 0.0)
    Tq = jnp.cross(pw - kin.xipos[li], F)
    onehot = (jnp.arange(6) == li).astype(dt)[:, None]
    body = onehot * jnp.concatenate([F, Tq])[None, :]
    pe = kin.flange_mat @ load.ee_point.astype(dt) + kin.flange_pos
    Fe = load.ee_force.astype(dt)
    Te = load.ee_moment.astype(dt) + jnp.cross(pe - kin.xipos[5], Fe)
    ee = (jnp.arange(6) == 5).astype(dt)[:, None] * jnp.concatenate([Fe, Te])[None, :]
    return body + ee


def labels_and_wrench(truth: Truth, q, load: Load) -> Labels:
    """Ground-truth labels from urhrc's kinematics (single robot)."""
    r = truth.robot
    dt = q.dtype
    poses = frame_poses(r, q)
    link = load.link
    Rk = poses[link][:3, :3]
    F = Rk @ load.force_local.astype(dt) + load.force_world.astype(dt)
    F = jnp.where(load.contact, F, 0.0)
    tau_c = contact_torque(r, q, link, load.point.astype(dt), F)
    fl = jnp.asarray(r.flange, dt)
    Tf = poses[-1] @ fl
    Ts = Tf @ jnp.asarray(r.sensor, dt)
    pe_dh = fl[:3, :3] @ load.ee_point.astype(dt) + fl[:3, 3]
    pe = Tf[:3, :3] @ load.ee_point.astype(dt) + Tf[:3, 3]
    Fe, Me = load.ee_force.astype(dt), load.ee_moment.astype(dt)
    tau_e = contact_torque(r, q, r.n, pe_dh, Fe, Me)
    m_t = jnp.asarray(truth.tool.mass, dt)
    ct = Tf[:3, :3] @ jnp.asarray(truth.tool.com, dt) + Tf[:3, 3]
    W = m_t * fx.effective_gravity(r, dt)                   # a tilted base turns gravity
    ps, Rs = Ts[:3, 3], Ts[:3, :3]
    Fw = Fe + W
    Mw = Me + jnp.cross(pe - ps, Fe) + jnp.cross(ct - ps, W)
    wrench_true = jnp.concatenate([Rs.T @ Fw, Rs.T @ Mw])
    return Labels(contact=load.contact, link=link.astype(jnp.int32), point=jnp.where(load.contact, load.point.astype(dt), 0.0),
                  force=F, tau_c=tau_c, polishing=load.polishing, ee_wrench=jnp.concatenate([Fe, Me]),
                  tau_e=tau_e, tau_ext=tau_c + tau_e, wrench_true=wrench_true)


def measure(truth: Truth, key_data, k, t, q, qd, current_true, x: EffectInput, labels: Labels) -> Measurement:
    """What the UR and the F/T sensor report (noise from ``fold_in(key, k)``)."""
    s = truth.sensors
    dt = q.dtype
    key = jax.random.fold_in(jax.random.wrap_key_data(key_data), k)
    k1, k2, k3, k4 = jax.random.split(key, 4)
    n = q.shape[0]
    i = fx.measured_current(truth.robot, x._replace(robot=truth.robot.rigid()), current_true)
    i = i + jnp.asarray(s.current_std, dt) * jax.random.normal(k3, (n,), dt)
    lsb = jnp.asarray(s.current_lsb, dt)
    i = jnp.where(lsb > 0, jnp.round(i / jnp.where(lsb > 0, lsb, 1.0)) * lsb, i)
    wstd = jnp.concatenate([jnp.full(3, s.ft_force_std, dt), jnp.full(3, s.ft_torque_std, dt)])
    w = labels.wrench_true + jnp.asarray(s.ft_bias, dt) + wstd * jax.random.normal(k4, (6,), dt)
    return Measurement(t=jnp.asarray(t, dt), q=q + jnp.asarray(s.q_std, dt) * jax.random.normal(k1, (n,), dt),
                       qd=qd + jnp.asarray(s.qd_std, dt) * jax.random.normal(k2, (n,), dt),
                       current=i, wrench=w, wrench_valid=jnp.asarray(True))


# ------------------------------------------------------------------------ the plant
class Plant:
    """The simulated UR ("what the real robot is").

    Args:
      robot: nominal robot (what the user's model believes; default ``urhrc.ur10()``); kept
        as ``plant.nominal``. The physics is built from ``truth.loaded_robot()`` (the true arm
        with the tool as payload; ``plant.loaded_robot``).
      truth: :class:`~urhrc.sim.truth.Truth` (default ``Truth(robot)``: the nominal robot
        itself, default sensor noise; its effects are ``truth.robot.effects``).
      timestep: default physics step [s] (> 0).
      integrator: MuJoCo integrator, ``"implicitfast"`` (default) or ``"euler"`` (equal here:
        no joint damping); RK4 is not supported (the servo needs a split step).

    Raises:
      EffectNotSupported: ``truth.robot`` has an effect the plant cannot simulate (a delay, joint
        elasticity); RobotDescriptionError: a payload effect that is no rigid body.

    Single-robot stepping with MuJoCo C (for a python control loop): :meth:`c_reset`,
    :meth:`c_step`. Batched simulation: :func:`urhrc.sim.rollout`.
    """

    def __init__(self, robot: Robot | None = None, truth: Truth | None = None, *, timestep: float = 0.002,
                 integrator: str = "implicitfast"):
        if robot is None and truth is None:
            robot = ur10()
        if truth is None:
            truth = Truth(robot=robot)
        if not isinstance(truth, Truth):
            raise TypeError(f"Plant: truth must be a urhrc.sim.Truth, got {type(truth).__name__}")
        validate(truth.robot)
        fx.check(truth.robot, "plant")
        if robot is not None and robot.n != truth.robot.n:
            raise ValueError(f"Plant: robot has {robot.n} joints but truth.robot has {truth.robot.n}")
        if truth.robot.n != 6:
            raise ValueError(f"Plant: only 6-joint arms are supported, truth.robot has {truth.robot.n}")
        if not np.isfinite(timestep) or timestep <= 0:
            raise ValueError(f"Plant: timestep must be > 0 [s], got {timestep!r}")
        if integrator not in ("implicitfast", "euler"):
            raise ValueError(f"Plant: integrator must be 'implicitfast' or 'euler', got {integrator!r}")
        self.nominal = truth.robot if robot is None else robot
        self.truth = truth
        self.loaded_robot = truth.loaded_robot()
        self.timestep = float(timestep)
        self.integrator = integrator
        self._mj = {}
        self._mjx = {}
        self._jit = {}
        self._c = None
        m = self.mjmodel()
        import mujoco
        name = lambda t, s: mujoco.mj_name2id(m, t, s)  # noqa: E731
        self.body_ids = np.array([name(mujoco.mjtObj.mjOBJ_BODY, f"link{i}") for i in range(1, 7)])
        self.site_ids = np.array([name(mujoco.mjtObj.mjOBJ_SITE, f"dh{i}") for i in range(1, 7)])
        self.flange_site = int(name(mujoco.mjtObj.mjOBJ_SITE, "flange"))

    @property
    def robot(self) -> Robot:
        """The true arm (``truth.robot``, without the tool; ``plant.replace(robot=...)`` sets it).

        The simulated rigid body is ``plant.loaded_robot`` (= ``truth.loaded_robot()``, the tool
        merged in): use that for the plant's dynamics, e.g. ``urhrc.motor_currents``.
        """
        return self.truth.robot

    def replace(self, **kw) -> "Plant":
        """A new plant with ``truth`` fields changed (e.g. ``robot=plant.robot.with_payload(4.0)``)."""
        return Plant(self.nominal, self.truth.replace(**kw), timestep=self.timestep, integrator=self.integrator)

    def mjmodel(self, dt: float | None = None):
        """The ``mujoco.MjModel`` of ``plant.loaded_robot`` with step ``dt`` (cached)."""
        dt = self.timestep if dt is None else float(dt)
        if not np.isfinite(dt) or dt <= 0:
            raise ValueError(f"dt must be > 0 [s], got {dt!r}")
        if dt not in self._mj:
            self._mj[dt] = build_mjmodel(self.loaded_robot, timestep=dt, integrator=self.integrator)
        return self._mj[dt]

    def mjx_model(self, dt: float | None = None):
        """The MJX model (cached per step and JAX default float dtype)."""
        from mujoco import mjx
        dt = self.timestep if dt is None else float(dt)
        key = (dt, str(jnp.zeros(()).dtype))
        if key not in self._mjx:
            self._mjx[key] = mjx.put_model(self.mjmodel(dt))
        return self._mjx[key]

    # ---------------------------------------------------------- single robot, MuJoCo C
    def c_reset(self, q0, qd0=None, *, dt: float | None = None, decimation: int = 1, seed: int = 0):
        """Start a single-robot MuJoCo C simulation at ``(q0, qd0)``; returns the first Measurement.

        Args:
          q0, qd0: (6,) initial state (qd0 default 0; the servo starts commanded to qd0 with
            its position reference at q0).
          dt: physics step [s] (default ``plant.timestep``).
          decimation: physics steps per :meth:`c_step` (control period = decimation * dt).
          seed: sensor-noise seed.
        """
        from .rollout import _CSim
        self._c = _CSim(self, dt, decimation, seed)
        return self._c.reset(q0, qd0)

    def c_step(self, qd_cmd, ext_force=None, ee_wrench=None, ee_point=None):
        """Advance one control period with velocity command ``qd_cmd`` (6,).

        Args:
          qd_cmd: (6,) joint velocity command [rad/s].
          ext_force: None or ``(link, point, force)``: a force (3,) [N, world axes] at
            ``point`` (3,) [m, DH frame ``link``] on link 1..6; or a
            :class:`~urhrc.sim.scenarios.Load`. Held for the period.
          ee_wrench: None or (6,) force/moment (world) on the held part at the flange origin.
          ee_point: None or (3,) where ``ee_wrench`` acts instead, flange frame [m].

        Returns:
          ``(Measurement, Labels)`` at the end of the period.
        """
        if self._c is None:
            raise RuntimeError("Plant.c_step: call plant.c_reset(q0) first")
        return self._c.step(qd_cmd, ext_force, ee_wrench, ee_point)
