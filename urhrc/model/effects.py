"""Pluggable physical effects: a model is a rigid body plus a list of effects.

An :class:`Effect` is a small term with a name (its registry ``kind``), the
joint it acts on, and a dict of parameters (a pytree). Each kind is registered
once in :data:`REGISTRY` with a one-line physical description, its parameter
names and defaults, and a function. The same registry serves the simulator
(effects of a plant's truth), identification (fitting the model's effects) and
diagnosis (fitting candidate effects to what the model leaves unexplained).

Two stages:

* ``"torque"`` effects add a joint torque to the left-hand side of eq. (1),
  like friction: the motor has to supply it. Signature
  ``fn(params, x) -> (n,) [N m]`` with ``x`` an :class:`EffectInput` of one sample.
* ``"measurement"`` effects change what the current sensor reports:
  ``fn(params, x, i) -> (n,) [A]`` maps the true current ``i`` to the measured one.
  (A time delay between current and position is a measurement effect evaluated
  on whole trajectories; see ``urhrc.diagnose``.)

Registering a new kind::

    register(EffectType("my_effect", "one line of physics", ("k",), {"k": 0.0},
                        stage="torque", fn=lambda p, x: ...))

makes it simulable, identifiable and diagnosable at once.
"""
from __future__ import annotations

import dataclasses
from typing import Any, Callable, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from .rigid import eq23, gravity, inverse_dynamics
from .registry import (PAYLOAD_PARAMS, REGISTRY, Effect, EffectInput, EffectType, _of_kind,  # noqa: F401
                       effective_armature, effective_gravity, link_params_extra, make, register, tilt_rotation)


def _joint_input(x: EffectInput, j: int) -> EffectInput:
    return EffectInput(q=x.q[j], qd=x.qd[j], qdd=x.qdd[j], t=x.t, tau=x.tau[j], drive_gain=x.drive_gain[j],
                       robot=x.robot, tau_dd=None if x.tau_dd is None else x.tau_dd[j])


def effect_torque(effects, x: EffectInput):
    """Sum of the torque-stage effects' joint torques (n,) [N m] for one sample."""
    out = jnp.zeros_like(x.qd)
    for e in effects:
        t = e.type
        if t.stage != "torque":
            continue
        if t.coupled:
            out = out + t.fn(e.params, x)
        else:
            out = out.at[e.joint].add(t.fn(e.params, _joint_input(x, e.joint)))
    return out


def apply_measurement(effects, x: EffectInput, current):
    """Current (n,) [A] as reported after the measurement-stage effects."""
    for e in effects:
        t = e.type
        if t.stage != "measurement":
            continue
        if t.coupled:
            current = t.fn(e.params, x, current)
        else:
            current = current.at[e.joint].set(t.fn(e.params, _joint_input(x, e.joint), current[e.joint]))
    return current


def apply_trajectory(effects, t, current):
    """Current (N, n) [A] after the trajectory-level effects (e.g. ``delay``) of ``effects``.

    Per-sample :func:`apply_measurement` leaves these out; apply this to whole recordings.
    """
    for e in effects:
        if e.type.trajectory is not None:
            current = e.type.trajectory(e.params, t, current, e.joint)
    return current


# --- the model's effects: what every consumer calls -----------------------------------------
# A robot carries its effects (``robot.effects``). Rigid-body kinds (payload, armature, tilt) are
# folded into M, C, g by the dynamics; torque kinds add to the joint torque next to eq. (23);
# measurement kinds map the true motor current to the reported one (and back, for the residual).

#: what each consumer can give an effect, and what it cannot do
CONSUMERS = {
    "dynamics": dict(inputs={"qdd", "tau", "tau_dd"}, state=False, trajectory=False,
                     what="per-sample motor currents (urhrc.motor_currents)",
                     fix="evaluate whole recordings with urhrc.model.effects.recording_currents"),
    "recording": dict(inputs={"qdd", "tau", "tau_dd"}, state=True, trajectory=True,
                      what="a whole recording (identification, diagnosis)", fix=""),
    "residual": dict(inputs={"tau"}, state=True, trajectory=False,
                     what="the residual and the HRC step (it sees q, qd, t and K i per sample)",
                     fix="remove the effect from the model the step is built on, or correct the "
                         "recording (a delay: shift the current column)"),
    "plant": dict(inputs={"qdd", "tau"}, state=True, trajectory=False,
                  what="the simulated plant (MuJoCo C and MJX)",
                  fix="simulate without it (a delay or elasticity needs a plant model of its own)"),
}


