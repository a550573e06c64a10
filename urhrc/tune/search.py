"""Population-based search (evosax CMA-ES) over the gains, on the exact metrics of the hard detector.

Issue 24 item 2. A candidate is a point ``x`` of the unit cube of :data:`SPACE` (log-uniform
between each entry's bounds; the off ratio linear); :func:`decode` makes it the residual gain
``G`` (n,) and the detector's :class:`~urhrc.hrc.detection.DetectionParams`: the on
thresholds ``th_on`` (n,) and ``norm_on``, and the rest and motion terms of
:mod:`urhrc.hrc.detection` (``th_move`` and ``rest_band`` as a factor on the static friction
band of the base gains, ``th_vel`` as a factor on its speed growth, ``base_rate``,
``th_steady``, ``settle_time``, ``min_on``, ``min_off``, ``move_hold`` and the release ratio
``th_off / th_on``).

The objective is the user's (:func:`objective`, the pick :func:`best_index`: within every bound
first): fewest misses, then the lowest median delay,
subject to false-alarm time <= ``max_false`` on every recording of the loss (as ``urhrc tune
--check`` and ``urhrc regress --recordings`` hold each recording to its bar; ``FA`` below is the
largest per-recording false-alarm time):

    f = misses + delay_median / 1 s + 10 relu(FA / max_false - 1)

(a miss costs more than any delay below 1 s; twice the allowed false-alarm time costs 10
misses), plus the optional constraints of :func:`objective` in the same form (false episodes,
isolation accuracy, polishing figure). ``K_r`` is not in :data:`SPACE`: a replay feeds the step
the recorded motion, so ``K_r`` moves only the command, never the residual or the flag
(``tests/tune/test_evaluate.py``); only closed-loop rows could score it. Every
candidate evaluated is kept, so the Pareto front of median delay against false-alarm time
(among the candidates with the fewest misses) comes from the same run (:func:`pareto`), and
a different ``max_false`` picks another point of it without a new search (:func:`pick`).

Pure given an ``evaluate(x (P, d)) -> dict of (P,)`` function; no files.
"""
from __future__ import annotations

import dataclasses
import time
from typing import Any, Callable, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

#: (name, size ("n": one per joint), low, high, scale): the searched quantities
SPACE = (
    ("G", "n", 2.0, 120.0, "log"),
    ("th_on", "n", 0.3, 30.0, "log"),
    ("norm_on", 1, 1.0, 60.0, "log"),
    ("move_scale", 1, 0.2, 4.0, "log"),     # th_move = move_scale x band
    ("band_scale", 1, 0.2, 4.0, "log"),     # rest_band = band_scale x band
    ("vel_scale", 1, 0.2, 4.0, "log"),      # th_vel = vel_scale x base th_vel
    ("base_rate", 1, 0.1, 20.0, "log"),
    ("th_steady", 1, 0.2, 8.0, "log"),
    ("settle_time", 1, 0.02, 1.0, "log"),
    ("min_on", 1, 0.005, 0.08, "log"),
    ("min_off", 1, 0.005, 0.3, "log"),
    ("move_hold", 1, 0.05, 2.0, "log"),
    ("off_ratio", 1, 0.3, 0.95, "lin"),
)

#: named sensitivities: the --max-false each stands for (false-alarm time on the loss's rows)
SENSITIVITY = {"high": 0.03, "medium": 0.015, "low": 0.005}


def dims(n: int = 6, space=SPACE) -> int:
    return sum(n if s == "n" else s for _, s, *_ in space)


def _slices(n: int, space=SPACE):
    out, k = {}, 0
    for name, s, *_ in space:
        m = n if s == "n" else s
        out[name] = slice(k, k + m)
        k += m
    return out


def values(x, n: int = 6, space=SPACE) -> dict:
    """The quantities of a candidate ``x`` (..., d) in [0, 1] (clipped): name -> (..., size)."""
    x = jnp.clip(x, 0.0, 1.0)
    sl = _slices(n, space)
    out = {}
    for name, _, lo, hi, scale in space:
        u = x[..., sl[name]]
        out[name] = lo * (hi / lo) ** u if scale == "log" else lo + (hi - lo) * u
    return out


