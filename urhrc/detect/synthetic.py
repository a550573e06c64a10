"""Planted pushes: a contact torque written into a recording at rest, with its labels (pure).

A position-controlled arm at rest answers a push ``tau_c`` with motor torque: at rest eq. (1)
gives ``K i = g(q) + tau_f - tau_c``, so the push appears in the currents as ``-tau_c / K``.
:func:`plant_push` adds that to a recording, and optionally what a real arm shows around a
push (Sec. "planted pushes" of docs/detection_ur10e.md): the joints yield a little while the
force changes (``qd``), spring back after the release (a short torque of the other sign while
moving), and friction holds a different torque afterwards (an offset within the static
friction band, reached with a time constant). The truth is returned as an event
``{"t_start", "t_end", "link"}``.
"""
from __future__ import annotations

import numpy as np
from ..model.kinematics import point_jacobian


def push_profile(t, t0, rise, hold, fall):
    """(N,) in [0, 1]: raised-cosine rise over ``rise`` s from ``t0``, ``hold`` s at 1, fall over ``fall`` s."""
    t = np.asarray(t, float)
    u = np.zeros_like(t)
    a, b, c = t0 + rise, t0 + rise + hold, t0 + rise + hold + fall
    up = (t >= t0) & (t < a)
    u[up] = 0.5 - 0.5 * np.cos(np.pi * (t[up] - t0) / rise)
    u[(t >= a) & (t < b)] = 1.0
    dn = (t >= b) & (t < c)
    u[dn] = 0.5 + 0.5 * np.cos(np.pi * (t[dn] - b) / fall)
    return u


def contact_torque(robot, q, link: int, point, force):
    """``tau_c = J_c^T F`` (n,) [N m] of a force (3,) [N] at ``point`` (3,) in DH frame ``link`` (eq. (2))."""
    import jax.numpy as jnp
    J = point_jacobian(robot, jnp.asarray(q, float), int(link), jnp.asarray(point, float))
    return np.asarray(J[:3].T @ jnp.asarray(force, float))


def plant_push(arrays: dict, robot, t0: float, link: int, point, force, rise=0.25, hold=0.5, fall=0.12,
               offset=None, offset_tau=0.5, rebound=0.0, rebound_tau=0.15, yield_speed=0.0,
               tremor=0.0, seed=0):
    """A copy of ``arrays`` (``t``, ``q``, ``qd``, ``current``, ...) with a push planted at ``t0``.

    Args:
      arrays: recording arrays (:func:`urhrc.detect.core.dataset_arrays`), robot at rest.
      robot: the model whose drive gains turn torque into current.
      t0: onset [s]. link: 1..n. point: (3,) [m] in DH frame ``link``. force: (3,) [N], base axes.
      rise, hold, fall: the push profile [s] (:func:`push_profile`).
      offset: (n,) torque friction holds after the push [N m] (None: none), reached with
        time constant ``offset_tau`` [s].
      rebound: spring-back after the release, a fraction of the peak torque of the other sign,
        decaying with ``rebound_tau`` [s], while the joints move back at ``yield_speed``.
      yield_speed: joint speed [rad/s] while the force changes (and during the rebound), on the
        joints the push loads.
      tremor: relative force fluctuation of a hand (white noise, low-passed at ~3 Hz).

    Returns:
      ``(arrays, event)``: the event is ``{"t_start": t0, "t_end": end of the fall, "link": link}``.
    """
    t = np.asarray(arrays["t"], float)
    q0 = np.asarray(arrays["q"][0])
    tau = contact_torque(robot, q0, link, point, force)
    u = push_profile(t, t0, rise, hold, fall)
    rng = np.random.default_rng(seed)
    if tremor > 0:
        w = rng.standard_normal(len(t))
        dt = float(np.median(np.diff(t)))
        a = 1 - np.exp(-2 * np.pi * 3.0 * dt)
        for k in range(1, len(w)):
            w[k] = w[k - 1] + a * (w[k] - w[k - 1])
        u = u * (1 + tremor * w / (np.std(w) + 1e-12))
    t_end = t0 + rise + hold + fall
    tau_t = u[:, None] * tau[None, :]
    after = np.clip(t - t_end, 0, None)
    post = t >= t_end
    if rebound > 0:
        tau_t = tau_t - (post * rebound * np.exp(-after / rebound_tau))[:, None] * tau[None, :]
    if offset is not None:
        tau_t = tau_t + (post * (1 - np.exp(-after / offset_tau)))[:, None] * np.asarray(offset)[None, :]
    K = np.asarray(robot.drive_gain, float)
    out = {k: np.array(v, copy=True) for k, v in arrays.items()}
    out["current"] = out["current"] - tau_t / K
    if yield_speed > 0:
        du = np.gradient(push_profile(t, t0, rise, hold, fall), t)
        loaded = np.abs(tau) > 0.1 * np.max(np.abs(tau))
        s = np.clip(du / (np.max(np.abs(du)) + 1e-12), -1, 1)
        if rebound > 0:
            s = s - post * np.exp(-after / rebound_tau)
        out["qd"] = out["qd"] + yield_speed * s[:, None] * (loaded * np.sign(tau))[None, :]
    return out, {"t_start": float(t0), "t_end": float(t_end), "link": int(link)}
