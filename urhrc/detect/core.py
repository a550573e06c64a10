"""Detection over whole recordings: the exported HRC step as one ``jax.lax.scan`` (pure).

:func:`replay_function` builds, from a robot, resolved gains and a rate, the function

    run(q (N, n), qd (N, n), current (N, n), wrench (N, 6), t (N,)) -> dict of (N, ...) arrays

that initialises the step of :func:`urhrc.hrc.gains.build_step` on row 0 (tare on
row 0's wrench, like ``urhrc run``) and applies its ``update`` to rows 1..N-1; row 0 reports the
initial state (r = 0, no contact). The step is exactly the one ``urhrc export`` compiles, with
its parameters :func:`urhrc.hrc.gains.step_params` of the same gains.

The update is evaluated re-arranged, with the step's own functions, in two parts:

1. state-free, every row at once (``jax.vmap``, in blocks of :data:`ROW_BLOCK` rows): input sanitising
   (:func:`~urhrc.hrc.step.sanitise`), ``M, C^T qd, g, J`` (:func:`~urhrc.hrc.step.step_kinematics`),
   ``tau_e`` of eq. (2) (:func:`~urhrc.hrc.step.ft_joint_torque`, bias tared on row 0),
   ``p = M qd``, ``tau = K i`` and friction eq. (23) with the model's stateless effects
   (:func:`~urhrc.hrc.residual.model_torques`), ``beta`` of eq. (3)
   (:func:`~urhrc.hrc.residual.residual_beta`) and the load ``K i``;
2. a lean ``jax.lax.scan`` carrying only the state: the input checks against the last accepted
   time (:func:`~urhrc.hrc.step.admit`), the residual recursion of eq. (3)/(4)
   (:func:`~urhrc.hrc.residual.residual_recursion`), stateful effects (friction with memory,
   backlash: their ``model_torques`` runs in the scan when the robot has any) and the detector
   (:func:`~urhrc.hrc.detection.detection_update`), with the step's accept/resync selections;
   its carry and its per-row output are each one flat float64 vector (bool and int32 exact).

The admittance law (eq. (5)) is not evaluated: ``detect`` reports no command, and the command
feeds nothing the residual or the detector reads. Same numbers as ``update`` ticked row by row
to float64 rounding (``tests/detect/test_core.py``); :func:`replay_function_step` scans ``update``
itself (the reference, and the old path of ``benchmarks/bench_detect.py``).

No files, no clocks: the CLI (``urhrc.commands.detect``) does I/O.
"""
from __future__ import annotations

import json
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from jax.flatten_util import ravel_pytree

from ..hrc import replay
from ..hrc.detection import safe_norm, thresholds
from ..hrc.gains import build_step, step_params
from ..hrc.step import OK
from ..hrc.types import Measurement
from ..io.gains import validate as validate_gains
from ..model.kinematics import flange_pose
from ..model.store import model_hash, resolve_model


class DetectInputError(ValueError):
    """A bad recording, rate, gains or events input (one line, names the field and the fix)."""


def resolve(robot, gains) -> tuple[Any, dict]:
    """``(Robot, validated gains)`` from what the CLI was given: a Robot, name or model folder
    (:func:`urhrc.model.store.resolve_model`) and a gains dict (:func:`urhrc.io.gains.validate`,
    :class:`~urhrc.io.gains.GainsError` naming the field)."""
    robot = resolve_model(robot)
    if isinstance(gains, (str, bytes)) or hasattr(gains, "__fspath__"):
        raise TypeError("resolve: pass the gains as a dict (the CLI reads the file)")
    return robot, validate_gains(dict(gains or {}), robot.n)


#: rows per vmapped block of the state-free part; iterations unrolled per step of the lean scan
ROW_BLOCK, SCAN_UNROLL = 1024, 1


