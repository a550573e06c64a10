"""The search (urhrc.tune.search) against planted truth, and the exact evaluator against urhrc detect.

Planted truth: residual streams of two joints with bounded (uniform) noise of half-width ``a_i``
and a static-friction offset held anywhere in the band ``[-B_i, B_i]`` (rows at both edges and
inside), with slow ramps planted as pushes. With no baseline and no motion terms, the detector
flags a contact-free tick exactly when ``|r_i| > th_i``, so the false-alarm time is 0 for
``th_i >= a_i + B_i`` and positive below it; a ramp of slope ``s`` is seen ``th / s`` after its
onset, so the objective (misses + median delay, false-alarm time <= max_false) is least at
``th_i* = a_i + B_i`` in closed form. The search starts far from it and must land within 10 %.
"""
import numpy as np
import jax
import jax.numpy as jnp
import pytest

from urhrc.hrc.detection import detection_init, detection_params, detection_update
from urhrc.hrc.scoring import pool, score_row
from urhrc.tune import search as S

A = np.array([0.5, 0.3])        # noise half-width [N m]
B = np.array([2.0, 1.0])        # friction band [N m]
SLOPE = 4.0                     # ramp [N m / s]
RATE = 200.0
SPACE = (("th_on", "n", 0.3, 30.0, "log"),)


def _streams(seed=0):
    rng = np.random.default_rng(seed)
    dt = 1.0 / RATE
    T = int(12.0 * RATE)
    t = np.arange(T) * dt
    offsets = [(B[0], B[1]), (-B[0], -B[1]), (B[0], -B[1]), (-B[0], B[1]), (0.3 * B[0], -0.5 * B[1]), (0.0, 0.0)]
    rows, events = [], []
    for k, c in enumerate(offsets):
        r = rng.uniform(-1.0, 1.0, (T, 2)) * A + np.asarray(c)
        evs = []
        if k >= 4:                                   # pushes on the rows inside the band
            for j, t0 in enumerate((3.0, 7.0)):
                jj = j if k == 4 else 1 - j
                on = (t >= t0) & (t < t0 + 2.0)
                r[on, jj] += np.sign(c[jj] if c[jj] else 1.0) * SLOPE * (t[on] - t0)
                evs.append({"t_start": t0, "t_end": t0 + 2.0})
        rows.append(r)
        events.append(evs)
    return t, np.stack(rows), events


def _flags(det, r, dt):
    """The hard detector over residual streams r (R, T, n) for P-batched ``det``: contact (P, R, T)."""
    def one(p, rr):
        def body(s, x):
            s, d = detection_update(s, x, jnp.zeros_like(x), jnp.asarray(dt, rr.dtype), p)
            return s, d.contact
        return jax.lax.scan(body, detection_init(rr.shape[-1], rr.dtype), rr)[1]
    return jax.vmap(jax.vmap(one, in_axes=(None, 0)), in_axes=(0, None))(det, r)


