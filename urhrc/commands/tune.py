"""``urhrc tune`` / ``urhrc sweep`` / ``urhrc regress``: argument parsing and reports (thin).

Each ``main_*(argv)`` returns the process exit code (``regress``: 1 on a regression).
"""
from __future__ import annotations

import argparse
import math
import os
import sys
import time

from urhrc.commands._common import ArgumentParser, positive


def _common(p):
    p.add_argument("--scenarios", type=positive(int), default=256, help="scenarios per set")
    p.add_argument("--duration", type=positive(float), default=10.0, help="[s] per scenario")
    p.add_argument("--rate", type=positive(float), default=500.0, help="control rate [Hz]")
    p.add_argument("--dt", type=positive(float), default=0.002, help="physics step [s]")
    p.add_argument("--seed", type=int, default=0, help="seed of the training set (held-out: seed + 1000)")
    p.add_argument("--model", default="identified", choices=["identified", "true", "nominal"],
                   help="a built-in model for the step (what the gains are tuned for; --robot overrides it)")
    p.add_argument("--robot", default=None,
                   help="the step's model: a model folder (urhrc identify / diagnose --add) or ur10 / ur10e")
    p.add_argument("--plant-effect", action="append", default=[], metavar="KIND[:joint=J][,NAME=VALUE]",
                   help="an effect of the simulated robot (repeatable; the urhrc simulate --effect form)")
    p.add_argument("--plant", default="paper", choices=["paper", "ur10e-real"],
                   help="the simulated robot: paper (UR10, the step handed its truth) or ur10e-real (a UR10e drawn "
                        "around the real one's identification; the step's model identified on it, F/T tared)")
    p.add_argument("--plant-spread", type=float, default=1.0, help="ur10e-real: spread of the truth's draw")
    p.add_argument("--truth-seed", type=int, default=0, help="seed of the plant's truth draw")
    p.add_argument("--detector-gains", default=None, metavar="GAINS.json",
                   help="detector settings beyond the paper's (th_vel, rest_band, ... of a gains file) for the step; "
                        "copied into --out")
    p.add_argument("--ident-dir", default="out/plant_ident", help="ur10e-real: cache of the plant's identification")
    p.add_argument("--backend", default=None, choices=["mjx", "mujoco"], help="default: mjx on GPU, else mujoco")
    p.add_argument("--distributed", action="store_true", help="jax.distributed.initialize() (several hosts)")
    p.add_argument("--quiet", "--no-progress", dest="no_progress", action="store_true",
                   help="no progress messages on stderr")
    p.add_argument("--x64", action="store_true", help="float64")


def _setup(a):
    import jax
    if a.x64:
        jax.config.update("jax_enable_x64", True)
    if a.distributed:
        from urhrc.tune.sharding import initialize
        initialize()
    return jax


def _scen(a, seed, n):
    import jax
    from urhrc import sim
    return sim.scenarios(jax.random.key(seed), n=n, duration=a.duration)


def _set_meta(a, seed, n):
    return {"seed": int(seed), "n": int(n), "duration": a.duration, "rate": a.rate, "dt": a.dt,
            "model": a.robot or a.model, "plant_effects": list(a.plant_effect), "plant": a.plant,
            "plant_spread": a.plant_spread, "truth_seed": a.truth_seed, "detector_gains": a.detector_gains}


def _problem(a):
    """The tuning problem of the command line; a bad --robot / --plant-effect raises ValueError."""
    from urhrc.tune import objective as ob
    from urhrc.model.store import effect_from_spec, resolve_model
    for e in a.plant_effect:
        effect_from_spec(e)
    model = a.model if a.robot is None else resolve_model(a.robot)
    if a.robot is not None and str(a.robot) not in ("ur10", "ur10e"):
        model = a.robot                     # a folder: its provenance says whether it holds the tool
    return ob.problem(model, rate=a.rate, dt=a.dt, plant_effects=tuple(a.plant_effect), plant=a.plant,
                      spread=a.plant_spread, truth_seed=a.truth_seed, detector=_detector_extras(a),
                      ident_dir=a.ident_dir, progress=None if a.no_progress else
                      (lambda m: print(f"urhrc tune: {m}", file=sys.stderr, flush=True)))