class EffectNotSupported(ValueError):
    """An effect of the model cannot be applied by this consumer (the message says why and what to do)."""


def check(robot, consumer: str) -> None:
    """Raise :class:`EffectNotSupported` if a consumer cannot apply one of ``robot.effects``.

    Args:
      robot: a :class:`~urhrc.model.robot.Robot`.
      consumer: ``"dynamics"``, ``"recording"``, ``"residual"`` or ``"plant"`` (see :data:`CONSUMERS`).
    """
    c = CONSUMERS[consumer]
    for e in getattr(robot, "effects", ()):
        t = e.type
        where = "all joints" if e.joint < 0 else f"joint {e.joint + 1}"
        why = None
        if t.rigid is not None:
            continue
        if t.trajectory is not None and not c["trajectory"]:
            why = "it acts on whole recordings, not on one sample"
        elif set(t.needs) - c["inputs"]:
            why = f"it needs {', '.join(sorted(set(t.needs) - c['inputs']))}, which {consumer} does not have"
        elif t.stateful and not c["state"]:
            why = "it carries state through time (friction with memory)"
        elif consumer == "residual" and t.stage == "measurement" and t.inverse is None:
            why = "its measured current cannot be inverted to the true one"
        if why:
            raise EffectNotSupported(f"effect {e.kind!r} on {where} cannot be applied by {c['what']}: {why}; "
                                     f"fix: {c['fix']}")


def _acting(robot, stage):
    return [(k, e) for k, e in enumerate(getattr(robot, "effects", ()))
            if e.type.rigid is None and e.type.stage == stage and e.type.trajectory is None]


def has_state(robot) -> bool:
    """True if one of the robot's effects carries state through time."""
    return any(e.type.stateful for e in getattr(robot, "effects", ()))


def _groups(robot):
    """The robot's stateful effects grouped by kind (static): ``[(kind, (k, ...)), ...]`` with
    ``k`` the effects' indices in ``robot.effects``, kinds in order of first appearance."""
    out: dict = {}
    for k, e in enumerate(getattr(robot, "effects", ())):
        if e.type.stateful:
            out.setdefault(e.kind, []).append(k)
    return [(kind, tuple(ks)) for kind, ks in out.items()]


@jax.tree_util.register_pytree_node_class
class EffectStates:
    """State of a robot's stateful effects, one state per kind: the states of all effects of a
    kind stacked along a leading axis (one ``(m,)`` array per leaf for ``m`` effects of the kind),
    so that a scan carries them as vectors and updates each kind in one vector operation.

    Why stacked (XLA:CPU, jax 0.10): a ``while`` loop (a scan) whose body XLA estimates to touch
    less than 1,024 bytes a step (``xla_cpu_small_while_loop_byte_threshold``) is compiled into
    one kernel (tens of ns a step); a larger one runs its body op by op, and a body of more than
    8 ops on buffers over 512 bytes (the scan's input and output rows) as a concurrent task graph
    set up again each step (about 1 us). With one scalar state per effect each effect brought its
    own ops and reads of the sample's rows, and 3 effects crossed both lines (see
    ``benchmarks/RESULTS.md``, bench_memory).

    Reads as the tuple it replaces, one entry per effect of ``robot.effects``:
    ``states[k]`` is effect ``k``'s own state (a pytree of scalars; ``()`` for a stateless
    effect), ``len(states)`` the number of effects.

    Attributes:
      groups: tuple, one stacked state per kind (the pytree children).
      where: static; per effect ``(group, position)`` or None (stateless).
    """

    def __init__(self, groups, where):
        self.groups = tuple(groups)
        self.where = tuple(where)

    def tree_flatten(self):
        return self.groups, self.where

    @classmethod
    def tree_unflatten(cls, where, groups):
        return cls(groups, where)

    def __len__(self):
        return len(self.where)

    def __getitem__(self, k):
        if self.where[k] is None:
            return ()
        g, i = self.where[k]
        return jax.tree_util.tree_map(lambda a: a[i], self.groups[g])

    def __iter__(self):
        return (self[k] for k in range(len(self)))

    def __repr__(self):
        return f"EffectStates({list(self)!r})"


