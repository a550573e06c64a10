"""``urhrc identify``: a model folder from the recordings you have.

    urhrc identify RECORDING... [--payload RECORDING... --payload-mass KG] --robot ur10e \\
                   [--validate RECORDING...] --out m/

Each positional (and ``--payload``) recording is classified by its motion: every joint at rest
-> static poses; one joint moving -> a single-joint run; several -> an excitation run. With
static poses with and without the payload (>= 20 each) the paper's procedure runs (Gaz,
Magrini, De Luca 2018, Sec. 4: gravity, drive gains, then friction on the single-joint runs);
otherwise the full identification (all inertials, gains, eq. (23) friction and rotor inertias by
Levenberg-Marquardt on the moving runs; the payload mass fixes the gains' scale, without it K_1
is held at its nominal value). Friction with memory (``memory_friction``, Dahl) is then fitted
per joint on what eq. (23) leaves at low speed and at rest (a second stage on the residual) and
kept where it helps. The command says which procedure ran and why, on stderr and in the report.

A nominal model folder (``--robot m/``) that carries effects (``Robot.effects``, e.g. written by
``urhrc diagnose --add``) keeps every one of them in the identified model, refitted: per-joint
kinds (stribeck, spring, cogging, ...) inside the full identification's LM with the rest, after a
search of their nonlinear parameters on the residual (diagnosis's ``fit_fixed``) between two LM
rounds; other kinds on the residual of all fit runs (the paper's procedure: of its single-joint
runs); ``memory_friction`` by its own stage, in place. Kinds the rigid-body fit owns (payload,
armature, tilt) or that the data cannot tell apart are kept at their given values, with an info
line saying why. stderr, the report and ``robot.json``'s provenance (``effects``) list the
parameters before and after.

The paper-style flags of earlier versions still work beside the positional files:
``--static`` (poses without payload), ``--static-payload``, ``--joint1``/``--joint1-payload``,
``--friction`` (single-joint runs).

Writes ``--out``/``robot.json`` (a model folder: ``urhrc.load_model``, ``--robot`` of every
command; provenance: procedure, input files, the fit/validation split), ``report.md`` and
``summary.json``. Input mistakes stop it before anything is written (exit 2, one line on
stderr). Progress goes to stderr (stage, LM iteration and cost) every ~2 s unless ``--quiet``;
WARNING lines (not converged, a model worse than the nominal one on validation data, gains or
masses far from nominal) are printed even then; ``--strict`` turns them into exit status 1.
"""
from __future__ import annotations

import argparse
import glob
import json
import sys
import threading
import time
from pathlib import Path

from urhrc.commands._common import reader_warnings
from urhrc.identify.errors import IdentificationError

__all__ = ["main_identify", "build_parser"]


class _InputError(ValueError):
    """A mistake in the command line or its files (exit 2, nothing written)."""


def _files(patterns):
    out = []
    for p in patterns or []:
        g = sorted(glob.glob(p))
        out += g if g else [p]
    return out


