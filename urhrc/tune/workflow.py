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
least the paper gains' (``isolation="paper"``), both scored by the same program.

The split is written into the gains (``metrics.split``). Simulated scenarios (item 3 (a)) are
not in this search yet: K_r and r_th (the admittance law, which these recordings cannot score)
are copied from the base gains.

>>> res = tune_gains(TuneOptions(max_false=0.01), doc, base)     # doc: urhrc.detect.gate.load(...)
>>> res.gains["G"], res.front                                  # gains dict, Pareto front rows
"""
from __future__ import annotations

import dataclasses
import warnings
from typing import Any, Callable, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ..detect import core
from ..hrc.gains import DETECTION_GAINS, step_params, validate
from . import search as S
from .evaluate import evaluate as exact
from .rows import push_strength, real_rows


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
      draws: copies of each rest recording in the loss, each with its own planted pushes
        (:func:`urhrc.tune.rows.real_rows`); the copies of a recording count as one recording
        for the false-alarm time and the false episodes (:func:`pooled_scores`).
      miss_weight: ``"count"``: every missed push costs 1 and the delay is the median over every
        detected push; ``"band"``: a miss costs ``min(1, strength)`` and the delay is the median
        over the pushes of strength >= 1 (:func:`urhrc.tune.rows.push_strength`: a push within the
        static friction band may be held by friction, invisible in the current).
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
    draws: int = 1
    miss_weight: str = "count"

    def bar(self) -> float:
        if self.sensitivity is not None:
            if self.sensitivity not in S.SENSITIVITY:
                raise ValueError(f"sensitivity {self.sensitivity!r}: expected one of {', '.join(S.SENSITIVITY)}")
            return S.SENSITIVITY[self.sensitivity]
        if self.max_false is None or not self.max_false > 0:
            raise ValueError(f"max_false must be > 0, got {self.max_false!r}; fix: e.g. --max-false 0.01")
        return float(self.max_false)


class TuneResult(NamedTuple):
    """What :func:`tune_gains` found.

    Attributes:
      gains: the picked gains (a gains dict, ``metrics`` filled in: loss rows, check rows, split).
      search: :class:`~urhrc.tune.search.SearchResult` (every candidate). front: rows of the
      Pareto front (dicts: false-alarm time, delay, misses, and whether it is the pick).
      check: the check rows' scores of the pick (None without labelled recordings).
      split: what the loss and the check saw.
    """

    gains: dict
    search: Any
    front: list
    check: dict | None
    split: dict


def pooled_scores(parts: list, sources: list | None = None, strength: list | None = None) -> dict:
    """The search's scores (name -> (P,) numpy) from the :class:`~urhrc.tune.evaluate.Metrics` of
    several row groups (same candidates): misses, median / p95 delay [s] over every event,
    ``false_alarm_time`` the worst recording's fraction, ``pooled_false_alarm_time``, false episodes.

    ``sources``: per part, per row, the recording it was made from. The copies of one recording
    (the same recording with other planted pushes, :func:`urhrc.tune.rows.real_rows`'s ``draws``)
    count as one recording: its false-alarm time is their flagged time over their contact-free
    time, its false episodes their mean; the worst recording and the sum of episodes are taken over
    recordings. None: every row is its own recording (the same as one copy each).

    ``strength``: per part an (R, E) array of each event's strength
    (:func:`urhrc.tune.rows.push_strength`; NaN: no event). With it, two more scores:
    ``miss_cost``, the missed events weighted by ``min(1, strength)`` (a push static friction could
    hold costs in proportion to how far it reaches out of the band), and ``delay_strong``, the
    median delay [s] over the detected events of strength >= 1 (NaN: none), with
    ``strong_events``, their count. :func:`urhrc.tune.search.objective` uses them in place of
    ``misses`` and ``delay_median``.
    """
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
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        med = np.nanmedian(delays, -1) if delays.shape[-1] else np.full(P, np.nan)
        p95 = np.nanpercentile(delays, 95, axis=-1) if delays.shape[-1] else np.full(P, np.nan)
    episodes = sum(np.asarray(m.false_episodes) for m in parts)
    worst = np.max(fa / np.maximum(free, 1e-12), -1)
    if sources is not None:
        src = [x for grp in sources for x in grp]
        if len(src) != fa.shape[-1]:
            raise ValueError(f"sources: {len(src)} names for {fa.shape[-1]} rows; fix: one name per row of every part")
        if any(getattr(m, "row_false_episodes", None) is None for m in parts):
            raise ValueError("sources: the parts carry no per-row false episodes; fix: Metrics from urhrc.tune.evaluate")
        eps = np.concatenate([np.asarray(m.row_false_episodes) for m in parts], -1).astype(float)
        names = sorted(set(src))
        idx = np.asarray([names.index(x) for x in src])
        one = np.eye(len(names))[idx]                                     # (R, S)
        worst = np.max((fa @ one) / np.maximum(free @ one, 1e-12), -1)
        episodes = np.sum((eps @ one) / one.sum(0), -1)
    out = {"misses": n_ev - det, "delay_median": med, "delay_p95": p95, "false_alarm_time": worst,
           "pooled_false_alarm_time": fa.sum(-1) / np.maximum(free.sum(-1), 1e-12),
           "false_episodes": episodes, "isolation_accuracy": iso, "free_s": free.sum(-1)}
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


def tune_gains(opts: TuneOptions, doc: dict, base: dict, progress: Callable | None = None) -> TuneResult:
    """Search the gains (module docstring).

    Args:
      opts: :class:`TuneOptions`. doc: a recordings file (:func:`urhrc.detect.gate.load`).
      base: the start gains (a gains dict with the detector keys, e.g. ``ur10e_rest.json``): the
        search starts there, and scales its static friction band (``th_move``) and speed growth
        (``th_vel``).
      progress: ``f(generation, best objective, wall s)``.
    """
    bar = opts.bar()
    if opts.miss_weight not in ("count", "band"):
        raise ValueError(f"miss_weight {opts.miss_weight!r}: expected 'count' or 'band'; fix: --miss-weight band")
    loss = real_rows(doc, pushes=opts.pushes, seed=opts.plant_seed, draws=opts.draws)
    strength = push_strength(loss) if opts.miss_weight == "band" else None
    try:
        chk = real_rows(doc, labelled=True)
    except ValueError:
        chk = None
    robot, gs = core.resolve(loss.robot, base)
    p0 = step_params(gs, robot.n)
    det0 = p0.detection
    band = np.asarray(gs["th_move"], float)
    vel = np.asarray(gs["th_vel"], float)
    if not np.any(band > 0):
        raise ValueError("base gains: 'th_move' is 0 on every joint; fix: start from gains with the static friction "
                         "band (e.g. data/gains/ur10e_rest.json)")
    def scores_of(pb, groups, **kw):
        return pooled_scores([exact(robot, pb, g, rate=loss.rate, base=gs, admittance=False) for g in groups], **kw)

    def scores(x, groups, **kw):
        G, det = S.decode(jnp.asarray(x, jnp.zeros(()).dtype), det0, band, vel, robot.n)
        return scores_of(candidates(p0, G, det), groups, **kw)

    lkw = {"sources": loss.sources, "strength": strength}
    evaluate = lambda x: scores(x, loss.groups, **lkw)  # noqa: E731
    x0 = S.encode(S.base_values(gs, gs), robot.n)
    limits, paper = {}, None
    if opts.isolation == "paper" or opts.max_episodes is not None:
        paper = paper_scores(robot, p0, lambda pb: scores_of(pb, loss.groups, **lkw), opts.popsize)
    start = None
    if opts.max_episodes == "base":
        start = {k: float(np.asarray(v)[0]) for k, v in evaluate(np.repeat(x0[None], opts.popsize, 0)).items()}
        limits["max_episodes"] = start["false_episodes"]
    elif opts.max_episodes is not None:
        limits["max_episodes"] = float(opts.max_episodes) * paper["free_s"] / 60.0
    if opts.isolation == "paper":
        iso = paper["isolation_accuracy"]
        if np.isfinite(iso) and iso > 0:
            limits["min_isolation"] = iso
    elif opts.isolation is not None:
        raise ValueError(f"isolation {opts.isolation!r}: expected 'paper' or None")
    sopts = S.SearchOptions(max_false=bar, generations=opts.generations, popsize=opts.popsize, sigma=opts.sigma,
                            seed=opts.seed, strategy=opts.strategy, x0=x0, limits=limits or None)
    res = S.search(evaluate, S.dims(robot.n), loss.n_events, sopts, progress)
    b = res.best
    front = S.pareto(res)
    rows = [{"false_alarm_time": float(res.metrics["false_alarm_time"][i]),
             "pooled_false_alarm_time": float(res.metrics["pooled_false_alarm_time"][i]),
             "delay_median_ms": float(1e3 * res.metrics["delay_median"][i]), "misses": int(res.metrics["misses"][i]),
             "pick": bool(i == b), "index": int(i)} for i in front]
    gains = S.gains_of(res.x[b], gs, {k: gs[k] for k in DETECTION_GAINS if k in gs}, band, vel, robot.n)
    check = None
    if chk is not None and chk.rate == loss.rate:
        cm = scores(res.x[b:b + 1], chk.groups)
        check = {k: float(v[0]) for k, v in cm.items()}
    split = {"loss": loss.split, "check": None if chk is None else chk.split,
             "note": "the check's recordings are scored once, after the pick; never in the loss"}
    m = res.metrics
    gains["metrics"] = {"loss": {k: float(v[b]) for k, v in m.items()}, "check_rows": check, "split": split,
                        "search": {"strategy": opts.strategy, "generations": opts.generations,
                                   "popsize": opts.popsize, "sigma": opts.sigma, "seed": opts.seed,
                                   "max_false": bar, "max_episodes_per_min": opts.max_episodes,
                                   "isolation": opts.isolation, "draws": opts.draws,
                                   "miss_weight": opts.miss_weight, "limits": limits, "paper_on_loss": paper,
                                   "start_on_loss": start,
                                   "evaluated": int(len(res.f)), "wall_s": res.wall_s}}
    return TuneResult(gains=gains, search=res, front=rows, check=check, split=split)


def front_table(rows: list) -> str:
    """The Pareto front as Markdown (false-alarm time, delay, misses; the pick in bold)."""
    out = ["| worst recording's false-alarm time | pooled | median delay [ms] | missed | |",
           "|---:|---:|---:|---:|---|"]
    for r in rows:
        out.append(f"| {100 * r['false_alarm_time']:.2f} % | {100 * r['pooled_false_alarm_time']:.2f} % | "
                   f"{r['delay_median_ms']:.0f} | {r['misses']} | {'**pick**' if r['pick'] else ''} |")
    return "\n".join(out)