def _detector_extras(a) -> dict:
    """The DETECTION_GAINS keys of --detector-gains (ValueError naming the file on a bad one)."""
    if not a.detector_gains:
        return {}
    import json
    from urhrc.hrc.gains import DETECTION_GAINS
    try:
        with open(a.detector_gains) as f:
            g = json.load(f)
    except (OSError, ValueError) as exc:
        raise ValueError(f"--detector-gains {a.detector_gains!r}: {exc}; fix: give a gains JSON file") from None
    return {k: g[k] for k in DETECTION_GAINS if k in g}


def _precheck(a):
    """The command line's input mistakes, cheaply and before any JAX work (ValueError, one line)."""
    from urhrc.model.store import effect_from_spec, resolve_model
    for e in a.plant_effect:
        effect_from_spec(e)
    if a.robot is not None:
        resolve_model(a.robot)
    _detector_extras(a)
    ratio = 1.0 / (a.rate * a.dt)
    if abs(ratio - round(ratio)) > 1e-6 or round(ratio) < 1:
        raise ValueError(f"--rate {a.rate:g} Hz: the control period must be a whole number of physics steps "
                         f"(--dt {a.dt:g} s); fix: e.g. --rate 500 or --rate 125")
    for flag in ("out", "table"):
        path = getattr(a, flag, None)
        if path:
            d = os.path.dirname(os.path.abspath(path))
            while not os.path.exists(d):
                d = os.path.dirname(d)
            if not os.path.isdir(d) or not os.access(d, os.W_OK):
                raise ValueError(f"--{flag} {path}: cannot write under {d}; fix: give a writable path")


def _weights(specs) -> dict:
    """The surrogate weights: the defaults with ``--weight TERM=VALUE`` applied (ValueError, one line)."""
    from urhrc.tune.objective import WEIGHTS
    out = dict(WEIGHTS)
    for spec in specs:
        name, sep, val = spec.partition("=")
        name = name.strip()
        if not sep or name not in WEIGHTS:
            raise ValueError(f"--weight {spec!r}: expected TERM=VALUE with TERM one of {', '.join(WEIGHTS)}; "
                             f"fix: e.g. --weight false=40")
        try:
            v = float(val)
        except ValueError:
            v = float("nan")
        if not (v >= 0 and v < float("inf")):
            raise ValueError(f"--weight {spec!r}: the weight must be a number >= 0; fix: e.g. --weight {name}=4")
        out[name] = v
    return out


