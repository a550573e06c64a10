"""eq. (23)'s value at rest (urhrc.identify.rest): the per-joint choice on synthetic data with a planted truth."""
import numpy as np
import pytest

from urhrc.identify.filtering import Prepared
from urhrc.identify.rest import CHOICES, fit_rest, friction_profile
from urhrc.identify.workflow import MOVING, REST, predict
from urhrc.model.dynamics import eq23
from urhrc.model.robot import Friction
from urhrc.model.store import resolve_model

TRUE = dict(a=np.full(6, 1.0), b=np.full(6, -1.0), S=np.full(6, 2.0), alpha=np.full(6, 50.0))


def _runs(robot, nu_true, held, seed=0):
    """3 recordings (12 s, 50 Hz): rest 2 s, a sinusoidal motion of every joint, rest 2 s. The
    current is the rigid body plus eq. (23) with ``nu_true`` while moving; at rest eq. (23)'s
    value at 0 plus ``held[k]`` (the torque the joint was left holding in run k) plus noise."""
    rng = np.random.default_rng(seed)
    t = np.arange(600) / 50.0
    out = []
    for k in range(3):
        w = 2 * np.pi / 4.0
        on = (t >= 2) & (t <= 10)
        amp = 0.4 + 0.1 * np.arange(6) + 0.05 * k
        qd = np.where(on[:, None], amp * np.sin(w * (t[:, None] - 2)), 0.0)
        qdd = np.where(on[:, None], amp * w * np.cos(w * (t[:, None] - 2)), 0.0)
        q = 0.3 + np.cumsum(qd, 0) / 50.0
        rigid = predict(robot.replace(friction=Friction.zeros(6)), Prepared(t, q, qd, qdd, 0 * q, 0 * q))
        f = eq23(TRUE["a"], TRUE["b"], TRUE["S"], TRUE["alpha"], nu_true, qd, xp=np)
        f = f + np.where(np.abs(qd) < REST, held[k], 0.0)
        i = rigid + f + 0.01 * rng.standard_normal(q.shape)
        out.append(Prepared(t, q, qd, qdd, i, i))
    return out


@pytest.fixture(scope="module")
def nominal():
    return resolve_model("ur10e")


def test_profile_recovers_planted_friction():
    rng = np.random.default_rng(1)
    qd = rng.uniform(-1, 1, 4000)
    e = eq23(0.7, -0.4, 1.5, 40.0, 0.0, qd, xp=np) + 0.005 * rng.standard_normal(qd.size)
    a, b, S = friction_profile([e], [qd], 40.0, [0.0])
    np.testing.assert_allclose([a[0], b[0], S[0]], [0.7, -0.4, 1.5], atol=0.02)


def test_centre_chosen_where_the_joints_hold_the_band_centre(nominal):
    """Planted truth: symmetric transition (nu = 0) and held torques scattered around the band's
    centre b + S/2 = 0; the model to correct carries nu = 0.02 rad/s (0.46 A at rest)."""
    held = np.array([[0.1], [-0.1], [0.05]]) * np.ones((1, 6))
    runs = _runs(nominal, np.zeros(6), held)
    given = nominal.replace(friction=Friction(nu=np.full(6, 0.02), **{k: v.copy() for k, v in TRUE.items()}))
    rf = fit_rest(given, runs, memory=False)
    assert all(c != "fitted" for c in rf.choice), rf.choice
    fr = rf.robot.friction
    at_rest = eq23(*(np.asarray(getattr(fr, k)) for k in ("a", "b", "S", "alpha", "nu")), 0.0, xp=np)
    np.testing.assert_allclose(at_rest, 0.0, atol=0.1)           # the planted mean held torque: 0.017 A
    np.testing.assert_allclose(fr.a, 1.0, atol=0.05)
    np.testing.assert_allclose(fr.S, 2.0, atol=0.1)
    # the left-out slow/rest score falls; the moving one does not rise
    c = [CHOICES.index(x) for x in rf.choice]
    assert np.all(rf.score[c, range(6)] < 0.3 * rf.score[0])
    assert np.all(rf.moving[c, range(6)] <= 1.02 * rf.moving[0])


def test_fitted_kept_where_the_rest_value_is_where_eq23_puts_it(nominal):
    """Planted truth: the joints hold eq. (23)'s own value at rest (nu = 0.02): nothing to change."""
    nu = np.full(6, 0.02)
    held = np.array([[0.02], [-0.02], [0.0]]) * np.ones((1, 6))
    runs = _runs(nominal, nu, held, seed=2)
    given = nominal.replace(friction=Friction(nu=nu.copy(), **{k: v.copy() for k, v in TRUE.items()}))
    rf = fit_rest(given, runs, memory=False)
    assert rf.choice == ("fitted",) * 6
    np.testing.assert_allclose(np.asarray(rf.robot.friction.nu), nu)