def _where(robot, groups):
    where = [None] * len(getattr(robot, "effects", ()))
    for g, (_, ks) in enumerate(groups):
        for i, k in enumerate(ks):
            where[k] = (g, i)
    return tuple(where)


def _joints_input(x: EffectInput, joints):
    """``x`` at the joints ``joints`` (static tuple), stacked: (m,) arrays (``t`` and ``robot`` not)."""
    j = np.asarray(joints)
    if np.array_equal(j, np.arange(j[0], j[0] + len(j))):
        take = lambda a: a[j[0]:j[0] + len(j)]  # a slice
    else:                                                                   # static slices, no gather
        take = lambda a: jnp.stack([a[int(i)] for i in j])
    return EffectInput(q=take(x.q), qd=take(x.qd), qdd=take(x.qdd), t=x.t, tau=take(x.tau),
                       drive_gain=take(x.drive_gain), robot=None,
                       tau_dd=None if x.tau_dd is None else take(x.tau_dd))


def _spread(v, joints, n):
    """(n,) vector with ``v[i]`` added at ``joints[i]`` (static) and 0 elsewhere: a pad or static
    slices (XLA fuses them with their producer; a scatter it runs as operations of its own)."""
    j = np.asarray(joints)
    if np.array_equal(j, np.arange(j[0], j[0] + len(j))):
        return jnp.pad(v, (int(j[0]), n - int(j[0]) - len(j)))
    zero = jnp.zeros((), v.dtype)
    return jnp.stack([sum((v[i] for i in np.flatnonzero(j == jj)), zero) if jj in j else zero
                      for jj in range(n)])


_XJ_AXES = EffectInput(q=0, qd=0, qdd=0, t=None, tau=0, drive_gain=0, robot=None, tau_dd=0)


def _stacked(robot, ks):
    """The parameters of effects ``ks`` stacked: dict name -> (m,) array."""
    es = [robot.effects[k] for k in ks]
    return {name: jnp.stack([jnp.asarray(e.params[name]) for e in es]) for name in es[0].params}


def init_state(robot, x: EffectInput):
    """Initial state of the robot's effects: an :class:`EffectStates` (one stacked state per
    stateful kind; indexable per effect like a tuple), or ``()`` per effect if none is stateful."""
    groups = _groups(robot)
    if not groups:
        return tuple(() for _ in getattr(robot, "effects", ()))
    out = []
    for kind, ks in groups:
        t = REGISTRY[kind]
        xj = _joints_input(x, [robot.effects[k].joint for k in ks])
        out.append(jax.vmap(lambda p, xj, t=t: t.init(p, xj._replace(robot=x.robot)),
                            in_axes=(0, _XJ_AXES))(_stacked(robot, ks), xj))
    return EffectStates(out, _where(robot, groups))


def _as_states(robot, groups, state):
    """``state`` as :class:`EffectStates` (a tuple of per-effect states is stacked; True if it was)."""
    if isinstance(state, EffectStates):
        return state, False
    per = list(state)
    stack = lambda *a: jnp.stack(a)
    return EffectStates([jax.tree_util.tree_map(stack, *[per[k] for k in ks]) for _, ks in groups],
                        _where(robot, groups)), True


def _packable(g):
    leaves = jax.tree_util.tree_leaves(g)
    return len({(a.dtype, a.shape) for a in leaves}) == 1 and leaves[0].ndim == 1


def _rows(st):
    """Each kind's state of ``st`` as one ``(leaves, m)`` array where its leaves are (m,) arrays of
    one dtype (else the kind's pytree as it is): the carry of :func:`recording_currents`' scan."""
    return tuple(jnp.stack(jax.tree_util.tree_leaves(g)) if _packable(g) else g for g in st.groups)


