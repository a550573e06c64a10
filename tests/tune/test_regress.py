"""urhrc regress (issue 15.5): a gate that can fail, with a table of what changed.

* the rule (urhrc.tune.regress.verdict) on planted numbers: a drop beyond tolerance fails in the
  metric's own direction, a big improvement is reported (not a failure), a class whose baseline
  is at or below its tolerance is not gated;
* the packaged baseline: every overall metric it gates can fail, and it loads from any working
  directory;
* the command, from a temporary working directory, on the packaged baseline's small set: passes
  with the baseline's gains (the same seeded run), fails with G halved (slower residual: the
  delay grows) and with every threshold x3 (detection falls, the delay grows).
"""
from __future__ import annotations

import importlib
import json

import numpy as np
import pytest

rg = importlib.import_module("urhrc.tune.regress")     # (urhrc.tune.regress is also the function's name)


# ------------------------------------------------------------------ the rule
def test_verdict_directions_and_tolerances():
    assert rg.verdict("detection_rate", 0.50, 0.35, 0.1) == "worse"        # fell 0.15 > 0.1
    assert rg.verdict("detection_rate", 0.50, 0.45, 0.1) == "ok"
    assert rg.verdict("detection_rate", 0.50, 0.75, 0.1) == "better"       # the unnoticed 0.50 -> 0.75
    assert rg.verdict("delay_median_ms", 96.0, 340.0, 60.0) == "worse"     # the unnoticed 96 -> 340 ms
    assert rg.verdict("delay_median_ms", 340.0, 96.0, 60.0) == "better"
    assert rg.verdict("false_alarms_per_hour", 0.0, 151.0, 30.0) == "worse"
    assert rg.verdict("isolation_accuracy", 0.6, 0.4, 0.15) == "worse"
    assert rg.verdict("polish_pos_err_rms_mm", 0.05, 0.2, 0.05) == "worse"
    # a rate whose baseline is at or below its tolerance cannot fail: not gated
    assert rg.verdict("detection_rate_by_link[3]", 0.25, 0.0, 0.25) == "not gated"
    # no detection any more: no delay to measure is a regression, not a pass
    assert rg.verdict("delay_median_ms", 96.0, float("nan"), 60.0) == "worse"
    assert rg.verdict("detection_rate_by_link[3]", float("nan"), 0.5, 0.25) == "not gated"


def test_compare_table_lists_every_gated_metric():
    base = {"detection_rate": 0.5, "isolation_accuracy": 0.4, "delay_median_ms": 96.0, "delay_p95_ms": 700.0,
            "false_alarms_per_hour": 0.0, "polish_pos_err_rms_mm": 0.06,
            "detection_rate_by_link": {"3": 0.2, "4": 0.6}}
    now = dict(base, detection_rate=0.75, delay_median_ms=340.0, detection_rate_by_link={"3": 0.0, "4": 0.2})
    rows = {r["metric"]: r for r in rg.compare_table(now, base)}
    assert rows["detection_rate"]["verdict"] == "better"
    assert rows["delay_median_ms"]["verdict"] == "worse"
    assert rows["detection_rate_by_link[4]"]["verdict"] == "worse"
    assert rows["detection_rate_by_link[3]"]["verdict"] == "not gated"
    assert rows["isolation_accuracy"]["verdict"] == "ok"
    bad = rg.compare(now, base)
    assert len(bad) == 2 and bad[0].startswith("delay_median_ms: 340 ms against baseline 96 ms")
    txt = rg.format_table(rg.compare_table(now, base))
    assert txt.splitlines()[0].split() == ["metric", "baseline", "now", "tolerance", "verdict"]
    assert "WORSE" in txt and "BETTER" in txt
    # false-alarm time (a fraction, no grace): gated once the baseline has it
    def fat(now, old):
        old_m = base if old is None else dict(base, false_alarm_time=old)
        rows = rg.compare_table(dict(base, false_alarm_time=now), old_m)
        return {r["metric"]: r for r in rows}["false_alarm_time"], rows
    assert fat(0.09, 0.07)[0]["verdict"] == "worse"                 # +0.02 > 0.005
    assert fat(0.073, 0.07)[0]["verdict"] == "ok"
    assert fat(0.5, None)[0]["verdict"] == "not gated"              # an older baseline without it
    assert "%" in rg.format_table(fat(0.09, 0.07)[1])