def test_cli_stage_says_what_it_chose(nominal):
    """``urhrc identify --rest-value auto``'s stage: the chosen model and one line per the choice;
    with one run, no transfer check: eq. (23) as fitted, said so."""
    from urhrc.identify.rest import rest_stage

    class Prog:
        def __init__(self):
            self.lines = []

        def stage(self, msg):
            self.lines.append(msg)

        info = stage
    held = np.array([[0.1], [-0.1], [0.05]]) * np.ones((1, 6))
    runs = _runs(nominal, np.zeros(6), held, seed=3)
    given = nominal.replace(friction=Friction(nu=np.full(6, 0.02), **{k: v.copy() for k, v in TRUE.items()}))
    prog, rec = Prog(), {}
    got = rest_stage(given, runs, prog, rec, memory=False)
    assert rec["rest"].choice == tuple(rec["rest"].choice) and "fitted" not in rec["rest"].choice
    assert np.all(np.abs(np.asarray(got.friction.nu)) < 0.005)
    assert "J1 " in prog.lines[-1] and "->" in prog.lines[-1]
    prog, rec = Prog(), {}
    got = rest_stage(given, runs[:1], prog, rec, memory=False)
    np.testing.assert_allclose(np.asarray(got.friction.nu), 0.02)
    assert "no transfer check" in prog.lines[-1]


def test_only_stops_after_a_recorded_motion_judge_the_choice(nominal):
    """Planted truth: after their recorded motion the joints hold the band's centre (0 A); before
    it (the first 2 s of each run) and through two runs where nothing moves they hold 0.46 A, what
    a motion nobody recorded left them with, which is also what the given model (nu = 0.02) predicts
    at rest. Judged on the stops whose history is in the file, the centre is chosen; judged on every
    rest sample (as before), ``"rest"`` was chosen on every joint, at the unrecorded value."""
    held = np.array([[0.1], [-0.1], [0.05]]) * np.ones((1, 6))
    runs = _runs(nominal, np.zeros(6), held, seed=4)
    still = []
    rng = np.random.default_rng(5)
    for k, p in enumerate(runs):
        early = p.t < 2.0
        p.current[early] += 0.46 - held[k]
        z = np.zeros_like(p.q)
        q = p.q[:1] + z
        rigid = predict(nominal.replace(friction=Friction.zeros(6)), Prepared(p.t, q, z, z, z, z))
        i = rigid + 0.46 + 0.01 * rng.standard_normal(q.shape)
        still.append(Prepared(p.t, q, z, z, i, i))
    given = nominal.replace(friction=Friction(nu=np.full(6, 0.02), **{k: v.copy() for k, v in TRUE.items()}))
    rf = fit_rest(given, runs + still[:2], memory=False)
    assert all(c in ("centre", "centre-refit") for c in rf.choice), rf.choice
    fr = rf.robot.friction
    at_rest = eq23(*(np.asarray(getattr(fr, k)) for k in ("a", "b", "S", "alpha", "nu")), 0.0, xp=np)
    np.testing.assert_allclose(at_rest, 0.0, atol=0.1)


def test_moved_before_restarts_with_each_run_of_a_concatenation():
    from urhrc.identify.workflow import moved_before
    moving = np.array([[0, 1], [1, 0], [0, 0], [0, 0], [1, 0], [0, 0]], bool)
    got = moved_before(moving, segments=[0, 3])
    np.testing.assert_array_equal(got, [[0, 1], [1, 1], [1, 1], [0, 0], [1, 0], [1, 0]])


def test_rest_after_motion_is_scored_apart_from_the_rest_held_before_it(nominal):
    """Planted truth: the model's own current plus a held offset of 0.4 A at rest before the
    motion and 0.1 A at rest after it: ``rest`` is their RMS (0.292 A), ``rest_after_motion`` 0.1 A."""
    from urhrc import io
    from urhrc.identify.full import EXCITATION_FILTER
    from urhrc.identify.workflow import regime_errors
    t = np.arange(1200) / 100.0
    w = 2 * np.pi / 6.0
    on = (t >= 3) & (t <= 9)
    amp = 0.3 + 0.05 * np.arange(6)
    qd = np.where(on[:, None], amp * np.sin(w * (t[:, None] - 3)), 0.0)
    qdd = np.where(on[:, None], amp * w * np.cos(w * (t[:, None] - 3)), 0.0)
    q = 0.2 + np.r_[np.zeros((1, 6)), np.cumsum(0.5 * (qd[1:] + qd[:-1]), 0) / 100.0]
    i = predict(nominal, Prepared(t, q, qd, qdd, 0 * q, 0 * q), memory=False)
    i = i + np.where(t[:, None] < 3, 0.4, np.where(t[:, None] > 9, 0.1, 0.0))
    ds = io.Dataset(t=t, q=q, qd=qd, current=i, robot="ur10e")
    err = regime_errors(ds, {"m": nominal}, EXCITATION_FILTER)
    assert min(err["n"]["rest_after_motion"]) > 250 and min(err["n"]["rest"]) > 550
    np.testing.assert_allclose(err["m"]["rest_after_motion"], 0.1, atol=0.01)
    np.testing.assert_allclose(err["m"]["rest"], np.sqrt((0.4 ** 2 + 0.1 ** 2) / 2), atol=0.02)