def _unrows(c, like, batched=False):
    """Inverse of :func:`_rows` (``like``: the :class:`EffectStates` ``c`` was made from, or one of
    the same robot); ``batched``: ``c``'s arrays have a leading sample axis, ``(N, leaves, m)``."""
    groups = []
    for a, g in zip(c, like.groups):
        if _packable(g):
            td = jax.tree_util.tree_structure(g)
            groups.append(jax.tree_util.tree_unflatten(td, [a[:, i] if batched else a[i]
                                                             for i in range(td.num_leaves)]))
        else:
            groups.append(a)
    return EffectStates(groups, like.where)


def _with_robot(robot, x):
    return x._replace(robot=robot.replace(effects=())) if x.robot is None else x


def _stateful_torque(robot, x: EffectInput, st, dt):
    """``(tau (n,) [N m], next EffectStates)`` of the robot's stateful torque kinds, each kind
    one vector update (``st``: :class:`EffectStates`)."""
    out = jnp.zeros_like(x.qd)
    new = list(st.groups)
    for kind, ks in _groups(robot):
        t = REGISTRY[kind]
        if t.stage != "torque":
            continue
        g, joints = st.where[ks[0]][0], [robot.effects[k].joint for k in ks]
        new[g], v = jax.vmap(lambda p, s, xj, t=t: t.update(p, s, xj._replace(robot=x.robot), dt),
                             in_axes=(0, 0, _XJ_AXES))(_stacked(robot, ks), st.groups[g], _joints_input(x, joints))
        out = out + _spread(v, joints, out.shape[0])
    return out, EffectStates(new, st.where)


def _stateless_torque(robot, x: EffectInput):
    """Joint torque (n,) [N m] of the robot's memoryless torque kinds."""
    return effect_torque([e for _, e in _acting(robot, "torque") if not e.type.stateful], x)


def torque(robot, x: EffectInput, state=None, dt=None):
    """Joint torque (n,) [N m] of the robot's torque-stage effects (rigid kinds excluded: they are
    in M, C, g), and their next state.

    Stateful effects of one kind are updated together, as one vector (:class:`EffectStates`).

    Args:
      robot: the model; x: one sample (``x.robot`` is filled in for coupled kinds).
      state: from :func:`init_state` (needed if :func:`has_state`), the state before the sample
        (a tuple of per-effect states is accepted too, and then returned as one).
      dt: () time since the previous sample [s] (stateful effects).

    Returns:
      ``(tau (n,), state)``.
    """
    x = _with_robot(robot, x)
    groups = _groups(robot)
    if not any(REGISTRY[kind].stage == "torque" for kind, _ in groups):
        return _stateless_torque(robot, x), (tuple(() for _ in getattr(robot, "effects", ())) if state is None
                                             else state)
    if state is None or dt is None:
        raise EffectNotSupported(f"effect {groups[0][0]!r} carries state: pass state= and dt=")
    st, legacy = _as_states(robot, groups, state)
    out, st = _stateful_torque(robot, x, st, dt)
    return out + _stateless_torque(robot, x), (tuple(st) if legacy else st)


def measured_current(robot, x: EffectInput, current):
    """Current (n,) [A] as the sensor reports it after the robot's measurement effects."""
    for _, e in _acting(robot, "measurement"):
        t = e.type
        if t.coupled:
            current = t.fn(e.params, x, current)
        else:
            current = current.at[e.joint].set(t.fn(e.params, _joint_input(x, e.joint), current[e.joint]))
    return current


def true_current(robot, x: EffectInput, current):
    """Inverse of :func:`measured_current`: the motor current (n,) [A] behind a reading."""
    for _, e in reversed(_acting(robot, "measurement")):
        t = e.type
        if t.inverse is None:
            raise EffectNotSupported(f"effect {e.kind!r}: its reading cannot be inverted")
        if t.coupled:
            current = t.inverse(e.params, x, current)
        else:
            current = current.at[e.joint].set(t.inverse(e.params, _joint_input(x, e.joint), current[e.joint]))
    return current