def main_tune(argv=None) -> int:
    p = ArgumentParser(prog="urhrc tune", description="Tune G, the detector and K_r: CMA-ES on the exact scores of "
                                                      "simulated scenarios and/or real recordings (--method search, the "
                                                      "default), or optax on a surrogate (--method gradient).")
    _common(p)
    p.add_argument("--iters", type=positive(int), default=100)
    p.add_argument("--lr", type=positive(float), default=0.05, help="Adam step in log space")
    p.add_argument("--resync", type=positive(int), default=None,
                   help="closed-loop rollout every N iterations (gradient, default 10) or generations (search, default 5)")
    p.add_argument("--batch", type=positive(int), default=None, help="replay minibatch rows per iteration")
    p.add_argument("--held-out", type=positive(int), default=None,
                   help="held-out scenarios (seed + 1000; gradient default: --scenarios; search: none unless given)")
    p.add_argument("--weight", action="append", default=[], metavar="TERM=VALUE",
                   help="a surrogate weight (repeatable; terms miss, false, iso, push, still; defaults "
                        "miss=1 false=4 iso=0.05 push=0.2 still=0.2), e.g. --weight false=40")
    p.add_argument("--grace", type=positive(float, zero=True), default=0.5,
                   help="[s] after a contact ends during which a flag is not penalised as a false alarm (0: every "
                        "flag outside a contact is, as urhrc detect scores a labelled recording)")
    p.add_argument("--real", default=None, metavar="RECORDINGS.json",
                   help="also replay the contact-free recordings of this file (the urhrc regress --recordings format; "
                        "labelled entries are skipped), with pushes planted into those at rest (urhrc.tune.realdata)")
    p.add_argument("--real-weight", type=positive(float, zero=True), default=1.0, help="--real: weight of its loss")
    p.add_argument("--real-pushes", type=positive(int, zero=True), default=3,
                   help="--real: pushes planted per recording at rest")
    p.add_argument("--check", default=None, metavar="RECORDINGS.json",
                   help="after tuning, run the tuned gains on these recordings (the urhrc regress --recordings "
                        "format, e.g. data/regress/recordings.json) through urhrc detect; exit 1 when a bar is missed")
    p.add_argument("--max-false", type=positive(float, zero=True), default=0.02,
                   help="--check: the largest false-alarm time allowed per recording (fraction)")
    p.add_argument("--min-detection", type=positive(float, zero=True), default=1.0,
                   help="--check: the smallest detection rate allowed per labelled recording")
    p.add_argument("--method", default="search", choices=["gradient", "search"],
                   help="search (default): evosax CMA-ES on the hard detector's exact scores of simulated scenarios "
                        "(closed-loop rollouts every --resync generations) and/or the recordings of --real (planted "
                        "pushes), picked under --max-false (urhrc.tune.workflow.tune_gains); gradient: optax on the "
                        "surrogate over simulated scenarios (+ --real)")
    p.add_argument("--sim", default="auto", choices=["auto", "yes", "no"],
                   help="--method search: simulated scenarios in the loss (auto: yes without --real, no with it)")
    p.add_argument("--base", default=None, metavar="GAINS.json",
                   help="--method search: the start gains (default: the paper's in simulation; "
                        "data/gains/ur10e_rest.json with --real)")
    p.add_argument("--kr-scales", type=_scales, default=(0.5, 1.0, 2.0), metavar="S1,S2,...",
                   help="--method search in simulation: factors on the start K_r tried closed loop on the pick; the "
                        "largest that keeps the polishing error within --polish x the paper gains' wins (default 0.5,1,2)")
    p.add_argument("--polish", type=_polish, default=1.2, metavar="X",
                   help="--method search in simulation: polishing error allowed, x the paper gains' (default 1.2; none)")
    p.add_argument("--sensitivity", default=None, choices=["high", "medium", "low"],
                   help="--method search: a named --max-false (high 3 %%, medium 1.5 %%, low 0.5 %%)")
    p.add_argument("--generations", type=positive(int), default=30, help="--method search: CMA-ES generations")
    p.add_argument("--popsize", type=positive(int), default=24, help="--method search: candidates per generation")
    p.add_argument("--constraints", default="soft", choices=["soft", "hard"],
                   help="--method search: what CMA-ES is told. soft (default): penalties per relative excess over "
                        "the bounds (false-alarm time, episodes, isolation, polishing); hard: every candidate within "
                        "the bounds ranks before every one outside. The pick is within the bounds first either way")
    p.add_argument("--restarts", type=positive(int), default=1, metavar="N",
                   help="--method search: N independent runs (search seeds --seed, --seed + 1, ...); the pick is the "
                        "least objective over every candidate of every run")
    p.add_argument("--max-episodes", type=_episodes, default="base", metavar="PER_MIN",
                   help="--method search: false episodes allowed on the loss's rows (summed over them): 'base' "
                        "(default: no more than the --base gains have there), a rate per contact-free minute, or "
                        "'none' (not constrained)")
    p.add_argument("--min-coverage", type=_coverage, default=None, metavar="FRACTION",
                   help="--method search: the share of the loss's contact time the flag must hold (pooled "
                        "coverage, as urhrc detect reports it): 'base' (at least the --base gains' there), a "
                        "fraction in (0, 1], or 'none' (default: not constrained)")
    p.add_argument("--isolation", default="paper", choices=["paper", "none"],
                   help="--method search: paper (default): isolation accuracy on the loss's planted pushes >= the "
                        "paper gains' on the same rows; none: not constrained")
    p.add_argument("--plant-draws", type=positive(int), default=1, metavar="N",
                   help="--method search: each rest recording enters the loss N times, each copy with its own "
                        "--real-pushes planted pushes (the copies count as one recording for the false-alarm bar)")
    p.add_argument("--miss-weight", default="count", choices=["count", "band"],
                   help="--method search: count (default): each missed push costs 1, the delay is the median over every "
                        "push; band: a miss costs min(1, peak torque / static friction band), the delay is the median "
                        "over the pushes beyond the band")
    p.add_argument("--check-max-false", type=positive(float, zero=True), default=None,
                   help="--method search --check: the false-alarm bar of the check (default --max-false); lets the "
                        "search keep a margin under the bar the held-out recordings are held to")
    p.add_argument("--front", default=None, metavar="DIR",
                   help="--method search: write the Pareto front (front.md, front.png, candidates.npz) here")
    p.add_argument("--shard", action="store_true", help="shard the replay batch over all devices")
    p.add_argument("--out", default="gains.json")
    p.add_argument("--table", default=None, help="also write the comparison table (Markdown) here")
    a = p.parse_args(argv)
    from urhrc.commands._common import starting
    starting("urhrc tune", a.no_progress, "JAX and MuJoCo")
    try:
        _precheck(a)
        a.weights = _weights(a.weight)
        if a.check or a.real:
            from urhrc.tune import gate
            a.check_doc = gate.load(a.check) if a.check else None
            a.real_doc = gate.load(a.real) if a.real else None
    except ValueError as exc:
        print(f"urhrc tune: error: {exc}", file=sys.stderr)
        return 2
    from urhrc._progress import Reporter
    rep = Reporter("urhrc tune", quiet=a.no_progress)
    with rep:
        if a.method == "search":
            if a.sim == "no" and not a.real:
                print("urhrc tune: error: --method search --sim no needs --real RECORDINGS.json (the loss's "
                      "recordings); fix: e.g. --real data/regress/recordings.json, or --sim yes", file=sys.stderr)
                return 2
            return _tune_search(a, rep)
        a.resync = a.resync or 10
        return _tune(a, rep)


