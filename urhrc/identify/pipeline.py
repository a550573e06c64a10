"""Identify a model from the recordings a user has: the whole workflow (what ``urhrc identify`` runs).

>>> result = identify_model([exc1, exc2], nominal=urhrc.ur10e(), payload=[exc_load], payload_mass=2.805)
>>> result.robot                  # the identified Robot, effects included
>>> result.warnings               # not converged, worse than nominal on validation data, ...

Each recording (a :class:`urhrc.io.Dataset`) is classified by its motion (:func:`.workflow.classify`):
every joint at rest -> static poses; one joint moving -> a single-joint run; several -> an
excitation run. With >= 20 static poses with and without the payload the paper's procedure runs
(Gaz, Magrini, De Luca 2018, Sec. 4: :func:`~urhrc.identify.paper.identify_paper`); otherwise the
full identification (:func:`~urhrc.identify.full.identify_full`). The effects the nominal model
carries are refitted (or held, with the reason), friction with memory is fitted on the residual
where it helps, and recordings given as ``validate`` are predicted by every stage's model.

Datasets in, a :class:`IdentifyResult` out: no file is read or written here (``urhrc identify``
loads and writes through :mod:`urhrc.io`).
"""
from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from .. import io
from ..model.effects import PAYLOAD_PARAMS, make
from .errors import IdentificationError
from .filtering import FilterSpec, prepare
from .full import EXCITATION_FILTER, Experiment, identify_full, lm_effect_ok
from .paper import identify_paper
from .rest import rest_stage
from .workflow import (LM_APPLIES, MEMORY, EffectsFit, choose_method, classify, effect_currents, effect_plan,
                       fit_effects, fit_memory_friction, free_params, pose_set, regime_errors, residual_rms)

__all__ = ["IdentifyOptions", "IdentifyResult", "Progress", "identify_model"]


@dataclasses.dataclass(frozen=True)
class IdentifyOptions:
    """Settings of :func:`identify_model` (the flags of ``urhrc identify``).

    Attributes:
      procedure: ``"auto"`` (the paper's when static poses with and without payload are given),
        ``"paper"`` or ``"full"``.
      memory_friction: ``"auto"`` (fit friction with memory and keep it where it helps) or ``"off"``.
      rest_value: eq. (23)'s value at rest: ``"fitted"`` or ``"auto"`` (:mod:`urhrc.identify.rest`).
      iters: full identification: most LM iterations. stride: every n-th sample.
      payload_com: payload centre of mass in the flange frame (3,) [m]; None: estimated (full) or 0.
      cutoff, q_cutoff, order: the paper's Butterworth filter of currents / positions [Hz].
      friction_method: the paper's friction fit, ``"lm"`` or ``"nelder-mead"``.
      joint1, joint1_payload: names of the joint-1 twin runs for K_1 (default: found by motion).
      friction: names of the single-joint runs preferred for eq. (23) friction.
    """
    procedure: str = "auto"
    memory_friction: str = "auto"
    rest_value: str = "fitted"
    iters: int = 80
    stride: int = 3
    payload_com: tuple | None = None
    cutoff: float = 1.0
    q_cutoff: float = 2.0
    order: int = 4
    friction_method: str = "lm"
    joint1: str | None = None
    joint1_payload: str | None = None
    friction: tuple = ()


@dataclasses.dataclass(frozen=True)
class IdentifyResult:
    """What :func:`identify_model` found.

    Attributes:
      robot: the identified :class:`urhrc.Robot` (its effects: the nominal's, refitted or held, and
        friction with memory where kept).
      method, why: the procedure that ran (``"paper"`` / ``"full"``) and why, in words.
      eq23_robot: the rigid body + eq. (23) friction, no effects; effects_robot: with the nominal's
        effects other than memory friction (None without any).
      inputs: ``(name, kind, moving joints (0-based), payload)`` per fit input, in the given order.
      fit, unused: names of the recordings fitted / not used by the procedure.
      validation: ``{name: regime_errors(...)}`` of every validation set (and unused static poses).
      warnings: WARNING lines (not converged, far from nominal, worse than nominal on validation).
      convergence: the LM's (or the closed form's) summary dict; K_se: (6,) drive-gain std. errors.
      paper, full: :class:`~urhrc.identify.paper.PaperResult` / :class:`~urhrc.identify.full.FullResult`
        of the procedure that ran (the other is None); memory: the :class:`.workflow.MemoryFit`
        or None; rest: the :class:`.rest.RestFit` or None.
      effect_rows: one dict per nominal effect (kind, joint, action, why, before, after, se).
      effects_rms: ``(before, after)`` (6,) residual RMS [A] on the fit data, or None.
    """
    robot: Any
    method: str
    why: str
    eq23_robot: Any
    effects_robot: Any
    inputs: tuple
    fit: tuple
    unused: tuple
    validation: dict
    warnings: tuple
    convergence: dict | None
    K_se: Any
    paper: Any = None
    full: Any = None
    memory: Any = None
    rest: Any = None
    effect_rows: tuple = ()
    effects_rms: tuple | None = None

    def models(self) -> dict:
        """The models every validation set is predicted by: ``{"nominal"?, "eq23", ...}`` (no nominal)."""
        out = {"eq23": self.eq23_robot}
        if self.effects_robot is not None:
            out["eq23+effects"] = self.effects_robot
        if len(self.robot.effects) != len(out[list(out)[-1]].effects):
            out["eq23+memory"] = self.robot
        return out


