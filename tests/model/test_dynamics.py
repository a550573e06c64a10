"""urhrc.model against pinocchio (same description), identities, URDF import, bad input, float32.

Every jitted function takes the robot as an argument and robots share one name, so each
function compiles once per module (all robots have the same shapes/dtypes).
"""
from __future__ import annotations

import os

import jax
import jax.numpy as jnp
import numpy as np
import pinocchio as pin
import pytest

import urhrc
from urhrc.model import dynamics as D
from urhrc.model import kinematics as K
from urhrc.model.pinocchio_bridge import to_pinocchio
from urhrc.model.robot import RobotDescriptionError, validate
from urhrc.model.urdf import example_robot_data_urdf, from_urdf

N_STATES = 100
TOL = 1e-9
UR10_URDF = example_robot_data_urdf("ur10_robot.urdf")
UR10E_URDF = os.environ.get("URHRC_UR10E_URDF", "/work/shared/data/ur10e-real/ur10e.urdf")


def _rel(a, b):
    a, b = np.asarray(a), np.asarray(b)
    return float(np.abs(a - b).max() / max(np.abs(b).max(), 1.0))


def _se3(xyz, rpy):
    return pin.SE3(pin.rpy.rpyToMatrix(np.asarray(rpy, float)), np.asarray(xyz, float)).homogeneous


def _robots():
    sensor = _se3([0.01, -0.02, 0.045], [0.1, -0.2, 0.3])
    payload = urhrc.ur10().with_payload(4.002, (0.012, -0.03, 0.081),
                                        [[0.011, 0.001, -0.002], [0.001, 0.013, 0.0005], [-0.002, 0.0005, 0.009]])
    payload = payload.replace(armature=np.array([0.4, 0.35, 0.2, 0.05, 0.05, 0.03]),
                              flange=_se3([0.0, 0.0, 0.02], [0.0, 0.0, 0.5]))
    out = {"ur10": urhrc.ur10(), "ur10e": urhrc.ur10e(), "ur10_payload": payload}
    # One shared name (static metadata) so the jitted functions compile once.
    return {k: validate(r.replace(sensor=sensor, name="test")) for k, r in out.items()}


ROBOTS = _robots()


def _states(robot, seed, n=N_STATES):
    rng = np.random.default_rng(seed)
    q = rng.uniform(np.maximum(robot.q_min, -np.pi), np.minimum(robot.q_max, np.pi), (n, robot.n))
    qd = rng.uniform(-1, 1, (n, robot.n)) * robot.qd_max
    qdd = rng.uniform(-1, 1, (n, robot.n)) * robot.qdd_max
    return q, qd, qdd


def _vm(f, n_state_args):
    return jax.jit(jax.vmap(f, in_axes=(None,) + (0,) * n_state_args))


@pytest.fixture(scope="module")
def fns():
    frames = lambda r, q: jnp.concatenate([K.frame_poses(r, q)[1:], K.flange_pose(r, q)[None],
                                           K.sensor_pose(r, q)[None]])
    jacs = lambda r, q: jnp.stack([K.jacobian(r, q, i) for i in range(1, r.n + 1)]
                                  + [K.jacobian(r, q, "flange"), K.jacobian(r, q, "sensor")])
    return dict(
        M=_vm(D.mass_matrix, 1), g=_vm(D.gravity, 1), C=_vm(D.coriolis_matrix, 2),
        CTqd=_vm(D.coriolis_transpose_qd, 2), Cqd=_vm(D.coriolis_qd, 2),
        Mdot=_vm(D.mass_matrix_dot, 2), rnea=_vm(D.inverse_dynamics, 3),
        frames=_vm(frames, 1), jacs=_vm(jacs, 1), terms=_vm(D.dynamics_terms, 2),
        fd=_vm(D.forward_dynamics, 3), currents=_vm(D.motor_currents, 3))


