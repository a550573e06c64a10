"""The ``sim`` backend's plant: a MuJoCo C UR10 with a stiff UR-like servo, and a scripted operator.

Moved from the HRC tests' harness (``tests/hrc_harness.py``) into the library so that
``urhrc run`` works with no robot. :class:`Harness` simulates the "real" UR10 of
:func:`urhrc.sim.truth.paper_truth`:

* rigid body from ``build_mjmodel(truth robot + tool payload)``, physics step ``dt / substeps``;
* a stiff joint velocity servo like the UR's ``speedj``: the command is integrated into a
  position reference and tracked by computed torque,
  ``tau = M (kq (q_ref - q) + kv (qd_cmd - qd)) + C qd + g + tau_f(qd)``, clipped to ``tau_max``;
* friction of eq. (23) acting on the joints (``qfrc_applied = -tau_f(qd)``);
* external wrenches at points on links 1..6 or on the tool (link 0), through ``mj_applyFT``;
* an F/T model (quasi-static): the environment wrench on the tool plus the tool weight,
  about the sensor origin, in sensor axes, plus bias and noise;
* currents ``i = tau / K`` (mean over the cycle) plus noise and quantisation; noisy q, qd.

:class:`Fig14` scripts the operator of the paper's Fig. 14 (polishing the held part,
pushing the forearm). (``urhrc.sim.Plant`` has a softer velocity-only servo, under which a
35 N polishing force moves the flange by centimetres; this plant keeps the UR's stiffness.)

Units: m, rad, s, N, N m, A.
"""
from __future__ import annotations

from dataclasses import dataclass

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from ..hrc.types import Measurement
from ..model.kinematics import flange_pose, linear_jacobian
from ..model.mujoco_model import build_mjmodel
from ..sim.truth import paper_truth

#: the paper's desired end-effector position (Section 5) [m]
PAPER_PD = np.array([-0.07, 0.89, 0.31])
#: a non-singular UR10 pose used as the IK seed [rad]
SEED_Q = np.array([-1.68, -1.2, 1.5, -1.9, -1.57, 0.0])


@dataclass
class Contact:
    """An external wrench: ``link`` 1..6 (point in DH frame ``link``) or 0 (tool; point in the flange frame).

    ``force`` (3,) [N] and ``moment`` (3,) [N m] in world axes.
    """

    link: int
    point: np.ndarray
    force: np.ndarray
    moment: np.ndarray | None = None


def plant_robot(truth=None):
    """The true rigid body with the tool as payload (what MuJoCo simulates)."""
    truth = paper_truth() if truth is None else truth
    return truth.robot.with_payload(truth.tool.mass, truth.tool.com)


def ik_position(robot, p_d, q0=SEED_Q, iters=50):
    """A few damped least-squares iterations on the flange position only (3 of 6 DOF)."""
    q = jnp.asarray(q0, float)
    for _ in range(iters):
        p = flange_pose(robot, q)[:3, 3]
        e = jnp.asarray(p_d) - p
        J = linear_jacobian(robot, q)
        q = q + J.T @ jnp.linalg.solve(J @ J.T + 1e-6 * jnp.eye(3), e)
    return np.asarray(q)