class Progress:
    """Where :func:`identify_model` says what it does (the default says nothing).

    ``stage(name)``: a stage starts; ``info(msg)``: a line; ``warn(msg)``: a WARNING (also in
    :attr:`IdentifyResult.warnings`); ``lm(k, cost, lam)``: an LM iteration (called from the
    compiled loop); ``iters``: the most LM iterations of the stage running.
    """
    iters = None

    def stage(self, name: str, announce: bool = True) -> None:
        pass

    def info(self, msg: str) -> None:
        pass

    def warn(self, msg: str) -> None:
        pass

    def lm(self, k, cost, lam) -> None:
        pass


class _Collect:
    """Forwards to the caller's progress and keeps the warnings."""

    def __init__(self, inner):
        self.inner, self.warnings = inner, []

    def __getattr__(self, name):
        return getattr(self.inner, name)

    def __setattr__(self, name, value):
        if name == "iters":
            self.inner.iters = value
        super().__setattr__(name, value)

    def warn(self, msg):
        self.warnings.append(msg)
        self.inner.warn(msg)


def _names(datas, names, prefix):
    if names is None:
        return [str(d.meta.get("source") or f"{prefix} {k + 1}") for k, d in enumerate(datas)]
    names = [str(n) for n in names]
    if len(names) != len(datas):
        raise ValueError(f"identify_model: {len(names)} names for {len(datas)} {prefix}s; fix: one name each")
    return names


def identify_model(recordings: Sequence, *, nominal, payload: Sequence = (), payload_mass: float | None = None,
                   validate: Sequence = (), names: Sequence[str] | None = None,
                   payload_names: Sequence[str] | None = None, validate_names: Sequence[str] | None = None,
                   options: IdentifyOptions = IdentifyOptions(), progress: Progress | None = None) -> IdentifyResult:
    """Identify a model of ``nominal``'s robot from recordings (the workflow of ``urhrc identify``).

    Args:
      recordings: :class:`urhrc.io.Dataset` s without payload (excitation runs, single-joint runs,
        static poses; classified by their motion).
      nominal: the nominal :class:`urhrc.Robot` (its effects are kept and refitted).
      payload: recordings with the payload mounted (need ``payload_mass``).
      payload_mass: the payload's mass [kg] (it fixes the drive gains' scale).
      validate: recordings predicted by every stage's model, never fitted.
      names, payload_names, validate_names: one name per recording (default: ``meta["source"]``
        or ``"recording k"``), used in the result, the messages and ``options.joint1`` etc.
      options: :class:`IdentifyOptions`.
      progress: a :class:`Progress` (default: silent).

    Returns:
      :class:`IdentifyResult`.

    Raises:
      IdentificationError: the data cannot give what is asked (too few poses, no moving run, ...).
      ValueError: inconsistent arguments (payload recordings without a mass, ...).
    """
    o = options
    recordings, payload, validate = list(recordings), list(payload), list(validate)
    if not recordings and not payload:
        raise ValueError("identify_model: no recordings given; fix: pass the recordings as a list of Datasets")
    if payload and not payload_mass:
        raise ValueError("identify_model: payload recordings need payload_mass [kg] (it fixes the gains' scale)")
    if payload_mass is not None and not payload_mass > 0:
        raise ValueError(f"identify_model: payload_mass must be > 0 [kg], got {payload_mass}")
    if o.iters < 1 or o.stride < 1:
        raise ValueError(f"identify_model: options.iters and options.stride must be >= 1, got {o.iters}, {o.stride}")
    prog = _Collect(progress or Progress())
    items = []
    for datas, nms, loaded in ((recordings, _names(recordings, names, "recording"), False),
                               (payload, _names(payload, payload_names, "payload recording"), True)):
        for nm, ds in zip(nms, datas):
            kind, joints = classify(ds)
            items.append((nm, ds, kind, joints, loaded))
    val = [(nm, ds, classify(ds)[0]) for nm, ds in zip(_names(validate, validate_names, "validation recording"),
                                                       validate)]
    rec = _run(_Settings(o, payload_mass), nominal, items, prog)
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
    return IdentifyResult(
        robot=rec["robot"], method=rec["method"], why=rec["why"], eq23_robot=rec["eq23_robot"],
        effects_robot=rec.get("effects_robot"),
        inputs=tuple((nm, kind, tuple(int(j) for j in js), bool(ld)) for nm, _, kind, js, ld in items),
        fit=tuple(rec["fit_files"]), unused=tuple(rec["unused"]), validation=val_err,
        warnings=tuple(prog.warnings), convergence=rec["convergence"], K_se=rec.get("K_se"),
        paper=rec.get("paper"), full=rec.get("full"), memory=rec.get("memory"), rest=rec.get("rest"),
        effect_rows=tuple(rec.get("effect_rows") or ()), effects_rms=rec.get("effects_rms"))