def encode(vals: dict, n: int = 6, space=SPACE) -> np.ndarray:
    """The inverse of :func:`values` for one candidate (values outside the bounds are clipped)."""
    parts = []
    for name, s, lo, hi, scale in space:
        v = np.broadcast_to(np.asarray(vals[name], float), (n if s == "n" else s,))
        u = np.log(v / lo) / np.log(hi / lo) if scale == "log" else (v - lo) / (hi - lo)
        parts.append(np.clip(u, 0.0, 1.0))
    return np.concatenate(parts)


def base_values(gains: dict, extra: dict) -> dict:
    """The :data:`SPACE` quantities of a gains file (``extra``: its detector keys, filled in)."""
    th = np.asarray(gains["th_on"], float)
    return {"G": gains["G"], "th_on": th, "norm_on": gains["norm_on"], "move_scale": 1.0, "band_scale": 1.0,
            "vel_scale": 1.0, "base_rate": max(extra.get("base_rate") or 0.0, 0.1),
            "th_steady": float(np.max(extra.get("th_steady", 1.0))),
            "settle_time": extra.get("settle_time") or 1.0, "min_on": gains["min_on"], "min_off": gains["min_off"],
            "move_hold": extra.get("move_hold", 0.3),
            "off_ratio": float(np.median(np.asarray(gains["th_off"], float) / th))}


def decode(x, det0, band, vel, n: int = 6, space=SPACE):
    """``(G (P, n), DetectionParams (P-batched))`` of candidates ``x`` (P, d).

    ``det0``: the base :class:`~urhrc.hrc.detection.DetectionParams` (the fields not searched);
    ``band`` (n,) the static friction band [N m]; ``vel`` (n,) the base speed growth [N m s/rad].
    """
    v = values(x, n, space)
    P = x.shape[0]
    b = lambda a: jnp.broadcast_to(jnp.asarray(a, x.dtype), (P,) + jnp.shape(a))  # noqa: E731
    s = lambda a: a[..., 0]  # noqa: E731
    det = jax.tree_util.tree_map(b, det0)
    th = v["th_on"]
    det = det._replace(th_on=th, th_off=s(v["off_ratio"])[:, None] * th, norm_on=s(v["norm_on"]),
                       norm_off=s(v["off_ratio"]) * s(v["norm_on"]), min_on=s(v["min_on"]), min_off=s(v["min_off"]),
                       th_move=v["move_scale"] * jnp.asarray(band, x.dtype), th_vel=v["vel_scale"] * jnp.asarray(vel, x.dtype),
                       rest_band=v["band_scale"] * jnp.asarray(band, x.dtype), base_rate=s(v["base_rate"]),
                       th_steady=jnp.broadcast_to(v["th_steady"], (P, n)), settle_time=s(v["settle_time"]),
                       move_hold=s(v["move_hold"]))
    return v["G"], det


def gains_of(x, gains: dict, extra: dict, band, vel, n: int = 6, space=SPACE) -> dict:
    """One candidate ``x`` (d,) as a gains dict (``gains`` and ``extra`` for the fields not searched)."""
    v = {k: np.asarray(a) for k, a in values(jnp.asarray(x), n, space).items()}
    r = lambda a, k=4: [float(f"{y:.{k}g}") for y in np.ravel(a)]  # noqa: E731
    s = lambda a, k=4: float(f"{float(np.ravel(a)[0]):.{k}g}")  # noqa: E731
    out = dict(gains)
    out.update(extra)
    if out.get("iso_sigma") is None:
        # the search scores every candidate with the base's least-squares scale (th_on / 20 of the base,
        # decode keeps det0's): write it, else the file's own th_on / 20 would isolate differently
        out["iso_sigma"] = r(np.asarray(gains["th_on"], float) / 20.0)
    ratio = s(v["off_ratio"])
    out.update(G=r(v["G"]), th_on=r(v["th_on"]), th_off=r(ratio * np.asarray(r(v["th_on"]))), norm_on=s(v["norm_on"]),
               norm_off=s(ratio * s(v["norm_on"])), min_on=s(v["min_on"]), min_off=s(v["min_off"]),
               th_move=r(s(v["move_scale"]) * np.asarray(band)), th_vel=r(s(v["vel_scale"]) * np.asarray(vel)),
               rest_band=r(s(v["band_scale"]) * np.asarray(band)), base_rate=s(v["base_rate"]),
               th_steady=s(v["th_steady"]), settle_time=s(v["settle_time"]), move_hold=s(v["move_hold"]))
    return out