def _scales(text):
    """``--kr-scales``: comma-separated factors > 0."""
    try:
        v = tuple(float(x) for x in str(text).split(","))
    except ValueError:
        v = ()
    if not v or not all(x > 0 and x < float("inf") for x in v):
        raise argparse.ArgumentTypeError(f"expected factors > 0 separated by commas, e.g. 0.5,1,2; got {text!r}")
    return v


def _polish(text):
    """``--polish``: a factor > 0 or 'none'."""
    if str(text).lower() == "none":
        return None
    try:
        v = float(text)
    except ValueError:
        v = float("nan")
    if not v > 0:
        raise argparse.ArgumentTypeError(f"expected a factor > 0 or 'none', got {text!r}")
    return v


def _episodes(text):
    """``--max-episodes``: a rate >= 0 per minute, 'base' or 'none'."""
    if str(text).lower() == "none":
        return None
    if str(text).lower() == "base":
        return "base"
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number >= 0, 'base' or 'none', got {text!r}") from None
    if not v >= 0:
        raise argparse.ArgumentTypeError(f"expected a number >= 0 or 'none', got {text!r}")
    return v


def _coverage(text):
    """``--min-coverage``: a fraction in (0, 1], 'base' or 'none'."""
    if str(text).lower() in ("none", "base"):
        return None if str(text).lower() == "none" else "base"
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a fraction in (0, 1], 'base' or 'none', got {text!r}") from None
    if not 0 < v <= 1:
        raise argparse.ArgumentTypeError(f"expected a fraction in (0, 1], 'base' or 'none', got {text!r}")
    return v


