"""Identification on synthetic experiments with a planted truth (paper_truth() + noise)."""
import dataclasses

import jax
import numpy as np
import pytest

import urhrc
from urhrc.identify import (IdentificationError, fit_drive_gains, fit_friction_lm, fit_friction_nm,
                            fit_gravity, identify_paper, load_robot, save_robot, static_poses)
from urhrc.sim import recordings as syn
from urhrc.identify.filtering import lowpass
from urhrc.model import gravity_paper as gp
from urhrc.model.catalog import PAPER_DRIVE_GAINS
from urhrc.sim.truth import paper_truth

M_L = 4.002


@pytest.fixture(scope="module")
def truth():
    return paper_truth(seed=0)


@pytest.fixture(scope="module")
def experiments(truth):
    com = syn.PAYLOAD_COM
    return dict(
        static=syn.static_poses_experiment(truth, 500, seed=0),
        static_payload=syn.static_poses_experiment(truth, 500, seed=0, payload=(M_L, com), noise_seed=7),
        joint1=syn.joint1_experiment(truth), joint1_payload=syn.joint1_experiment(truth, payload=(M_L, com)),
        friction=[syn.friction_experiment(truth, j) for j in range(6)])


@pytest.fixture(scope="module")
def result(experiments):
    e = experiments
    return identify_paper(urhrc.ur10(), e["static"], e["static_payload"], M_L, syn.PAYLOAD_COM, None,
                          e["joint1"], e["joint1_payload"], e["friction"], compare_nelder_mead=True)


def test_drive_gains_within_half_percent(result):
    err = result.robot.drive_gain[1:] / PAPER_DRIVE_GAINS[1:] - 1
    assert np.all(np.abs(err) < 0.005), err


def test_k1_within_two_percent(result):
    assert abs(result.k1.K1 / PAPER_DRIVE_GAINS[0] - 1) < 0.02


def test_gravity_coefficients(result, truth):
    with jax.enable_x64(True):
        true = np.asarray(gp.extended_gravity_coefficients(truth.robot))
    g = result.gravity
    z = np.abs(g.coeffs - true) / g.se
    ok = (np.abs(g.coeffs / true - 1) < 0.01) | (z < 2)
    # 30 coefficients: with exact Gaussian errors ~1.4 of them fall beyond 2 se by chance, so
    # all must be within 1 % or 3 se and at least 28/30 within 1 % or 2 se.
    assert np.all((np.abs(g.coeffs / true - 1) < 0.01) | (z < 3)), z
    assert ok.sum() >= 28, (ok.sum(), z)
    assert len(g.coeffs) == 30 and g.labels[0] == "xi_1/K_2"


def test_friction_residual_within_noise(result, truth):
    std = np.asarray(truth.sensors.current_std)
    for j, (qd, r, raw) in enumerate(result.friction_data):
        e = raw - urhrc.identify.friction_model(result.friction.theta[j], qd)
        assert np.sqrt(np.mean(e ** 2)) < 1.2 * std[j], j


def test_lm_reaches_nelder_mead_cost(result):
    assert np.all(result.friction.cost <= result.friction_nm.cost * (1 + 1e-9))


def test_robot_file_round_trip(result, tmp_path):
    f = save_robot(result.robot, tmp_path / "ur10_identified", provenance={"x": 1})
    r2 = load_robot(tmp_path / "ur10_identified")
    for a, b in zip(jax.tree_util.tree_leaves(result.robot), jax.tree_util.tree_leaves(r2)):
        assert np.array_equal(np.asarray(a), np.asarray(b))
    assert r2.name == result.robot.name
    txt = f.read_text().replace('"name": "ur10"', '"name": "ur10x"')
    f.write_text(txt)
    with pytest.raises(ValueError, match="sha256"):
        load_robot(f)


def test_identified_model_predicts_validation(result, truth):
    ds = syn.sinusoid_experiment(truth, duration=40.0)
    from urhrc.identify.filtering import prepare
    from urhrc.identify.paper import predict_currents
    p = prepare(ds)
    e_id = np.sqrt(np.mean((predict_currents(result.robot, p.q, p.qd, p.qdd) - p.current_raw) ** 2, 0))
    e_nom = np.sqrt(np.mean((predict_currents(urhrc.ur10(), p.q, p.qd, p.qdd, friction=False)
                             - p.current_raw) ** 2, 0))
    assert np.all(e_id < 2.0 * np.asarray(truth.sensors.current_std)), e_id
    assert np.all(e_id[1:] < e_nom[1:])