def excesses(m: dict, max_false: float, limits: dict | None = None) -> dict:
    """The relative excess over each bound that ``m`` has a metric for: name -> (P,), > 0 where the
    bound is broken: ``false_alarm_time`` ``FA / max_false - 1``; of ``limits`` (:func:`objective`)
    ``max_episodes`` ``(episodes + 1) / (max_episodes + 1) - 1``, ``min_isolation``
    ``1 - isolation / min_isolation`` (NaN isolation counts as 0), ``min_coverage``
    ``1 - coverage / min_coverage`` (NaN counts as 0) and ``max_polish``
    ``polish / max_polish - 1`` (NaN polishing counts as 0)."""
    lim = limits or {}
    out = {"false_alarm_time": np.asarray(m["false_alarm_time"], float) / max_false - 1.0}
    if lim.get("max_episodes") is not None and "false_episodes" in m:
        e = np.asarray(m["false_episodes"], float)
        out["max_episodes"] = (e + 1.0) / (float(lim["max_episodes"]) + 1.0) - 1.0
    if lim.get("min_isolation") and "isolation_accuracy" in m:
        iso = np.nan_to_num(np.asarray(m["isolation_accuracy"], float), nan=0.0)
        out["min_isolation"] = 1.0 - iso / float(lim["min_isolation"])
    if lim.get("min_coverage") and "coverage" in m:
        cov = np.nan_to_num(np.asarray(m["coverage"], float), nan=0.0)
        out["min_coverage"] = 1.0 - cov / float(lim["min_coverage"])
    if lim.get("max_polish") and "polish" in m:
        pol = np.nan_to_num(np.asarray(m["polish"], float), nan=0.0)
        out["max_polish"] = pol / float(lim["max_polish"]) - 1.0
    return out


def within_bounds(m: dict, max_false: float, limits: dict | None = None) -> np.ndarray:
    """(P,) bool: every :func:`excesses` <= 0 (the candidate breaks no bound)."""
    return np.all([e <= 0.0 for e in excesses(m, max_false, limits).values()], axis=0)


def best_index(f, m: dict, max_false: float, limits: dict | None = None) -> int:
    """The pick: the least objective ``f`` (N,) among the candidates within every bound
    (:func:`excesses` <= 0), and the least ``f`` of all only where none is (the bounds are hard for
    the pick: a candidate that breaks one never ranks before one that breaks none, however cheap
    its excess in ``f``; :func:`objective`'s penalties only lead the search back inside)."""
    f = np.asarray(f, float)
    ok = within_bounds(m, max_false, limits)
    if not np.any(ok):
        return int(np.argmin(f))
    return int(np.flatnonzero(ok)[np.argmin(f[ok])])


def objective(m: dict, n_events: int, max_false: float, limits: dict | None = None):
    """The scalar to minimise per candidate (module docstring); ``m``: ``misses``, ``delay_median``
    [s] (NaN: nothing detected), ``false_alarm_time`` (the largest per-recording fraction), each (P,).

    Where ``m`` has ``miss_cost`` and ``delay_strong`` (:func:`urhrc.tune.workflow.pooled_scores`
    with push strengths: misses weighted by strength, the median delay of the pushes static
    friction cannot hold), they stand in for ``misses`` and ``delay_median``.

    ``limits`` adds constraints of the same form (``weight`` per relative excess, ``limits["weight"]``,
    default 10), each taken only where its metric is in ``m``; the weight also multiplies the
    false-alarm term. With many events in the loss (simulated rows) a weight of 10 lets the
    search buy misses with a broken constraint: the workflow then sets ``weight = n_events + 1``.
    These penalties are what CMA-ES is told (they lead it back inside the bounds); the pick is
    :func:`best_index`, for which the bounds are hard: a small relative excess could still be
    cheaper than many misses (4096 simulated scenarios: isolation 0.636 against the floor 0.720).

    * ``max_episodes``: false episodes (``m["false_episodes"]``, summed over the loss's rows) <=
      this count: ``10 relu((episodes + 1) / (max_episodes + 1) - 1)``;
    * ``min_isolation``: ``m["isolation_accuracy"]`` >= this (NaN: nothing isolated, counts as 0):
      ``10 relu(1 - isolation / min_isolation)``;
    * ``min_coverage``: ``m["coverage"]`` >= this (the flagged share of the contacts' time; NaN
      counts as 0): ``10 relu(1 - coverage / min_coverage)``;
    * ``max_polish``: ``m["polish"]`` <= this: ``10 relu(polish / max_polish - 1)``.
    """
    misses = np.asarray(m["miss_cost"] if "miss_cost" in m else m["misses"], float)
    d = np.asarray(m["delay_strong"] if "delay_strong" in m else m["delay_median"], float)
    d = np.where(np.isfinite(d), d, 1.0)
    w = float((limits or {}).get("weight") or 10.0)
    f = misses + d
    for e in excesses(m, max_false, limits).values():
        f = f + w * np.maximum(e, 0.0)
    return f