@pytest.mark.slow          # CMA-ES generations on the exact evaluator (~20 s of CPU)
def test_search_lands_on_the_planted_optimum():
    t, r, events = _streams()
    R, T, n = r.shape
    E = 2
    ev_s = jnp.asarray([[e["t_start"] for e in evs] + [0.0] * (E - len(evs)) for evs in events])
    ev_e = jnp.asarray([[e["t_end"] for e in evs] + [0.0] * (E - len(evs)) for evs in events])
    ev_v = jnp.asarray([[True] * len(evs) + [False] * (E - len(evs)) for evs in events])
    tt, mask = jnp.asarray(t), jnp.ones(T, bool)
    det0 = detection_params(th=(1.0, 1.0), n=2, norm_on=1e6, min_on=1e-6, min_off=1e-6, v_moving=1e6)

    @jax.jit
    def run(x):
        v = S.values(x, 2, SPACE)
        P = x.shape[0]
        det = jax.tree_util.tree_map(lambda a: jnp.broadcast_to(a, (P,) + jnp.shape(a)), det0)
        det = det._replace(th_on=v["th_on"], th_off=0.7 * v["th_on"])
        c = _flags(det, jnp.asarray(r), 1.0 / RATE)
        sc = jax.vmap(jax.vmap(lambda cc, a, b, v: score_row(tt, mask, cc, jnp.zeros(T, jnp.int32), a, b,
                                                             jnp.zeros(E, jnp.int32), v)),
                      in_axes=(0, None, None, None))(c, ev_s, ev_e, ev_v)
        m = pool(sc)
        return (m.n_events - m.detections, m.delay_median_s,
                jnp.max(sc.false_alarm_time / sc.time_without_event, -1))

    def evaluate(x):
        mis, d, fa = (np.asarray(a) for a in run(jnp.asarray(x)))
        return {"misses": mis, "delay_median": d, "false_alarm_time": fa}

    x0 = S.encode({"th_on": [8.0, 0.6]}, 2, SPACE)           # far: one too high, one too low
    opts = S.SearchOptions(max_false=1e-4, generations=40, popsize=16, sigma=0.2, seed=0, x0=x0)
    res = S.search(evaluate, 2, 4, opts)
    best = np.asarray(S.values(jnp.asarray(res.x[res.best]), 2, SPACE)["th_on"])
    truth = A + B
    assert res.metrics["misses"][res.best] == 0
    assert res.metrics["false_alarm_time"][res.best] <= 1e-4
    np.testing.assert_array_less(np.abs(best / truth - 1.0), 0.10)
    # the delay in closed form: a ramp from offset c crosses th at (th - |c|) / slope without noise,
    # and no sooner than (th - |c| - a) / slope with it (the median of the four pushes)
    c = {(4, 0): 0.3 * B[0], (4, 1): 0.5 * B[1], (5, 0): 0.0, (5, 1): 0.0}
    hi = np.median([(best[j] - c[k, j]) / SLOPE for k, j in c])
    lo = np.median([(best[j] - c[k, j] - A[j]) / SLOPE for k, j in c])
    assert lo - 1e-9 <= res.metrics["delay_median"][res.best] <= hi + 2.0 / RATE
    # the Pareto front holds the pick and trades false-alarm time for delay monotonically
    front = S.pareto(res)
    assert res.best in front or res.f[front].min() <= res.f[res.best]
    fa = res.metrics["false_alarm_time"][front]
    d = res.metrics["delay_median"][front]
    assert np.all(np.diff(fa) >= 0) and np.all(np.diff(d) < 0)
    # restarts (tune --restarts): short runs from the far start with three seeds; merged, the pick is
    # the least objective of all, each run's candidates are those of the run alone, and the merged
    # pick is no worse than the best single run's
    short = [S.search(evaluate, 2, 4, S.SearchOptions(max_false=1e-4, generations=6, popsize=16, sigma=0.2,
                                                     seed=k, x0=x0)) for k in range(3)]
    merged = S.merge(short, 1e-4)
    assert len(merged.f) == sum(len(r.f) for r in short)
    assert merged.f[merged.best] == min(r.f.min() for r in short)
    again = S.search(evaluate, 2, 4, S.SearchOptions(max_false=1e-4, generations=6, popsize=16, sigma=0.2, seed=2, x0=x0))
    np.testing.assert_array_equal(merged.x[-len(again.f):], again.x)


def test_encode_is_the_inverse_of_values():
    vals = {name: (np.linspace(1.1, 1.6, 6) * lo if s == "n" else 1.3 * lo) if scale == "log" else 0.5
            for name, s, lo, hi, scale in S.SPACE}
    back = S.values(jnp.asarray(S.encode(vals)))
    for name, s, lo, hi, scale in S.SPACE:
        np.testing.assert_allclose(np.asarray(back[name]), np.broadcast_to(vals[name], np.shape(back[name])), rtol=1e-6)


def test_search_command_needs_some_loss_rows(capsys):
    from urhrc.commands.tune import main_tune
    assert main_tune(["--method", "search", "--sim", "no"]) == 2
    assert "--method search --sim no needs --real" in capsys.readouterr().err


def test_objective_limits_in_closed_form():
    """Each constraint of the objective adds 10 x its relative excess, nothing inside its bound."""
    m = {"misses": np.array([0, 0, 0, 1]), "delay_median": np.array([0.1, 0.1, 0.1, np.nan]),
         "false_alarm_time": np.array([0.005, 0.02, 0.005, 0.0]), "false_episodes": np.array([3, 3, 9, 0]),
         "isolation_accuracy": np.array([0.5, 0.5, 0.25, np.nan])}
    f0 = S.objective(m, 4, 0.01)
    np.testing.assert_allclose(f0, [0.1, 0.1 + 10.0 * 1.0, 0.1, 1.0 + 1.0])
    f = S.objective(m, 4, 0.01, {"max_episodes": 4.0, "min_isolation": 0.5})
    # episodes: 10 relu((e + 1) / 5 - 1): 0, 0, 10; isolation: 10 relu(1 - iso / 0.5), NaN as 0: 0, 0, 5, 10
    np.testing.assert_allclose(f - f0, [0.0, 0.0, 10.0 + 5.0, 10.0])


