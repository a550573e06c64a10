"""The exact evaluator against ``urhrc detect``: P candidates x R recorded-like rows with planted
pushes, in one program; every number equals detect's replay scored by detect's own scoring."""
import numpy as np
import pytest
from detect_harness import Q0, RATE, _gains_file, at_rest, detect, real_model

import urhrc.tune.evaluate as ev
from urhrc.sim.recordings import plant_push
from urhrc.hrc import scoring as score
from urhrc.tune.regress import scale_thresholds

pytestmark = [pytest.mark.usefixtures("x64")]
slow = pytest.mark.slow   # the case: two compiled programs, ~60 s CPU


@pytest.fixture(scope="module")
def case():
    robot = real_model()
    rng = np.random.default_rng(4)
    recs, evs = [], []
    for i, (N, pushes) in enumerate(((1000, 2), (800, 1), (700, 0))):
        a = at_rest(robot, N=N, q0=Q0 + 0.05 * i, noise=0.03 + 0.02 * i, seed=i)
        e = []
        for k in range(pushes):
            a, one = plant_push(a, robot, 1.5 + 4.5 * k, int(rng.integers(2, 7)), rng.uniform(-0.2, 0.2, 3),
                                rng.standard_normal(3) * 25.0, offset=rng.uniform(-0.5, 0.5, 6), rebound=0.2,
                                tremor=0.05, seed=k)
            e.append(one)
        recs.append(a)
        evs.append(e)
    g = _gains_file()
    cands = [g, scale_thresholds(g, 0.6), scale_thresholds(g, 1.8), {**g, "G": 8.0, "r_th": 4.0}]
    pol = [np.ones(len(recs[0]["t"]), bool), None, None]          # row 0: polishing outside its pushes
    rows = ev.rows_from_recordings(recs, evs, polishing=pol)
    m = ev.evaluate(robot, cands, rows, rate=RATE, base=g)
    return robot, recs, evs, cands, m


@slow
def test_evaluate_equals_urhrc_detect(case):
    from urhrc.hrc.gains import validate
    robot, recs, evs, cands, m = case
    assert validate(dict(cands[0]), robot.n)["isolation"] == "least_squares"
    links = []
    for p, g in enumerate(cands):
        per = []
        for r, (a, e) in enumerate(zip(recs, evs)):
            res = detect(robot, a, g)
            s = score.score_events(a["t"], res["contact"], res["link"], e)
            per.append(s)
            assert m.false_alarm_time_s[p, r] == pytest.approx(s["false_alarm_time_s"], abs=1e-9)
            assert m.time_without_event_s[p, r] == pytest.approx(s["time_without_event_s"], abs=1e-9)
            d = np.array([np.nan if x is None else x for x in s["delays_s"]])
            got = np.asarray(m.delays_s[p, r, :len(e)])
            assert np.array_equal(np.isnan(got), np.isnan(d)) and np.allclose(got[~np.isnan(d)], d[~np.isnan(d)])
            # each detected event's link (least squares: the evaluator fits each episode once, after
            # the scan, from its last peak; urhrc detect's step fits on every peak tick)
            want = [0 if x is None else int(x) for x in s["isolated_links"]]
            assert [int(x) for x in np.asarray(m.event_links[p, r, :len(e)])] == want, (p, r)
            links.extend(x for x in want if x)
        pl = score.pooled(per)
        assert int(m.n_events[p]) == pl["n_events"] == 3 and int(m.detections[p]) == pl["detections"]
        assert float(m.false_alarm_fraction[p]) == pytest.approx(pl["false_alarm_fraction"], abs=1e-12)
        assert int(m.false_episodes[p]) == pl["false_episodes"]
        det = [x for x in pl["delays_s"] if x is not None]
        if det:
            assert float(m.delay_median_s[p]) == pytest.approx(np.median(det), abs=1e-12)
            assert float(m.delay_p95_s[p]) == pytest.approx(np.percentile(det, 95), abs=1e-12)
        else:
            assert np.isnan(float(m.delay_median_s[p]))
        iso = pl["isolation_accuracy"]
        assert (np.isnan(float(m.isolation_accuracy[p])) if iso is None
                else float(m.isolation_accuracy[p]) == pytest.approx(iso))
    assert len(links) >= 6 and len(set(links)) >= 2        # links compared, and not all the same
    # the candidates differ (the test is not vacuous): lower thresholds flag more, higher miss more
    assert float(m.false_alarm_fraction[1]) > float(m.false_alarm_fraction[0])
    assert int(m.detections[2]) <= int(m.detections[0])