@dataclasses.dataclass(frozen=True)
class SearchOptions:
    """How to search.

    Attributes:
      max_false: the false-alarm time allowed on the loss's rows (fraction).
      generations, popsize: CMA-ES generations and population. sigma: initial step (unit cube).
      seed: of the search. strategy: an evosax algorithm name (``CMA_ES``, ``Sep_CMA_ES``, ...).
      x0: start point (d,) in the unit cube (default the middle).
      limits: further constraints of :func:`objective` (``max_episodes``, ``min_isolation``,
        ``min_coverage``, ``max_polish``; None: only the false-alarm time).
      constraints: what CMA-ES is told; the pick is :func:`best_index` either way. ``"soft"``
        (default): :func:`objective`, its penalties per relative excess; ``"hard"``: plus
        ``n_events + 2`` where any bound is broken, so every candidate within the bounds ranks
        before every one outside (outside, the penalties still order them toward the bounds). At
        the README's GPU size (4096 scenarios, 10 generations; docs/tuning.md) "soft" picked 2437
        misses within every bound, "hard" 3525: the penalties let CMA-ES cross the region outside
        the bounds, and the pick keeps within them. "hard" ends at a bound where the soft
        penalties would carry the search past it (tests/tune/test_search.py).
    """

    max_false: float = 0.01
    generations: int = 40
    popsize: int = 24
    sigma: float = 0.15
    seed: int = 0
    strategy: str = "CMA_ES"
    x0: Any = None
    limits: Any = None
    constraints: str = "soft"


class SearchResult(NamedTuple):
    """Every candidate the search evaluated, and the pick.

    Attributes:
      x: (N, d) candidates. metrics: name -> (N,) arrays (``misses``, ``delay_median`` [s],
      ``false_alarm_time``, ...). f: (N,) objective. best: index of the pick.
      history: per generation, the objective of the pick so far (:func:`best_index`). wall_s: [s]. n_events: events of the loss.
      limits: the constraints the objective used (:func:`objective`).
    """

    x: np.ndarray
    metrics: dict
    f: np.ndarray
    best: int
    history: list
    wall_s: float
    n_events: int
    limits: Any = None