def test_pick_is_within_every_bound_first():
    """The pick (best_index) ranks a candidate inside every bound before one outside any, however
    cheap its penalty: 1 % under the isolation floor with 0 misses loses to 3 misses inside it,
    and with none inside the least objective wins."""
    m = {"misses": np.array([0, 3, 5]), "delay_median": np.array([0.1, 0.1, 0.1]),
         "false_alarm_time": np.array([0.0, 0.0, 0.02]), "isolation_accuracy": np.array([0.495, 0.5, 0.9])}
    lim = {"min_isolation": 0.5}
    f = S.objective(m, 8, 0.01, lim)
    np.testing.assert_allclose(f, [0.1 + 10.0 * 0.01, 3.1, 5.1 + 10.0])
    assert np.argmin(f) == 0 and S.best_index(f, m, 0.01, lim) == 1
    ex = S.excesses(m, 0.01, lim)
    np.testing.assert_allclose(ex["min_isolation"], [0.01, 0.0, -0.8])
    np.testing.assert_allclose(ex["false_alarm_time"], [-1.0, -1.0, 1.0])
    # none inside (the floor raised above every candidate): the least objective
    lim2 = {"min_isolation": 0.95}
    f2 = S.objective(m, 8, 0.01, lim2)
    assert S.best_index(f2, m, 0.01, lim2) == int(np.argmin(f2))


def test_pooled_scores_weights_isolation_by_detections():
    """The search's isolation is each row group's accuracy weighted by its detections (NaN groups out)."""
    from urhrc.tune.evaluate import Metrics
    from urhrc.tune.workflow import pooled_scores

    def part(iso, det, delays, fa, free, eps):
        P = len(iso)
        return Metrics(detection_rate=None, delay_median_s=None, delay_p95_s=None, false_alarm_fraction=None,
                       false_episodes=np.asarray(eps), isolation_accuracy=np.asarray(iso, float), polish_speed_rms_mm_s=None,
                       polish_speed_max_mm_s=None, reorient_deg_per_s=None, detections=np.asarray(det),
                       n_events=np.full(P, np.shape(delays)[-1] * np.shape(delays)[-2]),
                       false_alarm_time_s=np.asarray(fa, float), time_without_event_s=np.asarray(free, float),
                       delays_s=np.asarray(delays, float))
    a = part([0.5, np.nan], [2, 0], [[[0.1, 0.2]], [[np.nan, np.nan]]], [[0.1], [0.0]], [[10.0], [10.0]], [1, 0])
    b = part([1.0, 0.0], [1, 1], [[[0.3]], [[0.4]]], [[0.0], [0.5]], [[20.0], [20.0]], [0, 2])
    s = pooled_scores([a, b])
    np.testing.assert_allclose(s["isolation_accuracy"], [(0.5 * 2 + 1.0 * 1) / 3, 0.0])
    np.testing.assert_array_equal(s["misses"], [0, 2])
    np.testing.assert_allclose(s["false_alarm_time"], [0.01, 0.025])
    np.testing.assert_allclose(s["free_s"], [30.0, 30.0])
    np.testing.assert_array_equal(s["false_episodes"], [1, 2])
    assert "coverage" not in s                             # parts without the contacts' times: no figure
    a2 = a._replace(event_time_s=np.array([[2.0], [2.0]]), event_contact_time_s=np.array([[1.0], [0.0]]))
    b2 = b._replace(event_time_s=np.array([[1.0], [1.0]]), event_contact_time_s=np.array([[1.0], [0.5]]))
    np.testing.assert_allclose(pooled_scores([a2, b2])["coverage"], [2.0 / 3.0, 0.5 / 3.0])   # pooled over time


def test_coverage_floor_is_a_bound():
    """``min_coverage``: excess 1 - coverage / floor (NaN as 0), in the objective at the limits' weight,
    and the pick is within it first: 0.6 against a floor of 0.7 with 0 misses loses to 2 misses at 0.8."""
    m = {"misses": np.array([0, 2, 1]), "delay_median": np.array([0.1, 0.1, 0.1]),
         "false_alarm_time": np.zeros(3), "coverage": np.array([0.6, 0.8, np.nan])}
    lim = {"min_coverage": 0.7}
    ex = S.excesses(m, 0.01, lim)
    np.testing.assert_allclose(ex["min_coverage"], [1 - 0.6 / 0.7, 1 - 0.8 / 0.7, 1.0])
    f = S.objective(m, 8, 0.01, lim)
    np.testing.assert_allclose(f, [0.1 + 10 * (1 - 0.6 / 0.7), 2.1, 1.1 + 10.0])
    assert S.best_index(f, m, 0.01, lim) == 1
    np.testing.assert_array_equal(S.within_bounds(m, 0.01, lim), [False, True, False])


