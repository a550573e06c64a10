"""The plant's model-error processes (urhrc.sim.errors) and their fit (urhrc.sim.match).

* planted truth: residual streams made by the processes themselves with known parameters (plus a
  white base), the fitter recovers them;
* the plant: the motor carries the processes' torque (the residual sees +tau_err), MuJoCo C = MJX;
* the default truth has no processes (Truth.errors None): existing plants are unchanged.
"""
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from urhrc.model.catalog import ur10e
from urhrc.sim import Plant, quiet, rollout
from urhrc.sim import errors as E
from urhrc.sim import match
from urhrc.sim.truth import Truth, paper_truth, ur10e_real_truth

pytestmark = pytest.mark.usefixtures("x64")

PLANTED = {"rest_std": [0.8, 0.7, 0.2, 0.2, 0.15, 0.13], "rest_tau": [0.5] * 6,
           "settle_std": [0.8, 0.7, 0.2, 0.2, 0.15, 0.13], "settle_time": [1.0] * 6,
           "move_std0": [1.0, 1.0, 0.5, 0.3, 0.3, 0.2], "move_std1": [4.0, 3.0, 2.0, 1.0, 1.0, 0.5],
           "move_tau": [0.3] * 6, "hold_std": [4.0, 3.5, 1.3, 0.6, 1.0, 0.6], "hold_tau": [0.5] * 6,
           "release_on": [1e9] * 6, "release_offset": [0.0] * 6, "release_tau": [1.0] * 6,
           "rebound_max": [0.0] * 6, "rebound_tau": [0.1] * 6}


def _profile(cycles=25, h=0.01):
    """rest 10 s, slow 4 s (0.05 rad/s), moving 4 s (0.6 rad/s), sign alternating per cycle."""
    seg = []
    for c in range(cycles):
        s = 1.0 if c % 2 else -1.0
        seg += [np.zeros((int(10 / h), 6)), np.full((int(4 / h), 6), 0.05 * s), np.full((int(4 / h), 6), 0.6 * s)]
    qd = np.concatenate(seg)
    return np.arange(len(qd)) * h, qd


def _planted_residual(params, qd, h, seed):
    err = E.ModelErrors.from_table(params, seed=seed)
    qd = jnp.asarray(qd)
    s0 = E.init(err, qd[0] + 1e-3 * seed, qd[0], jnp.full(6, 1e3))

    def f(s, v):
        tau, s = E.step(err, s, v, jnp.zeros(6), jnp.full(6, 1e3), h)
        return s, tau
    _, tau = jax.lax.scan(f, s0, qd)
    return np.asarray(tau)


@pytest.mark.slow
def test_fit_recovers_planted_processes():
    """Known parameters -> residual (processes + a white base of 0.1 N m) -> residual_stats -> fit:
    the wander at rest and the error at the moving speed (0.6 rad/s) within 20 %, the correlation
    times within 50 % (two lags of one 450-s stream), the held level within 25 %. Not claimed: intercept and slope apart (the slow
    runs also hold the held level relaxing into motion: intercept up to +50 %, slope down to -35 %)."""
    t, qd = _profile()
    rng = np.random.default_rng(0)
    r = _planted_residual(PLANTED, qd, 0.01, seed=3) + 0.1 * rng.standard_normal(qd.shape)
    base = 0.1 * rng.standard_normal(qd.shape)
    real = match.residual_stats([{"t": t, "qd": qd, "r": r}])
    b = match.residual_stats([{"t": t, "qd": qd, "r": base}])
    assert real["levels"]["n"] >= 24
    p = match.fit(real, b)
    for f, tol in (("rest_std", 0.2), ("rest_tau", 0.5), ("move_tau", 0.5), ("hold_std", 0.25)):
        np.testing.assert_allclose(p[f], PLANTED[f], rtol=tol, err_msg=f)
    at = lambda d: np.asarray(d["move_std0"]) + 0.6 * np.asarray(d["move_std1"])  # noqa: E731
    np.testing.assert_allclose(at(p), at(PLANTED), rtol=0.2)


