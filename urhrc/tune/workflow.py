"""``urhrc tune --method search`` as a library function: typed options in, a result object out.

:func:`tune_gains` searches (:mod:`urhrc.tune.search`, evosax CMA-ES) over G, the on
thresholds and the detector's rest and motion terms on the exact scores of the hard detector
(:func:`urhrc.tune.evaluate.evaluate`) over what the search sees (:mod:`urhrc.tune.rows`):

* in the loss: the robot's own contact-free recordings of a recordings file, with pushes
  planted into those at rest (issue 24 item 3 (b));
* for the check only, never in the loss: the file's labelled recordings (item 3 (c)), scored
  once, after the pick, by the same evaluator (and by ``urhrc detect`` in ``--check``).

Besides the false-alarm bar, the pick holds the false episodes on the loss's rows to at most the
start gains' (``max_episodes="base"``) and the isolation accuracy on its planted pushes to at
least the paper gains' (``isolation="paper"``), both scored by the same program; optionally
(``min_coverage``) the share of the pushes' time the flag holds to at least the start gains'.

and, with ``sim`` (:class:`SimLoss`; item 3 (a)), simulated contact scenarios: a closed-loop
rollout (:func:`urhrc.tune.objective.closed_loop`; MuJoCo C on a CPU, MJX on a GPU) of the
start gains, then of the CMA-ES mean every ``resync`` generations, makes the rows
(:func:`urhrc.tune.rows.sim_rows`, events the plant's true contacts) on which every candidate is
scored exactly. Their misses and delays pool with the recordings'; their false-alarm time is
pooled over the rows (a simulated row is no recording of the robot) and held to the same bar;
isolation is held to the paper gains' on the same rows, and the commanded end-effector speed
while polishing (the replay's eq. (5)) to ``polish`` x the paper gains'. As the rows change with
each rollout, the ``finalists`` best candidates are scored again on the last rows and the pick
and the front come from those scores.

K_r is not searched with the rest: a replay feeds the step the recorded motion, so K_r moves no
residual and no flag. It is chosen closed loop on the pick only (:func:`choose_kr`): one rollout
per factor of ``kr_scales`` on the K_r of the start gains, and the largest factor whose polishing
position error ``||p - p_d||`` (:func:`urhrc.tune.metrics.from_traces`) stays within ``polish``
x the paper gains' (their own rollout) and which misses no more than factor 1 wins: the fastest
reaction to a push that keeps the polishing. r_th is the start gains'.

The split is written into the gains (``metrics.split``).

>>> res = tune_gains(TuneOptions(max_false=0.01), doc, base)     # doc: urhrc.detect.gate.load(...)
>>> res.gains["G"], res.front                                  # gains dict, Pareto front rows
"""
from __future__ import annotations

import dataclasses
import time
import warnings
from typing import Any, Callable, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ..detect import core
from ..hrc.gains import DETECTION_GAINS, step_params, validate
from . import objective as ob
from . import search as S
from .evaluate import evaluate as exact
from .gains import robot_id
from .metrics import from_traces
from .rows import push_strength, real_rows, sim_rows


