"""The real UR10e's error at rest and at low speed, pooled over every recording nobody fitted.

The documented split (docs/identification_ur10e.md) holds out one excitation run, whose rest
samples are three stops: too few to judge a model of the held torque. This script scores the
models of the given folders on *every* unloaded recording of ``../shared/data/ur10e-real`` that
the documented command did not fit: the excitation runs of ``identification/`` other than the
14-harmonic pair (the 15-harmonic run and 15 older runs, 2019-09 to 2020-02, one of them skipped:
its positions are in degrees; payload runs left out: their payloads are unknown) and
``jointwise/ur-20_01_22-joint_3.csv``. Per joint and regime
(the controller's velocity: moving > 0.05 rad/s, slow, at rest < 0.002 rad/s), the RMS current
error [A] pooled over all their samples, for: the nominal model, each folder's model without
its effects ("eq. (23) only") and with them. Then, at rest, what *any* model that predicts one
held value per stop could reach at best: the RMS about each stop's own mean ("per-stop oracle").
The rest samples are also split by whether the joint has moved earlier in the same recording:
before its first motion a joint holds what a motion nobody recorded left it with, which no
model of the recording can know; after it, a model of friction with memory can be judged.

    python examples/rest_error_ur10e.py ur10e_identified/ [more model folders] [--data ../shared/data/ur10e-real]
"""
import argparse
import warnings
from pathlib import Path

import numpy as np

from urhrc import io
from urhrc.identify.full import EXCITATION_FILTER
from urhrc.identify.workflow import _prepare_eval, moved_before, predict, regimes
from urhrc.model.store import load_model, resolve_model

ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
ap.add_argument("models", nargs="+", help="model folders (urhrc identify --out)")
ap.add_argument("--data", default=None, help="the ur10e-real folder (default: ../shared/data/ur10e-real)")
args = ap.parse_args()
root = Path(args.data or io.ur10e_real_dir())
models = {"nominal": resolve_model("ur10e")}
for d in args.models:
    m = load_model(d)
    models[f"{Path(d).name}: eq. (23) only"] = m.replace(effects=())
    if m.effects:
        models[f"{Path(d).name}: with its effects"] = m
def _payload_run(name):
    """A run with a payload (its mass, centre and inertia unknown here): ``...Load``, ``-load...``."""
    n = name.lower()
    return "load" in n.replace("unload", "")


files = [f for f in sorted((root / "identification").glob("*.csv"))
         if not _payload_run(f.name) and "14harm" not in f.name]
files.append(root / "jointwise/ur-20_01_22-joint_3.csv")
REGIMES = ("moving", "slow", "rest", "rest after a recorded motion", "rest before any")
acc = {(k, r): np.zeros(2 * 6) for k in models for r in REGIMES}
oracle = {(k, r): np.zeros(6) for k in models for r in ("rest", "rest after a recorded motion")}
used = []
for f in files:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        try:
            ds = io.load(f)
        except io.DataFileError as e:
            print(f"skipped {f.name}: {str(e).splitlines()[0][:150]}")
            continue
    used.append(f.name)
    p = _prepare_eval(ds, EXCITATION_FILTER)
    reg = regimes(np.asarray(ds.qd))
    moved = moved_before(reg["moving"])                   # the joint has moved in this recording
    reg["rest after a recorded motion"] = reg["rest"] & moved
    reg["rest before any"] = reg["rest"] & ~moved         # held since before the recording: no model knows it
    for name, robot in models.items():
        err = predict(robot, p) - p.current
        for r, mask in reg.items():
            acc[(name, r)] += np.r_[np.sum((err * mask) ** 2, 0), mask.sum(0)]
        for j in range(6):                                   # each stop's spread about its own mean
            for key in ("rest", "rest after a recorded motion"):
                edge = np.flatnonzero(np.diff(np.r_[0, reg[key][:, j].astype(int), 0]))
                oracle[(name, key)][j] += sum(np.sum((err[a:b, j] - err[a:b, j].mean()) ** 2)
                                              for a, b in zip(edge[::2], edge[1::2]))
print(f"{len(used)} recordings not fitted: " + ", ".join(used))
w = max(len(k) for k in models) + 2
for r in REGIMES:
    n = acc[("nominal", r)][6:]
    print(f"\n{r} (samples per joint: {', '.join(str(int(x)) for x in n)})")
    print(" " * (w + 2) + "".join(f"{'J' + str(j + 1):>8s}" for j in range(6)))
    for name in models:
        s = acc[(name, r)]
        print(f"  {name:{w}s}" + "".join(f"{x:8.3f}" for x in np.sqrt(s[:6] / np.maximum(s[6:], 1))))
for key in ("rest", "rest after a recorded motion"):
    n = acc[("nominal", key)][6:]
    print(f"\n{key}, per-stop oracle (the best one held value per stop can do)")
    for name in models:
        print(f"  {name:{w}s}" + "".join(f"{x:8.3f}" for x in np.sqrt(oracle[(name, key)] / np.maximum(n, 1))))