@pytest.fixture(scope="module", params=list(ROBOTS))
def case(request, fns):
    robot = ROBOTS[request.param]
    q, qd, qdd = _states(robot, seed=hash(request.param) % 1000)
    model = to_pinocchio(robot)
    data = model.createData()
    ref = {k: [] for k in ("M", "C", "g", "rnea", "frames", "jacs", "aba")}
    fids = [model.getFrameId(f"dh_{i}") for i in range(1, 7)] + [model.getFrameId("flange"),
                                                                  model.getFrameId("sensor")]
    for s in range(N_STATES):
        M = pin.crba(model, data, q[s])
        ref["M"].append(np.triu(M) + np.triu(M, 1).T)
        ref["C"].append(pin.computeCoriolisMatrix(model, data, q[s], qd[s]).copy())
        ref["g"].append(pin.computeGeneralizedGravity(model, data, q[s]).copy())
        ref["rnea"].append(pin.rnea(model, data, q[s], qd[s], qdd[s]).copy())
        pin.computeJointJacobians(model, data, q[s])
        pin.framesForwardKinematics(model, data, q[s])
        ref["frames"].append(np.stack([data.oMf[f].homogeneous for f in fids]))
        ref["jacs"].append(np.stack([pin.getFrameJacobian(model, data, f, pin.LOCAL_WORLD_ALIGNED)
                                     for f in fids]))
    ref = {k: np.asarray(v) for k, v in ref.items()}
    return dict(name=request.param, robot=robot, q=q, qd=qd, qdd=qdd, model=model, data=data, ref=ref)


def _per_state(a, b):
    return max(_rel(a[s], b[s]) for s in range(len(b)))


@pytest.mark.parametrize("key,fn,args", [
    ("M", "M", 1), ("C", "C", 2), ("g", "g", 1), ("rnea", "rnea", 3), ("frames", "frames", 1),
    ("jacs", "jacs", 1)])
def test_against_pinocchio(case, fns, key, fn, args):
    st = (case["q"], case["qd"], case["qdd"])[:args]
    got = np.asarray(fns[fn](case["robot"], *st))
    assert _per_state(got, case["ref"][key]) < TOL, (case["name"], key)


@pytest.mark.slow
def test_coriolis_transpose_and_terms(case, fns):
    r, q, qd = case["robot"], case["q"], case["qd"]
    CTqd_ref = np.einsum("sji,sj->si", case["ref"]["C"], qd)
    assert _per_state(fns["CTqd"](r, q, qd), CTqd_ref) < TOL
    M, CTqd, g, J = fns["terms"](r, q, qd)
    assert _per_state(M, case["ref"]["M"]) < TOL
    assert _per_state(CTqd, CTqd_ref) < TOL
    assert _per_state(g, case["ref"]["g"]) < TOL
    assert _per_state(J, case["ref"]["jacs"][:, 6]) < TOL
    # unbatched call (no vmap) gives the same
    single = jax.jit(D.dynamics_terms)(r, q[0], qd[0])
    for a, b in zip(single, (M[0], CTqd[0], g[0], J[0])):
        assert _rel(a, b) < 1e-12
    # a constant robot (closed over) takes the scalar closed form with its single-call
    # barriers; with flange_pose=True it also returns the flange pose (pinocchio's oMf)
    one = jax.jit(lambda a, b: D.dynamics_terms(r, a, b, flange_pose=True))
    for s in range(3):
        got = one(q[s], qd[s])
        ref = (case["ref"]["M"][s], CTqd_ref[s], case["ref"]["g"][s], case["ref"]["jacs"][s, 6],
               case["ref"]["frames"][s, 6])
        assert len(got) == 5
        for a, b in zip(got, ref):
            assert _rel(a, b) < TOL