def build_parser():
    from urhrc.commands._common import ArgumentParser           # one-line argparse errors, exit 2
    p = ArgumentParser(prog="urhrc identify", description="a model folder from the recordings you have (see the module docstring)",
                                formatter_class=argparse.RawDescriptionHelpFormatter,
                                epilog="example (the shared UR10e data): see docs/identification_ur10e.md")
    p.add_argument("recordings", nargs="*", metavar="RECORDING",
                   help="recordings without payload: excitation runs, single-joint runs, static poses (globs ok)")
    p.add_argument("--payload", nargs="+", metavar="RECORDING", help="recordings with the payload (globs ok)")
    p.add_argument("--payload-mass", type=float, help="payload mass [kg] (needed with --payload/--static-payload)")
    p.add_argument("--payload-com", type=float, nargs=3, metavar=("X", "Y", "Z"),
                   help="payload centre of mass in the flange frame [m] (default: estimated by the full "
                        "identification, 0 0 0 for the paper's)")
    p.add_argument("--robot", default="ur10", help="nominal model: ur10, ur10e or a model folder (default ur10)")
    p.add_argument("--validate", nargs="+", metavar="RECORDING", default=[],
                   help="recordings to predict, not fitted (globs ok)")
    p.add_argument("--out", required=True, help="output folder (robot.json, report.md, summary.json)")
    p.add_argument("--procedure", choices=("auto", "paper", "full"), default="auto",
                   help="auto (default): the paper's when static poses with and without payload are given")
    p.add_argument("--memory-friction", choices=("auto", "off"), default="auto",
                   help="fit friction with memory on the residual and keep it where it helps (default auto)")
    p.add_argument("--rest-value", choices=("fitted", "auto"), default="fitted",
                   help="eq. (23)'s value at rest: as fitted (default), or chosen per joint by leave-one-run-out "
                        "over the fit runs (urhrc.identify.rest; docs/identification_ur10e.md)")
    p.add_argument("--iters", type=int, default=80, help="full identification: most LM iterations (default 80)")
    p.add_argument("--stride", type=int, default=3, help="full identification: every n-th sample (default 3)")
    p.add_argument("--quiet", action="store_true", help="no progress on stderr (warnings still)")
    p.add_argument("--strict", action="store_true", help="exit 1 if any WARNING was given (the model is written)")
    g = p.add_argument_group("paper-style inputs (optional, beside the positional files)")
    g.add_argument("--static", nargs="+", help="static poses without payload")
    g.add_argument("--static-payload", nargs="+", help="the same poses with the payload")
    g.add_argument("--joint1", help="joint-1-only motion without payload (for K_1)")
    g.add_argument("--joint1-payload", help="the same motion with the payload")
    g.add_argument("--friction", nargs="+", help="single-joint motions (globs ok)")
    g.add_argument("--cutoff", type=float, default=1.0, help="paper: current filter cutoff [Hz] (paper: 1)")
    g.add_argument("--q-cutoff", type=float, default=2.0, help="paper: position filter cutoff [Hz]")
    g.add_argument("--order", type=int, default=4, help="paper: Butterworth order (paper: 4)")
    g.add_argument("--method", choices=("lm", "nelder-mead"), default="lm", help="paper: friction fit")
    return p


# ------------------------------------------------------------------ progress
class _Progress:
    """Stage lines on stderr, and a heartbeat every ``period`` s while a stage runs."""

    def __init__(self, quiet: bool, period: float = 2.0):
        self.quiet, self.period = quiet, period
        self.stage_name, self.t_stage, self.t_last = "", time.monotonic(), time.monotonic()
        self.lm_state, self.iters = None, None
        self.warnings = []
        self._stop = threading.Event()
        self._lock = threading.Lock()
        self._thread = None
        if not quiet:
            self._thread = threading.Thread(target=self._beat, daemon=True)
            self._thread.start()

    def _print(self, msg):
        with self._lock:
            print(f"urhrc identify: {msg}", file=sys.stderr, flush=True)
            self.t_last = time.monotonic()

    def _beat(self):
        while not self._stop.wait(0.25):
            if self.stage_name and time.monotonic() - self.t_last >= self.period:
                msg = f"{self.stage_name} ... {time.monotonic() - self.t_stage:.0f} s"
                if self.lm_state is not None:
                    k, c = self.lm_state
                    msg += f", LM iteration {k}/{self.iters}, cost {c:.6g}"
                self._print(msg)

    def stage(self, name, announce: bool = True):
        self.stage_name, self.t_stage, self.lm_state = name, time.monotonic(), None
        if announce and not self.quiet:
            self._print(name)

    def info(self, msg):
        if not self.quiet:
            self._print(msg)

    def warn(self, msg):
        self.warnings.append(msg)
        self._print(f"WARNING: {msg}")

    def lm(self, k, cost, lam):          # called from inside the compiled LM loop
        self.lm_state = (int(k), float(cost))

    def close(self):
        self._stop.set()
        self.stage_name = ""


# ------------------------------------------------------------------ inputs
def _one_line(exc) -> str:
    return " ".join(str(exc).split())


def _sniff(path: Path, flag: str):
    """Refuse files that are not recordings (model folders, gains, step files) with a hint."""
    if path.is_dir():
        if (path / "robot.json").exists():
            raise _InputError(f"{flag} {str(path)!r} is a model folder, not a recording; fix: give it as --robot, "
                              "and recordings (.csv, .npz) as inputs")
        raise _InputError(f"{flag} {str(path)!r} is a folder; fix: give recording files (globs ok: 'dir/*.csv')")
    with open(path, "rb") as f:
        head = f.read(4096)
    text = head.lstrip()
    if path.suffix.lower() == ".json" or text[:1] == b"{":
        fmt = "JSON"
        try:
            fmt = json.loads(path.read_text(encoding="utf-8")).get("format", "JSON")
        except (ValueError, AttributeError, UnicodeDecodeError):
            pass
        raise _InputError(f"{flag} {str(path)!r} is a {fmt} file, not a recording; fix: pass measurement files "
                          "(.csv as ur_rtde or the UR10e logs write them, or .npz from urhrc.io.save)")


