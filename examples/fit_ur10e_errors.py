"""Fit the plant's model-error processes (``urhrc.sim.errors.ModelErrors``) to the real UR10e.

    PYTHONPATH=$PWD nice -n 10 python examples/fit_ur10e_errors.py [--last 14] [--out fit.json]

Data: the contact-free recordings of ``data/regress/recordings.json`` (p1-p7, jointwise, the
15-harmonic run; their last ``--last`` s), never ``collision/push_pose_1.csv``. Residual: ``urhrc
detect``'s ``r`` with ``data/gains/ur10e_rest.json`` (G = 25) and ``data/models/ur10e_full``.
The same trajectories are replayed in ``ur10e_real_truth(0, matched=True)`` without the processes
(the base);
:func:`urhrc.sim.match.fit` gives each process what the base lacks, per joint and regime. Prints
the statistics of both and the parameters (the dict pasted into ``urhrc/sim/ur10e_real_table.py``
as ``UR10E_ERRORS``). About 2 min on 2 shared cores.
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))
import _ur10e_rows as U  # noqa: E402
from urhrc.sim import match  # noqa: E402


def stats_of(rows, results):
    return match.residual_stats([{"t": r["t"], "qd": r["qd"], "r": res["r"]} for r, res in zip(rows, results)])


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--last", type=float, default=U.LAST)
    p.add_argument("--out", default=None, help="write {'real', 'base', 'params'} as JSON")
    a = p.parse_args()
    t0 = time.time()
    names, rows, _ = U.real_rows(pushes=0, last=a.last)
    real = stats_of(rows, U.detect(rows, "ur10e_rest"))
    sim = U.sim_rows(rows, [[] for _ in rows], matched="base")
    base = stats_of(sim, U.detect(sim, "ur10e_rest"))
    params = match.fit(real, base)
    fmt = lambda x: " ".join(f"{v:6.2f}" for v in x)  # noqa: E731
    print(f"{len(rows)} recordings ({', '.join(names)}), last {a.last:g} s each; {time.time() - t0:.0f} s")
    print("regime   n      real std [N m] (joints 1-6)              base std                       real inc")
    for k in (*match.REGIMES, "levels"):
        print(f"{k:8s} {real[k]['n']:5d}  {fmt(real[k]['std'])}   {fmt(base[k]['std'])}   "
              f"{fmt(real[k].get('inc', [np.nan] * 6))}")
    print("params = " + json.dumps(params))
    if a.out:
        Path(a.out).write_text(json.dumps({"real": real, "base": base, "params": params}, indent=1))


if __name__ == "__main__":
    main()