def test_identities(case, fns):
    r, q, qd, qdd = case["robot"], case["q"], case["qd"], case["qdd"]
    C = np.asarray(fns["C"](r, q, qd))
    Mdot = np.asarray(fns["Mdot"](r, q, qd))
    N = Mdot - 2 * C
    assert np.abs(N + np.swapaxes(N, 1, 2)).max() < 1e-9                       # skew-symmetric
    h = np.asarray(fns["rnea"](r, q, qd, np.zeros_like(qdd))) - np.asarray(fns["g"](r, q))
    assert _per_state(np.einsum("sij,sj->si", C, qd), h) < TOL
    assert _per_state(fns["Cqd"](r, q, qd), h) < TOL


@pytest.mark.slow
def test_forward_dynamics_and_currents(case, fns):
    base, q, qd, qdd = case["robot"], case["q"], case["qd"], case["qdd"]
    fr = urhrc.Friction(a=np.array([0.3, 0.25, 0.2, 0.1, 0.1, 0.08]), b=np.array([0.1, -0.2, 0.05, 0.0, 0.02, -0.01]),
                        S=np.array([1.2, 1.0, 0.8, 0.3, 0.3, 0.2]), alpha=np.array([20.0, 15, 30, 10, 10, 10]),
                        nu=np.array([0.01, -0.02, 0.0, 0.03, 0.0, 0.01]))
    r = validate(base.replace(friction=fr))
    Kg = np.asarray(r.drive_gain)
    fric_i = (fr.a * qd + fr.b) + fr.S / (1.0 + np.exp(-fr.alpha * (qd + fr.nu)))      # eq. (23), by hand
    tau = case["ref"]["rnea"] + Kg * fric_i                  # motor torque incl. friction, eq. (1)
    assert _per_state(fns["fd"](r, q, qd, tau), qdd) < 1e-8
    # pinocchio ABA with the friction torque removed
    model, data = case["model"], case["data"]
    aba = np.stack([pin.aba(model, data, q[s], qd[s], tau[s] - Kg * fric_i[s]) for s in range(N_STATES)])
    assert _per_state(aba, qdd) < 1e-8
    # eq. (24): currents = (M qdd + C qd + g) / K + friction
    M, C, g = case["ref"]["M"], case["ref"]["C"], case["ref"]["g"]
    i_ref = (np.einsum("sij,sj->si", M, qdd) + np.einsum("sij,sj->si", C, qd) + g) / Kg + fric_i
    assert _per_state(fns["currents"](r, q, qd, qdd), i_ref) < TOL


def test_point_jacobian_finite_differences():
    r = ROBOTS["ur10_payload"]
    q, _, _ = _states(r, 7, 5)
    pj = jax.jit(K.point_jacobian)
    pp = jax.jit(K.point_position)
    h = 1e-6
    for s in range(5):
        for link in (1, 3, 6):
            pt = jnp.array([0.05, -0.02, 0.1])
            J = np.asarray(pj(r, q[s], link, pt))
            fd = np.stack([(np.asarray(pp(r, q[s] + h * e, link, pt)) - np.asarray(pp(r, q[s] - h * e, link, pt)))
                           / (2 * h) for e in np.eye(6)], 1)
            assert np.abs(J[:3] - fd).max() < 1e-8
            assert np.allclose(J[:, link:], 0.0)


# ------------------------------------------------------------------------------------ URDF

def _compare_models(m0, m1, tip0, tip1, n=50, seed=3):
    d0, d1 = m0.createData(), m1.createData()
    rng = np.random.default_rng(seed)
    f0, f1 = m0.getFrameId(tip0), m1.getFrameId(tip1)
    for _ in range(n):
        q, v, a = rng.uniform(-np.pi, np.pi, 6), rng.uniform(-2, 2, 6), rng.uniform(-5, 5, 6)
        M0, M1 = pin.crba(m0, d0, q).copy(), pin.crba(m1, d1, q).copy()
        assert _rel(np.triu(M1), np.triu(M0)) < TOL
        assert _rel(pin.computeGeneralizedGravity(m1, d1, q), pin.computeGeneralizedGravity(m0, d0, q)) < TOL
        assert _rel(pin.rnea(m1, d1, q, v, a), pin.rnea(m0, d0, q, v, a)) < TOL
        assert _rel(pin.computeCoriolisMatrix(m1, d1, q, v), pin.computeCoriolisMatrix(m0, d0, q, v)) < TOL
        pin.framesForwardKinematics(m0, d0, q)
        pin.framesForwardKinematics(m1, d1, q)
        assert np.abs(d1.oMf[f1].homogeneous - d0.oMf[f0].homogeneous).max() < TOL


