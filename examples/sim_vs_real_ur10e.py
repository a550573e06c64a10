"""Sim vs real: false-alarm time of three gain sets, on the real UR10e and on its trajectories replayed in the plant.

    PYTHONPATH=$PWD nice -n 10 python examples/sim_vs_real_ur10e.py [--last 14] [--truth-seed 0] [--pushes 3]

Rows: the contact-free recordings of ``data/regress/recordings.json`` (p1-p7, the six jointwise runs,
the 15-harmonic run; their last ``--last`` s; never ``collision/push_pose_1.csv``). Real: the
recordings with 3 pushes planted into each validation pose exactly as ``urhrc tune --real`` does
(:func:`urhrc.sim.recordings.plant_push` with its after-release physics; the same random stream);
``--pushes 0``: none, the contact-free recordings alone (the rest rows are then rest, not pushes).
Simulation: the plant ``ur10e_real_truth`` tracks each recorded trajectory (MuJoCo C, 2 ms physics,
100 Hz) and the same pushes act on it as forces at the same point of the same link; columns for the
truth as ``urhrc tune --plant ur10e-real`` uses it (``matched=False``) and with the fitted
model-error processes (``matched=True``). Every row is scored by ``urhrc detect``'s step and metric
(model ``data/models/ur10e_full``): flagged time outside the pushes / time outside the pushes, pooled.
About 6 min on 2 shared cores.
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))
import _ur10e_rows as U  # noqa: E402


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--last", type=float, default=U.LAST)
    p.add_argument("--truth-seed", type=int, default=0)
    p.add_argument("--pushes", type=int, default=3, help="pushes planted per validation pose (0: none)")
    p.add_argument("--servo-w", type=float, default=None, help="matched column: servo natural frequency [rad/s]")
    a = p.parse_args()
    t0 = time.time()
    names, rows, events = U.real_rows(pushes=a.pushes, last=a.last)
    real = U.planted(rows, events)
    sims = {"unmatched": U.sim_rows(rows, events, matched=False, truth_seed=a.truth_seed),
            "matched": U.sim_rows(rows, events, matched=True, truth_seed=a.truth_seed, servo_w=a.servo_w)}
    still = [bool(abs(r["qd"]).max() < 0.005) for r in rows]      # the validation poses (U.real_rows plants there)
    rest = [i for i, s in enumerate(still) if s]
    moving = [i for i, s in enumerate(still) if not s]
    sel = lambda xs, idx: [xs[i] for i in idx]  # noqa: E731
    out, secs = {}, {}
    for g in U.GAINS:
        for src, rr in (("real", real), *sims.items()):
            res = U.detect(rr, g)
            fa = [U.false_alarm(sel(rr, idx), sel(res, idx), sel(events, idx)) for idx in (range(len(rr)), rest, moving)]
            out[g, src] = [f[0] for f in fa]
            secs[g, src] = fa[0][1:]
    n_push = sum(len(e) for e in events)
    print(f"{len(rows)} recordings (last {a.last:g} s each), {n_push} pushes planted; truth seed {a.truth_seed}; "
          f"servo w {a.servo_w or 'default'}; "
          f"{time.time() - t0:.0f} s")
    print()
    print("| gains | real | sim (tune's ur10e-real) | sim, matched | matched / real | real: at rest (pushes) / moving "
          "| matched: at rest (pushes) / moving | flagged s, real / matched (of free s) |")
    print("|---|---:|---:|---:|---:|---:|---:|---:|")
    for g in U.GAINS:
        r, u, m = out[g, "real"], out[g, "unmatched"], out[g, "matched"]
        ratio = m[0] / r[0] if r[0] > 0 else float("inf")
        print(f"| {g} | {100 * r[0]:.2f} % | {100 * u[0]:.2f} % | {100 * m[0]:.2f} % | {ratio:.2f} | "
              f"{100 * r[1]:.2f} / {100 * r[2]:.2f} % | {100 * m[1]:.2f} / {100 * m[2]:.2f} % | "
              f"{secs[g, 'real'][0]:.2f} / {secs[g, 'matched'][0]:.2f} ({secs[g, 'real'][1]:.0f}) |")
    order = lambda src: sorted(U.GAINS, key=lambda g: out[g, src][0])  # noqa: E731
    print()
    print("order, lowest first: real " + " < ".join(order("real")) + "; matched " + " < ".join(order("matched"))
          + "; unmatched " + " < ".join(order("unmatched")))
    ok = order("real") == order("matched") and all(
        1 / 1.5 <= out[g, "matched"][0] / max(out[g, "real"][0], 1e-12) <= 1.5 for g in U.GAINS)
    print(f"bar (same order, each within 1.5x): {'holds' if ok else 'missed'}")


if __name__ == "__main__":
    main()