@pytest.mark.slow
def test_shipped_tuned_gains_on_push_pose_1():
    """data/gains/ur10e_tuned.json: push_pose_1 is in its check only, never in its loss; the check's
    figures stored in the file are those `urhrc detect` gives on the labelled recording (labels:
    data/labels/push_pose_1.events.csv), and it finds every labelled push under 1 % false-alarm time."""
    import json
    import warnings
    from detect_harness import LABELS, MODEL, PUSH, ROOT
    from urhrc import io
    from urhrc.detect import core
    from urhrc.hrc import scoring as score
    from urhrc.io.events import read_events
    g = json.loads((ROOT / "data" / "gains" / "ur10e_tuned.json").read_text())
    split = g["metrics"]["split"]
    assert "push_pose_1" in split["check"]["recordings"] and "push_pose_1" not in split["loss"]["recordings"]
    if not PUSH.exists():
        pytest.skip(f"real UR10e data not found at {PUSH} (set URHRC_DATA)")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        ds = io.load(PUSH)
    r, gs = core.resolve(str(MODEL), {k: v for k, v in g.items() if k not in ("metrics", "notes", "created")})
    out = core.run_detection(r, gs, core.recording_rate(ds.t), core.dataset_arrays(ds))
    m = score.score_events(ds.t, out["contact"], out["link"], read_events(LABELS))
    stored = next(x for x in g["metrics"]["check"]["recordings"] if x["recording"] == "push_pose_1")
    assert m["detections"] == 4 and m["false_alarm_fraction"] <= 0.01, m
    assert m["false_alarm_fraction"] == pytest.approx(stored["false_alarm_time"], abs=1e-9)
    assert m["false_episodes"] == stored["false_episodes"]
    assert 1e3 * float(np.median(m["delays_s"])) == pytest.approx(stored["delay_median_ms"], abs=1e-6)


def test_gains_file_runs_the_scored_detector():
    """The gains file of a candidate (gains_of) gives the step the detector the search scored
    (decode): thresholds to the 4 digits written, and the base's least-squares isolation scale."""
    import json
    from detect_harness import GAINS
    from urhrc.hrc.gains import step_params, validate
    g0 = validate(json.loads(GAINS.read_text()), 6)
    p0 = step_params(g0, 6)
    band, vel = np.asarray(g0["th_move"], float), np.asarray(g0["th_vel"], float)
    x = np.random.default_rng(0).uniform(0.0, 1.0, S.dims(6))
    G, det = S.decode(jnp.asarray(x[None]), p0.detection, band, vel, 6)
    out = S.gains_of(x, g0, {}, band, vel, 6)
    p = step_params(validate({k: v for k, v in out.items() if k in g0}, 6), 6).detection
    np.testing.assert_allclose(np.asarray(p.iso_sigma), np.asarray(det.iso_sigma[0]), rtol=1e-12)
    np.testing.assert_allclose(np.asarray(p.iso_sigma), np.asarray(g0["th_on"]) / 20.0, rtol=1e-12)
    for f in ("th_on", "th_off", "rest_band", "th_move"):
        np.testing.assert_allclose(np.asarray(getattr(p, f)), np.asarray(getattr(det, f)[0]), rtol=2e-3, err_msg=f)
    np.testing.assert_allclose(np.asarray(out["G"]), np.asarray(G[0]), rtol=1e-3)


def test_hard_constraints_lead_the_search_to_the_bound():
    """Planted: 100 events, misses 100 (1 - x_0), isolation 1 - x_0 against a floor of 0.5, so the
    least objective within the bounds is at x_0 = 0.5 (50 misses), while the soft penalty makes
    x_0 = 1 (0 misses, 10 x the relative excess 1 = 10) the least of all. Told the hard ranking,
    CMA-ES ends at the bound; told the penalties alone, it goes past it, and only the pick keeps
    within it (best_index)."""
    def evaluate(x):
        u = np.clip(np.asarray(x)[:, 0], 0.0, 1.0)
        return {"misses": 100.0 * (1.0 - u), "delay_median": np.full(len(u), 0.1),
                "false_alarm_time": np.zeros(len(u)), "isolation_accuracy": 1.0 - u}
    out = {}
    for c in ("hard", "soft"):
        opts = S.SearchOptions(max_false=0.01, generations=30, popsize=12, sigma=0.1, seed=0, x0=np.array([0.2, 0.5]),
                               limits={"min_isolation": 0.5}, constraints=c)
        res = S.search(evaluate, 2, 100, opts)
        u = res.x[:, 0]
        out[c] = (u[res.best], float(np.mean(u[-12:])))
    assert abs(out["hard"][0] - 0.5) < 0.01 and out["hard"][0] <= 0.5
    assert abs(out["hard"][1] - 0.5) < 0.05                     # the last generation sits at the bound
    assert out["soft"][1] > 0.7 and out["soft"][0] <= 0.5       # past it; the pick still within it