@pytest.mark.parametrize("path", [UR10_URDF, UR10E_URDF], ids=["erd-ur10", "ur10e-real"])
def test_from_urdf_matches_urdf_model(path, fns):
    if path is None or not os.path.isfile(path):
        pytest.skip(f"URDF not available: {path}")
    robot = from_urdf(path)
    assert robot.n == 6 and np.all(robot.drive_gain == 1.0) and np.all(robot.friction.a == 0)
    _compare_models(pin.buildModelFromUrdf(path), to_pinocchio(robot), "tool0", "flange")
    # urhrc's own JAX dynamics on the imported robot also agree with the URDF model
    m0 = pin.buildModelFromUrdf(path)
    d0 = m0.createData()
    r = robot.replace(name="test")               # share the compiled functions of fns
    q, qd, qdd = _states(robot, 21)
    tau = np.asarray(fns["rnea"](r, q, qd, qdd))
    M = np.asarray(fns["M"](r, q))
    for s in range(0, N_STATES, 10):
        assert _rel(tau[s], pin.rnea(m0, d0, q[s], qd[s], qdd[s])) < TOL
        Mp = pin.crba(m0, d0, q[s])
        assert _rel(M[s], np.triu(Mp) + np.triu(Mp, 1).T) < TOL
    if "ur10_robot" in path:
        assert np.allclose(np.abs(robot.dh[:, [0, 2]]),
                           np.abs(urhrc.ur10().dh[:, [0, 2]]), atol=1e-12)   # same link lengths


def test_ur10_dh_vs_urdf_tool0():
    """ur10()'s DH flange vs the ROS UR10 URDF's tool0, up to constant frame offsets.

    World: URDF ``base_link`` is DH frame 0 rotated by pi about z; URDF frame ``base`` *is* DH
    frame 0. ``tool0`` differs from DH frame 6 by a constant rotation (no translation).
    """
    if UR10_URDF is None:
        pytest.skip("example-robot-data UR10 URDF not installed")
    m = pin.buildModelFromUrdf(UR10_URDF)
    d = m.createData()
    robot = urhrc.ur10()
    fb, ft, fl = m.getFrameId("base"), m.getFrameId("tool0"), m.getFrameId("base_link")
    fk = jax.jit(K.flange_pose)
    rng = np.random.default_rng(11)
    X = None
    for s in range(N_STATES):
        q = rng.uniform(-np.pi, np.pi, 6) if s else np.zeros(6)
        pin.framesForwardKinematics(m, d, q)
        T_base_tool0 = d.oMf[fb].inverse().homogeneous @ d.oMf[ft].homogeneous
        T6 = np.asarray(fk(robot, q))
        if X is None:
            X = np.linalg.inv(T6) @ T_base_tool0
            assert np.abs(X[:3, 3]).max() < TOL   # URDF rpy uses 3.14159265359
            Rz = np.diag([-1.0, -1.0, 1.0])
            assert np.abs(d.oMf[fl].rotation.T @ d.oMf[fb].rotation - Rz).max() < 1e-9
        assert np.abs(T6 @ X - T_base_tool0).max() < TOL


# ------------------------------------------------------------------------------- bad input

def test_bad_q_shape():
    r = urhrc.ur10()
    with pytest.raises(ValueError, match=r"q has shape \(5,\); expected \(6,\)"):
        D.mass_matrix(r, jnp.zeros(5))
    with pytest.raises(ValueError, match=r"qd has shape \(2, 6\)"):
        D.dynamics_terms(r, jnp.zeros(6), jnp.zeros((2, 6)))


