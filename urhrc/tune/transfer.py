"""Tuning that transfers: a plant like the real UR10e and a step whose model is identified on it.

``urhrc tune --plant ur10e-real`` (:func:`urhrc.tune.objective.problem` with ``plant="ur10e-real"``)
uses the two pieces here:

* :func:`identify_plant`: simulated excitation runs of the plant, without and with a 2.805 kg
  payload (the mass of the real UR10e's payload runs), written as recordings and identified by
  ``urhrc identify`` (its own entry point, as a user would call it: the full identification and
  the memory-friction stage); the step gets that model folder, never the truth. The model
  folder is cached under ``out`` keyed by the truth and the identification settings.
* :func:`tare_function`: the F/T bias is found by taring: at the start of every row the step is
  initialised with one raw F/T reading of the plant at rest at ``q0`` (true bias + tool weight +
  sensor noise, as :func:`urhrc.sim.plant.measure` reports it) and removes the tool weight it
  believes; the plant's bias is never handed over.

Only the identification touches files (recordings and the model folder, through ``urhrc.io`` and
``urhrc identify``).
"""
from __future__ import annotations

import hashlib
import json
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

#: default identification of the plant (what a user would record): excitation runs
IDENT_DEFAULTS = {"duration": 30.0, "rate": 100.0, "payload": 2.805, "iters": 30, "stride": 3, "seed": 0,
                  "amp": 0.6, "f0": 0.1, "runs": 1}


def _truth_key(truth, settings: dict) -> str:
    h = hashlib.sha256()
    for x in jax.tree_util.tree_leaves(truth):
        a = np.ascontiguousarray(np.asarray(x, np.float64))
        h.update(str(a.shape).encode())
        h.update(a.tobytes())
    h.update(repr([e.describe() for e in truth.robot.effects]).encode())
    h.update(json.dumps(settings, sort_keys=True).encode())
    return h.hexdigest()[:16]


def identify_plant(plant, out, *, dt: float = 0.002, progress=None, **settings):
    """Identify ``plant`` from simulated recordings with ``urhrc identify``; returns the model folder path.

    Args:
      plant: :class:`urhrc.sim.Plant` (its nominal robot names the robot, e.g. ``ur10e``).
      out: folder for the recordings and the model (``out/<key>/model/robot.json``; reused when
        it exists for the same truth and settings).
      dt: physics step of the experiments [s].
      progress: callable(str) for messages (default: none).
      **settings: override :data:`IDENT_DEFAULTS` (``duration`` [s] per run, ``rate`` [Hz],
        ``payload`` [kg], ``iters`` / ``stride`` of the full identification, ``seed``, ``amp``
        [rad], ``f0`` [Hz], ``runs``: excitation runs per payload condition).

    Returns:
      str, the model folder (``urhrc.load_model`` / ``--robot`` of every command). Its link 6 holds
      the plant's tool (mounted in every experiment).

    Raises:
      RuntimeError: ``urhrc identify`` failed (its message on stderr).
    """
    from .. import io
    from urhrc.commands.identify import main_identify   # TODO(issue 26): a library workflow
    from ..sim.experiments import experiment
    bad = sorted(set(settings) - set(IDENT_DEFAULTS))
    if bad:
        raise ValueError(f"identify_plant: unknown setting(s) {bad}; known: {sorted(IDENT_DEFAULTS)}")
    s = {**IDENT_DEFAULTS, **settings}
    say = progress or (lambda m: None)
    root = Path(out) / _truth_key(plant.truth, {**s, "dt": dt})
    model = root / "model"
    if (model / "robot.json").exists():
        say(f"plant identification: reusing {model}")
        return str(model)
    rec = root / "recordings"
    rec.mkdir(parents=True, exist_ok=True)
    free, loaded = [], []
    for k in range(int(s["runs"])):
        for payload, dest in ((0.0, free), (float(s["payload"]), loaded)):
            what = f"payload {payload:.3g} kg" if payload else "no payload"
            say(f"plant identification: simulating excitation run {k + 1} ({what})")
            ds = experiment("excitation", plant, payload=payload, duration=float(s["duration"]), rate=float(s["rate"]),
                            dt=dt, f0=float(s["f0"]), amp=float(s["amp"]),
                            seed=int(s["seed"]) + 17 * k + (1 if payload else 0))
            f = rec / f"excitation_{k + 1}{'_load' if payload else ''}.npz"
            io.save(ds, str(f))
            dest.append(str(f))
    argv = free + ["--payload", *loaded, "--payload-mass", str(float(s["payload"])), "--robot", str(plant.robot.name),
                   "--iters", str(int(s["iters"])), "--stride", str(int(s["stride"])), "--quiet", "--out", str(model)]
    say("plant identification: urhrc identify " + " ".join(argv))
    rc = main_identify(argv)
    if rc not in (0, 1) or not (model / "robot.json").exists():
        raise RuntimeError(f"identify_plant: urhrc identify exited {rc} on the simulated recordings in {rec}")
    return str(model)


def tare_function(truth, robot, seed: int = 0):
    """``tare(q0) -> (6,)`` raw F/T reading [N, N m] of the plant at rest at ``q0`` (jittable).

    What the sensor reports with nothing touching the tool: the tool's weight in sensor axes (the
    plant's own kinematics and tool), the true bias and one sample of the sensor noise (key from
    ``seed`` and ``q0``). The step tares on it (``step.init(..., wrench=tare(q0))``): its bias is
    this reading minus the tool weight it believes.
    """
    from ..hrc import ft as ftm
    from ..model.kinematics import flange_pose
    s = truth.sensors
    cal = ftm.ft_calibration(float(np.asarray(truth.tool.mass)), np.asarray(truth.tool.com))
    r = truth.robot
    bias = np.asarray(s.ft_bias, float)
    wstd = np.concatenate([np.full(3, float(np.asarray(s.ft_force_std))),
                           np.full(3, float(np.asarray(s.ft_torque_std)))])

    def tare(q0):
        dt = q0.dtype
        Tf = flange_pose(r, q0)
        Rs = (Tf @ jnp.asarray(r.sensor, dt))[:3, :3]
        w = ftm.tool_wrench(r, Rs, cal).astype(dt)
        tag = jax.lax.bitcast_convert_type(jnp.sum(q0 * jnp.arange(1, q0.shape[0] + 1, dtype=dt)).astype(jnp.float32),
                                           jnp.int32)
        key = jax.random.fold_in(jax.random.key(seed), tag)
        return w + jnp.asarray(bias, dt) + jnp.asarray(wstd, dt) * jax.random.normal(key, (6,), dt)
    return tare