@dataclasses.dataclass(frozen=True)
class TuneOptions:
    """Options of :func:`tune_gains`.

    Attributes:
      max_false: false-alarm time allowed on each recording of the loss (fraction), or None with
        ``sensitivity`` set. sensitivity: a name of :data:`urhrc.tune.search.SENSITIVITY`.
      generations, popsize, sigma, seed, strategy: of the search (:class:`~urhrc.tune.search.SearchOptions`).
      pushes: pushes planted per contact-free recording at rest. plant_seed: their seed.
      max_episodes: false episodes allowed on the loss's rows (summed over them): ``"base"`` (no
        more than the start gains have there), a number (per contact-free minute), or None (not
        constrained). isolation: ``"paper"``: isolation accuracy on the loss's
        planted pushes >= the paper gains' on the same rows (None: not constrained).
      min_coverage: the flagged share of the loss's contact time (:mod:`urhrc.hrc.scoring`'s
        coverage, pooled over its rows): ``"base"`` (at least the start gains' on the same rows),
        a fraction, or None (default: not constrained). A flag that drops and returns within a
        push, or blips, covers little of it.
      draws: copies of each rest recording in the loss, each with its own planted pushes
        (:func:`urhrc.tune.rows.real_rows`); the copies of a recording count as one recording
        for the false-alarm time and the false episodes (:func:`pooled_scores`).
      miss_weight: ``"count"``: every missed push costs 1 and the delay is the median over every
        detected push; ``"band"``: a miss costs ``min(1, strength)`` and the delay is the median
        over the pushes of strength >= 1 (:func:`urhrc.tune.rows.push_strength`: a push within the
        static friction band may be held by friction, invisible in the current).
      restarts: independent runs of the search, with the seeds ``seed``, ``seed + 1``, ...; every
        candidate of every run is kept and the pick is the least objective of all (CMA-ES lands in
        different places from different seeds: runs C and D of docs/tuning.md). With simulated
        scenarios each run starts from the start gains' rollout, as a run of its own would.
      constraints: what CMA-ES is told (:class:`~urhrc.tune.search.SearchOptions`): ``"soft"``
        (default) the penalties; ``"hard"`` ranks every candidate within the bounds before every
        one outside. The pick is within every bound first either way.
      resync: with simulated scenarios, generations between closed-loop rollouts of the CMA-ES mean.
      polish: with simulated scenarios, the polishing figure allowed, as a multiple of the paper
        gains' (None: not constrained). kr_scales: factors on the start gains' K_r tried closed loop
        on the pick (:func:`choose_kr`; ``(1.0,)``: K_r kept). finalists: candidates scored again on
        the last simulated rows (default ``2 x popsize``).
    """

    max_false: float | None = 0.01
    sensitivity: str | None = None
    generations: int = 30
    popsize: int = 24
    sigma: float = 0.15
    seed: int = 0
    strategy: str = "CMA_ES"
    pushes: int = 3
    plant_seed: int = 0
    max_episodes: Any = "base"
    isolation: str | None = "paper"
    min_coverage: Any = None
    draws: int = 1
    miss_weight: str = "count"
    restarts: int = 1
    constraints: str = "soft"
    resync: int = 5
    polish: float | None = 1.2
    kr_scales: tuple = (0.5, 1.0, 2.0)
    finalists: int | None = None

    def bar(self) -> float:
        if self.sensitivity is not None:
            if self.sensitivity not in S.SENSITIVITY:
                raise ValueError(f"sensitivity {self.sensitivity!r}: expected one of {', '.join(S.SENSITIVITY)}")
            return S.SENSITIVITY[self.sensitivity]
        if self.max_false is None or not self.max_false > 0:
            raise ValueError(f"max_false must be > 0, got {self.max_false!r}; fix: e.g. --max-false 0.01")
        return float(self.max_false)


class SimLoss(NamedTuple):
    """Simulated scenarios in the search's loss.

    Attributes:
      prob: :class:`urhrc.tune.objective.Problem` (plant, step model, rate).
      scen: :class:`urhrc.sim.Scenario` training rows. backend: the rollout's (None: MJX on a GPU,
      else MuJoCo C). meta: what to write into the split (seed, size, ...).
    """

    prob: Any
    scen: Any
    backend: str | None = None
    meta: Any = None


class TuneResult(NamedTuple):
    """What :func:`tune_gains` found.

    Attributes:
      gains: the picked gains (a gains dict, ``metrics`` filled in: loss rows, check rows, split).
      search: :class:`~urhrc.tune.search.SearchResult` (every candidate). front: rows of the
      Pareto front (dicts: false-alarm time, delay, misses, and whether it is the pick).
      check: the check rows' scores of the pick (None without labelled recordings).
      split: what the loss and the check saw.
      closed_loop: with simulated scenarios, :func:`choose_kr`'s table (None without).
    """

    gains: dict
    search: Any
    front: list
    check: dict | None
    split: dict
    closed_loop: Any = None


