"""Tuning that transfers (issue 15 item 3): the UR10e-like truth, the identified step, the F/T tare.

* ``ur10e_real_truth`` draws around the committed table: spread 0 gives the table exactly; over
  many seeds the log-ratios of the drawn drive gains / memory friction to the table have mean ~0
  and the table's standard deviation (a chi-square bound), and the sensors are the measured ones.
* ``problem(plant="ur10e-real")``: the step's model is what ``urhrc identify`` found on simulated
  runs of the plant: its drive gains differ from the truth's by an identification error (not 0,
  less than 30 % on joints 1-5 with the test's short runs); they are those of the model folder
  ``urhrc identify`` wrote, and not the truth's table either.
* The F/T bias is tared: the step's bias after ``init`` is the tare reading minus the tool weight
  the step believes; it matches the plant's hidden bias to within the F/T noise but not exactly,
  and the problem's calibration holds no bias.
"""
from __future__ import annotations

import numpy as np
import pytest

from urhrc.sim.truth import ur10e_real_truth
from urhrc.sim.ur10e_real_table import UR10E_REAL


def test_spread_zero_is_the_table():
    t = ur10e_real_truth(seed=3, spread=0.0)
    np.testing.assert_allclose(t.robot.drive_gain, UR10E_REAL["drive_gain"], rtol=1e-12)
    for k in ("a", "b", "S", "alpha", "nu"):
        np.testing.assert_allclose(getattr(t.robot.friction, k), UR10E_REAL["friction"][k], rtol=1e-12)
    mem = {e.joint + 1: e for e in t.robot.effects}
    assert sorted(mem) == sorted(int(j) for j in UR10E_REAL["memory_friction"])
    for j, p in UR10E_REAL["memory_friction"].items():
        for k in ("fh", "delta", "alpha"):
            assert float(mem[int(j)].params[k]) == pytest.approx(p[k], rel=1e-6)
    np.testing.assert_allclose(t.sensors.current_std, UR10E_REAL["noise"]["current_std"], rtol=1e-12)
    np.testing.assert_allclose(t.sensors.q_std, UR10E_REAL["noise"]["q_std"], rtol=1e-12)
    assert float(t.sensors.current_lsb) == UR10E_REAL["noise"]["current_lsb"]
    assert t.robot.name == "ur10e"


def test_draws_scatter_around_the_table():
    N = 200
    sp = UR10E_REAL["spread"]
    logK = np.array([np.log(np.asarray(ur10e_real_truth(seed=s).robot.drive_gain) / UR10E_REAL["drive_gain"])
                     for s in range(N)])
    fh = np.array([[float(e.params["fh"]) for e in ur10e_real_truth(seed=s).robot.effects] for s in range(N)])
    logfh = np.log(fh / np.array([p["fh"] for _, p in sorted(UR10E_REAL["memory_friction"].items())]))
    for x, sd in ((logK, sp["drive_gain"]), (logfh, sp["fh"])):
        # mean within 4 standard errors, std within the 99.9 % chi-square band for N = 200 (~ +-17 %)
        assert np.all(np.abs(x.mean(0)) < 4 * sd / np.sqrt(N)), x.mean(0)
        assert np.all(np.abs(x.std(0) / sd - 1) < 0.17), x.std(0) / sd
    # spread scales it; different seeds differ
    a, b = ur10e_real_truth(seed=1, spread=2.0), ur10e_real_truth(seed=1, spread=1.0)
    np.testing.assert_allclose(np.log(a.robot.drive_gain / np.asarray(UR10E_REAL["drive_gain"])),
                               2 * np.log(b.robot.drive_gain / np.asarray(UR10E_REAL["drive_gain"])), rtol=1e-9)
    with pytest.raises(ValueError, match="spread"):
        ur10e_real_truth(seed=0, spread=-1.0)


@pytest.fixture(scope="module")
def ident_dir(tmp_path_factory):
    return tmp_path_factory.mktemp("ident")


