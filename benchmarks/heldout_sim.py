"""The shipped gains on held-out simulated scenarios (issue 24 item 5): detection, isolation by both
rules (per link), polishing error.

For each gain set (the paper's, ``data/gains/ur10e_rest.json``, ``data/gains/ur10e_tuned.json``):

1. a closed-loop rollout of the held-out scenarios with that gain set's step in the loop
   (:func:`urhrc.tune.objective.closed_loop`, MuJoCo C on the CPU; holding rows run eq. (5), moving
   rows track their program), as ``urhrc tune`` evaluates its held-out set;
2. the polishing position error ``||p - p_d||`` on contact-free polishing ticks of holding rows
   (RMS and max [mm]) of that rollout (:func:`urhrc.tune.metrics.from_traces`: eq. (5) in the loop);
3. the exact evaluator (:func:`urhrc.tune.evaluate.evaluate`, the hard step, ``urhrc detect``'s
   scoring) on the rollout's measurements, labelled with the plant's true contacts (one event per
   run of contact ticks, its link the most frequent label), once with ``isolation="last_joint"``
   and once with ``isolation="least_squares"``: detection rate, median delay, false-alarm time,
   isolation accuracy overall and per true link.

Split: the held-out scenarios are ``urhrc.sim.scenarios(jax.random.key(SEED), n, duration)`` with
``--seed`` (default 24000); tuning seeds in the repository are 0..99 (``urhrc tune --seed``, its
held-out sets seed + 1000) and none of the shipped gains saw simulated rows of this seed. The
least-squares rule's scale and tolerance (``iso_sigma``: th_on / 20, ``iso_tol`` 6) were chosen on
the training seed (``--seed 0``, 48 rows, paper gains, paper plant: 0.78 against 0.17 for the
last-joint rule; th_on / 4 gave 0.41, th_on / 10 0.61), never on these rows.

    python benchmarks/heldout_sim.py [--plant paper|ur10e-real] [--n 96] [--duration 8] [--rate 125]
                                      [--seed 24000] [--gains paper,ur10e_rest,ur10e_tuned] [--json out.json]

``--plant paper``: :func:`urhrc.sim.paper_truth` (a UR10) with the ``identified`` step model, the
plant of the docs/tuning.md tables. ``--plant ur10e-real``: a UR10e drawn around the real
identification (:func:`urhrc.sim.truth.ur10e_real_truth`, truth seed 0) with the step model
``data/models/ur10e_full`` (the model the shipped UR10e gains are for) and contacts on UR10e
geometry; the F/T bias is tared on each row's first tick.
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import time
import warnings

import jax

jax.config.update("jax_enable_x64", True)

import numpy as np  # noqa: E402

ROOT = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..")
sys.path.insert(0, ROOT)

from urhrc import sim  # noqa: E402
from urhrc.hrc.gains import paper, step_params, validate  # noqa: E402
from urhrc.model.catalog import ur10, ur10e  # noqa: E402
from urhrc.tune import objective as ob  # noqa: E402
from urhrc.tune.evaluate import Rows, evaluate  # noqa: E402
from urhrc.tune.metrics import from_traces  # noqa: E402
from urhrc.tune.rows import sim_rows  # noqa: E402


def load(name):
    if name == "paper":
        return paper()
    path = name if name.endswith(".json") else os.path.join(ROOT, "data", "gains", f"{name}.json")
    g = json.load(open(path))
    return validate({k: v for k, v in g.items() if k not in ("metrics", "scenario_set", "robot", "seed")})


def rows_of(traces, scen) -> Rows:
    """The rollout's measurements as evaluator rows; events from the plant's true contact runs."""
    return sim_rows(traces, scen)


def event_peaks(traces, rows):
    """Per event (R, E): the peak contact force ||F_c|| [N], the peak max_j |tau_c,j| [N m] and the
    duration [s] (NaN for padding)."""
    lab = traces.labels
    t = np.asarray(traces.t, float)
    fn = np.linalg.norm(np.asarray(lab.force, float), axis=-1)
    tc = np.abs(np.asarray(lab.tau_c, float)).max(-1)
    s, e, v = (np.asarray(x) for x in (rows.ev_start, rows.ev_end, rows.ev_valid))
    R, E = s.shape
    pf, pt, du = (np.full((R, E), np.nan) for _ in range(3))
    for i in range(R):
        for k in range(E):
            if v[i, k]:
                sel = (t >= s[i, k] - 1e-9) & (t < e[i, k] - 1e-9)
                pf[i, k], pt[i, k], du[i, k] = fn[i, sel].max(), tc[i, sel].max(), e[i, k] - s[i, k]
    return pf, pt, du


def binned(detected, x, edges):
    """``{"lo-hi": [count, detection rate]}`` of events with x in [lo, hi)."""
    out = {}
    for lo, hi in zip(edges[:-1], edges[1:]):
        sel = np.isfinite(x) & (x >= lo) & (x < hi)
        if sel.any():
            out[f"{lo:g}-{hi:g}"] = [int(sel.sum()), float(detected[sel].mean())]
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--plant", default="paper", choices=["paper", "ur10e-real"])
    ap.add_argument("--n", type=int, default=96)
    ap.add_argument("--duration", type=float, default=8.0)
    ap.add_argument("--rate", type=float, default=None, help="control rate [Hz] (default 125 paper, 100 ur10e-real)")
    ap.add_argument("--seed", type=int, default=24000)
    ap.add_argument("--gains", default="paper,ur10e_rest,ur10e_tuned")
    ap.add_argument("--iso-sigma-scale", type=float, default=None, help="least_squares: iso_sigma = scale * th_on")
    ap.add_argument("--iso-tol", type=float, default=None)
    ap.add_argument("--json", default=None)
    a = ap.parse_args(argv)
    rate = a.rate or (125.0 if a.plant == "paper" else 100.0)
    t0 = time.perf_counter()
    if a.plant == "paper":
        prob = ob.problem("identified", rate=rate, dt=0.002)
        geo = ur10()
    else:
        prob = ob.problem(os.path.join(ROOT, "data", "models", "ur10e_full"), rate=rate, dt=0.002, plant="ur10e-real")
        geo = ur10e()
    held = sim.scenarios(jax.random.key(a.seed), n=a.n, duration=a.duration, robot=geo)
    ft = prob.step.params.ft
    bias = None if prob.tare is not None else np.asarray(ft.bias).tolist()
    base_ft = {"tool_mass": float(np.asarray(ft.tool_mass)), "tool_com": np.asarray(ft.tool_com).tolist(), "ft_bias": bias}
    print(f"plant {a.plant}, model {prob.robot_id}, {a.n} held-out scenarios (seed {a.seed}) x {a.duration:g} s at "
          f"{rate:g} Hz; load {os.getloadavg()[0]:.1f}", flush=True)
    out = {}
    for name in a.gains.split(","):
        g = {**load(name), **base_ft}
        if a.iso_sigma_scale is not None:
            g["iso_sigma"] = [a.iso_sigma_scale * x for x in g["th_on"]]
        if a.iso_tol is not None:
            g["iso_tol"] = a.iso_tol
        g = validate(g)
        p = step_params(g, 6)._replace(ft=ft)
        t1 = time.perf_counter()
        tr = ob.closed_loop(prob, held, p)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            cl = from_traces(prob, tr, held, grace=0.5)
        rows = rows_of(tr, held)
        t2 = time.perf_counter()
        res = {"closed_loop": {k: cl.get(k) for k in ("detection_rate", "isolation_accuracy", "polish_pos_err_rms_mm",
                                                      "polish_pos_err_max_mm", "false_alarm_time")}}
        for rule in ("last_joint", "least_squares"):
            gr = {**g, "isolation": rule}
            base = {**paper(), **base_ft, "isolation": rule}    # the step's structure; one compile per rule
            m = evaluate(prob.model, [gr], rows, rate=rate, base=base)
            d = np.asarray(m.delays_s)[0]                              # (R, E)
            el = np.asarray(m.event_links)[0]                            # (R, E)
            res[rule] = {"detection_rate": float(m.detection_rate[0]), "delay_median_ms": 1e3 * float(m.delay_median_s[0]),
                         "false_alarm_time": float(m.false_alarm_fraction[0]), "false_episodes": int(m.false_episodes[0]),
                         "isolation_accuracy": float(m.isolation_accuracy[0]),
                         "polish_speed_rms_mm_s": float(m.polish_speed_rms_mm_s[0]),
                         "n_events": int(m.n_events[0]), "detections": int(m.detections[0])}
            lk = np.asarray(rows.ev_link)
            det = np.isfinite(d) & np.asarray(rows.ev_valid)
            if rule == "least_squares":
                pf, pt, du = event_peaks(tr, rows)
                found = np.isfinite(d)
                res[rule]["detection_by_force_N"] = binned(found, pf, [0, 5, 10, 20, 40, 80, 1e9])
                res[rule]["detection_by_peak_tau_Nm"] = binned(found, pt, [0, 2, 5, 10, 20, 1e9])
                res[rule]["detection_by_duration_s"] = binned(found, du, [0, 0.1, 0.3, 1.0, 1e9])
            res[rule]["isolation_by_link"] = {str(j): [int((det & (lk == j)).sum()), float((el == lk)[det & (lk == j)].mean())]
                                              for j in range(1, 7) if (det & (lk == j)).any()}
        res["wall_s"] = {"rollout": t2 - t1, "evaluate": time.perf_counter() - t2}
        out[name] = res
        print(name, json.dumps(res), flush=True)
    print(f"total {time.perf_counter() - t0:.0f} s; load {os.getloadavg()[0]:.1f}")
    if a.json:
        json.dump({"args": vars(a), "rate": rate, "results": out}, open(a.json, "w"), indent=1)


if __name__ == "__main__":
    main()