class Harness:
    """MuJoCo C plant with a UR-like velocity servo, an F/T sensor and noisy measurements."""

    def __init__(self, truth=None, dt=0.002, substeps=2, servo_w=100.0, noise=1.0, seed=0, bias=True):
        self.truth = paper_truth(noise=noise) if truth is None else truth
        self.robot = plant_robot(self.truth)
        self.dt, self.substeps = float(dt), int(substeps)
        self.m = build_mjmodel(self.robot, timestep=self.dt / self.substeps, integrator="implicitfast")
        self.d = mujoco.MjData(self.m)
        self.kq, self.kv = servo_w ** 2, 2.0 * servo_w
        self.noise = float(noise)
        self.rng = np.random.default_rng(seed)
        s = self.truth.sensors
        self.bias = np.asarray(s.ft_bias, float) if bias else np.zeros(6)
        self.K = np.asarray(self.truth.robot.drive_gain, float)
        self.tau_max = np.asarray(self.robot.tau_max, float)
        f = self.truth.robot.friction
        self._fp = [np.asarray(x, float) for x in (f.a, f.b, f.S, f.alpha, f.nu)]
        self.site_ft = mujoco.mj_name2id(self.m, mujoco.mjtObj.mjOBJ_SITE, "ft_sensor")
        self.site_fl = mujoco.mj_name2id(self.m, mujoco.mjtObj.mjOBJ_SITE, "flange")
        self.site_dh = [mujoco.mj_name2id(self.m, mujoco.mjtObj.mjOBJ_SITE, f"dh{i}") for i in range(1, 7)]
        self.body = [mujoco.mj_name2id(self.m, mujoco.mjtObj.mjOBJ_BODY, f"link{i}") for i in range(1, 7)]
        self.tool_mass = float(np.asarray(self.truth.tool.mass))
        self.tool_com = np.asarray(self.truth.tool.com, float)
        self.g = np.asarray(self.robot.gravity, float)
        self._M = np.zeros((6, 6))

    def _fric(self, qd):
        a, b, S, al, nu = self._fp          # eq. (23), in current units, times K
        return self.K * ((a * qd + b) + S / (1.0 + np.exp(-al * (qd + nu))))

    # -- state -----------------------------------------------------------------------------
    def reset(self, q0, t0=0.0):
        """Rest at ``q0`` (6,) [rad]; returns the first :class:`Measurement` (at ``t0``)."""
        mujoco.mj_resetData(self.m, self.d)
        self.d.qpos[:] = q0
        self.d.qvel[:] = 0.0
        self.q_ref = np.array(q0, float)
        self.t = float(t0)
        mujoco.mj_forward(self.m, self.d)
        self._tau = self._servo(np.zeros(6))
        return self._measure(self._tau, [])

    @property
    def q(self):
        return self.d.qpos.copy()

    def site_pose(self, sid):
        return self.d.site_xpos[sid].copy(), self.d.site_xmat[sid].reshape(3, 3).copy()

    def flange(self):
        """Flange position (3,) [m] and rotation (3, 3) (true, noise-free)."""
        return self.site_pose(self.site_fl)

    def point_world(self, link, point):
        """World position (3,) of a point in DH frame ``link`` (1..6) or the flange frame (0)."""
        p, R = self.site_pose(self.site_fl if link == 0 else self.site_dh[link - 1])
        return p + R @ np.asarray(point, float)

    # -- one control cycle -----------------------------------------------------------------
    def _servo(self, qd_cmd):
        d = self.d
        mujoco.mj_fullM(self.m, d, self._M)
        a = self.kq * (self.q_ref - d.qpos) + self.kv * (qd_cmd - d.qvel)
        tau = self._M @ a + d.qfrc_bias + self._fric(d.qvel)
        return np.clip(tau, -self.tau_max, self.tau_max)

    def _apply(self, contacts):
        qf = np.zeros(6)
        for c in contacts:
            body = self.body[5] if c.link == 0 else self.body[c.link - 1]
            pw = self.point_world(c.link, c.point)
            mom = np.zeros(3) if c.moment is None else np.asarray(c.moment, float)
            mujoco.mj_applyFT(self.m, self.d, np.asarray(c.force, float), mom, pw, body, qf)
        return qf

    def step(self, qd_cmd, contacts=()):
        """Apply ``qd_cmd`` (6,) [rad/s] for one cycle with external ``contacts``; return the next Measurement."""
        qd_cmd = np.asarray(qd_cmd, float)
        contacts = list(contacts)
        taus = []
        h = self.dt / self.substeps
        for _ in range(self.substeps):
            self.q_ref = self.q_ref + qd_cmd * h
            mujoco.mj_step1(self.m, self.d)
            tau = self._servo(qd_cmd)
            self.d.ctrl[:] = tau
            self.d.qfrc_applied[:] = -self._fric(self.d.qvel) + self._apply(contacts)
            mujoco.mj_step2(self.m, self.d)
            taus.append(tau)
        self.t += self.dt
        mujoco.mj_forward(self.m, self.d)
        return self._measure(np.mean(taus, 0), [c for c in contacts if c.link == 0])

    def ft_wrench(self, tool_contacts):
        """Noise-free F/T reading without bias (6,) sensor frame [N, N m]."""
        ps, Rs = self.site_pose(self.site_ft)
        pf, Rf = self.flange()
        c_w = pf + Rf @ self.tool_com
        wg = self.tool_mass * self.g
        f = wg.copy()
        m = np.cross(c_w - ps, wg)
        for c in tool_contacts:
            pw = self.point_world(0, c.point)
            f = f + c.force
            m = m + np.cross(pw - ps, c.force) + (0 if c.moment is None else np.asarray(c.moment, float))
        return np.concatenate([Rs.T @ f, Rs.T @ m])

    def _measure(self, tau, tool_contacts):
        s, rng, k = self.truth.sensors, self.rng, self.noise
        cur = tau / self.K + rng.normal(0, 1, 6) * np.asarray(s.current_std) * (k > 0)
        lsb = float(np.asarray(s.current_lsb))
        if lsb > 0:
            cur = np.round(cur / lsb) * lsb
        q = self.d.qpos + rng.normal(0, 1, 6) * np.asarray(s.q_std) * (k > 0)
        qd = self.d.qvel + rng.normal(0, 1, 6) * np.asarray(s.qd_std) * (k > 0)
        w = self.ft_wrench(tool_contacts) + self.bias
        if k > 0:
            w = w + np.concatenate([rng.normal(0, float(np.asarray(s.ft_force_std)), 3),
                                    rng.normal(0, float(np.asarray(s.ft_torque_std)), 3)])
        return Measurement(t=np.asarray(self.t), q=q.copy(), qd=qd.copy(), current=cur, wrench=w,
                           wrench_valid=np.asarray(True))

    def tare_samples(self, k=20):
        """``k`` raw F/T readings (k, 6) at the current pose, nothing touching the tool."""
        s = self.truth.sensors
        w = self.ft_wrench([]) + self.bias
        sd = np.r_[np.full(3, float(np.asarray(s.ft_force_std))), np.full(3, float(np.asarray(s.ft_torque_std)))]
        return w + self.rng.normal(0, 1, (k, 6)) * sd * (self.noise > 0)


