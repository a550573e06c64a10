"""The step's ``update`` re-arranged for whole recordings: one owner of the replay's two parts.

A recording replayed through the HRC step (``urhrc detect``: :func:`urhrc.detect.core.replay_function`;
the tuning evaluator: :func:`urhrc.tune.evaluate.evaluator`) evaluates ``update`` in two parts,
with the step's own functions (:mod:`urhrc.hrc.step`):

1. :func:`tick_terms`, state-free, so every tick at once (``jax.vmap``): the input sanitising,
   ``M, C^T qd, g, J``, ``tau_e`` of eq. (2), ``p = M qd``, the load ``K i`` and, when the model
   has no stateful effect, ``beta`` of eq. (3) with its stateless effects;
2. :func:`tick_update`, in a ``jax.lax.scan`` over the state: the input checks against the last
   accepted time, the residual recursion of eq. (3)/(4), stateful effects (friction with memory,
   backlash) and the detector (and the least-squares isolation when the gains ask for it; ``x`` may
   hold the tick's ``frames``, :func:`~urhrc.hrc.isolation.link_frames`, computed once for many
   candidates), with the step's accept/resync selections.

Same numbers as ``update`` ticked row by row to float64 rounding (``tests/detect/test_core.py``).
The admittance law (eq. (5)) is not here: a caller that needs the command evaluates it on the
state :func:`tick_update` returns (``urhrc.tune.evaluate``).
"""
from __future__ import annotations

from typing import NamedTuple

import jax.numpy as jnp

from ..model import effects as fx
from ..model.small import mv
from .detection import detection_update
from .isolation import latch_link, latch_peak, link_frames, link_points
from .residual import model_torques, residual_beta, residual_recursion
from .step import GAP, OK, admit, ft_joint_torque, sanitise, select, step_kinematics


class Structure(NamedTuple):
    """What the replay's program depends on beyond the (traced) parameters.

    Attributes:
      dt_nom: [s] the nominal period (1 / rate). max_age, max_gap: [s] the input checks'.
      method: the residual's discretisation (``"exact"`` or ``"euler"``).
      stateful: the robot has stateful effects (their ``model_torques`` run in the scan).
      isolation: the step's isolation rule (``"last_joint"`` or ``"least_squares"``,
        :mod:`urhrc.hrc.isolation`), or ``"peak"``: the least-squares rule's peak tracking
        without its fit (the detector's ``link`` is then 1 in contact, 0 off, and
        :func:`tick_update` also returns the tick's ``(take, e)``: a caller that needs only each
        episode's final link fits it once from the ``e`` and ``q`` of its last take,
        :func:`~urhrc.hrc.isolation.episode_link`; ``urhrc.tune.evaluate``).
    """

    dt_nom: float
    max_age: float
    max_gap: float
    method: str
    stateful: bool
    isolation: str = "last_joint"


def structure(robot, gains: dict, rate: float) -> Structure:
    """The :class:`Structure` of the step that :func:`urhrc.hrc.gains.build_step` builds from these
    resolved ``gains`` at ``rate`` [Hz] for ``robot`` (the step's robot: ``step.robot``)."""
    return Structure(dt_nom=1.0 / float(rate), max_age=gains["max_age"], max_gap=gains["max_gap"],
                     method=gains["method"], stateful=fx.has_state(robot), isolation=gains["isolation"])