def recording_currents(robot, t, q, qd, qdd, i_rigid, tau=None, tau_dd=None):
    """The model's motor currents (N, n) [A] along a whole recording, all effects applied.

    ``i_rigid`` (N, n) is the current of the rigid body and eq. (23) (``motor_currents`` of the
    model without its effects, rigid kinds folded in). Stateful effects run as one
    ``jax.lax.scan`` (the first sample initialises them), trajectory effects (a delay) last.

    Args:
      t: (N,) [s]; q, qd, qdd: (N, n); tau: (N, n) rigid-body torque [N m] (load-dependent
        kinds); tau_dd: (N, n) its second time derivative (elasticity) or None.
    """
    K = jnp.asarray(robot.drive_gain, i_rigid.dtype)
    tau = i_rigid * K if tau is None else tau
    xs = EffectInput(q=q, qd=qd, qdd=qdd, t=t, tau=tau, drive_gain=jnp.broadcast_to(K, q.shape),
                     robot=None, tau_dd=tau_dd)
    rb = robot.replace(effects=())
    one = lambda x: x._replace(robot=rb)                                   # noqa: E731
    xn = xs._replace(robot=None)
    tau_fx = jax.vmap(lambda x: _stateless_torque(robot, one(x)))(xn)
    if has_state(robot):
        s0 = init_state(robot, one(jax.tree_util.tree_map(lambda a: a[0], xn)))
        dts = jnp.concatenate([jnp.zeros(1, t.dtype), jnp.diff(t)])
        # the scan carries the states only, each kind's leaves as one (leaves, m) array, so that its
        # body stays small (XLA:CPU then runs the whole loop as one kernel: EffectStates says why);
        # the torques follow from the state before each sample, for all samples at once
        def body(c, inp):
            c = _rows(_stateful_torque(robot, one(inp[0]), _unrows(c, s0), inp[1])[1])
            return c, c
        c0 = _rows(s0)
        c_after = jax.lax.scan(body, c0, (xn, dts))[1]                   # (N, leaves, m) per kind
        s_before = _unrows(jax.tree_util.tree_map(lambda a0, a: jnp.concatenate([a0[None], a[:-1]]), c0, c_after),
                           s0, batched=True)
        tau_fx = tau_fx + jax.vmap(lambda x, s, dt_: _stateful_torque(robot, one(x), s, dt_)[0])(xn, s_before, dts)
    i = i_rigid + tau_fx / K
    i = jax.vmap(lambda x, c: measured_current(robot, one(x), c))(xs._replace(robot=None), i)
    return apply_trajectory([e for e in getattr(robot, "effects", ()) if e.type.trajectory is not None], t, i)


def _eq23(*args):
    return eq23(*args)


# --- the built-in library ------------------------------------------------------------------
# Each kind: one line of physics, its parameters, which of them enter linearly (``lin``) and a
# search grid for the others (``grid``), what a missing one does to the model error
# (``signature``) and the motion that shows it (``hint``).
_VS_GRID = tuple(float(v) for v in np.geomspace(0.01, 0.5, 10))

register(EffectType(
    "viscous", "viscous friction: torque proportional to joint speed", ("fv",), {"fv": 0.0},
    "torque", lambda p, x: p["fv"] * x.qd, linear=True,
    signature="the error grows in proportion to the joint velocity",
    hint="move joint {j} at several different constant speeds, both directions"))
register(EffectType(
    "coulomb", "Coulomb friction, possibly asymmetric: a constant torque opposing motion",
    ("fc_pos", "fc_neg", "v_eps"), {"fc_pos": 0.0, "fc_neg": 0.0, "v_eps": 0.01}, "torque",
    lambda p, x: jnp.where(x.qd >= 0, p["fc_pos"], p["fc_neg"]) * jnp.tanh(x.qd / p["v_eps"]),
    lin=("fc_pos", "fc_neg"), grid={"v_eps": (0.003, 0.01, 0.03)},
    signature="the error steps when the velocity changes sign and stays constant with speed",
    hint="move joint {j} back and forth through zero velocity"))
register(EffectType(
    "stribeck", "Stribeck friction: extra static friction that fades as speed grows past v_s",
    ("fs", "vs"), {"fs": 0.0, "vs": 0.05}, "torque",
    lambda p, x: p["fs"] * jnp.exp(-(x.qd / p["vs"]) ** 2) * jnp.tanh(x.qd / 0.005),
    lin=("fs",), grid={"vs": _VS_GRID},
    signature="the error jumps when the velocity changes sign and shrinks at high speed",
    hint="move joint {j} slowly through zero velocity (below 0.1 rad/s) many times"))