def contact_torque(h: "Harness", contact: Contact):
    """``J_c^T F_c`` (6,) [N m] of a :class:`Contact` at the plant's current state (MuJoCo's ``mj_jac``)."""
    jp, jr = np.zeros((3, 6)), np.zeros((3, 6))
    body = h.body[5] if contact.link == 0 else h.body[contact.link - 1]
    mujoco.mj_jac(h.m, h.d, jp, jr, h.point_world(contact.link, contact.point), body)
    mom = np.zeros(3) if contact.moment is None else np.asarray(contact.moment, float)
    return jp.T @ np.asarray(contact.force, float) + jr.T @ mom


# -- scenarios of the paper's Fig. 14 ------------------------------------------------------------

def smooth_window(t, t0, t1, ramp=0.4):
    """0 outside [t0, t1], 1 inside, raised-cosine ramps of ``ramp`` [s] at both ends."""
    if t <= t0 or t >= t1:
        return 0.0
    a = min(1.0, (t - t0) / ramp, (t1 - t) / ramp)
    return 0.5 - 0.5 * np.cos(np.pi * a)


#: polishing tool point in the flange frame [m] (the part, 12 cm out of the flange)
TOOL_POINT = np.array([0.0, 0.0, 0.12])
#: the push point on the forearm (link 3), DH frame 3 [m]: mid-forearm
PUSH_POINT = np.array([0.28, 0.0, 0.0])


class Fig14:
    """External forces of the paper's Fig. 14 phases.

    ``polish``: list of (t0, t1) [s] with a polishing force on the part (normal 20 +- 12 N at
    1.5 Hz plus an 8 N tangential stroke, |f| <= 35 N; a 0.3 N m twist), world axes fixed at
    the start pose. ``push``: list of (t0, t1) with the operator's hand on link 3 at
    :data:`PUSH_POINT`: a spring-like hand pushing along ``push_dir`` up to ``push_force`` [N]
    until the point has moved ``travel`` [m] (then the force fades: the operator stops).
    """

    def __init__(self, polish=((4.0, 8.0),), push=((10.0, 15.0),), push_dir=(0.0, 0.0, -1.0),
                 push_force=40.0, travel=0.15, k_hand=600.0, link=3, point=PUSH_POINT,
                 normal=(0.0, -1.0, 0.0), max_force=35.0):
        self.polish, self.push = list(polish), list(push)
        self.push_dir = np.asarray(push_dir, float) / np.linalg.norm(push_dir)
        self.push_force, self.travel, self.k_hand = push_force, travel, k_hand
        self.link, self.point = link, np.asarray(point, float)
        self.normal = np.asarray(normal, float) / np.linalg.norm(normal)
        t = np.cross(self.normal, [0.0, 0.0, 1.0])
        self.tangent = t / np.linalg.norm(t)
        self.max_force = max_force
        self._anchor = {}

    def polishing_force(self, t):
        w = max(smooth_window(t, a, b) for a, b in self.polish) if self.polish else 0.0
        fn = 20.0 + 12.0 * np.sin(2 * np.pi * 1.5 * t)
        ft = 8.0 * np.cos(2 * np.pi * 1.5 * t)
        return w * (fn * self.normal + ft * self.tangent), w * 0.3 * self.normal

    def contacts(self, t, h: Harness):
        out = []
        f, m = self.polishing_force(t)
        if np.any(f != 0):
            out.append(Contact(0, TOOL_POINT, f, m))
        for k, (a, b) in enumerate(self.push):
            w = smooth_window(t, a, b, ramp=0.3)
            if w > 0:
                pw = h.point_world(self.link, self.point)
                anchor = self._anchor.setdefault(k, pw)
                gap = self.travel - float(self.push_dir @ (pw - anchor))
                mag = w * float(np.clip(self.k_hand * gap, 0.0, self.push_force))
                if mag > 0:
                    out.append(Contact(self.link, self.point, mag * self.push_dir))
        return out


