"""The plant's physics, one step at a time (pure JAX): ground-truth labels and state, the UR
servo, the sensors, the contact wrenches. :class:`urhrc.sim.plant.Plant` and both simulators
(:mod:`urhrc.sim.csim`, MuJoCo C; :mod:`urhrc.sim.rollout`, MJX) are built on it; see
:mod:`urhrc.sim.plant` for the physics in words.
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
from ..model.effects import EffectInput
from ..model.kinematics import contact_torque, frame_poses, point_jacobian
from ..model.mujoco_model import build_mjmodel
from ..model.robot import Robot, static_band, validate
from . import errors as errs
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
    band = static_band(truth.robot, q.dtype)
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
    band = static_band(r, dt)
    held0 = jnp.where(es.moving, 0.0, jnp.clip(es.x + es.level + es.swing, -band, band))
    load = -fb + tau_eff - (es.x + es.level + es.swing - held0)
    tau_err, es = errs.step(truth.errors, es, qd, load, band, hh)
    # at rest static friction holds the processes' torque within its band: the motor current carries
    # it and the joint does not move (a real arm at rest reports qd = 0; as a torque on the joint it
    # made the simulated arm creep, which a detector's motion memory reads as motion). In motion, and
    # beyond the band, it acts on the joint and the servo holds it.
    held = jnp.where(es.moving, 0.0, jnp.clip(tau_err, -band, band))
    tau_eff = tau_eff - (tau_err - held)
    return tau_m, -tau_f - tau_eff, (tau_m - held) / K, tau_f, tau_eff, ref, (state, es)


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
