"""Closed-loop, batched simulation of the plant under labelled scenarios.

``rollout(plant, scen, controller, dt)`` runs every scenario row for ``scen.duration``
seconds: at each control tick ``k`` (every ``decimation`` physics steps of ``dt``) the plant
is measured (:class:`~urhrc.hrc.types.Measurement`), the controller's
``update(state, meas) -> (state, qd_cmd, info)`` gives a joint-velocity command, and the
plant's servo ramps towards it over the control period and integrates it into its position
reference (see :mod:`urhrc.sim.plant`).

Backends:

* ``"mjx"``: MJX, ``jax.lax.scan`` over ticks inside ``jax.vmap`` over scenarios, one
  ``jax.jit`` per (plant, controller, shape, dt, decimation) (cached); default when a GPU
  is present.
* ``"mujoco"``: MuJoCo C ``MjData`` per scenario stepped from python (``mj_step1`` /
  ``mj_step2``), the controller and servo jitted and vmapped over the batch; default on CPU.

Both use the same servo/sensor/label code and agree to rounding (float64). The servo's state
(:class:`~urhrc.sim.plant.ServoRef`: position reference and integral) and the state of the
true robot's stateful effects (friction with memory, backlash) are part of the plant's state in
both: the MJX scan carries them, the C backend keeps them beside each ``MjData``.
"""
from __future__ import annotations

from typing import Any, Callable, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ..hrc.types import Measurement
from .plant import (Kin, Labels, Plant, TrueState, applied_wrenches, effect_init, effect_input, labels_and_wrench,
                    measure, servo, servo_ref0)
from .scenarios import Load, Scenario, load_at, reference
from .csim import CSim, Controller, _controller_for, tracking_controller  # noqa: F401 (re-exported)


class Traces(NamedTuple):
    """Result of :func:`rollout`, **batch-major**: every leaf is (B, T, ...) except ``t`` (T,).

    Attributes:
      t: (T,) tick times [s] (tick k at ``k * decimation * dt``).
      meas: :class:`Measurement` the controller received at each tick.
      qd_cmd: (B, T, 6) the command it returned.
      info: the controller's info dict.
      labels: :class:`~urhrc.sim.plant.Labels` (ground truth at the measured instant).
      state: :class:`~urhrc.sim.plant.TrueState` (true q, qd, qacc, torques, currents).
    """

    t: Any
    meas: Measurement
    qd_cmd: Any
    info: Any
    labels: Labels
    state: TrueState


def _check(plant, scen, dt, decimation, backend):
    if not isinstance(plant, Plant):
        raise TypeError(f"rollout: plant must be a urhrc.sim.Plant, got {type(plant).__name__}")
    if not isinstance(scen, Scenario):
        raise TypeError(f"rollout: scen must be a urhrc.sim.Scenario (from urhrc.sim.scenarios), "
                        f"got {type(scen).__name__}")
    if dt is None:
        dt = plant.timestep
    if not np.isfinite(dt) or dt <= 0:
        raise ValueError(f"rollout: dt must be > 0 [s], got {dt!r}")
    if isinstance(decimation, bool) or not isinstance(decimation, (int, np.integer)) or decimation < 1:
        raise ValueError(f"rollout: decimation must be an int >= 1, got {decimation!r}")
    if backend is None:
        backend = "mjx" if jax.default_backend() == "gpu" else "mujoco"
    if backend not in ("mjx", "mujoco"):
        raise ValueError(f"rollout: backend must be 'mjx' or 'mujoco', got {backend!r}")
    n_ticks = int(round(scen.duration / (dt * decimation)))
    if n_ticks < 1:
        raise ValueError(f"rollout: scen.duration = {scen.duration} s is shorter than one control "
                         f"period ({dt * decimation} s)")
    return float(dt), int(decimation), backend, n_ticks


def rollout(plant: Plant, scen: Scenario, controller=None, dt: float | None = None, *,
            decimation: int = 1, backend: str | None = None) -> Traces:
    """Simulate every scenario row in closed loop.

    Args:
      plant: the :class:`~urhrc.sim.plant.Plant`.
      scen: :class:`~urhrc.sim.scenarios.Scenario` batch (B rows; ``scen.duration`` seconds).
      controller: None (the reference tracker :func:`tracking_controller`), a
        :class:`Controller`, or a factory ``scen_row -> Controller`` (called per row inside vmap:
        lets a controller use the row's reference, ``reference(scen_row, t)``).
      dt: physics step [s] (default ``plant.timestep``).
      decimation: physics steps per control tick (e.g. 4: 2 ms physics, 8 ms control as CB3).
      backend: "mjx" or "mujoco" (default: "mjx" on GPU, else "mujoco").

    Returns:
      :class:`Traces` (batch-major), T = round(duration / (dt * decimation)) ticks.
    """
    dt, dec, backend, T = _check(plant, scen, dt, decimation, backend)
    if backend == "mjx":
        fn = _mjx_runner(plant, controller, T, dec, dt)
        meas, cmd, info, lab, st = fn(scen)
    else:
        sim = CSim(plant, dt, dec, seed=None, scen=scen)
        meas, cmd, info, lab, st = sim.run(controller, T)
    t = np.arange(T) * dec * dt
    return Traces(t=t, meas=meas, qd_cmd=cmd, info=info, labels=lab, state=st)