def rotation_angle(R0, R1):
    """Angle [rad] of the rotation R0^T R1."""
    c = (np.trace(R0.T @ R1) - 1.0) / 2.0
    return float(np.arccos(np.clip(c, -1.0, 1.0)))


# -- the ``sim`` backend ---------------------------------------------------------------------------

#: the paper's Fig. 14 session: polishing 4-8 s, push on the body 10-15 s, both 16-22 s
FIG14_PHASES = {"polishing": (4.0, 8.0), "push": (10.0, 15.0), "both": (16.0, 22.0)}


def fig14_session(polish=((4.0, 8.0), (16.0, 22.0)), push=((10.0, 15.0), (16.0, 22.0))) -> Fig14:
    """The scripted operator of the paper's Fig. 14 (times [s])."""
    return Fig14(polish=list(polish), push=list(push), push_dir=(0.0, 0.0, -1.0), push_force=40.0,
                 travel=0.15)


class SimBackend:
    """A MuJoCo-simulated UR10 with a scripted operator (the default ``urhrc run`` backend).

    Args:
      rate: control rate [Hz] (physics at 1 kHz or finer).
      duration: session length [s] (``done`` after it).
      scenario: a :class:`Fig14` (default :func:`fig14_session`) or any object with
        ``contacts(t, harness) -> [Contact]``.
      noise: sensor noise scale (1: the paper's sensors). seed: noise seed.
      q0: start pose (default: flange at the paper's p_d = (-0.07, 0.89, 0.31) m).
      realtime: pace the loop at ``rate`` (default False: as fast as possible).

    Ground truth per cycle is kept in ``history`` (t, p_true, R_true, f_true, tau_c).
    """

    name = "sim"

    def __init__(self, rate: float = 500.0, duration: float = 24.0, scenario=None, noise: float = 1.0,
                 seed: int = 0, q0=None, realtime: bool = False, truth=None, servo_w: float = 150.0):
        self.rate = float(rate)
        dt = 1.0 / self.rate
        sub = max(1, int(round(dt / 0.001)))
        self.h = Harness(truth=truth, dt=dt, substeps=sub, servo_w=servo_w, noise=noise, seed=seed)
        self.duration = float(duration)
        self.scenario = fig14_session() if scenario is None else scenario
        self.q0 = ik_position(self.h.robot, PAPER_PD) if q0 is None else np.asarray(q0, float)
        self.realtime = bool(realtime)
        self.history = {k: [] for k in ("t", "p_true", "R_true", "f_true", "tau_c")}
        self._meas = None
        self.stopped = False

    @property
    def robot(self):
        """The simulated robot (true rigid body with the tool as payload): the default step's model."""
        return self.h.robot

    def default_gains(self) -> dict:
        """Gains for this plant: the paper's, plus the tool behind the F/T sensor."""
        return {"tool_mass": self.h.tool_mass, "tool_com": self.h.tool_com.tolist()}

    def start(self):
        m0 = self.h.reset(self.q0)
        self._tare = self.h.tare_samples(50).mean(0)
        self._meas = self.h.step(np.zeros(6))
        self._record([])
        return m0

    def tare(self):
        return self._tare

    def read(self):
        return self._meas

    def _record(self, cs):
        p, R = self.h.flange()
        H = self.history
        H["t"].append(self.h.t); H["p_true"].append(p); H["R_true"].append(R)
        H["f_true"].append(sum((c.force for c in cs if c.link == 0), np.zeros(3)))
        H["tau_c"].append(sum((contact_torque(self.h, c) for c in cs if c.link > 0), np.zeros(6)))

    def send(self, qd_cmd):
        cs = self.scenario.contacts(self.h.t, self.h)
        self._meas = self.h.step(np.asarray(qd_cmd, float), cs)
        self._record(cs)

    def stop(self, qd_cmd):
        """Simulated robots have no stop of their own: apply the loop's ramp-down command."""
        self.stopped = True
        self.send(qd_cmd)

    def status(self) -> dict:
        return {"protective_stop": False}

    @property
    def done(self) -> bool:
        return self.h.t >= self.duration - 1e-9

    def close(self):
        pass

    def arrays(self) -> dict:
        return {k: np.asarray(v) for k, v in self.history.items()}