def _load(path, flag, prog):
    from urhrc import io
    p = Path(path)
    if not p.exists():
        raise _InputError(f"{flag} {path!r}: no such file; fix: check the path (globs are expanded)")
    _sniff(p, flag)
    with reader_warnings("urhrc identify"):          # a dropped row is said, never silent (even --quiet)
        try:
            ds = io.load(p)
        except (io.DataFileError, io.DatasetError, ValueError, OSError) as exc:
            raise _InputError(f"{flag} {path!r}: {_one_line(exc)}") from None
    return ds


def _inputs(a, prog):
    """Everything the command needs, loaded and checked before any computation or file is written."""
    from urhrc.model.robot import RobotDescriptionError
    from urhrc.model.store import resolve_model
    from urhrc.identify._common import check_robot_name
    from urhrc.identify.workflow import classify
    try:
        nominal = resolve_model(a.robot)
    except (RobotDescriptionError, OSError, ValueError) as exc:
        raise _InputError(_one_line(exc)) from None
    out = Path(a.out)
    if out.exists() and not out.is_dir():
        raise _InputError(f"--out {a.out!r} is a file; fix: give a folder (it is created)")
    if a.iters < 1 or a.stride < 1:
        raise _InputError(f"--iters and --stride must be >= 1, got {a.iters}, {a.stride}")
    items = []                  # (path, ds, kind, joints, loaded, role)
    groups = [(a.recordings, "RECORDING", False, None), (a.payload, "--payload", True, None),
              (a.static, "--static", False, "static"), (a.static_payload, "--static-payload", True, "static"),
              ([a.joint1] if a.joint1 else [], "--joint1", False, "single"),
              ([a.joint1_payload] if a.joint1_payload else [], "--joint1-payload", True, "single"),
              (a.friction, "--friction", False, "single")]
    for pats, flag, loaded, want in groups:
        for f in _files(pats):
            ds = _load(f, flag, prog)
            try:
                check_robot_name(nominal, ds, f"{flag} {f}")
            except IdentificationError as exc:
                raise _InputError(_one_line(exc)) from None
            kind, joints = classify(ds)
            if want == "static" and kind != "static":
                raise _InputError(f"{flag} {f!r}: joints {_j(joints)} move, it is not a static-pose recording; "
                                  "fix: give it as a positional RECORDING (it is classified by its motion)")
            if want == "single" and kind == "static":
                raise _InputError(f"{flag} {f!r}: no joint moves; fix: give single-joint runs")
            items.append((f, ds, kind, joints, loaded))
    if not items:
        raise _InputError("no recordings given; fix: urhrc identify RECORDING... --robot ur10e --out m/")
    if any(it[4] for it in items) and not a.payload_mass:
        raise _InputError("payload recordings need --payload-mass KG (the payload's mass fixes the gains' scale)")
    if a.payload_mass is not None and not (a.payload_mass > 0):
        raise _InputError(f"--payload-mass must be > 0 [kg], got {a.payload_mass}")
    if a.payload_mass and not any(it[4] for it in items):
        raise _InputError("--payload-mass is given but no payload recording; fix: add --payload RECORDING...")
    fitted = {str(Path(it[0]).resolve()) for it in items}
    val = []
    for f in _files(a.validate):
        ds = _load(f, "--validate", prog)
        try:
            check_robot_name(nominal, ds, f"--validate {f}")
        except IdentificationError as exc:
            raise _InputError(_one_line(exc)) from None
        if str(Path(f).resolve()) in fitted:
            raise _InputError(f"--validate {f!r} is also a fit input; fix: validate on recordings you did not fit")
        val.append((f, ds, classify(ds)[0]))
    return nominal, items, val


def _j(joints):
    return ", ".join(str(j + 1) for j in joints)


def _name(path):
    return Path(path).name