# ------------------------------------------------------------------------------ MJX
def _mjx_runner(plant: Plant, controller, T: int, dec: int, dt: float):
    dtype = jnp.zeros(()).dtype
    key = ("mjx", id(controller), T, dec, dt, str(dtype))
    if key in plant._jit:
        return plant._jit[key][1]
    from mujoco import mjx
    m = plant.mjx_model(dt)
    truth = plant.truth
    bids, sids, fl = plant.body_ids, plant.site_ids, plant.flange_site
    integ = mjx.euler if plant.integrator == "euler" else mjx.implicit

    def pre(d):
        d = mjx.fwd_position(m, d)
        d = mjx.fwd_velocity(m, d)
        kin = Kin(xipos=d.xipos[bids], site_pos=d.site_xpos[sids], site_mat=d.site_xmat[sids].reshape(6, 3, 3),
                  flange_pos=d.site_xpos[fl], flange_mat=d.site_xmat[fl].reshape(3, 3))
        return d, mjx.full_m(m, d), d.qfrc_bias, kin

    def post(d, tau, qfrc, xfrc):
        d = d.replace(ctrl=tau, qfrc_applied=qfrc, xfrc_applied=d.xfrc_applied.at[bids].set(xfrc))
        d = mjx.fwd_actuation(m, d)
        d = mjx.fwd_acceleration(m, d)
        d = d.replace(qacc=d.qacc_smooth)
        return integ(m, d)

    def run_one(s):
        ctrl = _controller_for(controller, s)
        q0, qd0, _ = reference(s, 0.0)
        d = mjx.make_data(m).replace(qpos=q0.astype(dtype), qvel=qd0.astype(dtype))
        cs = ctrl.init(q0, qd0)
        z = jnp.zeros(6, dtype)
        fx0 = effect_init(truth, d.qpos, d.qvel, pre(d)[2], d.time)     # effects' state (plant state)

        def tick(carry, k):
            d, cs, cmd_prev, slope, qacc_prev, qref_prev, fxs, t_fx = carry
            t = d.time
            d, M, bias, kin = pre(d)
            load = load_at(s, t)
            q, qd = d.qpos, d.qvel
            tau, qfrc, i_true, tau_f, tau_eff, qref, fxs = servo(truth, q, qd, M, bias, qacc_prev, t, cmd_prev, slope,
                                                                 qref_prev, dt, fxs, t - t_fx)
            xfrc = applied_wrenches(load, kin)
            x = effect_input(truth, q, qd, M, bias, qacc_prev, t)
            lab = labels_and_wrench(truth, q, load)
            meas = measure(truth, s.key, k, t, q, qd, i_true, x, lab)
            cs, cmd, info = ctrl.update(cs, meas)
            cmd = jnp.asarray(cmd, dtype)
            d = post(d, tau, qfrc, xfrc)
            qacc0 = d.qacc
            new_slope = (cmd - cmd_prev) / (dec * dt)

            def sub(c, j):
                d, qr, fxs, t_fx = c
                d, M, bias, kin = pre(d)
                v = cmd_prev + (j / dec) * (cmd - cmd_prev)
                tau, qfrc, *_, qr, fxs = servo(truth, d.qpos, d.qvel, M, bias, d.qacc, d.time, v, new_slope, qr, dt,
                                               fxs, d.time - t_fx)
                return (post(d, tau, qfrc, applied_wrenches(load_at(s, d.time), kin)), qr, fxs, d.time), None
            t_fx = t
            if dec > 1:
                (d, qref, fxs, t_fx), _ = jax.lax.scan(sub, (d, qref, fxs, t_fx), jnp.arange(1, dec, dtype=dtype))
            st = TrueState(q=q, qd=qd, qacc=qacc0, tau_motor=tau, tau_friction=tau_f,
                           tau_effects=tau_eff, current=i_true)
            return (d, cs, cmd, new_slope, d.qacc, qref, fxs, t_fx), (meas, cmd, info, lab, st)

        qref0 = servo_ref0((q0 - dt * qd0).astype(dtype))   # servo state: the first step's reference is q0
        carry0 = (d, cs, qd0.astype(dtype), z, z, qref0, fx0, d.time)
        _, out = jax.lax.scan(tick, carry0, jnp.arange(T))
        return out

    fn = jax.jit(jax.vmap(run_one))
    plant._jit[key] = (controller, fn)          # keep the controller alive: id() stays unique
    return fn


# ------------------------------------------------------------------------------ MuJoCo C
