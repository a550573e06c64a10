"""Effects with memory: friction that holds a torque at rest, and hysteresis in the transmission.

eq. (23) and the other kinds of :mod:`urhrc.model.effects` are memoryless functions of
``(q, qd, qdd, t)``. A real joint at rest holds a friction torque that depends on the way it
came to rest: after a motion in +q the bristles of the contacts (the teeth and bearings of the
harmonic drive) stay deflected in +q, so the motor keeps supplying that torque while the joint
stands still; after a motion in -q the held torque has the other sign. These kinds carry that
state through time (``init``/``update`` of :class:`~urhrc.model.effects.EffectType`, evaluated
with ``jax.lax.scan`` over a recording, and carried in the plant's state and the residual
step's state).

Both kinds are written as the *memory form of eq. (23)'s Coulomb step*: their torque is
``K f (w - m(qd))`` with ``w`` in [-1, 1] the memory state and ``m(qd) = tanh(alpha qd / 2)
= 2 sigmoid(alpha qd) - 1``, the shape of eq. (23)'s sigmoid. At a steady speed (after a travel
of many ``delta``) ``w = sign(qd) = m(qd)`` and the term vanishes, so it does not count twice the
Coulomb part that eq. (23) (``b + S/2 + (S/2) m(qd)``) already has; at rest it is ``K f w``: the
held torque, ``+K f`` after a long enough motion in +q, ``-K f`` in -q. With ``alpha`` equal to
eq. (23)'s ``alpha`` of the joint, the sum with eq. (23) is ``a qd + b + S/2 + (S/2 - f) m(qd)
+ f w``: for ``f = S/2`` the memoryless Coulomb step is replaced by the memory one entirely,
and for ``f <= S/2`` the sum's memoryless part still rises with speed (a larger ``alpha`` than
eq. (23)'s, or ``f > S/2``, makes it fall with speed near 0: negative damping there).
Parameters are in current units like eq. (23): the torque is ``K``
(``x.drive_gain``) times them.

Kinds (registry name: parameters):

* ``"memory_friction"``: ``fh`` [A], ``delta`` [rad], ``alpha`` [s/rad]. Pre-sliding friction with
  memory, the Dahl model (Dahl 1968; Dahl 1976). In its space (travel) domain form with exponent
  1, ``dw/dq = (1 - w sign(dq)) / delta``: the friction follows the joint's travel ``q`` since the
  last reversal, exponentially over the pre-sliding travel ``delta`` (the rest stiffness is
  ``K fh / delta`` [N m/rad]). It is integrated exactly over each sample's travel
  ``dq = q - q_prev``: ``w <- s + (w - s) exp(-|dq| / delta)``, ``s = sign(dq)``. This is exact
  for a motion that does not reverse within the sample, stable for any step (the map is a
  contraction towards +-1 and never overshoots however stiff ``fh / delta``), smooth in the
  parameters, and does not depend on ``dt`` (the Dahl model is rate-independent).
* ``"backlash"``: ``fb`` [A], ``beta`` [rad], ``alpha`` [s/rad]. Hysteresis in the transmission
  (the lost motion of a harmonic drive: its torque-twist curve is a loop): an elastic-perfectly
  plastic (Prandtl stop) operator on the joint travel, ``w <- clip(w + dq / beta, -1, 1)``. After
  a reversal the torque changes linearly over a travel of ``2 beta`` from ``-K fb`` to ``+K fb``
  and then stays; unlike the Dahl curve it has a corner where it saturates. Exact for any step,
  piecewise linear (differentiable almost everywhere).

Why Dahl. The LuGre model (Canudas de Wit, Olsson, Astrom, Lischinsky 1995) is the Dahl model
plus a Stribeck curve in the bristle's steady state, bristle damping ``sigma1`` and viscous
friction. The Stribeck and viscous parts are memoryless and already kinds of their own
(``stribeck``, eq. (23)); the damping term makes the model non-passive for some parameters
(Barabanov & Ortega 2000) and, with stiff bristles, needs an implicit step at the plant's 2 ms.
The elasto-plastic model (Dupont, Hayward, Armstrong, Altpeter 2002) removes the drift of
Dahl/LuGre under small oscillating forces with a breakaway displacement (it is the ``backlash``
kind's stop operator with a smooth transition); the generalized Maxwell-slip model (Al-Bender,
Lampaert, Swevers 2005) adds non-local memory with N elements, i.e. N states and 2N parameters
per joint, more than current measurements at rest can identify. The Dahl model is the smallest
model that holds a direction-dependent torque at rest: one state, two physical parameters (one
linear), smooth, and exactly integrable.

References:
  P. R. Dahl, "A solid friction model", Aerospace Corp. TOR-0158(3107-18)-1, 1968; "Solid
  friction damping of mechanical vibrations", AIAA J. 14(12), 1976.
  C. Canudas de Wit et al., "A new model for control of systems with friction", IEEE TAC 40(3), 1995.
  P. Dupont et al., "Single state elastoplastic friction models", IEEE TAC 47(5), 2002.
  F. Al-Bender, V. Lampaert, J. Swevers, "The generalized Maxwell-slip model", IEEE TAC 50(11), 2005.

Caveat: both kinds are driven by the joint's travel, so a consumer that feeds them measured
positions lets encoder noise walk the state a little (each sample moves ``w`` by at most
``|dq| / delta``; the UR's 1e-5 rad noise against ``delta`` ~ 1e-3 rad is about 1 %).
"""
from __future__ import annotations

