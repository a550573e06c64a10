"""A paced loop (``urhrc run --realtime``) warms its step up before the clock starts, so the
step's first calls (compile and load, then cold caches) are not cycle overruns (issue 26.7: the
first cycle, 911 ms, counted and the loop stopped itself with "repeated cycle overruns").

Planted ground truth on a fake clock: a step whose first three calls cost 911 ms, 5 ms and 5 ms
(the shape measured on the development VM: 19.5 s under heavy load, then 1.8 and 4.4 ms, then
steady) and 0.1 ms after; the backend costs nothing. At 500 Hz (2 ms, the default of `urhrc run`)
with the default safety (3 consecutive cycles longer than 1.5 periods stop the loop) the loop must
run every cycle; without the warm-up it stopped after 4."""
import numpy as np

import urhrc
from urhrc.hrc.types import Measurement
from urhrc.runtime import safety as sf
from urhrc.runtime.loop import Loop

COSTS = [0.911, 0.005, 0.005]       # [s] the step's first calls; 1e-4 s after


class Clock:
    def __init__(self):
        self.t = 100.0

    def __call__(self):
        return self.t

    def sleep_until(self, t):
        self.t = max(self.t, t)


class FakeStep:
    rate, dt, dtype, sha256, header = 500.0, 1 / 500.0, np.float64, "fake", {}
    robot = urhrc.ur10()
    layout = {"meas_size": 4}

    def __init__(self, clock):
        self.clock, self.calls = clock, 0

    def init(self, q0, qd0, w0, t0):
        return np.zeros(1)

    def pack(self, meas, now=None, out=None):
        return out

    def update(self, state, flat):
        self.clock.t += COSTS[self.calls] if self.calls < len(COSTS) else 1e-4
        self.calls += 1
        return state, np.zeros(3)

    def unpack(self, out):
        return {"qd_cmd": np.zeros(6), "reason": 0}


class FakeRobot:
    name, realtime, rate = "fake", True, 500.0

    def __init__(self, n):
        self.k, self.n = 0, n
        q = np.asarray(urhrc.ur10().q_min) / 2 + np.asarray(urhrc.ur10().q_max) / 2
        self.m = Measurement(t=np.asarray(0.0), q=q, qd=np.zeros(6), current=np.zeros(6), wrench=np.zeros(6),
                             wrench_valid=np.asarray(True))

    def start(self):
        return self.m

    def read(self):
        self.k += 1
        return self.m

    def send(self, cmd):
        pass

    def stop(self, cmd):
        pass

    def close(self):
        pass

    @property
    def done(self):
        return self.k >= self.n


def test_the_first_calls_are_warm_up_not_overruns():
    clock = Clock()
    step = FakeStep(clock)
    loop = Loop(step, FakeRobot(50), rate=500.0, realtime=True, clock=clock, sleep_until=clock.sleep_until,
                prewarm_us=0)
    s = loop.run()
    assert s.stop_reason == sf.OK and s.cycles == 50, (s.stop_text, s.cycles)
    assert s.overruns == 0
    assert max(s.compute_us) < 1000.0                      # no timed cycle paid for the warm-up
    assert step.calls == 50 + 3                            # three discarded warm-up calls, one per cycle after