def pooled_scores(parts: list, sources: list | None = None, strength: list | None = None,
                  pooled: list | None = None) -> dict:
    """The search's scores (name -> (P,) numpy) from the :class:`~urhrc.tune.evaluate.Metrics` of
    several row groups (same candidates): misses, median / p95 delay [s] over every event,
    ``false_alarm_time`` the worst recording's fraction, ``pooled_false_alarm_time``, false episodes,
    isolation, ``coverage`` (flagged time inside every event / time inside them, pooled), and
    ``polish`` (the largest finite ``polish_speed_rms_mm_s`` of the groups; NaN where none has
    polishing ticks).

    ``pooled``: per part, True where its rows count as one recording for the false-alarm time
    (simulated rows: their flagged time over their time without an event); its false episodes are
    summed. The other parts' rows are recordings, grouped by ``sources``.

    ``sources``: per part, per row, the recording it was made from (None for a pooled part). The
    copies of one recording (the same recording with other planted pushes,
    :func:`urhrc.tune.rows.real_rows`'s ``draws``) count as one recording: its false-alarm time is
    their flagged time over their contact-free time, its false episodes their mean; the worst
    recording and the sum of episodes are taken over recordings. None: every row is its own
    recording (the same as one copy each).

    ``strength``: per part an (R, E) array of each event's strength
    (:func:`urhrc.tune.rows.push_strength`; NaN: no event). With it, two more scores:
    ``miss_cost``, the missed events weighted by ``min(1, strength)`` (a push static friction could
    hold costs in proportion to how far it reaches out of the band), and ``delay_strong``, the
    median delay [s] over the detected events of strength >= 1 (NaN: none), with
    ``strong_events``, their count. :func:`urhrc.tune.search.objective` uses them in place of
    ``misses`` and ``delay_median``.
    """
    pooled = [False] * len(parts) if pooled is None else list(pooled)
    P = np.asarray(parts[0].detections).shape[0]
    delays = np.concatenate([np.asarray(m.delays_s).reshape(P, -1) for m in parts], -1)
    fa = np.concatenate([np.asarray(m.false_alarm_time_s) for m in parts], -1)
    free = np.concatenate([np.asarray(m.time_without_event_s) for m in parts], -1)
    n_ev = sum(int(np.asarray(m.n_events).reshape(-1)[0]) for m in parts)
    det = np.sum(np.isfinite(delays), -1)
    # isolation: each group's accuracy weighted by its detections (groups without a labelled link: NaN, left out)
    iso = np.stack([np.asarray(m.isolation_accuracy, float) for m in parts], -1)
    wd = np.stack([np.asarray(m.detections, float) for m in parts], -1) * np.isfinite(iso)
    iso = np.where(wd.sum(-1) > 0, np.nansum(np.nan_to_num(iso) * wd, -1) / np.maximum(wd.sum(-1), 1e-12), np.nan)
    pol = np.stack([np.asarray(m.polish_speed_rms_mm_s, float) for m in parts], -1)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        med = np.nanmedian(delays, -1) if delays.shape[-1] else np.full(P, np.nan)
        p95 = np.nanpercentile(delays, 95, axis=-1) if delays.shape[-1] else np.full(P, np.nan)
        pol = np.nanmax(pol, -1)
    rec = [k for k, pl in enumerate(pooled) if not pl]           # parts whose rows are recordings
    worst_parts = [np.zeros((P, 1))]
    episodes = sum(np.asarray(parts[k].false_episodes) for k, pl in enumerate(pooled) if pl) + 0.0
    if rec:
        fa_r = np.concatenate([np.asarray(parts[k].false_alarm_time_s) for k in rec], -1)
        free_r = np.concatenate([np.asarray(parts[k].time_without_event_s) for k in rec], -1)
        worst_parts.append(fa_r / np.maximum(free_r, 1e-12))
        ep_r = sum(np.asarray(parts[k].false_episodes) for k in rec)
        if sources is not None:
            src = [x for k in rec for x in sources[k]]
            if len(src) != fa_r.shape[-1]:
                raise ValueError(f"sources: {len(src)} names for {fa_r.shape[-1]} rows; fix: one name per row of every part")
            if any(getattr(parts[k], "row_false_episodes", None) is None for k in rec):
                raise ValueError("sources: the parts carry no per-row false episodes; fix: Metrics from urhrc.tune.evaluate")
            eps = np.concatenate([np.asarray(parts[k].row_false_episodes) for k in rec], -1).astype(float)
            names = sorted(set(src))
            idx = np.asarray([names.index(x) for x in src])
            one = np.eye(len(names))[idx]                                     # (R, S)
            worst_parts[-1] = (fa_r @ one) / np.maximum(free_r @ one, 1e-12)
            ep_r = np.sum((eps @ one) / one.sum(0), -1)
        episodes = episodes + ep_r
    for k, pl in enumerate(pooled):
        if pl:
            a, b = np.asarray(parts[k].false_alarm_time_s, float), np.asarray(parts[k].time_without_event_s, float)
            worst_parts.append(a.sum(-1, keepdims=True) / np.maximum(b.sum(-1, keepdims=True), 1e-12))
    worst = np.max(np.concatenate(worst_parts, -1), -1)
    out = {"misses": n_ev - det, "delay_median": med, "delay_p95": p95, "false_alarm_time": worst,
           "pooled_false_alarm_time": fa.sum(-1) / np.maximum(free.sum(-1), 1e-12),
           "false_episodes": episodes, "isolation_accuracy": iso, "polish": pol, "free_s": free.sum(-1)}
    if all(getattr(m, "event_time_s", None) is not None for m in parts):
        evt = sum(np.asarray(m.event_time_s, float).sum(-1) for m in parts)
        evc = sum(np.asarray(m.event_contact_time_s, float).sum(-1) for m in parts)
        out["coverage"] = np.where(evt > 0, evc / np.maximum(evt, 1e-12), np.nan)
    if strength is not None:
        st = np.concatenate([np.asarray(x, float).reshape(-1) for x in strength])
        if st.shape[-1] != delays.shape[-1]:
            raise ValueError(f"strength: {st.shape[-1]} event slots for {delays.shape[-1]}; fix: one (R, E) array per part")
        ev = np.isfinite(st)
        w = np.where(ev, np.minimum(np.nan_to_num(st), 1.0), 0.0)
        out["miss_cost"] = np.sum(w * ~np.isfinite(delays), -1)
        strong = np.where(ev & (np.nan_to_num(st) >= 1.0) & np.isfinite(delays), delays, np.nan)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            out["delay_strong"] = np.nanmedian(strong, -1) if strong.shape[-1] else np.full(P, np.nan)
        out["strong_events"] = np.full(P, int(np.sum(ev & (np.nan_to_num(st) >= 1.0))))
    return out


