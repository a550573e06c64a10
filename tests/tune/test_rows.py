"""The search's real rows (urhrc.tune.rows) with several draws of planted pushes, the push strength
against the planted current, and the search's scores with copies pooled per recording and misses
weighted by strength, against sums written out by hand (planted numbers); and sim_rows: a
closed-loop rollout's rows on planted labels (contact runs of known ticks and links, polishing,
holding rows)."""
from __future__ import annotations

import json
from types import SimpleNamespace

import numpy as np
import pytest

from detect_harness import GAINS, MODEL, at_rest, real_model
from urhrc import io
from urhrc.sim.recordings import HUMAN_PUSH
from urhrc.sim.scenarios import HOLD
from urhrc.tune import search as S
from urhrc.tune.evaluate import Metrics
from urhrc.tune.rows import push_strength, real_rows, sim_rows
from urhrc.tune.workflow import pooled_scores


@pytest.fixture(scope="module")
def doc(tmp_path_factory):
    from urhrc.tune import gate
    robot = real_model()
    d = tmp_path_factory.mktemp("rows")
    r = at_rest(robot, N=900, seed=3)
    io.save(io.Dataset(t=r["t"], q=r["q"], qd=r["qd"], current=r["current"], robot="ur10e"), d / "rest.npz")
    spec = {"format": gate.FORMAT, "version": 1, "recordings": [
        {"name": "rest", "recording": "rest.npz", "robot": str(MODEL), "gains": str(GAINS)}]}
    (d / "r.json").write_text(json.dumps(spec))
    return gate.load(d / "r.json"), r, robot


def test_draws_copy_the_rest_rows_with_their_own_pushes_and_strength(doc):
    doc, rest, robot = doc
    one = real_rows(doc, pushes=3, seed=0)
    many = real_rows(doc, pushes=3, seed=0, draws=3)
    assert many.n_pushes == 9 == 3 * one.n_pushes and many.n_events == 9
    assert [n for grp in many.names for n in grp] == ["rest", "rest #2", "rest #3"]
    assert [s for grp in many.sources for s in grp] == ["rest"] * 3
    g1, g3 = one.groups[0], many.groups[0]
    np.testing.assert_array_equal(np.asarray(g3.current[0]), np.asarray(g1.current[0]))     # draw 1: as before
    np.testing.assert_array_equal(np.asarray(g3.ev_start[0]), np.asarray(g1.ev_start[0]))
    assert not np.allclose(np.asarray(g3.current[1]), np.asarray(g3.current[2]))            # own pushes per copy
    # strength: the planted current change at mid-hold, as torque, over the band K S / 2
    K = np.asarray(robot.drive_gain)
    band = 0.5 * K * np.abs(np.asarray(robot.friction.S))
    s = push_strength(many)[0]
    N = len(rest["t"])
    t = np.asarray(rest["t"])
    assert s.shape == (3, 3) and np.all(np.isfinite(s))
    for r in range(3):
        # each copy's first push (no held offset of an earlier push yet), inside every hold: after the
        # longest rise, before the shortest rise + hold (full load, x the 5 % low-passed tremor)
        t0 = many.events[0][r][0]["t_start"]
        on = (t >= t0 + HUMAN_PUSH["rise"][1]) & (t <= t0 + HUMAN_PUSH["rise"][0] + HUMAN_PUSH["hold"][0])
        d = K * (rest["current"][on] - np.asarray(g3.current[r])[:N][on])      # (ticks, n) [N m]
        ref = np.max(np.abs(np.median(d, 0)) / band)
        assert s[r, 0] == pytest.approx(ref, rel=0.1), r
    with pytest.raises(ValueError, match="draws must be a whole number >= 1"):
        real_rows(doc, draws=0)


def _part(delays, fa, free, eps):
    """Metrics of one group of P candidates x R rows x E events (only what pooled_scores reads)."""
    delays = np.asarray(delays, float)
    P, R, E = delays.shape
    return Metrics(detection_rate=None, delay_median_s=None, delay_p95_s=None, false_alarm_fraction=None,
                   false_episodes=np.asarray(eps).sum(-1), isolation_accuracy=np.full(P, np.nan),
                   polish_speed_rms_mm_s=None, polish_speed_max_mm_s=None, reorient_deg_per_s=None,
                   detections=np.isfinite(delays).sum((-2, -1)), n_events=np.full(P, R * E),
                   false_alarm_time_s=np.asarray(fa, float), time_without_event_s=np.asarray(free, float),
                   delays_s=delays, row_false_episodes=np.asarray(eps))