def test_bad_descriptions():
    r = urhrc.ur10()
    with pytest.raises(RobotDescriptionError, match="robot has 6 joints, expected 7"):
        validate(r, n_joints=7)
    with pytest.raises(RobotDescriptionError, match=r"robot.mass has shape \(5,\)"):
        validate(r.replace(mass=np.ones(5)))
    m = np.asarray(r.mass).copy()
    m[2] = np.nan
    with pytest.raises(RobotDescriptionError, match="robot.mass contains non-finite"):
        validate(r.replace(mass=m))
    dh = np.asarray(r.dh).copy()
    dh[1, 0] = np.inf
    with pytest.raises(RobotDescriptionError, match="robot.dh contains non-finite"):
        validate(r.replace(dh=dh))


_URDF_2J = """<?xml version="1.0"?>
<robot name="two">
  <link name="base"/>
  <link name="l1"><inertial><mass value="1"/><origin xyz="0 0 0.1"/>
    <inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial></link>
  <link name="l2"><inertial><mass value="1"/><origin xyz="0.1 0 0"/>
    <inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial></link>
  <joint name="j1" type="revolute"><parent link="base"/><child link="l1"/><axis xyz="0 0 1"/>
    <limit lower="-3" upper="3" effort="10" velocity="1"/></joint>
  <joint name="j2" type="{j2type}"><parent link="l1"/><child link="l2"/><origin xyz="0 0 0.2"/>
    <axis xyz="0 1 0"/><limit lower="-1" upper="1" effort="10" velocity="1"/></joint>
</robot>
"""


@pytest.mark.parametrize("j2type,msg", [("revolute", "found 2 moving joints"),
                                        ("prismatic", "joint 'j2' is prismatic"),
                                        ("continuous", "joint 'j2' is continuous")])
def test_urdf_not_a_6r_arm(tmp_path, j2type, msg):
    f = tmp_path / "two.urdf"
    f.write_text(_URDF_2J.replace("{j2type}", j2type))
    with pytest.raises(RobotDescriptionError, match=msg) as e:
        from_urdf(f)
    assert "not a 6-joint serial revolute arm" in str(e.value)


# ---------------------------------------------------------------------------------- float32

@pytest.mark.slow
def test_float32_jit_vmap_grad(fns):
    r64 = ROBOTS["ur10_payload"]
    r32 = r64.astype(jnp.float32)
    q, qd, qdd = _states(r64, 5)
    q32, qd32, qdd32 = (jnp.asarray(x, jnp.float32) for x in (q, qd, qdd))
    f_id = fns["rnea"]
    out32, out64 = f_id(r32, q32, qd32, qdd32), f_id(r64, q, qd, qdd)
    assert out32.dtype == jnp.float32
    assert _rel(out32, out64) < 1e-4
    t32, t64 = (fns["terms"](r, a, b) for r, a, b in ((r32, q32, qd32), (r64, q, qd)))
    for a, b in zip(t32, t64):
        assert a.dtype == jnp.float32 and _rel(a, b) < 1e-4
    # gradients in float32 vs float64 central differences (padded to the compiled batch size)
    v = qd[0]
    f = lambda r, x: D.kinetic_energy(r, x, v.astype(x.dtype)) + D.gravity(r, x).sum()
    g32 = jax.jit(jax.grad(f, argnums=1))(r32, q32[0])
    h = 1e-6
    X = np.repeat(q[:1], N_STATES, 0)
    X[:12] += np.concatenate([h * np.eye(6), -h * np.eye(6)])
    Ms, gs = np.asarray(fns["M"](r64, X)), np.asarray(fns["g"](r64, X))
    vals = 0.5 * np.einsum("i,sij,j->s", v, Ms, v) + gs.sum(1)
    assert g32.dtype == jnp.float32 and _rel(g32, (vals[:6] - vals[6:12]) / (2 * h)) < 1e-4
    gterms = jax.jit(jax.grad(lambda x: sum(jnp.sum(t) for t in D.dynamics_terms(r32, x, qd32[0]))))
    gt = gterms(q32[0])
    T = fns["terms"](r64, X, np.repeat(qd[:1], N_STATES, 0))
    vals = sum(np.asarray(t).reshape(N_STATES, -1).sum(1) for t in T)
    assert gt.dtype == jnp.float32 and _rel(gt, (vals[:6] - vals[6:12]) / (2 * h)) < 1e-4
    J32 = jax.jit(K.jacobian)(r32, q32[0])
    assert J32.dtype == jnp.float32 and _rel(J32, K.jacobian(r64, q[0])) < 1e-4