# ------------------------------------------------------------------ the run
def _identify(a, nominal, items, prog):
    """Run the chosen procedure; returns a dict with the model and everything the report shows."""
    import numpy as np
    from urhrc.identify.filtering import FilterSpec, prepare
    from urhrc.identify.full import EXCITATION_FILTER, Experiment, identify_full
    from urhrc.identify.paper import identify_paper
    from urhrc.model.effects import PAYLOAD_PARAMS, make
    from urhrc.identify.full import lm_effect_ok
    from urhrc.identify.workflow import (LM_APPLIES, MEMORY, EffectsFit, choose_method, effect_currents, effect_plan, fit_effects,
                           fit_memory_friction, free_params, pose_set, residual_rms)
    st_u = [it for it in items if it[2] == "static" and not it[4]]
    st_l = [it for it in items if it[2] == "static" and it[4]]
    mv_u = [it for it in items if it[2] != "static" and not it[4]]
    mv_l = [it for it in items if it[2] != "static" and it[4]]
    ps_u = pose_set([it[1] for it in st_u]) if st_u else None
    ps_l = pose_set([it[1] for it in st_l]) if st_l else None
    n_u, n_l = (ps.n_samples if ps is not None else 0 for ps in (ps_u, ps_l))
    method, why = choose_method(n_u, n_l, len(mv_u), len(mv_l))
    if a.procedure != "auto" and a.procedure != method:
        if a.procedure == "paper" and n_u < 20:
            raise IdentificationError(f"--procedure paper needs >= 20 static poses without payload, got {n_u}")
        if a.procedure == "full" and not (mv_u or mv_l):
            raise IdentificationError("--procedure full needs moving recordings (excitation or single-joint)")
        method, why = a.procedure, f"--procedure {a.procedure} (asked for; auto would have chosen {method})"
    prog.info(f"procedure: {method}: {why}")
    rec = {"method": method, "why": why, "unused": [], "convergence": None, "effects_fit": None}
    eff_plan = effect_plan(nominal.effects)
    eff_plan_nm = [p for e, p in zip(nominal.effects, eff_plan) if e.kind != MEMORY]
    nominal_others = [e for e in nominal.effects if e.kind != MEMORY]
    if nominal.effects:
        prog.info(f"the nominal model carries {len(nominal.effects)} effect(s): "
                  + "; ".join(f"{_where(e)}: {'refitted' if act == 'refit' else act if act == 'memory' else 'held'}"
                              for e, (act, _) in zip(nominal.effects, eff_plan)))
    if method == "paper":
        spec = FilterSpec(cutoff=a.cutoff, order=a.order, q_cutoff=a.q_cutoff)
        su = [it for it in mv_u if it[2] == "single"]
        sl = [it for it in mv_l if it[2] == "single"]
        fr_files = set(_files(a.friction))
        # K_1 twin: --joint1/--joint1-payload if given, else a joint-1 run not given as --friction
        j1 = next((it for it in su if it[0] == a.joint1), None) or \
            next((it for it in su if it[3][0] == 0 and it[0] not in fr_files), None) or \
            next((it for it in su if it[3][0] == 0), None)
        j1p = next((it for it in sl if it[0] == a.joint1_payload), None) or \
            next((it for it in sl if it[3][0] == 0), None)
        single_u = {}
        for j in range(6):           # friction: --friction runs first, then runs that are not the K_1 twin
            c = [it for it in su if it[3][0] == j]
            c = [it for it in c if it[0] in fr_files] or [it for it in c if it is not j1] or c
            if c:
                single_u[j] = c[0]
        fr = [single_u[j][1] if j in single_u else None for j in range(6)]
        rec["unused"] = [it[0] for it in mv_u + mv_l if it[2] == "excitation"]
        rec["unused"] += [it[0] for it in mv_l if it[2] == "single" and it[3][0] != 0]
        missing = [j for j in range(6) if fr[j] is None]
        if missing:
            prog.warn(f"no single-joint run of joint(s) {_j(missing)}: their eq. (23) friction is not identified (0)")
        if not (j1 and j1p) and ps_l is not None:
            prog.info("no joint-1 twin (single-joint runs of joint 1 with and without payload): K_1 stays nominal")
        prog.stage("paper's procedure (gravity, drive gains, friction)")
        res = identify_paper(nominal, ps_u, ps_l, a.payload_mass, tuple(a.payload_com or (0.0, 0.0, 0.0)), None,
                             j1[1] if (j1 and j1p) else None, j1p[1] if (j1 and j1p) else None,
                             fr if any(f is not None for f in fr) else None, spec=spec, friction_method=a.method)
        robot = res.robot.replace(effects=())
        if any(act == "refit" for act, _ in eff_plan_nm):
            runs = [single_u[j][1] for j in sorted(single_u)]
            if runs:
                prog.stage(f"the nominal model's effects, refitted on the residual of the {len(runs)} single-joint "
                           "run(s) (the static poses' gravity and gains are fitted without them)")
                rec["effects_fit"] = fit_effects(robot.replace(
                    effects=tuple(e for e in nominal.effects if e.kind != MEMORY)), runs, eff_plan_nm)
                rec["effects_data"] = (runs, None)
        rec["paper"] = res
        rec["K_se"] = np.concatenate([[res.k1.se if res.k1 else np.nan],
                                      res.gains.se[1:] if res.gains else np.full(5, np.nan)])
        rec["convergence"] = {"converged": True, "iterations": 0,
                              "reason": "gravity and drive gains by linear least squares (closed form); friction "
                                        "by the multistart LM of eq. (23)"}
        mem_prep = [prepare(single_u[j][1], EXCITATION_FILTER, trim=1.0) for j in sorted(single_u)]
        rec["fit_files"] = [it[0] for it in st_u + st_l] + [f[0] for f in ([j1, j1p] if (j1 and j1p) else [])] + \
            [single_u[j][0] for j in sorted(single_u)]
    else:
        rec["unused"] = [it[0] for it in st_u + st_l]
        if rec["unused"]:
            prog.info(f"static poses are not fitted by the full identification: {len(rec['unused'])} file(s) "
                      "predicted in the report instead")
        runs = [(it[1], False) for it in mv_u] + [(it[1], True) for it in mv_l]
        fix = {} if mv_l else {0: float(nominal.drive_gain[0])}
        # the nominal's effects and the rigid body + eq. (23), fitted together: per-joint kinds inside
        # the LM (identify_full(effects=...)), the others subtracted from its data at their latest
        # values; between two LM rounds, every refitted effect is refitted on the LM's residual
        # with diagnosis's fitter (fit_effects: a global search of its nonlinear parameters, such as
        # a Stribeck speed, which the LM then refines), and kinds it cannot tell apart are held
        lm_nominal = nominal.replace(effects=tuple(e for e in nominal.effects if e.kind in LM_APPLIES))
        effects = list(e for e in nominal.effects if e.kind != MEMORY)
        plan = list(eff_plan_nm)
        rounds = 2 if any(act == "refit" for act, _ in plan) else 1
        known_pl = nominal.with_payload(a.payload_mass or 0.0, a.payload_com or (0.0, 0.0, 0.0))
        rigid, pl_fx, stage_se, best = nominal, [() for _ in runs], {}, None
        for rnd in range(rounds):
            in_lm = [k for k, (act, _) in enumerate(plan) if act == "refit" and lm_effect_ok(effects[k])]
            sub = [k for k, e in enumerate(effects) if k not in in_lm and e.kind not in LM_APPLIES]
            if sub:
                carry = [(known_pl if ld and rnd == 0 else rigid).replace(effects=tuple(effects[k] for k in sub))
                         for _, ld in runs]
                corr = [effect_currents(rb, [ds], [ex])[0] for rb, (ds, _), ex in zip(carry, runs, pl_fx)]
                exps = [Experiment(_minus(ds, c), ld) for (ds, ld), c in zip(runs, corr)]
            else:
                exps = [Experiment(ds, ld) for ds, ld in runs]
            what = "" if rounds == 1 else f", round {rnd + 1} of {rounds}"
            what += f", with {len(in_lm)} of the model's effects" if in_lm else ""
            prog.stage(f"full identification on {len(exps)} run(s) (regressor, friction pre-fit, LM{what})")
            prog.iters = a.iters
            res = identify_full(lm_nominal, exps, payload_mass=a.payload_mass if mv_l else None,
                                payload_com=a.payload_com, fix_gains=fix, stride=a.stride, iters=a.iters,
                                progress=prog.lm, effects=[effects[k] for k in in_lm],
                                free=[free_params(effects[k]) for k in in_lm])
            if best is not None and not sub and best[0].cost <= res.cost:
                res, in_lm = best[0], best[2]        # the same data: the round with the lower LM cost is kept
                effects = list(best[1])
            for k, e in zip(in_lm, res.effects):
                effects[k] = e
            best = (res, tuple(effects), in_lm)
            rigid = res.robot
            pl_fx = [(make("payload", -1, **dict(zip(PAYLOAD_PARAMS, map(float, res.payload_params)))),) if ld
                     else () for _, ld in runs]
            last = rnd == rounds - 1
            todo = [(act if act != "refit" or not (last and k in in_lm) else "lm", why)
                    for k, (act, why) in enumerate(plan)]
            if any(act == "refit" for act, _ in todo):
                prog.stage(f"the nominal model's effects, refitted on the residual of all {len(runs)} fit run(s)"
                           + ("" if rounds == 1 else f" (round {rnd + 1} of {rounds})"))
                ef = fit_effects(rigid.replace(effects=tuple(effects)), [ds for ds, _ in runs], todo, pl_fx)
                effects = list(ef.effects)
                for k, row in enumerate(ef.rows):
                    if row["action"] == "held" and plan[k][0] == "refit":
                        plan[k] = ("held", row["why"])
                        effects[k] = nominal_others[k]
                    elif row["action"] == "refitted":
                        stage_se[k] = row["se"]
        robot = res.robot
        rec["effects_data"] = ([ds for ds, _ in runs], pl_fx)
        if effects:
            lm_se = dict(zip(in_lm, res.effects_se))
            rec["effects_fit"] = EffectsFit(tuple(effects), [
                {"kind": e.kind, "joint": int(e.joint), "action": "refitted" if act == "refit" else act, "why": why,
                 "before": _params(nominal_others[k]), "after": _params(e),
                 "se": lm_se.get(k, stage_se.get(k, {})) if act == "refit" else {}}
                for k, (e, (act, why)) in enumerate(zip(effects, plan))], None, None)
        rec["full"] = res
        rec["K_se"] = res.K_se
        rec["convergence"] = res.convergence
        c = res.convergence
        prog.info(f"LM: {c['iterations']} iterations ({c['accepted_steps']} accepted), cost {c['cost0']:.6g} -> "
                  f"{c['cost']:.6g}; {c['reason']}")
        if not c["converged"]:
            prog.warn(f"the full identification did not converge: {c['reason']}")
        mem_prep = [prepare(it[1], EXCITATION_FILTER, trim=1.0) for it in mv_u]
        rec["fit_files"] = [it[0] for it in mv_u + mv_l]
    robot = robot.replace(effects=())
    rec["eq23_robot"] = robot
    # the nominal's effects other than memory friction: refitted (rec["effects_fit"]) or as given
    ef = rec["effects_fit"]
    others = ef.effects if ef is not None else tuple(e for e in nominal.effects if e.kind != MEMORY)
    rows = ef.rows if ef is not None else [
        {"kind": e.kind, "joint": int(e.joint), "action": act if act != "refit" else "held",
         "why": why if act != "refit" else "no moving run of the fit data to refit it on; kept as given",
         "before": _params(e), "after": _params(e), "se": {}}
        for e, (act, why) in zip(others, eff_plan_nm)]
    if others:
        robot = robot.replace(effects=others)
        rec["effects_robot"] = robot
    if a.rest_value == "auto" and mem_prep:          # eq. (23)'s value at rest (urhrc/identify/rest.py)
        from urhrc.identify.rest import rest_stage
        robot = rest_stage(robot, mem_prep, prog, rec, memory=a.memory_friction == "auto")
    given_mem = {e.joint: e for e in nominal.effects if e.kind == MEMORY}
    rec["memory"] = None
    mem = dict(given_mem)                         # joint -> the memory effect the model ends with
    if a.memory_friction == "auto" and mem_prep:
        prog.stage("friction with memory (second stage, on the residual of eq. (23)"
                   + (" and the model's effects)" if others else ")"))
        mf = fit_memory_friction(robot, mem_prep, keep=tuple(given_mem))
        rec["memory"] = mf
        mem.update({e.joint: e for e in mf.effects})
        new = [j for j in range(6) if mf.accepted[j] and j not in given_mem]
        if new:
            prog.info("memory friction kept on joint(s) " + _j(new) + " (fit data, |qd| <= 0.05 rad/s: RMS " +
                      ", ".join(f"J{j + 1} {mf.rms_before[j]:.3f} -> {mf.rms_after[j]:.3f} A" for j in new) + ")")
        elif not given_mem:
            prog.info("memory friction: no joint gains > 10 % at low speed on the fit data; not added")
    elif given_mem:
        why = "--memory-friction off" if a.memory_friction != "auto" else "no moving run to fit it on"
        for j, e in given_mem.items():
            prog.info(f"{_where(e)}: kept at its given values ({_fmt(_params(e))}): {why}")
    elif a.memory_friction == "auto":
        prog.info("memory friction: no moving run to fit it on; not added")
    rec["effect_rows"] = []
    k_other = iter(rows)
    for e in nominal.effects:                      # the given order; new memory effects appended
        if e.kind == MEMORY:
            m = mem[e.joint]
            refitted = m is not e
            rec["effect_rows"].append({"kind": MEMORY, "joint": int(e.joint), "action": "refitted" if refitted
                                       else "held", "why": "" if refitted else "not refitted (see above); kept as given",
                                       "before": _params(e), "after": _params(m), "se": {}})
        else:
            rec["effect_rows"].append(next(k_other))
    final = []
    k_other = iter(others)
    for e in nominal.effects:
        final.append(mem[e.joint] if e.kind == MEMORY else next(k_other))
    final += [mem[j] for j in sorted(mem) if j not in given_mem]
    for row in rec["effect_rows"]:
        e = make(row["kind"], row["joint"], **row["after"])
        if row["action"] == "refitted":
            se = row.get("se") or {}
            prog.info(f"{_where(e)}: refitted: " + ", ".join(
                f"{k} {row['before'][k]:.4g} -> {v:.4g}" + (f" (± {se[k]:.2g})" if k in se else "")
                for k, v in row["after"].items()))
        elif row["kind"] != MEMORY or a.memory_friction == "auto" and mem_prep:
            prog.info(f"{_where(e)}: kept at its given values ({_fmt(row['after'])}): {row['why']}")
    if ef is not None and rec.get("effects_data") and any(r["action"] == "refitted" for r in ef.rows):
        datas, extras = rec["effects_data"]
        before = residual_rms(robot, tuple(nominal_others), datas, extras)
        after = residual_rms(robot, others, datas, extras)
        rec["effects_rms"] = (before, after)
        prog.info("residual RMS on the fit data with the nominal model's effects as given -> refitted: " + ", ".join(
            f"J{j + 1} {before[j]:.3f} -> {after[j]:.3f} A" for j in range(6)))
    rec["robot"] = robot.replace(effects=tuple(final)) if final else robot
    return rec


