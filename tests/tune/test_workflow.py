"""urhrc.tune.workflow: the scores the search pools over real and simulated row groups, the K_r
rule on planted closed-loop figures, and (slow) the search over simulated scenarios by CLI."""
import json

import numpy as np
import pytest

from urhrc.tune.evaluate import Metrics
from urhrc.tune.workflow import pick_kr, pooled_scores

NAN = float("nan")


def _metrics(fa, free, delays, iso, det, pol, episodes):
    P = 1
    d = np.asarray(delays, float)[None]
    return Metrics(detection_rate=np.full(P, NAN), delay_median_s=np.full(P, NAN), delay_p95_s=np.full(P, NAN),
                   false_alarm_fraction=np.full(P, NAN), false_episodes=np.full(P, episodes),
                   isolation_accuracy=np.full(P, iso), polish_speed_rms_mm_s=np.full(P, pol),
                   polish_speed_max_mm_s=np.full(P, NAN), reorient_deg_per_s=np.full(P, NAN),
                   detections=np.full(P, det), n_events=np.full(P, d.shape[1] * d.shape[2]),
                   false_alarm_time_s=np.asarray(fa, float)[None], time_without_event_s=np.asarray(free, float)[None],
                   delays_s=d)


def test_pooled_scores_hold_real_rows_each_and_simulated_rows_pooled():
    # real group: 2 recordings, one flagged 1 s of 10 (10 %); 2 pushes, one missed
    real = _metrics([1.0, 0.0], [10.0, 10.0], [[0.1], [NAN]], iso=1.0, det=1, pol=NAN, episodes=1)
    # simulated group: 3 rows, one flagged 1.5 s of 10 (15 % alone, 5 % pooled); 3 events, all found
    simr = _metrics([1.5, 0.0, 0.0], [10.0, 10.0, 10.0], [[0.2], [0.3], [0.4]], iso=0.5, det=3, pol=0.07, episodes=2)
    s = pooled_scores([real, simr], pooled=[False, True])
    np.testing.assert_allclose(s["false_alarm_time"], [0.10])            # max(10 %, 0 %, pooled 5 %)
    np.testing.assert_allclose(s["pooled_false_alarm_time"], [2.5 / 50.0])
    np.testing.assert_allclose(s["misses"], [1])
    np.testing.assert_allclose(s["delay_median"], [0.25])                 # median of 0.1, 0.2, 0.3, 0.4
    np.testing.assert_allclose(s["isolation_accuracy"], [(1.0 * 1 + 0.5 * 3) / 4])
    np.testing.assert_allclose(s["polish"], [0.07])                       # the group that has polishing ticks
    np.testing.assert_allclose(s["false_episodes"], [3])
    # every row its own recording (the real path's rule): the simulated row's 15 % is the worst
    np.testing.assert_allclose(pooled_scores([real, simr])["false_alarm_time"], [0.15])


def test_pick_kr_takes_the_largest_factor_within_the_polishing_bar():
    rows = [{"scale": 0.5, "polish_rms_mm": 0.030, "misses": 3}, {"scale": 1.0, "polish_rms_mm": 0.040, "misses": 3},
            {"scale": 2.0, "polish_rms_mm": 0.049, "misses": 3}, {"scale": 4.0, "polish_rms_mm": 0.080, "misses": 3}]
    assert pick_kr(rows, 0.05) == (rows[2], True)
    assert pick_kr(rows, None) == (rows[3], True)
    # a factor that misses more contacts than factor 1 is not taken, however still it polishes
    rows[2]["misses"] = 4
    assert pick_kr(rows, 0.05) == (rows[1], True)
    # none within the bar: the least polishing error, and the bar is said to be missed
    assert pick_kr(rows, 0.01) == (rows[0], False)
    # no polishing ticks (NaN): the bar cannot be missed
    assert pick_kr([{"scale": 1.0, "polish_rms_mm": NAN, "misses": 0}], 0.05)[1]


@pytest.mark.slow          # one tiny search by CLI: rollouts, the evaluator, the K_r stage (72 s of CPU; 194 s at load 10)
def test_search_over_simulated_scenarios_by_cli(tmp_path, capsys):
    """``urhrc tune`` (search, the default) on simulated scenarios only: the file's split names them,
    and the closed-loop K_r table's figures for the chosen factor agree with the closed-loop step's own
    flag on the same rollout (an independent scorer: urhrc.tune.metrics.from_traces)."""
    import jax
    from urhrc import sim
    from urhrc.cli import main
    from urhrc.hrc.gains import step_params, validate
    from urhrc.tune import objective as ob
    from urhrc.tune.metrics import from_traces
    out = tmp_path / "g.json"
    argv = ["tune", "--scenarios", "4", "--duration", "2", "--rate", "125", "--generations", "2", "--popsize", "4",
            "--resync", "1", "--kr-scales", "1,2", "--seed", "3", "--out", str(out), "--quiet"]
    assert main(argv) == 0
    printed = capsys.readouterr().out
    assert "K_r closed loop on the pick" in printed
    g = json.loads(out.read_text())
    sp = g["metrics"]["split"]
    assert sp["loss"] is None and sp["sim"]["scenarios"] == 4 and sp["sim"]["seed"] == 3
    assert sp["sim"]["rollouts"] == 2                     # the start gains, then the mean before generation 2
    cl = g["metrics"]["closed_loop"]
    row = next(r for r in cl["rows"] if r["scale"] == cl["scale"])
    np.testing.assert_allclose(g["kr"], np.asarray(cl["kr"]), rtol=1e-3)
    # the same rollout again, scored by the closed-loop step's own flag
    jax.config.update("jax_enable_x64", True)
    prob = ob.problem("identified", rate=125.0, dt=0.002)
    scen = sim.scenarios(jax.random.key(3), n=4, duration=2.0)
    p = step_params(validate({k: v for k, v in g.items() if k != "metrics"}), 6)._replace(ft=prob.step.params.ft)
    m = from_traces(prob, ob.closed_loop(prob, scen, p), scen, grace=0.5)
    n = m["n_episodes"]
    assert n == sp["sim"]["events"] > 0
    assert round(m["detection_rate"] * n) == n - row["misses"]