def search(evaluate: Callable, d: int, n_events: int, opts: SearchOptions, progress: Callable | None = None,
           resync: Callable | None = None, every: int = 0) -> SearchResult:
    """Minimise :func:`objective` with an evosax strategy.

    Args:
      evaluate: ``x (P, d) in [0, 1] -> dict of (P,) numpy arrays`` (``misses``, ``delay_median``,
        ``false_alarm_time`` at least): the exact scores of the loss's rows.
      d: dimensions. n_events: events in the loss's rows. progress: ``f(gen, best_f, wall_s)``.
      resync: ``f(x_mean (d,))``, called before generation ``g`` when ``every > 0``, ``g > 0`` and
        ``g % every == 0`` with the strategy's mean (clipped to the cube): the caller may renew
        the rows ``evaluate`` scores (a closed-loop rollout of that candidate) and the limits
        (``opts.limits``, read every generation). Candidates of earlier generations keep the scores
        of the rows they were scored on.
    """
    import evosax.algorithms as algos
    if opts.constraints not in ("hard", "soft"):
        raise ValueError(f"constraints {opts.constraints!r}: expected 'hard' or 'soft'; fix: --constraints hard")
    t0 = time.perf_counter()

    def told(f, m):
        """What CMA-ES ranks (SearchOptions.constraints)."""
        if opts.constraints == "soft":
            return f
        return f + (float(n_events) + 2.0) * ~within_bounds(m, opts.max_false, opts.limits)

    x0 = jnp.full((d,), 0.5) if opts.x0 is None else jnp.asarray(opts.x0, float)
    es = getattr(algos, opts.strategy)(population_size=opts.popsize, solution=x0)
    params = es.default_params
    if hasattr(params, "std_init"):
        params = params.replace(std_init=jnp.asarray(opts.sigma))
    key = jax.random.key(opts.seed)
    key, k0 = jax.random.split(key)
    state = es.init(k0, x0, params)
    xs, ms, fs, hist = [], [], [], []
    # the start point itself is a candidate (the search never returns worse than it)
    # (scored in a population-sized batch: one compiled program serves every call)
    m0 = {k: np.asarray(v)[:1] for k, v in evaluate(np.repeat(np.asarray(x0)[None], opts.popsize, 0)).items()}
    xs.append(np.asarray(x0)[None]), ms.append(m0), fs.append(objective(m0, n_events, opts.max_false, opts.limits))
    for g in range(opts.generations):
        if resync is not None and every > 0 and g > 0 and g % every == 0:
            resync(np.clip(np.asarray(state.mean), 0.0, 1.0))
        key, ka, kt = jax.random.split(key, 3)
        pop, state = es.ask(ka, state, params)
        xp = np.clip(np.asarray(pop), 0.0, 1.0)
        m = evaluate(xp)
        f = objective(m, n_events, opts.max_false, opts.limits)
        # the clipped point is what was scored; CMA-ES is told the score plus the distance outside
        pen = np.sum((np.asarray(pop) - xp) ** 2, -1)
        state, _ = es.tell(kt, pop, jnp.asarray(told(f, m) + pen), state, params)
        xs.append(xp), ms.append(m), fs.append(f)
        mm = {k: np.concatenate([np.asarray(a[k]) for a in ms]) for k in m}
        ff = np.concatenate(fs)
        hist.append(float(ff[best_index(ff, mm, opts.max_false, opts.limits)]))
        if progress is not None:
            progress(g, hist[-1], time.perf_counter() - t0)
    x = np.concatenate(xs)
    metrics = {k: np.concatenate([np.asarray(mm[k]) for mm in ms]) for k in ms[0]}
    f = np.concatenate(fs)
    return SearchResult(x=x, metrics=metrics, f=f, best=best_index(f, metrics, opts.max_false, opts.limits), history=hist,
                        wall_s=time.perf_counter() - t0, n_events=n_events,
                        limits=opts.limits)


def merge(results: list, max_false: float) -> SearchResult:
    """One :class:`SearchResult` of several runs over the same loss (restarts with other seeds):
    every candidate of each, in order; the pick :func:`best_index` over all (``max_false`` and the
    first run's limits); ``history`` the runs' histories one after the other; ``wall_s`` their sum."""
    r0 = results[0]
    if len(results) == 1:
        return r0
    f = np.concatenate([r.f for r in results])
    metrics = {k: np.concatenate([np.asarray(r.metrics[k]) for r in results]) for k in r0.metrics}
    return SearchResult(x=np.concatenate([r.x for r in results]), metrics=metrics, f=f,
                        best=best_index(f, metrics, max_false, r0.limits), history=[h for r in results for h in r.history],
                        wall_s=float(sum(r.wall_s for r in results)), n_events=r0.n_events, limits=r0.limits)


def pareto(res: SearchResult) -> np.ndarray:
    """Indices of the candidates on the front of median delay against false-alarm time, among those
    with the fewest misses, sorted by false-alarm time."""
    m = res.metrics
    mis = np.asarray(m["misses"])
    ok = np.flatnonzero(mis == mis.min())
    fa = np.asarray(m["false_alarm_time"])[ok]
    d = np.asarray(m["delay_median"])[ok]
    d = np.where(np.isfinite(d), d, np.inf)
    order = np.lexsort((d, fa))
    front, best = [], np.inf
    for i in order:
        if d[i] < best:
            front.append(ok[i])
            best = d[i]
    return np.asarray(front, int)


def pick(res: SearchResult, max_false: float) -> int:
    """The candidate of the run for another ``max_false``: :func:`best_index` under it."""
    return best_index(objective(res.metrics, res.n_events, max_false, res.limits), res.metrics, max_false, res.limits)
