"""urhrc.tune.rows.sim_rows: a closed-loop rollout's rows as the exact evaluator scores them, on
planted labels (contact runs of known ticks and links, polishing, holding rows)."""
from types import SimpleNamespace

import numpy as np

from urhrc.sim.scenarios import HOLD
from urhrc.tune.rows import sim_rows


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