def paper_scores(robot, p0, scores_of, popsize: int) -> dict:
    """The paper gains' scores (G, K_r, r_th, th_on, norm_on of :func:`urhrc.hrc.gains.validate`'s
    defaults, no rest or motion terms) through the same program as the candidates (``p0``'s
    structure): name -> float."""
    pp = step_params(validate({}, robot.n), robot.n)
    pp = jax.tree_util.tree_map(lambda a, b: jnp.asarray(a, jnp.asarray(b).dtype).reshape(jnp.shape(b)), pp, p0)
    pb = jax.tree_util.tree_map(lambda x: jnp.broadcast_to(jnp.asarray(x), (popsize,) + jnp.shape(x)), pp)
    return {k: float(np.asarray(v)[0]) for k, v in scores_of(pb).items()}


def candidates(p0, G, det):
    """:class:`~urhrc.hrc.step.HRCParams` with a leading axis P: ``p0`` (unbatched) with the residual
    gain ``G`` (P, n) and the detector ``det`` (P-batched) of :func:`urhrc.tune.search.decode`."""
    P = G.shape[0]
    pb = jax.tree_util.tree_map(lambda x: jnp.broadcast_to(jnp.asarray(x, G.dtype), (P,) + jnp.shape(x)), p0)
    return pb._replace(residual=pb.residual._replace(gain=G), detection=det)


def plant_ft(prob) -> dict:
    """The F/T keys of a gains file for the simulated plant of ``prob`` (tool, and the bias where the
    plant's is given; None where each row is tared)."""
    ft = prob.step.params.ft
    bias = None if prob.tare is not None else np.asarray(ft.bias).tolist()
    return {"tool_mass": float(np.asarray(ft.tool_mass)), "tool_com": np.asarray(ft.tool_com).tolist(), "ft_bias": bias}


def _unbatch(pb, i: int = 0):
    return jax.tree_util.tree_map(lambda a: a[i], pb)


def choose_kr(prob, scen, p_pick, p_paper, scales, polish: float | None, score, backend=None) -> dict:
    """K_r closed loop (module docstring): the pick ``p_pick`` (unbatched HRCParams) with its K_r times
    each of ``scales``, and the paper gains ``p_paper``, each in one rollout of ``scen``.

    ``score(rows) -> dict`` scores ``p`` on a rollout's rows (the exact evaluator; misses, false-alarm
    time). Returns ``{"scale", "kr", "bar_mm", "rows": [...], "paper": {...}}``; the rows hold per
    factor the polishing position error RMS / max [mm], the reorientation under a push [deg/s]
    (:func:`urhrc.tune.metrics.from_traces`) and the exact scores on that rollout."""
    def one(p):
        tr = ob.closed_loop(prob, scen, p, backend=backend)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            cl = from_traces(prob, tr, scen, grace=0.5)
        rows = sim_rows(tr, scen)
        return {"polish_rms_mm": cl["polish_pos_err_rms_mm"], "polish_max_mm": cl["polish_pos_err_max_mm"],
                "reorient_deg_per_s": cl["reorient_deg_per_s"]}, rows
    paper, _ = one(p_paper)
    unseen = polish is not None and not np.isfinite(paper["polish_rms_mm"])    # no polishing ticks in these rows
    bar = None if polish is None or unseen else polish * paper["polish_rms_mm"]
    out = []
    for sc in scales:
        p = p_pick._replace(admittance=p_pick.admittance._replace(kr=p_pick.admittance.kr * sc))
        r, rows = one(p)
        m = score(p, rows)
        r.update(scale=float(sc), misses=float(m["misses"]), delay_median=float(m["delay_median"]),
                 false_alarm_time=float(m["false_alarm_time"]), isolation_accuracy=float(m["isolation_accuracy"]))
        out.append(r)
    if unseen:          # nothing to hold K_r to: keep the start gains' (factor 1, else the first)
        best, met = next((r for r in out if r["scale"] == 1.0), out[0]), False
    else:
        best, met = pick_kr(out, bar)
    return {"scale": best["scale"], "kr": (np.asarray(p_pick.admittance.kr) * best["scale"]).tolist(), "bar_mm": bar,
            "met": met, "rows": out, "paper": paper}