def tick_terms(robot, meas, dtype, ft, ft_bias, effects0, s: Structure):
    """The state-free terms of one tick of ``update``.

    Args:
      robot: the step's robot (``step.robot``). meas: :class:`~urhrc.hrc.types.Measurement`.
      dtype: float dtype. ft: :class:`~urhrc.hrc.ft.FTCalibration`. ft_bias: (6,) the tare.
      effects0: :attr:`~urhrc.hrc.residual.ResidualState.effects` at init (for the stateless effects).
      s: :class:`Structure`.

    Returns:
      ``(x, (q, J_flange, T_flange))``: ``x`` the dict :func:`tick_update` reads (``t``, ``finite``,
      ``qd``, ``p``, ``load``, and ``beta``, or with stateful effects ``q``, ``current``, ``ctq``,
      ``g``, ``tau_e``); then the sanitised ``q`` and the flange's Jacobian and pose (for eq. (5)).
    """
    tk, finite, qk, qdk, ik, wk = sanitise(meas, dtype)
    M, ctq, g, Jf, Tf, Rs, Js = step_kinematics(robot, qk, qdk)
    _, tau_e = ft_joint_torque(wk, robot, Rs, Js, ft, ft_bias)
    K = jnp.asarray(robot.drive_gain, dtype)
    x = dict(t=tk, finite=finite, qd=qdk, p=mv(M, qdk), load=K * ik)     # p = M qd; K i (eq. (6))
    if s.stateful:
        x.update(q=qk, current=ik, ctq=ctq, g=g, tau_e=tau_e)
    else:
        if s.isolation in ("least_squares", "peak"):
            x["q"] = qk
        tau, tau_f, _ = model_torques(robot, effects0, tk, qk, qdk, ik, s.dt_nom)
        x["beta"] = residual_beta(ctq, g, tau_f, tau, tau_e)
    return x, (qk, Jf, Tf)


def tick_update(robot, carry, x, params, wrench_valid, s: Structure):
    """One tick of the state: ``(carry, reason)``.

    Args:
      robot: the step's robot. carry: ``(r, p, t, effects, detection)`` after the previous tick
      (the residual, momentum and time of the last accepted tick, the effects' and detector's state).
      x: the tick's :func:`tick_terms`. params: :class:`~urhrc.hrc.step.HRCParams`.
      wrench_valid: () bool. s: :class:`Structure`.

    Returns:
      the carry after the tick (a rejected tick keeps it; a gap re-anchors the momentum and the
      clock) and ``reason`` () int32 (:data:`~urhrc.hrc.step.REASONS`); with ``s.isolation ==
      "peak"`` also ``(take () bool, e (n,))``: the tick was accepted and is its episode's peak so
      far, and the residual less its baseline there.
    """
    r_prev, p_prev, t_prev, fx_state, det = carry
    reason, dt_meas = admit(x["t"], x["finite"], wrench_valid, t_prev, s.dt_nom, s.max_age, s.max_gap, now=x["t"])
    ok = reason == OK
    resync = ok | (reason == GAP)
    dts = jnp.where(ok, dt_meas, s.dt_nom)
    if s.stateful:
        tau, tau_f, fx_new = model_torques(robot, fx_state, x["t"], x["q"], x["qd"], x["current"], dts)
        beta = residual_beta(x["ctq"], x["g"], tau_f, tau, x["tau_e"])
        fx_state = select(ok, fx_new, fx_state)
    else:
        beta = x["beta"]
    gain = jnp.asarray(params.residual.gain, x["p"].dtype)
    r = jnp.where(ok, residual_recursion(r_prev, p_prev, x["p"], beta, dts, gain, s.method), r_prev)
    p_prev = jnp.where(resync, x["p"], p_prev)
    t_prev = jnp.where(resync, x["t"], t_prev)
    det_new, _ = detection_update(det, r, x["qd"], dts, params.detection, load=x["load"])
    if s.isolation == "least_squares":        # the step's least-squares isolation (urhrc.hrc.isolation)
        frames = x["frames"] if "frames" in x else (lambda: link_frames(robot, x["q"]))
        link, peak = latch_link(det.link, det.iso_peak, det_new.contact, r - det_new.baseline, frames,
                                link_points(robot), params.detection.iso_sigma, params.detection.iso_tol)
        det_new = det_new._replace(link=link, iso_peak=peak)
    elif s.isolation == "peak":
        e = r - det_new.baseline
        take, peak = latch_peak(det.link, det.iso_peak, det_new.contact, e, params.detection.iso_sigma)
        det_new = det_new._replace(link=det_new.contact.astype(jnp.int32), iso_peak=peak)
        det = select(ok, det_new, det)
        return (r, p_prev, t_prev, fx_state, det), reason, (ok & take, e)
    det = select(ok, det_new, det)
    return (r, p_prev, t_prev, fx_state, det), reason