def _tune_search(a, rep) -> int:
    """``--method search``: :func:`urhrc.tune.workflow.tune_gains`, then print, write and check."""
    with rep.stage("starting JAX"):
        import jax
        jax.config.update("jax_enable_x64", True)          # as urhrc detect runs the recordings
        import numpy as np
        from urhrc.io.gains import load as load_gains
        from urhrc.tune.gains import paper_gains, save_gains
        from urhrc.tune.workflow import SimLoss, TuneOptions, front_table, plant_ft, tune_gains
    use_sim = a.sim == "yes" or (a.sim == "auto" and not a.real)
    rest_path = os.path.join(os.path.dirname(__file__), "..", "..", "data", "gains", "ur10e_rest.json")
    base_path = a.base or (None if use_sim and not a.real else rest_path)
    try:
        base = load_gains(base_path) if base_path else paper_gains()
        opts = TuneOptions(max_false=a.max_false, sensitivity=a.sensitivity, generations=a.generations,
                           popsize=a.popsize, seed=a.seed, pushes=a.real_pushes, max_episodes=a.max_episodes,
                           min_coverage=a.min_coverage,
                           isolation=None if a.isolation == "none" else a.isolation, resync=a.resync or 5,
                           polish=a.polish, kr_scales=a.kr_scales, draws=a.plant_draws, miss_weight=a.miss_weight,
                           restarts=a.restarts, constraints=a.constraints)
        bar = opts.bar()
        check_bar = bar if a.check_max_false is None else float(a.check_max_false)
        sim_loss = None
        if use_sim:
            with rep.stage("building the simulated plant, the model and the step"):
                prob = _problem(a)
            with rep.stage("drawing the training scenarios"):
                train = _scen(a, a.seed, a.scenarios)
            sim_loss = SimLoss(prob, train, backend=a.backend, meta=_set_meta(a, a.seed, a.scenarios))
    except (ValueError, OSError) as exc:
        print(f"urhrc tune: error: {exc}", file=sys.stderr)
        return 2
    where = " and ".join(x for x in (
        f"{a.scenarios} simulated scenarios x {a.duration:g} s at {a.rate:g} Hz (pooled, a rollout every "
        f"{opts.resync} generations)" if use_sim else "", f"each contact-free recording of {a.real}" if a.real else "") if x)
    rep.say(f"search: {a.generations} generations x {a.popsize} candidates"
            + (f" x {a.restarts} restarts" if a.restarts > 1 else "") + f", false-alarm time <= {100 * bar:g} % on "
            f"{where} (the first generation compiles the replay)")
    t0 = time.perf_counter()
    with rep.stage("searching", done=False):
        res = tune_gains(opts, a.real_doc if a.real else None, base, progress=lambda g, f, w: rep.say(
            f"generation {g + 1}/{a.generations}: objective of the pick {f:.4g}, {w:.1f} s"), sim=sim_loss, say=rep.say)
    g = res.gains
    g["metrics"]["tune_wall_s"] = time.perf_counter() - t0
    held_tab = None
    if use_sim and (a.held_out or 0) > 0:
        from urhrc.hrc.gains import step_params, validate
        from urhrc.tune.metrics import jsonable, table
        from urhrc.tune.optimize import evaluate as closed_eval
        held = _scen(a, a.seed + 1000, a.held_out)
        ft = prob.step.params.ft
        cols = {}
        for name, gg in (("paper (G=3.6, K_r=0.16, r_th=10)", {**paper_gains(), **plant_ft(prob)}), ("tuned", g)):
            with rep.stage(f"evaluating the {name.split()[0]} gains closed loop on {a.held_out} held-out scenarios "
                           f"(seed {a.seed + 1000})"):
                p = step_params(validate({k: v for k, v in gg.items() if k not in ("metrics",)}), prob.model.n)
                cols[name] = closed_eval(prob, held, p._replace(ft=ft), backend=a.backend, grace=a.grace)
        g["metrics"]["held_out_paper"] = jsonable(cols["paper (G=3.6, K_r=0.16, r_th=10)"])
        g["metrics"]["held_out_tuned"] = jsonable(cols["tuned"])
        held_tab = (table(cols), table(cols, markdown=False))
    bad = []
    if a.check:
        from urhrc.tune import gate
        with rep.stage(f"checking the picked gains on the recordings of {a.check} (urhrc detect)"):
            checked, bad = gate.check(a.check_doc, g, check_bar, a.min_detection)
        g["metrics"]["check"] = {"file": a.check, "max_false": check_bar, "min_detection": a.min_detection,
                                 "recordings": checked, "failed": bad}
    seen = " and ".join(x for x in (
        f"{a.scenarios} simulated scenarios (seed {a.seed}, closed-loop rollouts every {opts.resync} generations; K_r "
        f"closed loop on the pick, factors {','.join(f'{s:g}' for s in opts.kr_scales)})" if use_sim else "",
        f"the contact-free recordings of {a.real} with planted pushes" if a.real else "") if x)
    g["notes"] = (f"picked by `urhrc tune --method search` (evosax {opts.strategy}, {a.generations} x {a.popsize} "
                  f"candidates" + (f" in each of {a.restarts} restarts (seeds {a.seed}-{a.seed + a.restarts - 1})"
                                   if a.restarts > 1 else "") + f", exact scores of the hard detector, {a.constraints} constraints; false-alarm time <= {bar:g}, "
                  f"false episodes "
                  f"{a.max_episodes}, isolation {a.isolation}, coverage {a.min_coverage}, polishing {a.polish if use_sim else None}"
                  + (f", {a.plant_draws} draw(s) of {a.real_pushes} pushes per rest recording, misses weighted by "
                     f"{a.miss_weight}" if a.real else "") + f") on {seen}, "
                  f"started from {os.path.relpath(base_path) if base_path else 'the paper gains'}; labelled recordings "
                  "are scored once after the pick (metrics.check), never in the loss (metrics.split). docs/tuning.md.")
    save_gains(a.out, g)
    rows_are = " + ".join(x for x in ("simulated scenarios" if use_sim else "",
                                      "contact-free recordings with planted pushes" if a.real else "") if x)
    print(f"\nPareto front (loss rows: {rows_are}):\n" + front_table(res.front))
    L = g["metrics"]["loss"]
    print(f"\npick: {L['misses']:.0f} missed of {res.search.n_events}, median delay {1e3 * L['delay_median']:.0f} ms, "
          f"worst recording {100 * L['false_alarm_time']:.2f} %, pooled {100 * L['pooled_false_alarm_time']:.2f} %, "
          f"{L['false_episodes']:.3g} false episode(s), isolation {L['isolation_accuracy']:.3f}"
          + (f", coverage {L['coverage']:.3f}" if L.get("coverage") is not None else ""))
    if "miss_cost" in L:
        print(f"      weighted misses {L['miss_cost']:.3f}, median delay over the {L['strong_events']:.0f} pushes beyond "
              f"the friction band {1e3 * L['delay_strong']:.0f} ms")
    S_ = g["metrics"]["search"]
    if S_.get("paper_on_loss"):
        pp = S_["paper_on_loss"]
        print(f"paper gains on the same rows: {pp['misses']:.0f} missed, isolation {pp['isolation_accuracy']:.3f}, "
              f"{pp['false_episodes']:.0f} false episode(s); limits {S_['limits']}")
    from urhrc.tune.search import excesses
    ex = excesses({k: np.array([v]) for k, v in L.items()}, bar, S_.get("limits"))
    broken = [f"{k} {100 * float(e[0]):.1f} % over its bound" for k, e in ex.items() if e[0] > 0]
    if broken:
        print(f"urhrc tune: warning: no candidate of this search met every bound; the pick breaks "
              f"{', '.join(broken)} (fix: more --generations, a larger --popsize, --restarts, or looser bounds)",
              file=sys.stderr)
    if res.closed_loop is not None:
        c = res.closed_loop
        mm = lambda v, f=".4f": ("n/a (no contact-free polishing)" if v is None or not math.isfinite(float(v))  # noqa: E731
                                 else f"{float(v):{f}} mm")
        bar_s = ("none: the paper gains' polishing is " + mm(c["paper"]["polish_rms_mm"]) if c["bar_mm"] is None
                 else f"{c['bar_mm']:.4f} mm = {a.polish} x the paper gains' {mm(c['paper']['polish_rms_mm'])}")
        print(f"\nK_r closed loop on the pick (training scenarios; polishing bar {bar_s}):")
        for r in c["rows"]:
            print(f"  K_r x {r['scale']:g}: polishing RMS {mm(r['polish_rms_mm'])} (max {mm(r['polish_max_mm'], '.3f')}), "
                  f"reorientation {r['reorient_deg_per_s']:.1f} deg/s, {r['misses']:.0f} missed"
                  f"{'  <- chosen' if r['scale'] == c['scale'] else ''}")
        if not c["met"] and c["bar_mm"] is None:
            print("urhrc tune: warning: the training scenarios have no contact-free polishing ticks on holding rows; "
                  "K_r kept at the start gains' (more --scenarios)", file=sys.stderr)
        elif not c["met"]:
            print(f"urhrc tune: WARNING: no K_r factor keeps the polishing error within {a.polish} x the paper gains' "
                  "(the least error was chosen)", file=sys.stderr)
    if held_tab is not None:
        print(f"\nheld-out simulated scenarios ({a.held_out}, seed {a.seed + 1000}), closed loop:\n" + held_tab[1])
        if a.table:
            os.makedirs(os.path.dirname(os.path.abspath(a.table)), exist_ok=True)
            with open(a.table, "w") as f:
                f.write(f"Held-out set: {a.held_out} scenarios (seed {a.seed + 1000}) x {a.duration:g} s at "
                        f"{a.rate:g} Hz; searched on {a.scenarios} (seed {a.seed}), {a.generations} x {a.popsize}; "
                        f"model {prob.robot_id}.\n\n" + held_tab[0] + "\n")
    if a.front:
        from urhrc.report.tune import search_front_figure
        os.makedirs(a.front, exist_ok=True)
        with open(os.path.join(a.front, "front.md"), "w") as f:
            f.write(front_table(res.front) + "\n")
        m = res.search.metrics
        np.savez_compressed(os.path.join(a.front, "candidates.npz"), x=res.search.x, f=res.search.f,
                            **{k: np.asarray(v) for k, v in m.items()})
        search_front_figure(m["false_alarm_time"], 1e3 * m["delay_median"], m["misses"], [r["index"] for r in res.front],
                            res.search.best, os.path.join(a.front, "front.png"))
    print(f"search {g['metrics']['tune_wall_s']:.1f} s ({len(res.search.f)} candidates); gains -> {a.out}")
    if a.check:
        for r in g["metrics"]["check"]["recordings"]:
            det = "" if r.get("detection_rate") is None else (f"detected {r['detection_rate']:.2f}, delay median "
                                                              f"{float('nan') if r['delay_median_ms'] is None else r['delay_median_ms']:.0f} ms, ")
            print(f"  {r['recording']}: {det}false-alarm time {100 * r['false_alarm_time']:.2f} %, "
                  f"{r['false_episodes']:.0f} false episode(s)")
        if bad:
            for line in bad:
                print(f"urhrc tune: WARNING: bar missed on a real recording: {line}", file=sys.stderr)
            print(f"urhrc tune: the gains were written to {a.out}, but they miss {len(bad)} bar(s) of --check; exit 1",
                  file=sys.stderr)
            return 1
    return 0


