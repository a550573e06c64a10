"""Model-error processes of the simulated truth: what a real arm's residual does that no model knows.

A rigid-body model with eq. (23) friction leaves a real UR10e's residual far from white noise
(docs/tuning.md, "A simulation matched to the robot"): at rest the torque static friction holds
sits anywhere within its band and wanders; after a stop or a released push it settles at a new
level; in motion the model's error grows with speed. :class:`ModelErrors` describes four
processes per joint, and :func:`step` advances them once per physics step. The plant
(:mod:`urhrc.sim.plant`, :func:`urhrc.sim.physics.servo`) applies their sum ``tau_err``, a torque
that no model has: the motor current carries ``-tau_err`` and the residual sees ``+tau_err``. In
motion it acts on the joint (``qfrc_applied += tau_err``, like an external torque the servo
holds); at rest static friction holds it within the band ``K S / 2`` and only the current carries
it, so the joint does not move (a real arm at rest reports qd = 0; as a torque on the joint it made
the simulated arm creep at 1-3e-4 rad/s, which a detector's motion memory read as motion). Sensor
noise stays in :class:`~urhrc.sim.truth.Sensors`.

Per joint ``j`` and physics step ``h`` (``v = max_j |qd_j|``, the arm is *moving* when
``v > v_rest``; ``age``: time since the arm last stopped):

1. **held static friction** ``level``: at each stop a new target is drawn, ``hold_std z``
   clipped to the static band ``band = K S / 2`` of the true friction; ``level`` moves to it with
   ``hold_tau`` at rest and relaxes to 0 with ``hold_tau`` in motion (sliding releases it);
2. **release**: when the load the servo holds on a joint at rest (``|tau_ext|`` estimated from its
   feedback torque) has exceeded ``release_on`` and falls back below ``release_on / 2``, the joint's target
   is drawn again, uniform within ``+-release_offset band``, reached with ``release_tau``, and a
   spring-back of ``-u rebound_max`` times the peak load (``u`` uniform in [0, 1]) decays with
   ``rebound_tau`` (the procedure of :func:`urhrc.sim.recordings.plant_push`);
3. **speed-dependent error and wander**: an Ornstein-Uhlenbeck torque ``x`` with standard
   deviation ``move_std0 + move_std1 |qd_j|`` and correlation time ``move_tau`` in motion,
   ``sqrt(rest_std^2 + (settle_std^2 - rest_std^2) exp(-age / settle_time))`` and ``rest_tau``
   at rest (the settling swing after a stop, then the wander at rest). Exact discretisation:
   ``x <- a x + sigma sqrt(1 - a^2) xi``, ``a = exp(-h / tau)``.

The random stream is the truth's ``seed`` folded with the bits of the start state (rows that
start elsewhere draw differently). All quantities in N m, s, rad/s. ``tau_err = x + level +
swing``. Pure JAX: the same code runs in both backends (state carried beside the effects').
"""
from __future__ import annotations

import dataclasses
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

#: the parameter fields of :class:`ModelErrors` that are per joint (6,)
JOINT_ERROR_FIELDS = ("rest_std", "rest_tau", "settle_std", "settle_time", "move_std0", "move_std1", "move_tau",
                "hold_std", "hold_tau", "release_on", "release_offset", "release_tau", "rebound_max",
                "rebound_tau")


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class ModelErrors:
    """Parameters of the model-error processes (see the module docstring; every field (6,) unless said).

    Attributes:
      rest_std, rest_tau: OU wander at rest, long after a stop [N m], [s].
      settle_std, settle_time: its size just after a stop [N m] and how fast that decays [s].
      move_std0, move_std1, move_tau: OU in motion, std ``move_std0 + move_std1 |qd_j|``
        [N m], [N m s/rad], correlation time [s].
      hold_std, hold_tau: held static-friction level drawn at a stop [N m] (clipped to the band)
        and its time constant [s].
      release_on: load [N m] above which a joint counts as loaded (a push); released below half.
      release_offset, release_tau: new held level after a release, uniform within
        ``+-release_offset`` times the band, and its time constant [s].
      rebound_max, rebound_tau: spring-back after a release, up to this fraction of the peak load,
        decaying with ``rebound_tau`` [s].
      v_rest: () speed [rad/s] below which the arm is at rest.
      seed: () int, the random stream.
    """

    rest_std: Any
    rest_tau: Any
    settle_std: Any
    settle_time: Any
    move_std0: Any
    move_std1: Any
    move_tau: Any
    hold_std: Any
    hold_tau: Any
    release_on: Any
    release_offset: Any
    release_tau: Any
    rebound_max: Any
    rebound_tau: Any
    v_rest: Any = dataclasses.field(default_factory=lambda: np.asarray(0.005))
    seed: Any = dataclasses.field(default_factory=lambda: np.asarray(0, np.uint32))

    @staticmethod
    def from_table(tab: dict, seed: int = 0) -> "ModelErrors":
        """From a dict of the fields (lists of 6 for the per-joint ones; ``v_rest`` optional).

        Raises ValueError naming a missing or misshapen field.
        """
        kw = {}
        for f in JOINT_ERROR_FIELDS:
            if f not in tab:
                raise ValueError(f"ModelErrors: the table has no '{f}'; fix: add it (6 values per joint)")
            x = np.asarray(tab[f], float)
            if x.shape != (6,) or not np.all(np.isfinite(x)):
                raise ValueError(f"ModelErrors: '{f}' must be 6 finite numbers, got {tab[f]!r}")
            kw[f] = x
        for f in ("rest_tau", "settle_time", "move_tau", "hold_tau", "release_tau", "rebound_tau"):
            if np.any(kw[f] <= 0):
                raise ValueError(f"ModelErrors: '{f}' must be > 0 [s], got {tab[f]!r}")
        return ModelErrors(**kw, v_rest=np.asarray(float(tab.get("v_rest", 0.005))),
                           seed=np.asarray(int(seed) & 0xFFFFFFFF, np.uint32))

    def replace(self, **kw) -> "ModelErrors":
        return dataclasses.replace(self, **kw)