def test_packaged_baseline_can_fail_on_every_overall_metric(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)                       # not the repository root
    base = rg.load_baseline()
    assert base["scenario_set"] == rg.DEFAULT_SET     # the command of the module docstring made it
    assert not [k for k in rg.MUST_GATE if k in rg.ungateable(base)]
    for k in rg.MUST_GATE:
        assert base["metrics"].get(k) is not None, k
    # what it gates per class, it can fail on
    rows = rg.compare_table(base["metrics"], base["metrics"], base["tolerance"])
    gated = [r for r in rows if r["verdict"] != "not gated"]
    assert all(not r["higher_is_better"] or r["baseline"] > r["tolerance"] for r in gated)
    assert {r["metric"] for r in gated} >= set(rg.MUST_GATE)


def test_baseline_errors_are_one_line(tmp_path):
    with pytest.raises(rg.BaselineError, match="no such file"):
        rg.load_baseline(tmp_path / "nope.json")
    (tmp_path / "g.json").write_text(json.dumps({"G": 3.6}))
    with pytest.raises(rg.BaselineError, match="not a regression baseline"):
        rg.load_baseline(tmp_path / "g.json")


def test_th_scale_override_scales_every_threshold():
    base = rg.load_baseline()
    g0 = rg.gains_to_check(base)
    g3 = rg.gains_to_check(base, override="th_scale=3")
    np.testing.assert_allclose(g3["th_on"], 3 * np.asarray(g0["th_on"]))
    np.testing.assert_allclose(g3["norm_on"], 3 * g0["norm_on"])


# ------------------------------------------------------------------ the command
@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """``urhrc regress`` in-process from a temporary folder: baseline gains, G halved, thresholds x3."""
    import os

    from urhrc.commands.regress import main_regress
    cwd = os.getcwd()
    os.chdir(tmp_path_factory.mktemp("elsewhere"))
    out = {}
    try:
        for name, extra in (("baseline", []), ("half_G", ["--set", "G=1.8"]), ("th_x3", ["--set", "th_scale=3"])):
            import contextlib
            import io
            buf = io.StringIO()
            with contextlib.redirect_stdout(buf):
                rc = main_regress(["--quiet", "--json"] + extra)
            text = buf.getvalue()
            rows, _ = json.JSONDecoder().raw_decode(text)       # the rows, then the verdict lines
            out[name] = (rc, {r["metric"]: r for r in rows}, text)
    finally:
        os.chdir(cwd)
    return out


@pytest.mark.slow
def test_regress_passes_on_the_baseline_gains(runs):
    rc, rows, text = runs["baseline"]
    assert rc == 0, text
    assert "no regression" in text
    worse = [k for k, r in rows.items() if r["verdict"] == "worse"]
    assert not worse


@pytest.mark.slow
def test_regress_fails_with_halved_G(runs):
    rc, rows, text = runs["half_G"]
    assert rc == 1, text
    assert "REGRESSION" in text
    d = rows["delay_median_ms"]
    assert d["now"] > d["baseline"] + d["tolerance"], d       # G halved: the residual's lag doubles


@pytest.mark.slow
def test_regress_fails_with_thresholds_x3(runs):
    rc, rows, text = runs["th_x3"]
    assert rc == 1, text
    r = rows["detection_rate"]
    assert r["verdict"] == "worse" and r["now"] < r["baseline"] - r["tolerance"], r