def _tune(a, rep) -> int:
    t_all = time.perf_counter()
    with rep.stage("starting JAX"):
        jax = _setup(a)
        from urhrc.tune.gains import paper_gains, save_gains
        from urhrc.tune.metrics import jsonable, table
        from urhrc.tune.optimize import evaluate, tune
    n_held = a.held_out or a.scenarios
    rep.say(f"{a.scenarios} scenarios x {a.duration:g} s at {a.rate:g} Hz, {a.iters} iterations (a closed-loop "
            f"rollout every {a.resync}), {n_held} held-out; devices {jax.devices()}")
    try:
        with rep.stage("building the simulated plant, the model and the step"):
            prob = _problem(a)
    except ValueError as exc:
        print(f"urhrc tune: error: {exc}", file=sys.stderr)
        return 2
    with rep.stage("drawing the training and held-out scenarios"):
        train = _scen(a, a.seed, a.scenarios)
        held = _scen(a, a.seed + 1000, n_held)
    mesh = None
    if a.shard:
        from urhrc.tune.sharding import batch_mesh
        mesh = batch_mesh()
    t0 = time.perf_counter()
    last = [t0]

    def on_iter(it, loss, theta):
        now = time.perf_counter()
        if it == 0 or it == a.iters - 1 or now - last[0] >= 1.0:
            el = now - t0
            rep.say(f"iteration {it + 1}/{a.iters}: loss {loss:.4g}, {el:.0f} s, "
                    f"eta {el / (it + 1) * (a.iters - it - 1):.0f} s")
            last[0] = now
    real = None
    if a.real:
        from urhrc.tune.realdata import real_data
        try:
            with rep.stage(f"reading the real recordings of {a.real} (pushes planted into those at rest)"):
                real = real_data(a.real_doc, prob, a.rate, pushes=a.real_pushes, seed=a.seed, grace=a.grace,
                                 detector=_detector_extras(a))
        except ValueError as exc:
            print(f"urhrc tune: error: {exc}", file=sys.stderr)
            return 2
        rep.say(f"real rows: {', '.join(real.names)}; {real.n_pushes} planted pushes")
    with rep.stage(f"tuning, {a.iters} iterations (the first one compiles the rollout and its gradient)", done=False):
        gains, hist = tune(prob, train, iters=a.iters, lr=a.lr, resync=a.resync, batch=a.batch, backend=a.backend,
                           mesh=mesh, progress=False, callback=on_iter, grace=a.grace, weights=a.weights,
                           real=real, real_weight=a.real_weight)
    t_tune = time.perf_counter() - t0
    with rep.stage(f"evaluating the paper's gains on {n_held} held-out scenarios"):
        m_paper = evaluate(prob, held, paper_gains(), backend=a.backend, grace=a.grace)
    with rep.stage(f"evaluating the tuned gains on {n_held} held-out scenarios"):
        m_tuned = evaluate(prob, held, gains, backend=a.backend, grace=a.grace)
    gains.update(seed=a.seed, scenario_set={**_set_meta(a, a.seed, a.scenarios), "held_out_seed": a.seed + 1000,
                                            "held_out_n": n_held, "grace": a.grace, "weights": a.weights,
                                            "real": a.real, "real_weight": a.real_weight if a.real else None,
                                            "real_pushes": a.real_pushes if a.real else None},
                 robot=prob.robot_id, metrics={"held_out_tuned": jsonable(m_tuned), "held_out_paper": jsonable(m_paper),
                                               "tune_wall_s": t_tune, "loss_first": hist["loss"][0],
                                               "loss_last": hist["loss"][-1]})
    gains.update(_detector_extras(a))
    bad = []
    if a.check:
        from urhrc.tune import gate
        with rep.stage(f"checking the tuned gains on the {len(a.check_doc['recordings'])} recording(s) of {a.check}"):
            with jax.enable_x64(True):                       # as urhrc detect runs them
                checked, bad = gate.check(a.check_doc, gains, a.max_false, a.min_detection)
        gains["metrics"]["check"] = {"file": a.check, "max_false": a.max_false, "min_detection": a.min_detection,
                                     "recordings": checked, "failed": bad}
    save_gains(a.out, gains)
    cols = {"paper (G=3.6, K_r=0.16, r_th=10)": m_paper, "tuned": m_tuned}
    tab = table(cols)                                     # Markdown, for --table
    gl = _gains_table(paper_gains(), gains)
    print("\n" + table(cols, markdown=False) + "\n\n" + gl)
    print(f"\ntuning {t_tune:.1f} s (rollouts {hist['rollout_s']:.1f} s, first replay+compile {hist['compile_s']:.1f} s, "
          f"replays {hist['replay_s']:.1f} s), total {time.perf_counter() - t_all:.1f} s; gains -> {a.out}")
    if a.table:
        os.makedirs(os.path.dirname(os.path.abspath(a.table)), exist_ok=True)
        with open(a.table, "w") as f:
            f.write(f"Held-out set: {n_held} scenarios (seed {a.seed + 1000}) x {a.duration:g} s at {a.rate:g} Hz; "
                    f"tuned on {a.scenarios} (seed {a.seed}), {a.iters} iterations; model {prob.robot_id}.\n\n")
            f.write(tab + "\n\n" + gl + "\n")
    if a.check:
        print(f"\ntuned gains on the recordings of {a.check} (urhrc detect):")
        for r in gains["metrics"]["check"]["recordings"]:
            det = "" if r.get("detection_rate") is None else (f"detected {r['detection_rate']:.2f}, delay median "
                                                              f"{float('nan') if r['delay_median_ms'] is None else r['delay_median_ms']:.0f} ms, ")
            print(f"  {r['recording']}: {det}false-alarm time {100 * r['false_alarm_time']:.2f} %, "
                  f"{r['false_episodes']:.0f} false episode(s)")
        for line in bad:
            print(f"urhrc tune: WARNING: bar missed on a real recording: {line}", file=sys.stderr)
        if bad:
            print(f"urhrc tune: the gains were written to {a.out}, but they miss {len(bad)} bar(s) of --check; "
                  "exit 1", file=sys.stderr)
            return 1
    return 0


def _gains_table(a: dict, b: dict) -> str:
    f = lambda v: ", ".join(f"{x:.3g}" for x in v) if isinstance(v, list) else f"{v:.3g}"  # noqa: E731
    rows = ["| gain | paper | tuned |", "|---|---|---|"]
    for k in ("G", "kr", "kp", "r_th", "th_on", "norm_on"):
        rows.append(f"| {k} | {f(a[k])} | {f(b[k])} |")
    return "\n".join(rows)


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    cmds = {"tune": main_tune}
    if not argv or argv[0] not in cmds:
        print("usage: python -m urhrc.commands.tune tune ...", file=sys.stderr)
        return 2
    return cmds[argv[0]](argv[1:])


if __name__ == "__main__":
    sys.exit(main())