# ------------------------------------------------------------------ bad input
def test_too_few_poses(truth):
    ds = syn.static_poses_experiment(truth, 8, seed=1, samples_per_pose=1)
    with pytest.raises(IdentificationError, match="only 8 static poses"):
        fit_gravity(urhrc.ur10(), *static_poses(ds))


def test_degenerate_poses(truth):
    ds = syn.static_poses_experiment(truth, 60, seed=1, samples_per_pose=1)
    q, i = static_poses(ds)
    q[:, 1:] = q[0, 1:]          # only joint 1 varies: gravity cannot be told apart
    with pytest.raises(IdentificationError, match="rank-deficient"):
        fit_gravity(urhrc.ur10(), q, i)


def test_payload_twin_mismatch(experiments):
    e = experiments
    other = syn.static_poses_experiment(paper_truth(), 500, seed=3, payload=(M_L, syn.PAYLOAD_COM))
    with pytest.raises(IdentificationError, match="does not match its unloaded twin"):
        identify_paper(urhrc.ur10(), e["static"], other, M_L, syn.PAYLOAD_COM)


def test_payload_not_felt(truth, experiments):
    nom = urhrc.ur10()
    g0 = fit_gravity(nom, *static_poses(experiments["static"]))
    g1 = fit_gravity(nom, *static_poses(syn.static_poses_experiment(truth, 500, seed=0, noise_seed=9)))
    with pytest.raises(IdentificationError, match="do not show"):
        fit_drive_gains(nom, g0, g1, M_L, syn.PAYLOAD_COM)


def test_file_from_other_robot(experiments):
    ds = dataclasses.replace(experiments["static"], robot="ur10e")
    with pytest.raises(IdentificationError, match="recorded on robot 'ur10e'"):
        identify_paper(urhrc.ur10(), ds)


def test_gains_need_scale(truth):
    from urhrc.identify import identify_full
    ds = syn.sinusoid_experiment(truth, duration=20.0)
    with pytest.raises(IdentificationError, match="up to a common scale"):
        identify_full(urhrc.ur10(), [ds])


# ------------------------------------------------------------------ pieces
def test_rnea_batch_matches_pinocchio():
    # the batched Newton-Euler used throughout identification, with a payload and rotor inertias
    pin = pytest.importorskip("pinocchio")
    from urhrc.model.evaluate import rigid_torque
    from urhrc.model.pinocchio_bridge import to_pinocchio
    r = urhrc.ur10().with_payload(M_L, syn.PAYLOAD_COM, np.diag([0.01, 0.02, 0.015]))
    r = r.replace(armature=np.array([0.4, 0.35, 0.2, 0.05, 0.05, 0.03]))
    rng = np.random.default_rng(3)
    q, qd, qdd = (rng.uniform(-3, 3, (40, 6)) for _ in range(3))
    model = to_pinocchio(r)
    data = model.createData()
    ref = np.stack([pin.rnea(model, data, *x) for x in zip(q, qd, qdd)])
    got = rigid_torque(r, q, qd, qdd)
    assert np.abs(got - ref).max() <= 1e-9 * max(np.abs(ref).max(), 1.0)


def test_lowpass_is_zero_phase():
    fs = 125.0
    t = np.arange(5000) / fs
    x = np.sin(2 * np.pi * 0.2 * t)
    y = lowpass(x + 0.01 * np.random.default_rng(0).normal(size=t.size), fs, 1.0, 4)
    assert np.max(np.abs(y - x)[200:-200]) < 0.01


def test_lm_vs_nm_direct():
    rng = np.random.default_rng(1)
    qd = np.concatenate([rng.uniform(-1, 1, 3000), rng.normal(0, 0.02, 500)])
    th = np.array([0.8, -0.4, 0.9, 40.0, 0.003])
    r = urhrc.identify.friction_model(th, qd) + rng.normal(0, 0.05, qd.size)
    lm = fit_friction_lm([qd] * 2, [r] * 2)
    nm = fit_friction_nm([qd] * 2, [r] * 2)
    assert np.all(lm.cost[:2] <= nm.cost[:2] * (1 + 1e-9))
    assert np.all(np.isnan(lm.cost[2:]))          # joints without data
    assert np.allclose(lm.theta[0, :3], th[:3], atol=0.05)