def test_fit_of_the_base_alone_is_zero():
    """A 'real' residual that is the base itself (another draw, 0.3 N m white) leaves the processes
    at most a third of it."""
    t, qd = _profile(cycles=6)
    rng = np.random.default_rng(1)
    a = match.residual_stats([{"t": t, "qd": qd, "r": 0.3 * rng.standard_normal(qd.shape)}])
    b = match.residual_stats([{"t": t, "qd": qd, "r": 0.3 * rng.standard_normal(qd.shape)}])
    p = match.fit(a, b)
    assert max(p["rest_std"]) < 0.1 and max(p["move_std0"]) < 0.1 and max(p["hold_std"]) < 0.15


def test_bad_table_names_the_field():
    bad = dict(PLANTED, rest_tau=[0.5] * 5)
    with pytest.raises(ValueError, match="'rest_tau' must be 6 finite numbers"):
        E.ModelErrors.from_table(bad)
    with pytest.raises(ValueError, match="has no 'hold_std'"):
        E.ModelErrors.from_table({k: v for k, v in PLANTED.items() if k != "hold_std"})


def test_default_truths_have_no_processes():
    assert Truth(robot=ur10e()).errors is None and paper_truth().errors is None
    assert ur10e_real_truth(0).errors is None
    a, b = ur10e_real_truth(3), ur10e_real_truth(3, matched=True)
    np.testing.assert_array_equal(a.robot.drive_gain, b.robot.drive_gain)      # the same draws otherwise
    np.testing.assert_array_equal(a.robot.friction.S, b.robot.friction.S)
    np.testing.assert_array_equal(a.sensors.ft_bias, b.sensors.ft_bias)
    assert b.errors is not None and len(b.robot.effects) == 0


@pytest.fixture(scope="module")
def matched_pair(x64):
    truth = ur10e_real_truth(0, matched=True)
    e = truth.errors                          # slow processes only: the servo cannot hold a torque faster than it
    truth = truth.replace(errors=e.replace(rest_tau=np.maximum(e.rest_tau, 0.5), hold_tau=np.maximum(e.hold_tau, 0.5)))
    q0 = np.array([[0.3, -1.2, 1.4, -1.7, -1.6, 0.2]])
    scen = quiet(q0, 1.0, seed=0)
    on = rollout(Plant(ur10e(), truth=truth), scen, None, 0.002, decimation=5, backend="mujoco")
    off = rollout(Plant(ur10e(), truth=truth.replace(errors=None)), scen, None, 0.002, decimation=5,
                  backend="mujoco")
    return truth, scen, on, off


@pytest.mark.slow          # two MuJoCo C rollouts with and without the processes (~17 s of CPU)
def test_the_motor_carries_the_process_torque_and_friction_holds_it(matched_pair):
    """Holding a pose, static friction holds the processes' torque (within the band K S / 2): the
    motor current carries it, K (i_with - i_without) is not small (RMS > 0.5 N m on some joint,
    its held level and wander), while the joints do not move (positions within 1e-6 rad and speeds within 1e-5
    rad/s of the run without them: a real arm at rest reports qd = 0) and nothing of it acts on
    the joints (the plant's physical effect torque is 0)."""
    truth, _, on, off = matched_pair
    K = np.asarray(truth.robot.drive_gain)
    d = K * (np.asarray(on.state.current) - np.asarray(off.state.current))[0, 20:]
    assert np.sqrt(np.mean(d ** 2, 0)).max() > 0.5            # joint 1's held level and wander
    band = 0.5 * K * np.abs(np.asarray(truth.robot.friction.S))
    assert np.all(np.abs(d) <= band + 1e-9)
    np.testing.assert_allclose(np.asarray(on.state.q), np.asarray(off.state.q), atol=1e-6)
    np.testing.assert_allclose(np.asarray(on.state.qd), np.asarray(off.state.qd), atol=1e-5)
    np.testing.assert_allclose(np.asarray(on.state.tau_effects)[0, 20:], 0.0, atol=1e-12)


# MJX = MuJoCo C with the processes present: tests/sim/test_plant.py::test_mjx_matches_mujoco_c