def _params(e):
    import numpy as np
    return {k: float(np.asarray(v)) for k, v in e.params.items()}


def _fmt(p):
    return ", ".join(f"{k}={v:.4g}" for k, v in p.items())


def _where(e):
    return f"{e.kind} on " + ("all joints" if e.joint < 0 else f"joint {e.joint + 1}")


def _minus(ds, c):
    """The recording with ``c`` (N, n) [A] taken off its currents."""
    import dataclasses
    return dataclasses.replace(ds, current=ds.current - c)


def _sanity(nominal, rec, val_err, prog):
    import numpy as np
    r = rec["robot"]
    K, K0 = np.asarray(r.drive_gain, float), np.asarray(nominal.drive_gain, float)
    for j in range(len(K)):
        ratio = K[j] / K0[j]
        if not (0.67 < ratio < 1.5):
            prog.warn(f"drive gain of joint {j + 1} is {K[j]:.4g} N m/A, {ratio:.2f}x the nominal {K0[j]:.4g}: "
                      "check the payload mass and that the recordings are of this robot")
    m, m0 = float(np.sum(r.mass)), float(np.sum(nominal.mass))
    if not (0.67 < m / m0 < 1.5):
        prog.warn(f"total link mass {m:.3g} kg is {m / m0:.2f}x the nominal {m0:.3g} kg")
    for name, e in val_err.items():
        nom = np.asarray(e["nominal"]["all"])
        best = next(m for m in ("eq23+memory", "eq23+effects", "eq23") if m in e)
        got = np.asarray(e[best]["all"])
        worse = [j for j in range(6) if got[j] > nom[j] * 1.001]
        if worse:
            prog.warn(f"the identified model predicts {name} WORSE than the nominal model on joint(s) {_j(worse)}: "
                      + ", ".join(f"J{j + 1} {got[j]:.3f} A vs {nom[j]:.3f} A" for j in worse))


