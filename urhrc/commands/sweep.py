"""``urhrc sweep``: a grid or random sweep of the gains over simulated scenarios; the Pareto front of
false alarms against detection delay."""
from __future__ import annotations

import os
import sys
import time

from urhrc._progress import Reporter
from urhrc.commands._common import ArgumentParser, positive
from urhrc.commands.tune import _common, _precheck, _problem, _scen, _set_meta, _setup


def main_sweep(argv=None) -> int:
    p = ArgumentParser(prog="urhrc sweep", description="Grid/random sweep; Pareto front of false alarms vs delay.")
    _common(p)
    p.add_argument("--grid", default="G=1:20:8,r_th=2:20:10")
    p.add_argument("--random", type=positive(int, zero=True), default=0,
                   help="draw N random points in the grid's ranges instead")
    p.add_argument("--chunk-rows", type=positive(int), default=8192, help="rows per batched rollout")
    p.add_argument("--out", default="sweep")
    a = p.parse_args(argv)
    from urhrc.tune.sweep import grid_points, parse_grid
    try:
        _precheck(a)
        grid = parse_grid(a.grid)
        if os.path.exists(a.out) and not os.path.isdir(a.out):
            raise ValueError(f"--out {a.out}: a file, not a folder; fix: give a folder name")
    except ValueError as exc:
        print(f"urhrc sweep: error: {exc}", file=sys.stderr)
        return 2
    pts = grid_points(grid, "random" if a.random else "grid", a.random, a.seed)
    rep = Reporter("urhrc sweep", quiet=a.no_progress)
    with rep:
        with rep.stage("starting JAX"):
            _setup(a)
            from urhrc.report.tune import write_sweep
            from urhrc.tune.sweep import run_sweep
        rep.say(f"{len(pts)} grid points x {a.scenarios} scenarios x {a.duration:g} s at {a.rate:g} Hz")
        try:
            with rep.stage("building the simulated plant, the model and the step"):
                prob = _problem(a)
        except ValueError as exc:
            print(f"urhrc sweep: error: {exc}", file=sys.stderr)
            return 2
        with rep.stage("drawing the scenarios"):
            scen = _scen(a, a.seed, a.scenarios)
        t0 = time.perf_counter()
        with rep.stage("sweeping (the first chunk compiles the batched rollout)", done=False):
            res = run_sweep(prob, scen, pts, backend=a.backend, chunk_rows=a.chunk_rows, progress=False, say=rep.say)
        paths = write_sweep(res, a.out, {**_set_meta(a, a.seed, a.scenarios), "grid": a.grid, "robot": prob.robot_id})
    print(open(paths["md"]).read())
    print(f"{len(pts)} points in {time.perf_counter() - t0:.1f} s; files: " + ", ".join(paths.values()))
    return 0