@pytest.mark.slow
def test_full_identification(truth):
    from urhrc.identify import Experiment, identify_full
    from urhrc.identify.excitation import FourierTrajectory
    # multi-sine on all joints (5 harmonics of 0.05 Hz, velocity amplitudes up to 0.3 rad/s
    # per harmonic). NB: with weaker excitation (position amplitudes a/w, small qdd) the LM
    # from the nominal start did not converge within 80 iterations (K_4 off by 78 %).
    rng = np.random.default_rng(5)
    w = 2 * np.pi * 0.05 * np.arange(1, 6)
    A = rng.uniform(-0.3, 0.3, (6, 5))
    traj = FourierTrajectory(np.array([0, -1.57, 0, -1.57, 0, 0]), A, np.zeros((6, 5)), 0.05)
    t = np.arange(int(40 * 125)) / 125.0
    q, qd, qdd = traj.sample(t)
    e0 = syn.record(truth, t, q, qd, qdd, seed=1)
    e1 = syn.record(truth, t, q, qd, qdd, (M_L, syn.PAYLOAD_COM), seed=2)
    # payload COM given: before the per-joint friction pre-fit (the default start) the sigmoid's
    # steepness ran off to a step from the S = 0 start and the fit stalled at 1.6-3.1x the noise
    r = identify_full(urhrc.ur10(), [Experiment(e0), Experiment(e1, True)], payload_mass=M_L,
                      payload_com=syn.PAYLOAD_COM, stride=4, iters=60)
    assert np.all(np.abs(r.K / PAPER_DRIVE_GAINS - 1) < 0.05), r.K
    assert np.all(r.rms < 1.5 * np.asarray(truth.sensors.current_std)), r.rms
    assert np.all(r.robot.mass > 0)
    ev = np.linalg.eigvalsh(np.asarray(r.robot.inertia))
    assert np.all(ev > 0) and np.all(ev[:, 0] + ev[:, 1] >= ev[:, 2] - 1e-12)
    assert 0 < r.base["rank"] < 60 and np.isfinite(r.base["cond"])
    assert np.all(np.isfinite(r.K_se)) and np.all(r.K_se > 0)


@pytest.mark.slow
def test_excitation_design_improves_conditioning():
    from urhrc.identify import design_excitation, trajectory_condition
    from urhrc.identify.excitation import FourierTrajectory
    nom = urhrc.ur10()
    tr = design_excitation(nom, n_harmonics=3, steps=40, n_samples=40, seed=0)
    x0 = np.random.default_rng(0).normal(scale=0.1, size=(2, 6, 3))
    start = FourierTrajectory(tr.q0, x0[0], x0[1], tr.f0)
    assert trajectory_condition(nom, tr, 60) < trajectory_condition(nom, start, 60)
    q, qd, qdd = tr.sample(np.linspace(0, 10, 500))
    assert np.all(np.abs(qd) <= np.asarray(nom.qd_max) * 1.01)
    assert np.all(np.abs(qdd) <= np.asarray(nom.qdd_max) * 1.01)


@pytest.mark.slow
def test_cli(tmp_path, truth):
    from urhrc import io
    from urhrc.commands.identify import main_identify
    com = syn.PAYLOAD_COM
    st = syn.static_poses_experiment(truth, 200, seed=0, samples_per_pose=5)
    stl = syn.static_poses_experiment(truth, 200, seed=0, samples_per_pose=5, payload=(M_L, com), noise_seed=3)
    paths = {}
    for k, d in {"poses": st, "poses_4kg": stl, "j1": syn.joint1_experiment(truth, duration=30),
                 "j1_4kg": syn.joint1_experiment(truth, (M_L, com), duration=30),
                 "sinus": syn.sinusoid_experiment(truth, duration=30),
                 **{f"joint_{j + 1}": syn.friction_experiment(truth, j, n_samples=3000) for j in range(6)}}.items():
        paths[k] = str(io.save(d, tmp_path / f"{k}.npz"))
    out = tmp_path / "ur10_identified"
    rc = main_identify(["--static", paths["poses"], "--static-payload", paths["poses_4kg"],
                        "--payload-mass", str(M_L), "--payload-com", *map(str, com),
                        "--joint1", paths["j1"], "--joint1-payload", paths["j1_4kg"],
                        "--friction", str(tmp_path / "joint_*.npz"), "--validate", paths["sinus"],
                        "--out", str(out)])
    assert rc == 0
    r = urhrc.identify.load_robot(out)
    assert np.all(np.abs(r.drive_gain / PAPER_DRIVE_GAINS - 1) < 0.02)
    assert (out / "report.md").exists() and (out / "summary.json").exists()
    assert (out / "fig8_friction.png").exists() and (out / "fig9_sinus.png").exists()
    rc = main_identify(["--static", paths["j1"], "--out", str(tmp_path / "bad")])
    assert rc == 2