@pytest.fixture(scope="module")
def prob(ident_dir):
    from urhrc.tune import objective as ob
    d = ident_dir
    # a small identification (one 8 s excitation run each way, few LM iterations): the test checks
    # where the step's model comes from, not how good it is
    return ob.problem(rate=100.0, plant="ur10e-real", truth_seed=5, ident_dir=str(d),
                      ident={"duration": 8.0, "iters": 6, "stride": 4})


@pytest.mark.slow
def test_identified_model_is_not_the_truth(prob, ident_dir):
    K_m = np.asarray(prob.model.drive_gain, float)
    K_t = np.asarray(prob.truth.robot.drive_gain, float)
    rel = np.abs(K_m / K_t - 1)
    # identified (6 LM iterations on 8 s runs): close on joints 1-5 (joint 6, the least excited, is
    # off by up to ~60 % in runs this short) ...
    assert np.all(rel[:5] < 0.3), rel
    assert np.all(rel > 1e-4), rel                  # ... but not handed over
    assert not np.allclose(K_m, UR10E_REAL["drive_gain"], rtol=1e-4)
    import glob
    from urhrc.model.store import load_model
    (folder,) = glob.glob(str(ident_dir / "*" / "model"))
    np.testing.assert_allclose(np.asarray(load_model(folder).drive_gain), K_m, rtol=1e-12)
    fm, ft = prob.model.friction, prob.truth.robot.friction
    assert not np.allclose(np.asarray(fm.S), np.asarray(ft.S), rtol=1e-4)
    # the plant simulates the drawn truth with its memory friction; the step's model is a ur10e
    assert [e.kind for e in prob.plant.truth.robot.effects] == ["memory_friction"] * 4
    assert prob.model.name == "ur10e"


@pytest.mark.slow
def test_ft_bias_is_tared(prob):
    import jax.numpy as jnp
    from urhrc.hrc import ft as ftm
    from urhrc.model.kinematics import flange_pose
    assert np.allclose(np.asarray(prob.step.params.ft.bias), 0.0)        # nothing handed over
    q0 = jnp.asarray([0.3, -1.4, 1.2, -1.3, -1.5, 0.2])
    import jax
    w0 = jax.jit(prob.tare)(q0)
    st = jax.jit(lambda q, w: prob.step.init(q, jnp.zeros(6), wrench=w))(q0, w0)
    Rs = (flange_pose(prob.model, q0) @ jnp.asarray(prob.model.sensor))[:3, :3]
    expect = np.asarray(w0) - np.asarray(ftm.tool_wrench(prob.model, Rs, prob.step.params.ft))
    np.testing.assert_allclose(np.asarray(st.ft_bias), expect, atol=1e-5)
    true_bias = np.asarray(prob.truth.sensors.ft_bias)
    sd = np.array([0.1] * 3 + [0.005] * 3)
    err = np.abs(np.asarray(st.ft_bias) - true_bias)
    assert np.all(err < 5 * sd), err                 # the tare finds the hidden bias ...
    assert np.any(err > 1e-6), err                   # ... from a noisy reading
    # the closed loop's controller tares on the same reading at each row's q0 (no rollout needed)
    from urhrc import sim
    from urhrc.tune import objective as ob
    from urhrc.tune.gains import paper_gains
    scen = sim.scenarios(jax.random.key(0), n=2, duration=0.3)
    gs = ob.with_gains(prob, scen, paper_gains())
    st = jax.jit(jax.vmap(lambda s, q, qd: prob.controller(s).init(q, qd)))(gs, jnp.asarray(scen.q0),
                                                                           jnp.asarray(scen.qd0))
    for b in range(2):
        q = jnp.asarray(scen.q0[b])
        Rs0 = (flange_pose(prob.model, q) @ jnp.asarray(prob.model.sensor))[:3, :3]
        np.testing.assert_allclose(np.asarray(st.ft_bias[b]), np.asarray(prob.tare(q))
                                   - np.asarray(ftm.tool_wrench(prob.model, Rs0, prob.step.params.ft)), atol=1e-4)