def phase_summary(hist: dict, t0: float, t1: float, contact=None, link=None, t_log=None) -> dict:
    """EE position change [mm], orientation change [deg], contact and isolated link over [t0, t1]."""
    t = hist["t"]
    i = (t >= t0) & (t <= t1)
    if not i.any():
        return {}
    k0 = int(np.argmax(i))
    p, R = hist["p_true"], hist["R_true"]
    out = {"dp_mm": 1e3 * float(np.abs(p[i] - p[k0]).max()),
           "rot_deg": float(np.degrees(max(rotation_angle(R[k0], Rk) for Rk in R[i])))}
    if contact is not None:
        j = (t_log >= t0) & (t_log <= t1)
        c = np.asarray(contact)[j].astype(bool)
        out["contact"] = bool(c.any())
        lk = np.asarray(link)[j][c]
        out["link"] = int(np.bincount(lk.astype(int)).argmax()) if lk.size else 0
    return out


def np_sensor_rotation(robot, q):
    """Rotation (3, 3) of the F/T sensor frame in the base frame (numpy DH; for the RTDE backend)."""
    T = np.asarray(robot.base, float)
    dh = np.asarray(robot.dh, float)
    for i in range(dh.shape[0]):
        a, al, d, off = dh[i]
        th = q[i] + off
        ct, st, ca, sa = np.cos(th), np.sin(th), np.cos(al), np.sin(al)
        T = T @ np.array([[ct, -st * ca, st * sa, a * ct], [st, ct * ca, -ct * sa, a * st], [0, sa, ca, d], [0, 0, 0, 1]])
    T = T @ np.asarray(robot.flange, float) @ np.asarray(robot.sensor, float)
    return T[:3, :3]


def simulate(h: Harness, update, state, T, contacts_fn=lambda t, h: [],
             log_info=("r", "contact", "link", "f_e", "p", "reason", "moving")):
    """Closed loop of an in-process step against the plant, for ``T`` [s].

    Args:
      h: the plant (already :meth:`Harness.reset`). update: ``(state, meas) -> (state, cmd,
        info)``, e.g. ``jax.jit(urhrc.hrc.hrc_step(...).update)``. state: its initial state.
      contacts_fn: ``(t, h) -> [Contact]`` the operator at time ``t`` (e.g. ``Fig14.contacts``).
      log_info: keys of ``info`` to record.

    Returns:
      ``(logs, state)``: ``logs`` a dict of arrays over the cycles, ``t`` (T,) [s], ``q`` (T, n)
      [rad], ``p_true`` (T, 3) [m] and ``R_true`` (T, 3, 3) the flange pose, ``cmd`` (T, n)
      [rad/s], ``tau_c`` (T, n) [N m] the true joint torques of body contacts, ``f_true``
      (T, 3) [N] the true force on the tool, and the ``log_info`` entries.
    """
    n = int(round(T / h.dt))
    meas = h.step(np.zeros(6))
    logs = {k: [] for k in ("t", "q", "p_true", "R_true", "cmd", "tau_c", "f_true") + tuple(log_info)}
    for _ in range(n):
        state, cmd_j, info = update(state, meas)
        cmd, sel = jax.device_get((cmd_j, {k: info[k] for k in log_info}))
        cs = contacts_fn(h.t, h)
        tau_c = sum((contact_torque(h, c) for c in cs if c.link > 0), np.zeros(6))
        f_true = sum((c.force for c in cs if c.link == 0), np.zeros(3))
        meas = h.step(cmd, cs)
        p, R = h.flange()
        for k, v in (("t", h.t), ("q", h.q), ("p_true", p), ("R_true", R), ("cmd", cmd), ("tau_c", tau_c),
                     ("f_true", f_true)):
            logs[k].append(v)
        for k in log_info:
            logs[k].append(sel[k])
    return {k: np.asarray(v) for k, v in logs.items()}, state