# ---------------------------------------------------------------------------------- closed forms

@pytest.mark.slow
def test_closed_forms_differentiate_wrt_robot_and_params(fns):
    """grad w.r.t. a traced robot's inertials and w.r.t. params= against central differences."""
    r = ROBOTS["ur10_payload"]
    q, qd, qdd = (x[0] for x in _states(r, 11, 1))

    def f(mass, params=None):
        rr = r.replace(mass=mass)
        return (jnp.sum(D.mass_matrix(rr, q, params) ** 2) + jnp.sum(D.coriolis_matrix(rr, q, qd, params))
                + jnp.sum(D.gravity(rr, q, params)) + jnp.sum(D.inverse_dynamics(rr, q, qd, qdd, params)))
    m0 = jnp.asarray(r.mass)
    pi = D.link_params(r)
    g, gp = jax.jit(jax.grad(f, argnums=(0, 1)))(m0, pi)
    h = 1e-6
    dm = np.concatenate([h * np.eye(6), -h * np.eye(6)])
    dp = np.zeros((2, 6, 10))
    dp[0, 2, 3], dp[1, 2, 3] = h, -h
    vals = jax.jit(jax.vmap(f))(m0 + np.concatenate([dm, np.zeros((2, 6))]),
                                pi + np.concatenate([np.zeros((12, 6, 10)), dp]))
    assert _rel(g, (vals[:6] - vals[6:12]) / (2 * h)) < 1e-6
    assert abs(float(gp[2, 3]) - float(vals[12] - vals[13]) / (2 * h)) < 1e-5 * max(1.0, abs(float(gp[2, 3])))


def test_gravity_jacobian_and_rigid_effects():
    r = ROBOTS["ur10"]
    q = _states(r, 12, 1)[0][0]
    G = D.gravity_jacobian(r, q)
    assert G.shape == (6, 3) and _rel(G @ np.asarray(r.gravity), D.gravity(r, q)) < 1e-12
    # a tilt effect turns gravity, an armature effect adds to diag(M), a payload effect is a payload
    from urhrc.model import effects as fx
    tilt = r.with_effects(fx.make("tilt", rx=0.1, ry=-0.05))
    g_rot = fx.tilt_rotation(0.1, -0.05) @ np.asarray(r.gravity)
    assert _rel(D.gravity(tilt, q), D.gravity(r.replace(gravity=np.asarray(g_rot)), q)) < 1e-12
    arm = r.with_effects(fx.make("armature", joint=2, Ia=0.7))
    assert _rel(D.mass_matrix(arm, q) - D.mass_matrix(r, q), np.diag([0, 0, 0.7, 0, 0, 0])) < 1e-12
    pl = urhrc.ur10().with_payload(3.0, (0.01, 0.02, 0.03))
    pe = D.payload_params(pl)
    eff = r.with_effects(fx.make("payload", **dict(zip(fx.PAYLOAD_PARAMS, np.asarray(pe)))))
    qd = _states(r, 13, 1)[1][0]
    assert _rel(D.inverse_dynamics(eff, q, qd, qd), D.inverse_dynamics(pl.replace(name="test", sensor=r.sensor), q, qd, qd)) < 1e-12
