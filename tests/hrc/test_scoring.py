"""hrc/scoring: the traceable score (score_row + pool) equals the list one (score_events + pooled),
on random flags and events with the edge cases (a latched flag before an event, an episode lasting
to the end, events without a link, padding)."""
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from urhrc.hrc import scoring as sc

pytestmark = pytest.mark.usefixtures("x64")


def _case(rng, N, T):
    t = np.cumsum(rng.uniform(0.008, 0.012, N)) + 100.0
    c = np.zeros(N, bool)
    for _ in range(rng.integers(1, 6)):
        a = rng.integers(0, N - 5)
        c[a:a + rng.integers(3, 60)] = True
    if rng.random() < 0.5:
        c[-10:] = True                                                  # lasts to the end
    link = np.where(c, rng.integers(1, 7, N), 0)
    evs = []
    for _ in range(rng.integers(0, 4)):
        a = float(rng.uniform(t[0], t[-1] - 0.3))
        evs.append({"t_start": a, "t_end": a + float(rng.uniform(0.05, 0.5)),
                    "link": int(rng.integers(1, 7)) if rng.random() < 0.7 else None})
    return t, c, link, evs


def test_traceable_score_equals_score_events():
    rng = np.random.default_rng(0)
    T, E = 400, 4
    rows, ref = [], []
    for _ in range(12):
        N = int(rng.integers(100, T + 1))
        t, c, link, evs = _case(rng, N, T)
        ref.append(sc.score_events(t, c, link, evs))
        pad = T - N
        tt = np.concatenate([t, t[-1] + 0.01 * np.arange(1, pad + 1)])
        m = len(evs)
        rows.append(dict(t=tt, mask=np.arange(T) < N, c=np.concatenate([c, np.ones(pad, bool)]),   # padding ignored
                         lk=np.concatenate([link, np.full(pad, 6)]),
                         a=np.array([e["t_start"] for e in evs] + [0.0] * (E - m)),
                         b=np.array([e["t_end"] for e in evs] + [0.0] * (E - m)),
                         el=np.array([e["link"] or 0 for e in evs] + [0] * (E - m)), ev=np.arange(E) < m))
    st = {k: jnp.asarray(np.stack([r[k] for r in rows])) for k in rows[0]}
    per = jax.jit(jax.vmap(sc.score_row))(st["t"], st["mask"], st["c"], st["lk"], st["a"], st["b"], st["el"], st["ev"])
    for i, s in enumerate(ref):
        assert per.false_alarm_time[i] == pytest.approx(s["false_alarm_time_s"], abs=1e-12)
        assert per.time_without_event[i] == pytest.approx(s["time_without_event_s"], abs=1e-12)
        assert int(per.false_episodes[i]) == s["false_episodes"]
        assert per.contact_time[i] / per.time[i] == pytest.approx(s["contact_fraction"], abs=1e-12)
        assert per.event_time[i] == pytest.approx(s["event_time_s"], abs=1e-12)
        assert per.event_contact_time[i] == pytest.approx(s["event_contact_time_s"], abs=1e-12)
        d = np.array([np.nan if x is None else x for x in s["delays_s"]])
        got = np.asarray(per.delays[i, :len(d)])
        assert np.array_equal(np.isnan(got), np.isnan(d)) and np.allclose(got[~np.isnan(d)], d[~np.isnan(d)])
        assert [int(x) if x is not None else 0 for x in s["isolated_links"]] == list(np.asarray(per.links[i, :len(d)]))
    pl, P = sc.pooled(ref), sc.pool(per)
    assert pl["n_events"] > 5 and 0 < pl["detections"] < pl["n_events"] and pl["false_episodes"] > 0   # not vacuous
    assert int(P.n_events) == pl["n_events"] and int(P.detections) == pl["detections"]
    assert float(P.false_alarm_fraction) == pytest.approx(pl["false_alarm_fraction"], abs=1e-12)
    assert int(P.false_episodes) == pl["false_episodes"]
    assert float(P.delay_median_s) == pytest.approx(pl["delay_median_s"], abs=1e-12)
    assert float(P.delay_p95_s) == pytest.approx(pl["delay_p95_s"], abs=1e-12)
    assert float(P.isolation_accuracy) == pytest.approx(pl["isolation_accuracy"], abs=1e-12)
    assert 0 < pl["coverage"] < 1 and float(P.coverage) == pytest.approx(pl["coverage"], abs=1e-12)


def test_coverage_is_the_flagged_share_of_the_contact():
    """Analytic: 100 Hz, one push over [1, 2) s flagged over [1.2, 1.45) and [1.6, 1.85) (the flag
    drops for 0.15 s inside it): coverage 0.5 with one detection (delay 0.2 s); no event: None."""
    t = np.arange(0.0, 3.0, 0.01)
    c = ((t >= 1.2 - 1e-9) & (t < 1.45 - 1e-9)) | ((t >= 1.6 - 1e-9) & (t < 1.85 - 1e-9))
    m = sc.score_events(t, c, np.where(c, 3, 0), [{"t_start": 1.0, "t_end": 2.0}])
    assert m["detections"] == 1 and m["delays_s"][0] == pytest.approx(0.2)
    assert m["coverage"] == pytest.approx(0.5, abs=1e-9) and m["event_time_s"] == pytest.approx(1.0, abs=1e-9)
    assert sc.score_events(t, c, np.where(c, 3, 0), [])["coverage"] is None