def _blocked_vmap(f, xs):
    """``jax.vmap(f)(*xs)`` evaluated ROW_BLOCK rows at a time (the last row repeated up to a whole
    block, then dropped): the terms of a block stay in cache on a CPU. Same numbers per row."""
    N = xs[0].shape[0]
    B = ROW_BLOCK
    if not B or N <= B:
        return jax.vmap(f)(*xs)
    nb = -(-N // B)
    pad = lambda x: jnp.concatenate([x, jnp.repeat(x[-1:], nb * B - N, axis=0)]).reshape((nb, B) + x.shape[1:])  # noqa: E731
    out = jax.lax.map(lambda blk: jax.vmap(f)(*blk), tuple(pad(x) for x in xs))
    return jax.tree_util.tree_map(lambda y: y.reshape((nb * B,) + y.shape[2:])[:N], out)


def replay_function(robot, gains: dict, rate: float):
    """A jittable ``run(q, qd, current, wrench, t) -> dict`` (see the module docstring): the step's
    state-free terms for all rows at once, then a lean scan over its state.

    Args:
      robot: :class:`urhrc.Robot`. gains: resolved (:func:`resolve`). rate: [Hz].

    Returns:
      ``run(q, qd, current, wrench, t, params=None)`` (``params``: an
      :class:`~urhrc.hrc.step.HRCParams` to use instead of the gains', e.g. traced for a sweep;
      see :func:`urhrc.hrc.gains.step_params`); its dict holds per row: ``r`` (N, n) [N m], ``r_norm`` (N,), ``contact`` (N,)
      bool, ``link`` (N,) int32 (1..n, 0: none), ``raw`` (N,) bool, ``joint`` (N, n) bool,
      ``th`` (N, n) the on-thresholds in force [N m], ``baseline`` (N, n) [N m], ``reason``
      (N,) int32, ``valid`` (N,) bool.
    """
    step = build_step(robot, gains, rate)
    robot_m = step.robot
    params0 = step.params
    has_bias = gains["ft_bias"] is not None
    s = replay.structure(robot_m, gains, rate)   # static: effect states (memory friction) go into the scan

    def run(q, qd, current, wrench, t, params=None):
        dt_ = q.dtype
        params = params0 if params is None else params
        st0 = step.init(q[0], qd[0], t0=t[0], wrench=None if has_bias else wrench[0][None, :], params=params)
        valid = jnp.ones((), bool)

        # 1. state-free terms of update, every row at once
        def row(tk, qk, qdk, ik, wk):
            m = Measurement(t=tk, q=qk, qd=qdk, current=ik, wrench=wk, wrench_valid=valid)
            return replay.tick_terms(robot_m, m, dt_, params.ft, st0.ft_bias, st0.residual.effects, s)[0]

        rows = _blocked_vmap(row, (t[1:], q[1:], qd[1:], current[1:], wrench[1:]))

        # 2. the lean scan: residual recursion, stateful effects and the detector
        def report(r, det, reason):                # what a row reports of the state (as the step's info)
            return dict(r=r, contact=det.contact, link=det.link, joint=det.joint, norm=det.norm,
                        baseline=det.baseline, motion=det.motion, reason=reason)

        # one flat carry and one flat row of output (bool and int32 are exact in float64): fewer
        # small buffers per iteration, which is what a scan of small ops costs on a CPU
        c0 = (st0.residual.r, st0.residual.p, st0.t, st0.residual.effects, st0.detection)
        flat0, unravel = ravel_pytree(c0)
        unravel_y = ravel_pytree(report(st0.residual.r, st0.detection, jnp.zeros((), jnp.int32)))[1]

        def body(cf, x):
            c, reason = replay.tick_update(robot_m, unravel(cf), x, params, valid, s)
            return ravel_pytree(c)[0], ravel_pytree(report(c[0], c[4], reason))[0]

        _, yf = jax.lax.scan(body, flat0, rows, unroll=SCAN_UNROLL)
        ys = jax.vmap(unravel_y)(yf)
        # per-row reports of the state (as the step's info), every row at once
        d0 = st0.detection
        P = params.detection
        ys["th"] = jax.vmap(lambda m, v: thresholds(P, d0._replace(motion=m), v))(ys["motion"], qd[1:])
        out = dict(r=ys["r"], r_norm=jax.vmap(safe_norm)(ys["r"]), contact=ys["contact"], link=ys["link"],
                   raw=ys["joint"].any(axis=-1) | ys["norm"], joint=ys["joint"], th=ys["th"],
                   baseline=ys["baseline"], reason=ys["reason"], valid=ys["reason"] == OK)
        first = dict(r=st0.residual.r, r_norm=jnp.zeros((), dt_), contact=d0.contact, link=d0.link,
                     raw=jnp.zeros((), bool), joint=d0.joint, th=thresholds(P, d0, qd[0]),
                     baseline=d0.baseline, reason=jnp.zeros((), jnp.int32), valid=jnp.ones((), bool))
        return {k: jnp.concatenate([jnp.asarray(first[k]).astype(out[k].dtype)[None], out[k]]) for k in out}

    return run


def replay_function_step(robot, gains: dict, rate: float):
    """:func:`replay_function` evaluated as the step itself: ``update`` scanned row by row (the
    reference of the re-arrangement, and the old path; ~3x slower on a CPU). Same arguments,
    signature and outputs as :func:`replay_function`."""
    step = build_step(robot, gains, rate)
    robot_m = step.robot
    params0 = step.params
    p_d_fixed = gains["p_d"]
    has_bias = gains["ft_bias"] is not None

    def run(q, qd, current, wrench, t, params=None):
        dt_ = q.dtype
        params = params0 if params is None else params
        st0 = step.init(q[0], qd[0], t0=t[0], wrench=None if has_bias else wrench[0][None, :], params=params)
        p_d = (jnp.asarray(p_d_fixed, dt_) if p_d_fixed is not None
               else flange_pose(robot_m, q[0])[:3, 3].astype(dt_))
        params = params._replace(admittance=params.admittance._replace(p_d=p_d))
        valid = jnp.ones((), bool)

        def body(st, x):
            tk, qk, qdk, ik, wk = x
            m = Measurement(t=tk, q=qk, qd=qdk, current=ik, wrench=wk, wrench_valid=valid)
            st, _, info = step.update(st, m, params, now=tk)
            d = st.detection
            th = thresholds(params.detection, d, qdk)
            return st, dict(r=info["r"], r_norm=info["r_norm"], contact=info["contact"], link=info["link"],
                            raw=d.joint.any() | d.norm, joint=info["joint"], th=th, baseline=d.baseline,
                            reason=info["reason"], valid=info["valid"])

        _, ys = jax.lax.scan(body, st0, (t[1:], q[1:], qd[1:], current[1:], wrench[1:]))
        d0 = st0.detection
        first = dict(r=st0.residual.r, r_norm=jnp.zeros((), dt_), contact=d0.contact, link=d0.link,
                     raw=jnp.zeros((), bool), joint=d0.joint, th=thresholds(params.detection, d0, qd[0]),
                     baseline=d0.baseline, reason=jnp.zeros((), jnp.int32), valid=jnp.ones((), bool))
        return {k: jnp.concatenate([jnp.asarray(first[k]).astype(ys[k].dtype)[None], ys[k]]) for k in ys}

    return run


def recording_rate(t, rate: float | None = None, name: str = "recording", tol: float = 0.05) -> float:
    """The recording's rate [Hz] from its time stamps (1 / median dt); a given ``rate`` must match.

    Raises:
      DetectInputError: fewer than 2 rows, non-increasing time, or ``rate`` off by more than ``tol``.
    """
    t = np.asarray(t, float)
    if t.shape[0] < 2:
        raise DetectInputError(f"{name}: needs at least 2 rows, got {t.shape[0]}")
    dt = np.diff(t)
    if not np.all(dt > 0):
        k = int(np.argmin(dt > 0)) + 1
        raise DetectInputError(f"{name}: time stamps do not increase at row {k + 1}; fix: sort or clean the file")
    med = float(np.median(dt))
    file_rate = float(f"{1.0 / med:.6g}")          # 6 digits: 99.9999999998 Hz from jittered stamps is 100
    if rate is not None and abs(float(rate) - file_rate) > tol * file_rate:
        raise DetectInputError(f"--rate {float(rate):g} Hz does not match {name} ({file_rate:.4g} Hz from its time "
                               f"stamps, median dt {1e3 * med:.3g} ms); fix: drop --rate or resample the file")
    return file_rate


def dataset_arrays(ds, dtype=np.float64) -> dict:
    """The scan's inputs from a :class:`urhrc.io.Dataset`: zero wrench (valid) when the file has none."""
    N = ds.n_samples
    w = np.zeros((N, 6)) if ds.wrench is None else np.asarray(ds.wrench)
    return dict(q=np.asarray(ds.q, dtype), qd=np.asarray(ds.qd, dtype), current=np.asarray(ds.current, dtype),
                wrench=np.asarray(w, dtype), t=np.asarray(ds.t, dtype))


def padded(arrays: dict, block: int = 8192) -> tuple[dict, int]:
    """``arrays`` padded to ``block`` x a power of two rows (the last row repeated, time going on at
    the median step), so that recordings of similar length share one compiled scan (a compilation
    takes 10-20 s on 2 cores, a scan of 8192 rows ~0.04 s: every recording up to 8192 rows, 16 s at
    500 Hz, shares one); returns the padded arrays and the true row count. The scan is causal:
    padding changes no real row."""
    N = arrays["t"].shape[0]
    M = block
    while M < N:
        M *= 2
    if M == N:
        return arrays, N
    dt = float(np.median(np.diff(arrays["t"]))) if N > 1 else 0.01
    out = {k: np.concatenate([v, np.repeat(v[-1:], M - N, axis=0)]) for k, v in arrays.items() if k != "t"}
    out["t"] = np.concatenate([arrays["t"], arrays["t"][-1] + dt * np.arange(1, M - N + 1)])
    return out, N


_COMPILED: dict = {}


def _structure_key(robot, gains: dict, rate: float):
    """What the compiled scan depends on beyond the (traced) parameters."""
    g = {k: gains[k] for k in ("method", "max_age", "max_gap", "tool_mass", "tool_com", "p_d", "isolation")}
    return (model_hash(robot), float(rate), json.dumps(g, sort_keys=True), gains["ft_bias"] is None)


def compiled(robot, gains: dict, rate: float):
    """The jitted :func:`replay_function` for this robot, rate and step structure, cached: every
    number of the gains (G, thresholds, the detector's extras, F/T bias) is passed as traced
    ``params``, so recordings and gains of one robot and rate share one compilation per padded
    length."""
    key = _structure_key(robot, gains, rate)
    f = _COMPILED.get(key)
    if f is None:
        f = _COMPILED[key] = jax.jit(replay_function(robot, gains, rate))
    return f


def run_detection(robot, gains: dict, rate: float, arrays: dict, fn=None, params=None) -> dict:
    """Run the step over one recording (``arrays`` from :func:`dataset_arrays`); numpy results.

    ``fn``: a jitted :func:`replay_function` to use (default: :func:`compiled`); ``params``:
    the step's parameters (default: those of ``gains``, :func:`urhrc.hrc.gains.step_params`).
    """
    f = fn if fn is not None else compiled(robot, gains, rate)
    if params is None:
        params = step_params(gains, robot.n)
    a, N = padded(arrays)
    out = f(a["q"], a["qd"], a["current"], a["wrench"], a["t"], params)
    return {k: np.asarray(v)[:N] for k, v in out.items()}