@slow
def test_admittance_figures_equal_the_step(case):
    """The commanded polishing speed and reorientation rate equal those of ``HRCStep.update`` (the
    whole step, eq. (5) with its limits) scanned over row 0 for the last candidate."""
    import jax
    import jax.numpy as jnp
    from urhrc.hrc import Measurement
    from urhrc.hrc.gains import build_step, step_params
    from urhrc.model.kinematics import flange_pose, jacobian
    robot, recs, evs, cands, m = case
    a, e, g = recs[0], evs[0], cands[-1]
    step = build_step(robot, g, RATE)
    p = step_params(g, 6)
    q = jnp.asarray(a["q"])
    p = p._replace(admittance=p.admittance._replace(p_d=flange_pose(step.robot, q[0])[:3, 3]))

    def run(q, qd, cur, w, t):
        st = step.init(q[0], qd[0], t0=t[0], wrench=w[0][None, :], params=p)

        def body(st, x):
            m_ = Measurement(t=x[4], q=x[0], qd=x[1], current=x[2], wrench=x[3], wrench_valid=jnp.ones((), bool))
            st, cmd, _ = step.update(st, m_, p, now=x[4])
            J = jacobian(step.robot, x[0])
            return st, (jnp.linalg.norm(J[:3] @ cmd), jnp.linalg.norm(J[3:] @ cmd))
        return jax.lax.scan(body, st, (q[1:], qd[1:], cur[1:], w[1:], t[1:]))[1]
    v, w = (np.asarray(x) for x in jax.jit(run)(*(jnp.asarray(a[k]) for k in ("q", "qd", "current", "wrench", "t"))))
    t = a["t"][1:]
    inside = np.zeros(len(t), bool)
    for ev_ in e:
        inside |= (t >= ev_["t_start"]) & (t < ev_["t_end"])
    assert inside.sum() > 50 and np.degrees(np.median(w[inside])) > 0.1          # the push reorients
    r1 = ev.evaluate(robot, [g], ev.rows_from_recordings([a], [e], polishing=[np.ones(len(a["t"]), bool)]),
                     rate=RATE, base=cands[0])
    assert float(r1.reorient_deg_per_s[0]) == pytest.approx(np.degrees(np.median(w[inside])), rel=1e-9)
    assert float(r1.polish_speed_rms_mm_s[0]) == pytest.approx(1e3 * np.sqrt(np.mean(v[~inside] ** 2)), rel=1e-9)
    assert float(r1.polish_speed_max_mm_s[0]) == pytest.approx(1e3 * v[~inside].max(), rel=1e-9)
    # in the P x R program the row-0 figures are those of the only polishing row
    assert float(m.polish_speed_rms_mm_s[-1]) == pytest.approx(float(r1.polish_speed_rms_mm_s[0]), rel=1e-9)


@slow
def test_kr_does_not_enter_the_replayed_residual(case):
    """A replay feeds the step the recorded q, qd: K_r moves only the command (eq. (5)), never the
    residual or the flag. Every detection figure is identical under K_r x 4; the commanded polishing
    speed is not (the test is not vacuous)."""
    robot, recs, evs, cands, m = case
    pol = [np.ones(len(recs[0]["t"]), bool), None, None]
    rows = ev.rows_from_recordings(recs, evs, polishing=pol)
    big = [{**g, "kr": [4.0 * k for k in np.broadcast_to(g.get("kr", 0.16), (6,))], "r_th": 0.5} for g in cands]
    small = [{**g, "r_th": 0.5} for g in cands]
    m1, m4 = (ev.evaluate(robot, c, rows, rate=RATE, base=cands[0]) for c in (small, big))
    for f in ("false_alarm_time_s", "delays_s", "false_episodes", "detections", "isolation_accuracy"):
        np.testing.assert_array_equal(np.asarray(getattr(m1, f)), np.asarray(getattr(m4, f)))
    assert np.all(np.asarray(m4.polish_speed_rms_mm_s) > 1.5 * np.asarray(m1.polish_speed_rms_mm_s))


def test_candidates_in_chunks_equal_one_call():
    """Above the per-call budget the candidates run in equal chunks (the last padded): every field
    equals one call's, in order, for P not a multiple of the chunk."""
    import jax.numpy as jnp

    class R:                                   # R = 3 rows of T = 5 ticks
        q = np.zeros((3, 5, 6))
    calls = []

    def f(g, rows):                            # per candidate: a (P,) and a (P, R) field
        calls.append(int(g["G"].shape[0]))
        return ev.Metrics(*([g["G"].sum(-1)] * 11), g["G"][:, :3] * 2.0, g["G"][:, 3:], None)
    g = {"G": jnp.arange(7 * 6, dtype=float).reshape(7, 6)}
    whole = ev.in_chunks(f, g, R, 10 ** 9)
    parts = ev.in_chunks(f, g, R, 2 * 15 + 7)          # 2 candidates per call: 4 calls, 1 padded
    assert calls == [7, 2, 2, 2, 2]
    for a, b in zip(whole, parts):
        assert (a is None and b is None) or np.array_equal(np.asarray(a), np.asarray(b))
    assert np.asarray(parts.false_alarm_time_s).shape == (7, 3)
    with pytest.raises(ValueError, match="max_candidate_row_ticks"):
        ev.in_chunks(f, g, R, 0)


@slow
def test_terms_in_blocks_of_ticks_equal_one_block(case, monkeypatch):
    """Where R x T exceeds TERM_ROW_TICKS the candidate-free terms run in blocks of ticks (the
    last padded): the detection figures equal the one-block program's (the case's, 3 rows of up to
    1000 ticks, here in blocks of 70 ticks: 15 blocks, the last padded by 51)."""
    robot, recs, evs, cands, m = case
    rows = ev.rows_from_recordings(recs, evs, polishing=[np.ones(len(recs[0]["t"]), bool), None, None])
    monkeypatch.setattr(ev, "TERM_ROW_TICKS", 3 * 70)
    f = ev.evaluator(robot, RATE, cands[0], admittance=False)          # traced now: blocks of 70 ticks
    mb = f(ev.stack_gains(cands, robot.n), rows)
    for k in ("detections", "false_episodes", "event_links"):
        np.testing.assert_array_equal(np.asarray(getattr(mb, k)), np.asarray(getattr(m, k)), err_msg=k)
    for k in ("false_alarm_time_s", "delays_s", "isolation_accuracy"):
        np.testing.assert_allclose(np.asarray(getattr(mb, k)), np.asarray(getattr(m, k)), rtol=1e-12, atol=1e-12,
                                   err_msg=k)
    assert np.isfinite(np.asarray(m.delays_s)).sum() >= 6                 # events detected, so delays compared