def main_identify(argv=None) -> int:
    """Entry point; returns the exit status (2: input or identification error, one line on stderr)."""
    a = build_parser().parse_args(argv)
    prog = _Progress(a.quiet)
    try:
        return _main(a, prog, list(sys.argv[1:] if argv is None else argv))
    except (_InputError, IdentificationError) as exc:
        prog.close()
        print(f"urhrc identify: error: {_one_line(exc)}", file=sys.stderr)
        return 2
    finally:
        prog.close()


def _main(a, prog, argv) -> int:
    from urhrc.model.store import save_model
    from urhrc.identify.full import EXCITATION_FILTER
    from urhrc.report.identify import write_identify_report
    from urhrc.identify.workflow import regime_errors
    prog.stage("loading and checking the recordings", announce=False)   # an input error is the only line
    nominal, items, val = _inputs(a, prog)
    for f, ds, kind, joints, loaded in items:
        what = {"static": "static poses", "single": f"single-joint run (joint {_j(joints)})",
                "excitation": f"excitation run (joints {_j(joints)})"}[kind]
        prog.info(f"{_name(f)}: {what}{', with payload' if loaded else ''}; {ds.n_samples} samples, {ds.duration:.1f} s")
    rec = _identify(a, nominal, items, prog)
    models = {"nominal": nominal, "eq23": rec["eq23_robot"]}
    if rec.get("effects_robot") is not None:
        models["eq23+effects"] = rec["effects_robot"]
    if len(rec["robot"].effects) != len(models[list(models)[-1]].effects):
        models["eq23+memory"] = rec["robot"]
    val_err = {}
    unused_static = [(f, ds) for f, ds, *_ in items if f in rec["unused"] and _is_static(ds)]
    for name, ds in _validation_sets([(f, ds) for f, ds, _ in val], unused_static):
        prog.stage(f"validation on {name}")
        val_err[name] = regime_errors(ds, models, EXCITATION_FILTER)
    _sanity(nominal, rec, val_err, prog)
    prog.stage("writing the model folder and the report")
    prov = {"command": "urhrc identify " + " ".join(argv), "method": rec["method"], "why": rec["why"],
            "inputs": [{"file": str(f), "kind": k, "moving_joints": [j + 1 for j in js], "payload": bool(ld)}
                       for f, _, k, js, ld in items],
            "split": {"fit": [str(f) for f in rec["fit_files"]], "unused": [str(f) for f in rec["unused"]],
                      "validate": [str(f) for f, _, _ in val]},
            "payload_mass": a.payload_mass, "convergence": rec["convergence"], "warnings": prog.warnings,
            "effects": [{"kind": r["kind"], "joint": r["joint"] + 1, "action": r["action"], "why": r["why"],
                         "before": r["before"], "after": r["after"], "se": r.get("se") or {}}
                        for r in rec["effect_rows"]]}
    save_model(rec["robot"], a.out, provenance=prov)
    if rec["method"] == "paper":       # the paper's figures (Figs. 4, 7-9 like); report.md is replaced below
        from urhrc.report.identify import write_report
        write_report(a.out, rec["paper"], {Path(f).stem: ds for f, ds, kind in val if kind != "static"})
    write_identify_report(a.out, nominal, rec, items, val_err, prog.warnings, prov)
    prog.close()
    n_w = len(prog.warnings)
    print(f"identified model ({rec['method']}) written to {Path(a.out) / 'robot.json'} (report.md, summary.json)"
          + (f"; {n_w} WARNING(s), see above and report.md" if n_w else ""))
    return 1 if (a.strict and n_w) else 0


def _validation_sets(val, unused_static):
    """``(name, dataset)`` to predict: moving recordings one by one; the static ones (each a pose
    held for a while, or a pose set) joined into one set per group, so that their error is over
    all poses rather than one constant per file."""
    from urhrc import io
    out = [(_name(f), ds) for f, ds in val if not _is_static(ds)]
    for group, label in (([(f, ds) for f, ds in val if _is_static(ds)], "validation"),
                         (unused_static, "not fitted")):
        if len(group) == 1:
            out.append((_name(group[0][0]), group[0][1]))
        elif group:
            name = f"static poses ({label}: {', '.join(_name(f) for f, _ in group)})"
            try:
                out.append((name, io.concatenate([ds for _, ds in group])))
            except io.DatasetError:
                out += [(_name(f), ds) for f, ds in group]
    return out


def _is_static(ds):
    from urhrc.identify.workflow import classify
    return classify(ds)[0] == "static"



if __name__ == "__main__":
    sys.exit(main_identify())
