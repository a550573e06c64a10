"""``urhrc regress``: rerun a fixed scenario set (and fixed recordings through ``urhrc detect``);
exit 1 when detection regresses beyond tolerance."""
from __future__ import annotations

import sys

from urhrc._progress import Reporter
from urhrc.commands._common import ArgumentParser


def main_regress(argv=None) -> int:
    p = ArgumentParser(prog="urhrc regress",
                       description="Rerun the baseline's scenario set (and, with --recordings, fixed recordings "
                                   "through urhrc detect): a table of what changed; exit 1 on a regression beyond "
                                   "tolerance (the rule: urhrc.tune.regress).")
    p.add_argument("--baseline", default=None, help="baseline JSON (default: the one shipped with urhrc)")
    p.add_argument("--recordings", default=None, metavar="FILE",
                   help="also rerun the recordings of this file (urhrc.tune.gate; e.g. data/regress/recordings.json)")
    p.add_argument("--gains", default=None, help="gains JSON to check (default: the baseline's, and each recording's)")
    p.add_argument("--set", dest="override", default=None,
                   help='override gains, e.g. "G=1.8" or "th_scale=3" (all thresholds x3)')
    p.add_argument("--backend", default=None, choices=["mjx", "mujoco"])
    p.add_argument("--write-baseline", action="store_true",
                   help="(re)write the baseline (with --baseline) and/or the recordings' metrics (with --recordings) "
                        "from a fresh run")
    p.add_argument("--update", action="store_true", help="after the check, store this run's metrics in the baseline")
    p.add_argument("--strict", action="store_true", help="also exit 1 when a metric improved beyond tolerance "
                                                         "(a stale baseline: accept it with --update)")
    p.add_argument("--json", action="store_true", help="print the comparison rows as JSON")
    p.add_argument("--quiet", action="store_true", help="no progress messages on stderr")
    p.add_argument("--x64", action="store_true", help="(ignored: the set runs in the baseline's own dtype)")
    a = p.parse_args(argv)
    from urhrc.tune import gate
    from urhrc.tune.gains import load_gains
    from urhrc.tune.regress import (BaselineError, compare_table, format_table, load_baseline, make_baseline, gains_to_check,
                          run_set)
    try:
        rec_doc = gate.load(a.recordings) if a.recordings else None
        user_gains = load_gains(a.gains) if a.gains else None
        if a.write_baseline:
            if a.baseline is None and not a.recordings:
                raise ValueError("--write-baseline needs --baseline FILE (the packaged one: "
                                 "urhrc/tune/data/detection_baseline.json) or --recordings FILE")
            base = g = None
        else:
            base = load_baseline(a.baseline)
            g = gains_to_check(base, user_gains, a.override)
    except (BaselineError, gate.GateError, ValueError) as exc:
        print(f"urhrc regress: error: {exc}", file=sys.stderr)
        return 2
    rep = Reporter("urhrc regress", quiet=a.quiet)
    rec_results = None
    with rep:
        with rep.stage("starting JAX"):
            import jax
            if rec_doc is not None:         # urhrc detect's dtype (the scenario set keeps the baseline's)
                jax.config.update("jax_enable_x64", True)
        if rec_doc is not None:
            rec_results = []
            for k, e in enumerate(rec_doc["recordings"]):
                first = " (the first compiles the step's scan)" if k == 0 else ""
                with rep.stage(f"detecting on {e['name']}{first}"):
                    rec_results.append(gate.run_one(e, user_gains, a.override))
        if a.write_baseline:
            if rec_doc is not None:
                gate.write(rec_doc, rec_results)
                print(f"wrote the metrics of {len(rec_results)} recording(s) to {a.recordings}")
            if a.baseline is not None:
                try:
                    with rep.stage("running the baseline set with the paper's gains (the first rollout compiles)"):
                        make_baseline(a.baseline)
                except BaselineError as exc:
                    print(f"urhrc regress: error: {exc}", file=sys.stderr)
                    return 2
                print(f"wrote {a.baseline}")
            return 0
        s = base["scenario_set"]
        with rep.stage(f"rerunning the baseline set ({s.get('n')} scenarios x {float(s.get('duration', 0)):g} s "
                       f"at {float(s.get('rate', 0)):g} Hz; the first rollout compiles)"):
            m = run_set(s, g, a.backend)
    rows = compare_table(m, base["metrics"], base.get("tolerance", {}))
    rec_rows = gate.compare(rec_doc, rec_results) if rec_doc is not None else []
    if a.json:
        import json
        from urhrc.tune.metrics import jsonable
        print(json.dumps(jsonable(rows if rec_doc is None else {"scenario_set": rows, "recordings": rec_rows}),
                         indent=1))
    else:
        print(format_table(rows))
        if rec_rows:
            print("\n" + gate.format_rows(rec_rows))
    worse = [r["metric"] for r in rows if r["verdict"] == "worse"]
    worse += [f"{r['recording']}: {r['metric']}" for r in rec_rows if r["verdict"] == "worse"]
    better = [r["metric"] for r in rows if r["verdict"] == "better"]
    better += [f"{r['recording']}: {r['metric']}" for r in rec_rows if r["verdict"] == "better"]
    print()
    if better:
        print(f"improved beyond tolerance: {', '.join(better)}"
              + ("" if a.update else " (the baseline is stale; `--update` stores these metrics)"))
    if a.update:
        from urhrc.tune.regress import make_baseline as _mb
        _mb(a.baseline or _packaged(), base["scenario_set"],
            g if (a.gains or a.override) else base.get("gains", "paper"), base.get("tolerance"), metrics=m)
        print(f"updated {a.baseline or _packaged()}")
        if rec_doc is not None:
            gate.write(rec_doc, rec_results)
            print(f"updated {a.recordings}")
    if worse:
        print(f"REGRESSION (worse beyond tolerance): {', '.join(worse)}")
        return 1
    if better and a.strict and not a.update:
        print("stale baseline (--strict)")
        return 1
    print("no regression")
    return 0


def _packaged():
    from urhrc.tune.regress import default_baseline_path
    return str(default_baseline_path())


def _packaged():
    from urhrc.tune.regress import default_baseline_path
    return str(default_baseline_path())