def pick_kr(rows: list, bar: float | None):
    """The K_r factor of :func:`choose_kr`'s ``rows`` (dicts with ``scale``, ``polish_rms_mm``,
    ``misses``): the largest whose polishing RMS is <= ``bar`` (None: any; NaN polishing, no
    polishing ticks: passes) and which misses no more than factor 1 (else the first row); when none
    passes, the one with the least polishing error. Returns ``(row, met)``."""
    ref = next((r for r in rows if r["scale"] == 1.0), rows[0])
    ok = [r for r in rows if (bar is None or not r["polish_rms_mm"] > bar) and r["misses"] <= ref["misses"]]
    if ok:
        return max(ok, key=lambda r: r["scale"]), True
    return min(rows, key=lambda r: np.nan_to_num(r["polish_rms_mm"], nan=np.inf)), False


def tune_gains(opts: TuneOptions, doc: dict | None, base: dict, progress: Callable | None = None,
               sim: SimLoss | None = None, say: Callable | None = None) -> TuneResult:
    """Search the gains (module docstring).

    Args:
      opts: :class:`TuneOptions`. doc: a recordings file (:func:`urhrc.detect.gate.load`), or None
        with ``sim``.
      base: the start gains (a gains dict; with recordings, one with the detector keys, e.g.
        ``ur10e_rest.json``): the search starts there, and scales its static friction band
        (``th_move``) and speed growth (``th_vel``).
      progress: ``f(generation, the objective of the pick so far (within the bounds first), wall s)``.
      sim: :class:`SimLoss`: simulated scenarios in the loss too (or alone, ``doc`` None).
      say: ``f(str)`` for messages of the closed-loop stages.
    """
    bar = opts.bar()
    if doc is None and sim is None:
        raise ValueError("nothing to search on: give the robot's recordings (--real) or simulated scenarios")
    if opts.miss_weight not in ("count", "band"):
        raise ValueError(f"miss_weight {opts.miss_weight!r}: expected 'count' or 'band'; fix: --miss-weight band")
    if int(opts.restarts) < 1:
        raise ValueError(f"restarts must be >= 1, got {opts.restarts!r}; fix: e.g. --restarts 4")
    say = say or (lambda m: None)
    groups = []      # (rows, robot, rate, base gains, admittance, pooled, sources, strength)
    loss = chk = None
    if doc is not None:
        loss = real_rows(doc, pushes=opts.pushes, seed=opts.plant_seed, draws=opts.draws)
        try:
            chk = real_rows(doc, labelled=True)
        except ValueError:
            chk = None
        robot, gs = core.resolve(loss.robot, base)
    else:
        prob = sim.prob
        robot = prob.model
        gs = validate({**{k: v for k, v in dict(base).items() if k not in ("metrics", "robot")}, **plant_ft(prob)},
                      robot.n)
    p0 = step_params(gs, robot.n)
    det0 = p0.detection
    band = np.asarray(gs["th_move"], float)
    vel = np.asarray(gs["th_vel"], float)
    if doc is not None and not np.any(band > 0):
        raise ValueError("base gains: 'th_move' is 0 on every joint; fix: start from gains with the static friction "
                         "band (e.g. data/gains/ur10e_rest.json)")
    if loss is not None:
        strength = push_strength(loss) if opts.miss_weight == "band" else [None] * len(loss.groups)
        for g, src, st in zip(loss.groups, loss.sources, strength):
            groups.append([g, robot, loss.rate, gs, False, False, src, st])
    n_real = len(groups)
    sim_state = {}
    if sim is not None:
        prob = sim.prob
        gsim = validate({**{k: v for k, v in gs.items() if k not in ("metrics", "robot")}, **plant_ft(prob)}, robot.n)
        p0s = step_params(gsim, prob.model.n)._replace(ft=prob.step.params.ft)
        groups.append([None, prob.model, prob.rate, gsim, opts.polish is not None, True, None, None])
        sim_state.update(prob=prob, gsim=gsim, p0s=p0s, rollouts=0, rollout_s=0.0)

    def score_group(g, pb):
        rows, rob, rate, b, adm = g[:5]
        return exact(rob, pb, rows, rate=rate, base=b, admittance=adm)

    def scores_of(pb_real, pb_sim):
        parts = [score_group(g, pb_real if k < n_real else pb_sim) for k, g in enumerate(groups)]
        strength = None
        if opts.miss_weight == "band":          # a simulated contact counts in full (strength 1)
            strength = [g[7] if k < n_real else np.where(np.asarray(g[0].ev_valid), 1.0, np.nan)
                        for k, g in enumerate(groups)]
        return pooled_scores(parts, sources=[g[6] for g in groups] if n_real else None, strength=strength,
                             pooled=[g[5] for g in groups])

    def batches(x):
        G, det = S.decode(jnp.asarray(x, jnp.zeros(()).dtype), det0, band, vel, robot.n)
        pr = candidates(p0, G, det)
        ps = candidates(sim_state["p0s"], G, det) if sim is not None else None
        return pr, ps

    def closed_params(x):
        """Unbatched closed-loop HRCParams of candidate x (d,)."""
        return _unbatch(batches(np.asarray(x)[None])[1])

    def paper_batch(simulated: bool, P: int):
        """The paper gains (:func:`paper_scores`) in the structure of the real (p0) or simulated rows' params."""
        if simulated:
            pp = step_params(validate(plant_ft(sim.prob), robot.n), robot.n)._replace(ft=sim.prob.step.params.ft)
        else:
            pp = step_params(validate({}, robot.n), robot.n)
        like = sim_state["p0s"] if simulated else p0
        pp = jax.tree_util.tree_map(lambda a, b: jnp.asarray(a, jnp.asarray(b).dtype).reshape(jnp.shape(b)), pp, like)
        return jax.tree_util.tree_map(lambda x: jnp.broadcast_to(jnp.asarray(x), (P,) + jnp.shape(x)), pp)

    def paper_now():
        pr = paper_batch(False, opts.popsize)
        ps = paper_batch(True, opts.popsize) if sim is not None else None
        return {k: float(np.asarray(v)[0]) for k, v in scores_of(pr, ps).items()}

    limits, paper, start = {}, None, None
    if opts.isolation not in ("paper", None):
        raise ValueError(f"isolation {opts.isolation!r}: expected 'paper' or None")

    def apply_limits(pap, sta):
        """The bounds from the paper gains' (``pap``) and the start gains' (``sta``) scores on the
        rows scored now (dicts of floats; None where not needed)."""
        nonlocal paper, start
        paper, start = pap, sta
        if opts.isolation == "paper":
            iso = paper["isolation_accuracy"]
            if np.isfinite(iso) and iso > 0:
                limits["min_isolation"] = iso
        if sim is not None and opts.polish and np.isfinite(paper.get("polish", np.nan)) and paper["polish"] > 0:
            limits["max_polish"] = float(opts.polish) * paper["polish"]
        if opts.max_episodes == "base":
            limits["max_episodes"] = start["false_episodes"]
        elif opts.max_episodes is not None:
            limits["max_episodes"] = float(opts.max_episodes) * paper["free_s"] / 60.0
        if opts.min_coverage == "base":
            if np.isfinite(start.get("coverage", np.nan)) and start["coverage"] > 0:
                limits["min_coverage"] = start["coverage"]
        elif opts.min_coverage is not None:
            limits["min_coverage"] = float(opts.min_coverage)

    extra = {}

    def evaluate(x):
        """Scores (P,) of candidates ``x`` (P, d). With simulated rows the paper gains and the start
        point ride in the same batch (P + 2): the bounds are renewed from the rows scored now, with
        no evaluation of their own after a rollout (:func:`apply_limits`)."""
        if sim is None:
            return scores_of(*batches(x))
        if not extra:
            extra.update(real=paper_batch(False, 1), sim=paper_batch(True, 1))
        P = len(x)
        pr, ps = batches(np.concatenate([np.asarray(x), x0[None]]))
        cat = lambda b, pp: jax.tree_util.tree_map(lambda a, c: jnp.concatenate([a, c.astype(a.dtype)]), b, pp)  # noqa: E731
        m = scores_of(cat(pr, extra["real"]), cat(ps, extra["sim"]))
        row = lambda i: {k: float(np.asarray(v)[i]) for k, v in m.items()}  # noqa: E731
        apply_limits(row(P + 1), row(P))
        return {k: np.asarray(v)[:P] for k, v in m.items()}

    def rollout(x, why):
        t0 = time.perf_counter()
        tr = ob.closed_loop(sim.prob, sim.scen, closed_params(x), backend=sim.backend)
        groups[-1][0] = sim_rows(tr, sim.scen)
        sim_state["rollouts"] += 1
        sim_state["rollout_s"] += time.perf_counter() - t0
        say(f"closed-loop rollout {sim_state['rollouts']} ({why}): {sim.scen.n} scenarios, "
            f"{time.perf_counter() - t0:.1f} s")

    x0 = S.encode(S.base_values(gs, gs), robot.n)
    if sim is not None:
        rollout(x0, "the start gains")
        evaluate(np.repeat(x0[None], opts.popsize, 0))         # the bounds on the first rows
    else:
        need = opts.isolation == "paper" or opts.max_episodes is not None
        apply_limits(paper_now() if need else None,
                     {k: float(np.asarray(v)[0]) for k, v in evaluate(np.repeat(x0[None], opts.popsize, 0)).items()}
                     if "base" in (opts.max_episodes, opts.min_coverage) else None)

    def resync(xm):
        rollout(xm, "the CMA-ES mean")       # the next evaluation renews the bounds on its rows

    n_events = (loss.n_events if loss is not None else 0) + (
        int(np.asarray(groups[-1][0].ev_valid).sum()) if sim is not None else 0)
    if sim is not None:
        limits["weight"] = float(max(10, n_events + 1))     # a broken constraint outranks every miss
    sopts = S.SearchOptions(max_false=bar, generations=opts.generations, popsize=opts.popsize, sigma=opts.sigma,
                            seed=opts.seed, strategy=opts.strategy, x0=x0, limits=limits or None,
                            constraints=opts.constraints)
    if sopts.limits is None:
        sopts = dataclasses.replace(sopts, limits=limits)          # the same dict: resync may fill it
    runs = []
    for k in range(int(opts.restarts)):
        if k and sim is not None:            # each run from the start gains' rows, as a run of its own
            rollout(x0, f"the start gains, restart {k + 1}")        # the search's first evaluation renews the bounds
        runs.append(S.search(evaluate, S.dims(robot.n), n_events, dataclasses.replace(sopts, seed=opts.seed + k),
                             progress, resync=resync if sim is not None else None, every=max(int(opts.resync), 0)))
        if opts.restarts > 1:
            say(f"restart {k + 1}/{opts.restarts} (seed {opts.seed + k}): objective of its pick {runs[-1].f[runs[-1].best]:.4g}")
    res = S.merge(runs, bar)
    pick_from = res
    closed = None
    if sim is not None:
        # the rows changed with each rollout: the best candidates scored again on the last rows
        K = int(opts.finalists or 2 * opts.popsize)
        # within every bound on their own rows first (best_index), the start point always (it is the
        # fallback within the bounds)
        ok = S.within_bounds(res.metrics, bar, limits)
        order = np.lexsort((res.f, ~ok))
        keep, seen = [0], {tuple(np.round(res.x[0], 9))}
        for i in order:
            key = tuple(np.round(res.x[i], 9))
            if key not in seen:
                seen.add(key)
                keep.append(i)
            if len(keep) == K:
                break
        xf = res.x[keep]
        ms = []
        for a in range(0, len(xf), opts.popsize):
            xb = xf[a:a + opts.popsize]
            pad = opts.popsize - len(xb)
            m = evaluate(np.concatenate([xb, np.repeat(xb[-1:], pad, 0)]) if pad else xb)
            ms.append({k: np.asarray(v)[:len(xb)] for k, v in m.items()})
        mf = {k: np.concatenate([m[k] for m in ms]) for k in ms[0]}
        ff = S.objective(mf, n_events, bar, limits)
        pick_from = S.SearchResult(x=xf, metrics=mf, f=ff, best=S.best_index(ff, mf, bar, limits), history=res.history,
                                   wall_s=res.wall_s, n_events=n_events, limits=dict(limits))
    b = pick_from.best
    front = S.pareto(pick_from)
    rows = [{"false_alarm_time": float(pick_from.metrics["false_alarm_time"][i]),
             "pooled_false_alarm_time": float(pick_from.metrics["pooled_false_alarm_time"][i]),
             "delay_median_ms": float(1e3 * pick_from.metrics["delay_median"][i]),
             "misses": int(pick_from.metrics["misses"][i]),
             "pick": bool(i == b), "index": int(i)} for i in front]
    gains = S.gains_of(pick_from.x[b], gs, {k: gs[k] for k in DETECTION_GAINS if k in gs}, band, vel, robot.n)
    if sim is not None:
        t0 = time.perf_counter()
        say(f"K_r closed loop on the pick: factors {', '.join(f'{s:g}' for s in opts.kr_scales)} and the paper gains")

        def score(p, rows_):
            groups[-1][0] = rows_
            # the batch of the search's evaluations (P + 2: the candidates, the start point, the paper
            # gains), so the compiled program is theirs, not a new one
            pb = jax.tree_util.tree_map(lambda a: jnp.broadcast_to(jnp.asarray(a), (opts.popsize + 2,) + jnp.shape(a)), p)
            parts = [score_group(groups[-1], pb)]
            return {k: float(np.asarray(v)[0]) for k, v in pooled_scores(parts, pooled=[True]).items()}
        pp = _unbatch(paper_batch(True, 1))
        closed = choose_kr(sim.prob, sim.scen, closed_params(pick_from.x[b]), pp, opts.kr_scales, opts.polish, score,
                           sim.backend)
        closed["wall_s"] = time.perf_counter() - t0
        gains["kr"] = [float(f"{v:.4g}") for v in closed["kr"]]
        gains["robot"] = robot_id(sim.prob.model)
        pol = ", ".join("x{:g}: {:.4f}".format(r["scale"], r["polish_rms_mm"]) for r in closed["rows"])
        say(f"K_r x {closed['scale']:g} (polishing RMS {pol} mm; paper {closed['paper']['polish_rms_mm']:.4f} mm, "
            f"bar {closed['bar_mm']} mm), {closed['wall_s']:.0f} s")
    check = None
    if chk is not None and chk.rate == loss.rate:
        G, det = S.decode(jnp.asarray(pick_from.x[b:b + 1], jnp.zeros(()).dtype), det0, band, vel, robot.n)
        cm = pooled_scores([exact(robot, candidates(p0, G, det), g, rate=loss.rate, base=gs, admittance=False)
                            for g in chk.groups])
        check = {k: float(v[0]) for k, v in cm.items()}
    sim_split = None
    if sim is not None:
        sim_split = {"scenarios": sim.scen.n, "duration_s": float(sim.scen.duration), "rate": sim.prob.rate,
                     "events": int(np.asarray(groups[-1][0].ev_valid).sum()), "rollouts": sim_state["rollouts"],
                     "resync_generations": opts.resync, **(sim.meta or {})}
    split = {"loss": None if loss is None else loss.split, "sim": sim_split,
             "check": None if chk is None else chk.split,
             "note": "the check's recordings are scored once, after the pick; never in the loss"}
    m = pick_from.metrics
    gains["metrics"] = {"loss": {k: float(v[b]) for k, v in m.items()}, "check_rows": check, "split": split,
                        "closed_loop": closed,
                        "search": {"strategy": opts.strategy, "generations": opts.generations,
                                   "popsize": opts.popsize, "sigma": opts.sigma, "seed": opts.seed,
                                   "restarts": int(opts.restarts), "constraints": opts.constraints,
                                   "restart_pick_objective": [float(r.f[r.best]) for r in runs],
                                   "max_false": bar, "max_episodes_per_min": opts.max_episodes,
                                   "min_coverage": opts.min_coverage,
                                   "isolation": opts.isolation, "draws": opts.draws, "miss_weight": opts.miss_weight,
                                   "polish": opts.polish if sim is not None else None,
                                   "limits": dict(limits), "paper_on_loss": paper,
                                   "start_on_loss": start, "rollout_s": sim_state.get("rollout_s"),
                                   "evaluated": int(len(res.f)), "wall_s": res.wall_s}}
    return TuneResult(gains=gains, search=res, front=rows, check=check, split=split, closed_loop=closed)


def front_table(rows: list) -> str:
    """The Pareto front as Markdown (false-alarm time, delay, misses; the pick in bold)."""
    out = ["| worst recording's false-alarm time | pooled | median delay [ms] | missed | |",
           "|---:|---:|---:|---:|---|"]
    for r in rows:
        out.append(f"| {100 * r['false_alarm_time']:.2f} % | {100 * r['pooled_false_alarm_time']:.2f} % | "
                   f"{r['delay_median_ms']:.0f} | {r['misses']} | {'**pick**' if r['pick'] else ''} |")
    return "\n".join(out)