class ErrorState(NamedTuple):
    """The processes' state (single robot). ``key`` (2,) uint32 raw key data; ``x``, ``level``,
    ``target``, ``target_tau``, ``swing``, ``swing_tau``, ``peak`` (6,); ``loaded`` (6,) bool;
    ``moving`` () bool; ``age`` () [s] since the last stop."""

    key: Any
    x: Any
    level: Any
    target: Any
    target_tau: Any
    swing: Any
    swing_tau: Any
    peak: Any
    loaded: Any
    moving: Any
    age: Any


def init(err: ModelErrors, q, qd, band) -> ErrorState:
    """The state at the start ``(q, qd)`` (single robot; ``band`` (6,) [N m] the static band): the
    key from ``seed`` folded with the bits of ``q`` and ``qd``; the held level drawn as at a stop
    (a recording starts at rest where an unrecorded motion stopped), the other processes at 0;
    the clock ``age`` as if the arm had stopped long ago."""
    dt = q.dtype
    mix = jnp.sum(jnp.asarray(q) * jnp.arange(1, 7)) + jnp.sum(jnp.asarray(qd))
    bits = jax.lax.bitcast_convert_type(mix.astype(jnp.float32), jnp.uint32)
    key = jax.random.fold_in(jax.random.fold_in(jax.random.key(0), jnp.asarray(err.seed, jnp.uint32)), bits)
    key, k0 = jax.random.split(key)
    z = jnp.zeros(6, dt)
    v = jnp.max(jnp.abs(qd))
    band = jnp.asarray(band, dt)
    lv = jnp.clip(jnp.asarray(err.hold_std, dt) * jax.random.normal(k0, (6,), dt), -band, band)
    lv = jnp.where(v > jnp.asarray(err.v_rest, dt), 0.0, lv)
    return ErrorState(key=jax.random.key_data(key), x=z, level=lv, target=lv, target_tau=jnp.asarray(err.hold_tau, dt),
                      swing=z, swing_tau=jnp.asarray(err.rebound_tau, dt), peak=z, loaded=jnp.zeros(6, bool),
                      moving=v > jnp.asarray(err.v_rest, dt), age=jnp.asarray(1e3, dt))


def step(err: ModelErrors, s: ErrorState, qd, load, band, h) -> tuple[Any, ErrorState]:
    """Advance the processes over one physics step ``h`` [s] (single robot).

    Args:
      qd: (6,) joint velocities; load: (6,) the load the servo holds [N m] (an external torque
        estimate, for the release); band: (6,) static friction band ``K S / 2`` [N m].

    Returns ``(tau_err (6,) [N m], state)``.
    """
    dt = qd.dtype
    P = lambda f: jnp.asarray(getattr(err, f), dt)  # noqa: E731
    h = jnp.asarray(h, dt)
    key = jax.random.wrap_key_data(s.key)
    key, k1, k2, k3 = jax.random.split(key, 4)
    moving = jnp.max(jnp.abs(qd)) > P("v_rest")
    stop = s.moving & ~moving
    age = jnp.where(stop, 0.0, s.age + h)
    # (3) speed-dependent error in motion, settling swing and wander at rest: one OU torque
    rest2 = P("rest_std") ** 2 + (P("settle_std") ** 2 - P("rest_std") ** 2) * jnp.exp(-age / P("settle_time"))
    sig = jnp.where(moving, P("move_std0") + P("move_std1") * jnp.abs(qd), jnp.sqrt(jnp.maximum(rest2, 0.0)))
    a = jnp.exp(-h / jnp.where(moving, P("move_tau"), P("rest_tau")))
    x = a * s.x + sig * jnp.sqrt(1.0 - a * a) * jax.random.normal(k1, (6,), dt)
    # (1) held static friction: a new level at each stop
    band = jnp.asarray(band, dt)
    hold = jnp.clip(P("hold_std") * jax.random.normal(k2, (6,), dt), -band, band)
    target = jnp.where(stop, hold, s.target)
    ttau = jnp.where(stop, P("hold_tau"), s.target_tau)
    # (2) release of a held load: new level and a spring-back
    mag = jnp.abs(load)
    on = P("release_on")
    loaded = jnp.where(s.loaded, mag > 0.5 * on, mag > on) & ~moving        # pushes on an arm at rest
    peak = jnp.where(loaded, jnp.where(mag > jnp.abs(s.peak), load, s.peak), s.peak)
    rel = s.loaded & ~loaded & ~moving
    u = jax.random.uniform(k3, (6, 2), dt)
    target = jnp.where(rel, P("release_offset") * band * (2.0 * u[:, 0] - 1.0), target)
    ttau = jnp.where(rel, P("release_tau"), ttau)
    swing = jnp.where(rel, -u[:, 1] * P("rebound_max") * s.peak, s.swing)
    peak = jnp.where(rel, 0.0, peak)
    target = jnp.where(moving & ~rel, 0.0, target)
    ttau = jnp.where(moving & ~rel, P("hold_tau"), ttau)
    b = jnp.exp(-h / ttau)
    level = target + (s.level - target) * b
    swing = swing * jnp.exp(-h / s.swing_tau)
    tau = x + level + swing
    return tau, ErrorState(key=jax.random.key_data(key), x=x, level=level, target=target, target_tau=ttau,
                           swing=swing, swing_tau=s.swing_tau, peak=peak, loaded=loaded, moving=moving, age=age)
