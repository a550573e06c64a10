"""``urhrc simulate``: recordings of the simulated UR, with effects planted in its truth.

    urhrc simulate excitation --out rec/excitation.csv --effect spring:joint=1,k=4,q0=0.3
    urhrc simulate static_poses --n-poses 200 --out rec/poses.csv
    urhrc simulate static_poses --n-poses 200 --payload 4.0 --out rec/poses_4kg.csv
    urhrc simulate friction --joint 3 --out rec/joint_3.csv
    urhrc simulate hold --duration 10 --push 3:1.5:3:40 --out rec/push.csv

The plant is :class:`urhrc.sim.Plant` with ``paper_truth`` of ``--robot`` (true drive gains,
friction of eq. (23), rotor inertia, a 0.45 kg tool, UR-like sensor noise) and the effects given
with ``--effect`` added to its truth (the same registry the model uses). The file is a ur_rtde-style
CSV (or ``.npz``) that every other command reads; its metadata say how it was made.
"""
from __future__ import annotations

import sys
import time

from urhrc.commands._common import ArgumentParser, positive
from urhrc.sim.experiments import EXPERIMENTS


def build_parser():
    p = ArgumentParser(prog="urhrc simulate", description=__doc__.split("\n")[0])
    p.add_argument("experiment", choices=EXPERIMENTS, help="what to record")
    p.add_argument("--out", required=True, help="output file (.csv or .npz)")
    p.add_argument("--robot", default="ur10", help="nominal robot the truth is drawn around: ur10, ur10e or a model folder")
    p.add_argument("--effect", action="append", default=[], metavar="KIND[:joint=J][,NAME=VALUE]",
                   help="an effect planted in the simulated robot (repeatable; joints from 1)")
    p.add_argument("--duration", type=positive(float), help="[s] (excitation, joint1, sinusoid, hold)")
    p.add_argument("--rate", type=positive(float), default=125.0, help="sample rate [Hz] (default 125)")
    p.add_argument("--seed", type=int, default=0, help="seed of the motion and of the sensor noise")
    p.add_argument("--truth-seed", type=int, default=0,
                   help="seed of the simulated robot's inertial perturbation (keep it for recordings of one robot)")
    p.add_argument("--noise", type=positive(float, zero=True), default=1.0, help="sensor noise scale (0: none; default 1: a UR's)")
    p.add_argument("--payload", type=positive(float, zero=True), default=0.0, help="payload on the flange [kg]")
    p.add_argument("--payload-com", type=float, nargs=3, default=(0.0, 0.0, 0.05), metavar=("X", "Y", "Z"),
                   help="its centre of mass, flange frame [m]")
    p.add_argument("--n-poses", type=positive(int), help="static_poses: how many poses")
    p.add_argument("--joint", type=int, help="friction: which joint moves (1..6)")
    p.add_argument("--push", help="hold: T0:HOLD:LINK:FORCE, a push of FORCE [N] on LINK (2..6) at T0 for HOLD [s]")
    p.add_argument("--quiet", action="store_true", help="no progress messages")
    return p


def _options(a):
    o = {"seed": a.seed, "rate": a.rate}
    if a.duration is not None:
        if a.experiment not in ("excitation", "joint1", "sinusoid", "hold"):
            raise ValueError(f"--duration: {a.experiment} has no duration")
        o["duration"] = a.duration
    if a.payload:
        if a.experiment in ("hold", "friction"):
            raise ValueError(f"--payload: {a.experiment} runs without a payload")
        o["payload"], o["payload_com"] = a.payload, tuple(a.payload_com)
    if a.n_poses is not None:
        if a.experiment != "static_poses":
            raise ValueError("--n-poses is for static_poses")
        o["n_poses"] = a.n_poses
    if a.joint is not None:
        if a.experiment != "friction":
            raise ValueError("--joint is for friction")
        if a.joint not in range(1, 7):
            raise ValueError(f"--joint {a.joint}: give a joint 1..6")
        o["joint"] = a.joint
    if a.push:
        if a.experiment != "hold":
            raise ValueError("--push is for hold")
        try:
            o["push"] = tuple(float(x) for x in a.push.split(":"))
        except ValueError:
            raise ValueError(f"--push {a.push!r}: expected T0:HOLD:LINK:FORCE, e.g. 3:1.5:3:40") from None
        if len(o["push"]) != 4:
            raise ValueError(f"--push {a.push!r}: expected T0:HOLD:LINK:FORCE, e.g. 3:1.5:3:40")
    return o


def main_simulate(argv=None) -> int:
    a = build_parser().parse_args(argv)
    from pathlib import Path
    from urhrc.model.effects import make
    from urhrc.model.store import effect_from_spec, resolve_model
    try:
        nominal = resolve_model(a.robot)
        effects = [make(k, j, **p) for k, j, p in (effect_from_spec(s, n_joints=nominal.n) for s in a.effect)]
        opts = _options(a)
        if Path(a.out).suffix.lower() not in (".csv", ".npz"):
            raise ValueError(f"--out {a.out!r}: give a .csv or .npz file name")
        if not (a.rate > 0 and a.noise >= 0):
            raise ValueError("--rate must be > 0 and --noise >= 0")
    except ValueError as exc:
        print(f"urhrc simulate: error: {exc}", file=sys.stderr)
        return 2
    from urhrc import io
    from urhrc.sim.experiments import experiment
    from urhrc.sim.plant import Plant
    from urhrc.sim.truth import paper_truth
    truth = paper_truth(nominal.rigid(), noise=a.noise, seed=a.truth_seed)
    try:
        truth = truth.replace(robot=truth.robot.with_effects(*effects))
        plant = Plant(nominal.rigid(), truth)
    except ValueError as exc:           # an effect the plant cannot simulate
        print(f"urhrc simulate: error: {exc}", file=sys.stderr)
        return 2
    t0 = time.time()
    from urhrc._progress import Reporter
    rep = Reporter("urhrc simulate", quiet=a.quiet)
    with rep, rep.stage(f"simulating {a.experiment} on the MuJoCo plant "
                        f"({', '.join(e.describe() for e in effects) or 'no extra effects'}; the first run compiles)"):
        ds = experiment(a.experiment, plant, **opts)
    meta = dict(ds.meta, planted=[e.describe() for e in effects], truth="paper_truth", nominal=str(nominal.name))
    ds = io.Dataset(t=ds.t, q=ds.q, qd=ds.qd, current=ds.current, wrench=ds.wrench, qdd=ds.qdd, labels=ds.labels,
                    robot=ds.robot, meta=meta)
    io.save(ds, a.out)
    print(f"wrote {a.out}: {a.experiment}, {ds.n_samples} rows, {time.time() - t0:.1f} s")
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main_simulate())