register(EffectType(
    "sigmoid", "the paper's friction of eq. (23): affine plus sigmoid in velocity (current units x K)",
    ("a", "b", "S", "alpha", "nu"), {"a": 0.0, "b": 0.0, "S": 0.0, "alpha": 50.0, "nu": 0.0}, "torque",
    lambda p, x: x.drive_gain * _eq23(p["a"], p["b"], p["S"], p["alpha"], p["nu"], x.qd),
    lin=("a", "b", "S"), grid={"alpha": (10.0, 30.0, 100.0)},
    signature="the error has an offset, a step at zero velocity and a slope in velocity (eq. 23)",
    hint="move joint {j} through zero velocity and at several speeds"))
register(EffectType(
    "load_friction", "load-dependent friction: Coulomb friction growing with the transmitted torque",
    ("mu",), {"mu": 0.0}, "torque",
    lambda p, x: p["mu"] * jnp.abs(x.tau) * jnp.tanh(x.qd / 0.01), linear=True, needs=("tau",),
    signature="the error steps with the velocity sign, more where the joint carries more load",
    hint="move joint {j} through zero velocity in poses with high and low gravity load"))
register(EffectType(
    "drift_friction", "time-dependent (warm-up, temperature) friction: viscous friction drifting in time",
    ("fv0", "rate"), {"fv0": 0.0, "rate": 0.0}, "torque",
    lambda p, x: (p["fv0"] + p["rate"] * x.t) * x.qd, linear=True,
    signature="the error follows the velocity and grows or shrinks over the recording (warm-up)",
    hint="repeat the same motion of joint {j} over a longer time (minutes, from cold)"))
register(EffectType(
    "armature", "rotor inertia (armature) reflected through the gearbox", ("Ia",), {"Ia": 0.0},
    "torque", lambda p, x: p["Ia"] * x.qdd, linear=True, rigid="armature", needs=("qdd",),
    signature="the error follows the joint acceleration",
    hint="accelerate joint {j} hard in both directions"))
register(EffectType(
    "cogging", "position-periodic torque ripple (motor cogging, gear meshing)",
    ("A", "B", "period"), {"A": 0.0, "B": 0.0, "period": 2 * np.pi / 8}, "torque",
    lambda p, x: p["A"] * jnp.sin(2 * np.pi * x.q / p["period"]) + p["B"] * jnp.cos(2 * np.pi * x.q / p["period"]),
    lin=("A", "B"), grid={"period": tuple(float(2 * np.pi / k) for k in range(2, 61))},
    signature="the error repeats periodically with the joint position",
    hint="move joint {j} slowly over a wide range of positions"))
register(EffectType(
    "spring", "a joint spring (cables, hoses) pulling towards a rest angle", ("k", "q0"),
    {"k": 0.0, "q0": 0.0}, "torque", lambda p, x: p["k"] * (x.q - p["q0"]), lin=("k",),
    signature="the error grows linearly with the joint position",
    hint="hold joint {j} still at several positions far apart"))
register(EffectType(
    "current_offset", "a constant offset in the current measurement", ("c",), {"c": 0.0},
    "measurement", lambda p, x, i: i + p["c"], linear=True, inverse=lambda p, x, i: i - p["c"],
    signature="the error is a constant offset",
    hint="hold joint {j} at rest in poses where its gravity torque is zero"))
register(EffectType(
    "gain_error", "a wrong drive gain: the current is scaled by (1 + e)", ("e",), {"e": 0.0},
    "measurement", lambda p, x, i: i * (1.0 + p["e"]), linear=True,
    inverse=lambda p, x, i: i / (1.0 + p["e"]),
    signature="the error is proportional to the current itself",
    hint="move joint {j} with and without a known payload"))
register(EffectType(
    "deadzone", "backlash / dead zone: current reading stuck near zero below a threshold",
    ("width",), {"width": 0.0}, "measurement",
    lambda p, x, i: jnp.sign(i) * jnp.maximum(jnp.abs(i) - p["width"], 0.0),
    # a reading of 0 may hide any current within the band: the inverse takes the band's middle (0)
    inverse=lambda p, x, i: jnp.sign(i) * (jnp.abs(i) + p["width"]) * (jnp.abs(i) > 0),
    grid={"width": tuple(float(v) for v in np.geomspace(0.01, 1.0, 12))},
    signature="the error pulls the current towards zero by a constant amount (a dead band)",
    hint="move joint {j} so that its current passes slowly through zero"))


