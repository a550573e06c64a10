"""The exact evaluator against ``urhrc detect``: P candidates x R recorded-like rows with planted
pushes, in one program; every number equals detect's replay scored by detect's own scoring."""
import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from detect_harness import Q0, RATE, _gains_file, at_rest, detect, real_model  # noqa: E402

from urhrc.hrc import scoring as score  # noqa: E402
from urhrc.detect.synthetic import plant_push  # noqa: E402
import urhrc.tune.evaluate as ev  # noqa: E402
from urhrc.tune.regress import scale_thresholds  # noqa: E402

pytestmark = pytest.mark.usefixtures("x64")


@pytest.fixture(scope="module")
def case():
    robot = real_model()
    rng = np.random.default_rng(4)
    recs, evs = [], []
    for i, (N, pushes) in enumerate(((1500, 2), (1200, 1), (900, 0))):
        a = at_rest(robot, N=N, q0=Q0 + 0.05 * i, noise=0.03 + 0.02 * i, seed=i)
        e = []
        for k in range(pushes):
            a, one = plant_push(a, robot, 2.0 + 6.0 * k, int(rng.integers(2, 7)), rng.uniform(-0.2, 0.2, 3),
                                rng.standard_normal(3) * 25.0, offset=rng.uniform(-0.5, 0.5, 6), rebound=0.2,
                                tremor=0.05, seed=k)
            e.append(one)
        recs.append(a)
        evs.append(e)
    g = _gains_file()
    cands = [g, scale_thresholds(g, 0.6), scale_thresholds(g, 1.8), {**g, "G": 8.0}]
    rows = ev.rows_from_recordings(recs, evs)
    m = ev.evaluate(robot, cands, rows, rate=RATE, base=g)
    return robot, recs, evs, cands, m


def test_evaluate_equals_urhrc_detect(case):
    robot, recs, evs, cands, m = case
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
    # the candidates differ (the test is not vacuous): lower thresholds flag more, higher miss more
    assert float(m.false_alarm_fraction[1]) > float(m.false_alarm_fraction[0])
    assert int(m.detections[2]) <= int(m.detections[0])