from typing import Any, NamedTuple

import jax.numpy as jnp
import numpy as np

from .registry import EffectType, register


class MemoryState(NamedTuple):
    """State of a memory kind on one joint (scalars).

    Attributes:
      w: () memory state in [-1, 1] (the held torque is ``K f w`` at rest).
      q: () joint position of the sample the state belongs to [rad].
    """

    w: Any
    q: Any


def _coulomb(p, x):
    return jnp.tanh(0.5 * p["alpha"] * x.qd)           # = 2 sigmoid(alpha qd) - 1, eq. (23)'s shape


def _init(p, x):
    """At the first sample: the state a steady motion at ``qd`` would have (0 at rest), so the
    term starts at zero whatever the speed."""
    return MemoryState(w=_coulomb(p, x), q=jnp.asarray(x.q, jnp.result_type(x.q, p["alpha"])))


def dahl_step(w, dq, delta):
    """Dahl's model (exponent 1) integrated exactly over a travel ``dq`` [rad]: the new ``w``."""
    s = jnp.sign(dq)
    return s + (w - s) * jnp.exp(-jnp.abs(dq) / delta)


def stop_step(w, dq, beta):
    """The Prandtl stop (elastic-perfectly plastic) operator over a travel ``dq`` [rad]."""
    return jnp.clip(w + dq / beta, -1.0, 1.0)


def _friction_update(p, s, x, dt):
    w = dahl_step(s.w, x.q - s.q, p["delta"])
    return MemoryState(w=w, q=jnp.asarray(x.q, s.q.dtype)), x.drive_gain * p["fh"] * (w - _coulomb(p, x))


def _backlash_update(p, s, x, dt):
    w = stop_step(s.w, x.q - s.q, p["beta"])
    return MemoryState(w=w, q=jnp.asarray(x.q, s.q.dtype)), x.drive_gain * p["fb"] * (w - _coulomb(p, x))


def _stateful_fn(kind):
    def fn(p, x):
        raise TypeError(f"effect {kind!r} carries state through time: evaluate it with "
                        "urhrc.model.effects.torque(robot, x, state, dt) (state from init_state) or over a "
                        "recording with urhrc.model.effects.recording_currents")
    return fn


_ALPHA_GRID = (20.0, 45.0, 100.0)

register(EffectType(
    "memory_friction",
    "friction with memory (Dahl pre-sliding): the joint holds +-K fh at rest, in the direction of its last "
    "motion, built up over a travel delta [rad] after each reversal",
    ("fh", "delta", "alpha"), {"fh": 0.0, "delta": 1e-3, "alpha": 45.0}, "torque", _stateful_fn("memory_friction"),
    lin=("fh",), grid={"delta": tuple(float(v) for v in np.geomspace(2e-4, 2e-2, 6)), "alpha": _ALPHA_GRID},
    signature="the error at rest depends on the direction of the last motion (a held current of about +-fh "
              "that flips sign with each reversal)",
    hint="move joint {j} in short point-to-point steps, alternately up and down, resting a second after each",
    init=_init, update=_friction_update))

register(EffectType(
    "backlash",
    "hysteresis in the transmission (lost motion): after each reversal the torque changes linearly over a "
    "travel of 2 beta [rad] from -K fb to +K fb, then stays (a stop operator on the joint travel)",
    ("fb", "beta", "alpha"), {"fb": 0.0, "beta": 2e-3, "alpha": 45.0}, "torque", _stateful_fn("backlash"),
    lin=("fb",), grid={"beta": tuple(float(v) for v in np.geomspace(5e-4, 5e-2, 6)), "alpha": _ALPHA_GRID},
    signature="the error at rest depends on the direction of the last motion, and after a reversal it "
              "changes linearly with the travel until it saturates",
    hint="move joint {j} in small steps of growing size (0.1 to 5 degrees), alternately up and down, "
         "resting after each",
    init=_init, update=_backlash_update))