def _model_robot(x, kind):
    """The model's Robot that a coupled effect needs (``EffectInput.robot``)."""
    if x.robot is None:
        raise ValueError(f"effect {kind!r} needs EffectInput.robot (the model's Robot)")
    return x.robot


def _payload_torque(p, x):
    r = _model_robot(x, "payload")
    n = r.n
    vec = jnp.stack([jnp.asarray(p[k], float) for k in PAYLOAD_PARAMS])
    pi = jnp.zeros((n, 10), vec.dtype).at[-1].set(vec)
    r0 = r.replace(armature=jnp.zeros(n, vec.dtype), effects=(), gravity=effective_gravity(r, vec.dtype))
    return inverse_dynamics(r0, x.q, x.qd, x.qdd, params=pi)


register(EffectType(
    "payload", "an unknown payload on the flange (mass, centre of mass, inertia)", PAYLOAD_PARAMS,
    {k: 0.0 for k in PAYLOAD_PARAMS}, "torque", _payload_torque, linear=True, coupled=True, rigid="payload",
    signature="the error follows the gravity and inertia of the wrist on joints 2-6 together",
    hint="move the wrist (joints 4-6) through many orientations and accelerate it"))


def _tilt_torque(p, x):
    r = _model_robot(x, "tilt")
    rx, ry = jnp.asarray(p["rx"], float), jnp.asarray(p["ry"], float)
    g0 = effective_gravity(r, rx.dtype)
    r = r.replace(effects=tuple(e for e in r.effects if e.type.rigid != "tilt"))
    return gravity(r.replace(gravity=tilt_rotation(rx, ry) @ g0), x.q) - gravity(r.replace(gravity=g0), x.q)


register(EffectType(
    "tilt", "a tilted base: gravity not along -z of the base (mounting angle rx, ry [rad])",
    ("rx", "ry"), {"rx": 0.0, "ry": 0.0}, "torque", _tilt_torque, lin=("rx", "ry"), coupled=True, rigid="tilt",
    signature="the error looks like gravity acting sideways, even on joint 1",
    hint="turn joint 1 over a wide range with the arm stretched out"))
register(EffectType(
    "joint_elasticity",
    "joint elasticity: the motor runs ahead of the measured link by tau/k, so its rotor inertia B "
    "adds (B/k) d2tau/dt2 (c = B/k [s^2])", ("c",), {"c": 0.0}, "torque",
    lambda p, x: p["c"] * _need_tau_dd(x), linear=True, needs=("tau_dd",),
    signature="the error follows the second time derivative of the joint torque (fast load changes)",
    hint="move joint {j} with fast reversals of its load (high jerk)"))


def _need_tau_dd(x):
    if x.tau_dd is None:
        raise ValueError("effect 'joint_elasticity' needs EffectInput.tau_dd (d2tau/dt2 along the "
                         "trajectory): compute it from the recording (urhrc.diagnose does)")
    return x.tau_dd


def _delay(p, t, current, joint):
    """``i_meas(t) = i(t - d)``: linear interpolation along the recording, held at the ends."""
    d = float(np.asarray(p["d"]))
    t = np.asarray(t, float)
    cur = np.array(current, float)
    cols = range(cur.shape[1]) if joint < 0 else [joint]
    for j in cols:
        cur[:, j] = np.interp(t - d, t, np.asarray(current, float)[:, j])
    return cur


register(EffectType(
    "delay", "a time delay between the current and the position samples (d [s], current late if > 0)",
    ("d",), {"d": 0.0}, "measurement", lambda p, x, i: i, coupled=True,
    grid={"d": tuple(float(v) for v in np.linspace(-0.1, 0.1, 41) if abs(v) > 1e-9)},
    trajectory=_delay,
    signature="the error follows the rate of change of the current (it is shifted in time)",
    hint="move all joints with fast, smooth changes of speed"))

from . import memory as _memory  # noqa: E402,F401  (stateful kinds: memory_friction, backlash)
