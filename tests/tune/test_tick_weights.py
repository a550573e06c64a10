"""The surrogate's tick weights, now computed on the device (urhrc.tune.objective.tick_weights),
against the host definition they replace: busy = within a contact episode or ``grace`` ticks after
its end (urhrc.tune.metrics.busy_mask), free = not busy and past the first 0.1 s."""
from types import SimpleNamespace

import numpy as np

from urhrc.sim.scenarios import HOLD
from urhrc.tune import objective as ob
from urhrc.tune.metrics import busy_mask


def test_device_weights_equal_host_definition():
    rng = np.random.default_rng(3)
    B, T, rate, grace, floor = 7, 400, 100.0, 0.5, 1.5
    contact = np.zeros((B, T), bool)
    for b in range(B):                                   # a few episodes per row, one touching the end
        for s in rng.integers(0, T - 5, 3):
            contact[b, s:s + rng.integers(1, 60)] = True
    contact[0, -3:] = True
    tau_c = rng.normal(0, 2.0, (B, T, 6)) * contact[..., None]
    link = rng.integers(0, 7, (B, T)).astype(np.int32)
    motion = np.where(np.arange(B) % 2 == 0, HOLD, HOLD + 1)
    prob = SimpleNamespace(tau_floor=floor, rate=rate)
    traces = SimpleNamespace(labels=SimpleNamespace(contact=contact, tau_c=tau_c, link=link))
    w = ob.tick_weights(prob, traces, SimpleNamespace(motion=motion), grace)

    g = int(round(grace * rate))
    free = ~busy_mask(contact, g)
    free[:, : int(round(0.1 * rate)) + 1] = False
    det = contact & (np.abs(tau_c).max(-1) > floor)
    hold = (motion == HOLD)[:, None]
    np.testing.assert_array_equal(np.asarray(w.free), free)
    np.testing.assert_array_equal(np.asarray(w.det), det)
    np.testing.assert_array_equal(np.asarray(w.push), det & hold)
    np.testing.assert_array_equal(np.asarray(w.still), free & hold)
    np.testing.assert_array_equal(np.asarray(w.link), link)
    assert free.sum() > 0 and (~free).sum() > contact.sum()     # the grace window is exercised