def test_pooled_scores_pools_copies_and_weights_misses_by_strength():
    nan = np.nan
    # one candidate, two groups: group a holds two copies of recording "x" (1 event each), group b one of "y"
    a = _part([[[0.10], [nan]]], fa=[[1.0, 0.0]], free=[[10.0, 10.0]], eps=[[3, 1]])
    b = _part([[[0.30, 0.05]]], fa=[[0.3]], free=[[20.0]], eps=[[2]])
    per_row = pooled_scores([a, b])
    assert per_row["false_alarm_time"][0] == pytest.approx(0.1)          # the worst row: 1 s of 10 s
    assert per_row["false_episodes"][0] == 6 and per_row["misses"][0] == 1
    m = pooled_scores([a, b], sources=[["x", "x"], ["y"]],
                      strength=[np.array([[2.0], [0.25]]), np.array([[0.5, 3.0]])])
    assert m["false_alarm_time"][0] == pytest.approx(max(1.0 / 20.0, 0.3 / 20.0))   # x: (1 + 0) s of 20 s
    assert m["pooled_false_alarm_time"][0] == pytest.approx(1.3 / 40.0)
    assert m["false_episodes"][0] == pytest.approx((3 + 1) / 2 + 2)                  # mean over x's copies
    assert m["miss_cost"][0] == pytest.approx(0.25)            # the missed push reaches 0.25 of the band
    assert m["delay_strong"][0] == pytest.approx(np.median([0.10, 0.05]))   # detected, strength >= 1
    assert m["strong_events"][0] == 2
    assert m["delay_median"][0] == pytest.approx(0.10) and m["misses"][0] == 1      # unchanged figures
    # the objective reads the weighted misses and the strong pushes' delay in their place
    f = S.objective(m, 4, 0.1)
    assert f[0] == pytest.approx(0.25 + 0.075)
    with pytest.raises(ValueError, match="sources: 2 names for 3 rows"):
        pooled_scores([a, b], sources=[["x"], ["y"]])


def test_search_flags_reject_bad_input(capsys):
    from urhrc.commands.tune import main_tune
    for args, word in ((["--plant-draws", "0"], "--plant-draws"), (["--miss-weight", "force"], "--miss-weight")):
        with pytest.raises(SystemExit) as e:
            main_tune(["--method", "search"] + args)
        assert e.value.code == 2
        err = capsys.readouterr().err.strip().splitlines()[-1]
        assert word in err, err


def test_sim_rows_events_are_the_plants_contact_runs():
    B, T, dt = 3, 50, 0.008
    t = np.arange(T) * dt
    contact = np.zeros((B, T), bool)
    link = np.zeros((B, T), np.int32)
    contact[0, 10:20] = True
    link[0, 10:20] = 3
    link[0, 12] = 4                                   # one tick of another label: the run's most frequent wins
    contact[1, 5:8] = True
    link[1, 5:8] = 2
    contact[1, 30:50] = True                          # runs to the row's end
    link[1, 30:50] = 6
    pol = np.zeros((B, T), bool)
    pol[2, 20:40] = True
    rng = np.random.default_rng(0)
    meas = SimpleNamespace(q=rng.normal(size=(B, T, 6)), qd=rng.normal(size=(B, T, 6)),
                           current=rng.normal(size=(B, T, 6)), wrench=rng.normal(size=(B, T, 6)))
    traces = SimpleNamespace(t=t, meas=meas, labels=SimpleNamespace(contact=contact, link=link, polishing=pol))
    motion = np.array([HOLD, HOLD + 1, HOLD])
    rows = sim_rows(traces, SimpleNamespace(motion=motion))
    assert rows.ev_start.shape == (B, 2)
    np.testing.assert_allclose(np.asarray(rows.ev_start)[0, 0], t[10])
    np.testing.assert_allclose(np.asarray(rows.ev_end)[0, 0], t[19] + dt)
    np.testing.assert_array_equal(np.asarray(rows.ev_valid), [[True, False], [True, True], [False, False]])
    np.testing.assert_array_equal(np.asarray(rows.ev_link)[:2], [[3, 0], [2, 6]])
    np.testing.assert_allclose(np.asarray(rows.ev_start)[1], [t[5], t[30]])
    np.testing.assert_allclose(np.asarray(rows.ev_end)[1], [t[7] + dt, t[49] + dt])
    np.testing.assert_array_equal(np.asarray(rows.hold), [True, False, True])
    np.testing.assert_array_equal(np.asarray(rows.ev_push), [[True, False], [False, False], [False, False]])
    np.testing.assert_array_equal(np.asarray(rows.polishing), pol)
    np.testing.assert_allclose(np.asarray(rows.q), meas.q)
    np.testing.assert_allclose(np.asarray(rows.t)[2], t)
    assert bool(np.asarray(rows.mask).all())