class _Settings:
    """The options plus the payload mass (what the stages read as ``o.<name>``)."""

    def __init__(self, options, payload_mass):
        self._o, self.payload_mass = options, payload_mass

    def __getattr__(self, name):
        return getattr(self._o, name)


def _j(joints):
    return ", ".join(str(j + 1) for j in joints)


def _name(name):
    return Path(str(name)).name



def _run(o, nominal, items, prog):
    """Run the chosen procedure; returns a dict with the model and everything the report shows."""
    st_u = [it for it in items if it[2] == "static" and not it[4]]
    st_l = [it for it in items if it[2] == "static" and it[4]]
    mv_u = [it for it in items if it[2] != "static" and not it[4]]
    mv_l = [it for it in items if it[2] != "static" and it[4]]
    ps_u = pose_set([it[1] for it in st_u]) if st_u else None
    ps_l = pose_set([it[1] for it in st_l]) if st_l else None
    n_u, n_l = (ps.n_samples if ps is not None else 0 for ps in (ps_u, ps_l))
    method, why = choose_method(n_u, n_l, len(mv_u), len(mv_l))
    if o.procedure != "auto" and o.procedure != method:
        if o.procedure == "paper" and n_u < 20:
            raise IdentificationError(f"procedure='paper' needs >= 20 static poses without payload, got {n_u}")
        if o.procedure == "full" and not (mv_u or mv_l):
            raise IdentificationError("procedure='full' needs moving recordings (excitation or single-joint)")
        method, why = o.procedure, f"procedure {o.procedure!r} (asked for; auto would have chosen {method})"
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
        spec = FilterSpec(cutoff=o.cutoff, order=o.order, q_cutoff=o.q_cutoff)
        su = [it for it in mv_u if it[2] == "single"]
        sl = [it for it in mv_l if it[2] == "single"]
        fr_files = set(o.friction)
        # K_1 twin: --joint1/--joint1-payload if given, else a joint-1 run not given as --friction
        j1 = next((it for it in su if it[0] == o.joint1), None) or \
            next((it for it in su if it[3][0] == 0 and it[0] not in fr_files), None) or \
            next((it for it in su if it[3][0] == 0), None)
        j1p = next((it for it in sl if it[0] == o.joint1_payload), None) or \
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
        res = identify_paper(nominal, ps_u, ps_l, o.payload_mass, tuple(o.payload_com or (0.0, 0.0, 0.0)), None,
                             j1[1] if (j1 and j1p) else None, j1p[1] if (j1 and j1p) else None,
                             fr if any(f is not None for f in fr) else None, spec=spec, friction_method=o.friction_method)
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
        known_pl = nominal.with_payload(o.payload_mass or 0.0, o.payload_com or (0.0, 0.0, 0.0))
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
            prog.iters = o.iters
            res = identify_full(lm_nominal, exps, payload_mass=o.payload_mass if mv_l else None,
                                payload_com=o.payload_com, fix_gains=fix, stride=o.stride, iters=o.iters,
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
    if o.rest_value == "auto" and mem_prep:          # eq. (23)'s value at rest (urhrc/identify/rest.py)
        robot = rest_stage(robot, mem_prep, prog, rec, memory=o.memory_friction == "auto")
    given_mem = {e.joint: e for e in nominal.effects if e.kind == MEMORY}
    rec["memory"] = None
    mem = dict(given_mem)                         # joint -> the memory effect the model ends with
    if o.memory_friction == "auto" and mem_prep:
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
        why = "memory_friction='off'" if o.memory_friction != "auto" else "no moving run to fit it on"
        for j, e in given_mem.items():
            prog.info(f"{_where(e)}: kept at its given values ({_fmt(_params(e))}): {why}")
    elif o.memory_friction == "auto":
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
        elif row["kind"] != MEMORY or o.memory_friction == "auto" and mem_prep:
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
    return {k: float(np.asarray(v)) for k, v in e.params.items()}


def _fmt(p):
    return ", ".join(f"{k}={v:.4g}" for k, v in p.items())


def _where(e):
    return f"{e.kind} on " + ("all joints" if e.joint < 0 else f"joint {e.joint + 1}")


def _minus(ds, c):
    """The recording with ``c`` (N, n) [A] taken off its currents."""
    return dataclasses.replace(ds, current=ds.current - c)


def _sanity(nominal, rec, val_err, prog):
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



def _validation_sets(val, unused_static):
    """``(name, dataset)`` to predict: moving recordings one by one; the static ones (each a pose
    held for a while, or a pose set) joined into one set per group, so that their error is over
    all poses rather than one constant per file."""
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
    return classify(ds)[0] == "static"
