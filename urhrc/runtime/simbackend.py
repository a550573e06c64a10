"""The ``sim`` backend: the library's plant, :class:`urhrc.sim.Plant`, under a scripted operator.

There is one plant. :class:`PlantDriver` steps a :class:`~urhrc.sim.Plant` (MuJoCo C,
:class:`~urhrc.sim.csim.CSim`'s ``reset`` / ``step``) once per control period and
turns a scenario's :class:`Contact` list into the plant's loads (``ext_force`` on a link,
``ee_wrench`` at :data:`TOOL_POINT` on the held part). Everything physical comes from the plant:
the rigid body of ``truth.loaded_robot()``, the UR-like servo, friction of eq. (23) and the true
robot's effects, the motor currents, and the F/T reading (polishing wrench + tool weight +
``truth.sensors.ft_bias`` + noise, sensor frame). This module only scripts the operator and
reports:

* :class:`Fig14` scripts the paper's Fig. 14 (polishing the held part, pushing the forearm);
* :class:`SimBackend` is the ``urhrc run`` backend (start/tare/read/send/stop/status/done/close);
* :func:`simulate` runs an in-process step in closed loop against a :class:`PlantDriver`;
* :func:`phase_summary`, :func:`rotation_angle` report a session.

Units: m, rad, s, N, N m, A.
"""
from __future__ import annotations

from dataclasses import dataclass
from functools import partial

import jax
import jax.numpy as jnp
import numpy as np

from ..model.kinematics import contact_torque, dh_transform, flange_pose, linear_jacobian
from ..sim.plant import Plant
from ..sim.csim import CSim
from ..sim.truth import paper_truth

#: the contact torque of one ``Contact`` per control period, compiled once per link dtype and
#: moment kind (eager it was ~0.1 s a call: 60 JAX operations dispatched one by one)
_contact_torque_jit = jax.jit(contact_torque)

#: the paper's desired end-effector position (Section 5) [m]
PAPER_PD = np.array([-0.07, 0.89, 0.31])
#: a non-singular UR10 pose used as the IK seed [rad]
SEED_Q = np.array([-1.68, -1.2, 1.5, -1.9, -1.57, 0.0])
#: polishing tool point in the flange frame [m] (the part, 12 cm out of the flange)
TOOL_POINT = np.array([0.0, 0.0, 0.12])
#: the push point on the forearm (link 3), DH frame 3 [m]: mid-forearm
PUSH_POINT = np.array([0.28, 0.0, 0.0])


@dataclass
class Contact:
    """An external wrench: ``link`` 1..6 (point in DH frame ``link``) or 0 (the held part; point in the flange frame).

    ``force`` (3,) [N] and ``moment`` (3,) [N m] in world axes (a moment only on the part, link 0).
    """

    link: int
    point: np.ndarray
    force: np.ndarray
    moment: np.ndarray | None = None


def plant_robot(truth=None):
    """The rigid body the plant simulates: ``truth.loaded_robot()`` (the tool merged into the payload)."""
    return (paper_truth() if truth is None else truth).loaded_robot()


@partial(jax.jit, static_argnames="iters")
def _ik_position(robot, p_d, q0, iters):
    def body(_, q):
        e = p_d - flange_pose(robot, q)[:3, 3]
        J = linear_jacobian(robot, q)
        return q + J.T @ jnp.linalg.solve(J @ J.T + 1e-6 * jnp.eye(3, dtype=q.dtype), e)
    return jax.lax.fori_loop(0, iters, body, q0)


def ik_position(robot, p_d, q0=SEED_Q, iters=50):
    """A few damped least-squares iterations on the flange position only (3 of 6 DOF).

    p_d: (3,) the flange position [m]; q0: (6,) the seed [rad]. Returns q (6,) [rad], numpy.
    One compiled loop (eager, the 50 iterations dispatched ~15,000 JAX operations: 4 s a call)."""
    q0 = jnp.asarray(q0, float)
    return np.asarray(_ik_position(robot, jnp.asarray(p_d, q0.dtype), q0, int(iters)))


def plant_loads(contacts):
    """``Plant.c_step`` keyword arguments for a list of :class:`Contact` (at most one on links 1..6
    and one on the part, link 0): ``ext_force=(link, point, force)``, ``ee_wrench`` (6,) and
    ``ee_point`` (3,) (flange frame)."""
    kw = {}
    for c in contacts:
        f = np.asarray(c.force, float)
        m = np.zeros(3) if c.moment is None else np.asarray(c.moment, float)
        if c.link == 0:
            if "ee_wrench" in kw:
                raise ValueError("Contact: the plant takes one force on the part (link 0) at a time; add them up")
            kw["ee_wrench"], kw["ee_point"] = np.r_[f, m], np.asarray(c.point, float)
        else:
            if "ext_force" in kw:
                raise ValueError("Contact: the plant takes one body contact (links 1..6) at a time")
            if np.any(m != 0):
                raise ValueError(f"Contact: a moment is supported on the part (link 0) only, got one on link {c.link}")
            kw["ext_force"] = (int(c.link), np.asarray(c.point, float), f)
    return kw


class PlantDriver:
    """A :class:`~urhrc.sim.Plant` stepped once per control period under :class:`Contact` lists.

    Args:
      truth: the plant's :class:`~urhrc.sim.Truth` (default ``paper_truth(noise=noise)``).
      rate: control rate [Hz]; physics runs at ``plant.timestep`` (2 ms) or finer, a whole
        number of physics steps per period.
      noise: sensor noise scale of the default truth. seed: sensor-noise seed.
      servo_w: None (the truth's servo) or the servo's natural frequency [rad/s] (all joints).

    Attributes: ``plant``, ``robot`` (the simulated rigid body, ``plant.loaded_robot``),
    ``tool_mass`` [kg] and ``tool_com`` (3,) [m] (the tool behind the F/T sensor), ``dt`` [s],
    ``labels`` (the plant's :class:`~urhrc.sim.Labels` of the last step).
    """

    def __init__(self, truth=None, rate: float = 500.0, noise: float = 1.0, seed: int = 0, servo_w=None):
        truth = paper_truth(noise=noise) if truth is None else truth
        if servo_w is not None:
            truth = truth.replace(servo_gain=np.full(6, float(servo_w)))
        self.plant = Plant(truth=truth)
        self.truth = truth
        if not np.isfinite(rate) or rate <= 0:
            raise ValueError(f"rate must be > 0 [Hz], got {rate!r}")
        self.dt = 1.0 / float(rate)
        self.decimation = max(1, int(np.ceil(self.dt / self.plant.timestep - 1e-9)))
        self.seed = int(seed)
        self.robot = self.plant.loaded_robot
        self.tool_mass = float(np.asarray(truth.tool.mass))
        self.tool_com = np.asarray(truth.tool.com, float)
        self.labels = None
        self.meas = None
        self._c = None

    # -- state
    def reset(self, q0, seed: int | None = None):
        """Rest at ``q0`` (6,) [rad], time 0; returns the first Measurement."""
        self._q_reset = np.array(q0, float)
        self._seed = self.seed if seed is None else int(seed)
        self._c = CSim(self.plant, self.dt / self.decimation, self.decimation, self._seed)
        out = self._c.reset(self._q_reset)
        self.meas, self.labels = jax.tree_util.tree_map(lambda x: np.asarray(x)[0], out)   # (batch of one)
        return self.meas

    def step(self, qd_cmd, contacts=()):
        """Apply ``qd_cmd`` (6,) [rad/s] for one period under ``contacts``; returns the next Measurement."""
        self.meas, self.labels = self._c.step(np.asarray(qd_cmd, float), **plant_loads(contacts))
        return self.meas

    def tare_samples(self, k: int = 50):
        """``k`` raw F/T readings (k, 6) [N, N m] taken at rest before time 0, nothing touching the part.

        Call right after :meth:`reset`. The plant holds the reset pose for ``k`` periods (on a
        noise stream of its own, :meth:`tare_seed`), then is reset again to the same rest state
        at time 0: the session starts after the tare, as on the robot."""
        if self._c is None or self._c.k != 0:
            raise RuntimeError("tare_samples: call it right after reset(q0), with the plant at rest")
        h = self.dt / self.decimation
        tare = CSim(self.plant, h, self.decimation, self.tare_seed(self._seed))
        tare.reset(self._q_reset)
        w = np.stack([np.asarray(tare.step(np.zeros(6))[0].wrench) for _ in range(int(k))])
        self.reset(self._q_reset, self._seed)
        return w

    @staticmethod
    def tare_seed(seed: int) -> int:
        """The noise seed of the tare readings of a session with noise seed ``seed``."""
        return (int(seed) * 7919 + 104729) % 2 ** 31

    @property
    def _d(self):
        return self._c.data[0]

    @property
    def t(self) -> float:
        return float(self._d.time)

    @property
    def q(self):
        return self._d.qpos.copy()

    def flange(self):
        """Flange position (3,) [m] and rotation (3, 3) (true, noise-free)."""
        d, i = self._d, self.plant.flange_site
        return d.site_xpos[i].copy(), d.site_xmat[i].reshape(3, 3).copy()

    def point_world(self, link, point):
        """World position (3,) of a point in DH frame ``link`` (1..6) or the flange frame (0)."""
        d = self._d
        i = self.plant.flange_site if link == 0 else self.plant.site_ids[link - 1]
        return d.site_xpos[i] + d.site_xmat[i].reshape(3, 3) @ np.asarray(point, float)

    def contact_torque(self, contact: Contact):
        """``J_c^T [F_c; M_c]`` (6,) [N m] of a :class:`Contact` at the plant's current (true) state, in
        float64: :func:`urhrc.model.kinematics.contact_torque` on the simulated arm (a contact on the
        part, link 0, acts at its point in the flange frame, i.e. on link 6)."""
        r = self.robot
        link, point = int(contact.link), np.asarray(contact.point, float)
        if link == 0:
            fl = np.asarray(r.flange, float)
            link, point = r.n, fl[:3, :3] @ point + fl[:3, 3]
        with jax.enable_x64(True):
            return np.asarray(_contact_torque_jit(r, np.asarray(self.q, np.float64), link, point,
                                             np.asarray(contact.force, np.float64),
                                             None if contact.moment is None else np.asarray(contact.moment, float)))


# -- scenarios of the paper's Fig. 14 ------------------------------------------------------------

def smooth_window(t, t0, t1, ramp=0.4):
    """0 outside [t0, t1], 1 inside, raised-cosine ramps of ``ramp`` [s] at both ends."""
    if t <= t0 or t >= t1:
        return 0.0
    a = min(1.0, (t - t0) / ramp, (t1 - t) / ramp)
    return 0.5 - 0.5 * np.cos(np.pi * a)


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

    def contacts(self, t, h: PlantDriver):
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
    """The simulated UR10 (:class:`~urhrc.sim.Plant` of ``paper_truth``) with a scripted operator:
    the default ``urhrc run`` backend.

    Args:
      rate: control rate [Hz] (physics at 2 ms or finer).
      duration: session length [s] (``done`` after it).
      scenario: a :class:`Fig14` (default :func:`fig14_session`) or any object with
        ``contacts(t, driver) -> [Contact]`` (``driver``: the :class:`PlantDriver`).
      noise: sensor noise scale (1: the paper's sensors). seed: noise seed.
      q0: start pose (default: flange at the paper's p_d = (-0.07, 0.89, 0.31) m).
      realtime: pace the loop at ``rate`` (default False: as fast as possible).
      truth: the plant's truth (default ``paper_truth(noise=noise)``).
      servo_w: None (the truth's servo, 150 rad/s) or another natural frequency [rad/s].
      tare_cycles: periods at rest before time 0 whose mean F/T reading is the tare
        (:meth:`PlantDriver.tare_samples`; 0: the first measurement's reading).

    Ground truth per cycle is kept in ``history``: t [s], p_true (3,) [m] and R_true (3, 3)
    the flange pose, f_true (3,) [N] the force on the part, tau_c (6,) [N m] the body contact's
    ``J_c^T F_c`` (the plant's labels).
    """

    name = "sim"

    def __init__(self, rate: float = 500.0, duration: float = 24.0, scenario=None, noise: float = 1.0,
                 seed: int = 0, q0=None, realtime: bool = False, truth=None, servo_w: float | None = None,
                 tare_cycles: int = 50):
        self.rate = float(rate)
        self.h = PlantDriver(truth=truth, rate=self.rate, noise=noise, seed=seed, servo_w=servo_w)
        self.plant = self.h.plant
        self.duration = float(duration)
        self.scenario = fig14_session() if scenario is None else scenario
        self.q0 = ik_position(self.h.robot, PAPER_PD) if q0 is None else np.asarray(q0, float)
        self.realtime = bool(realtime)
        self.tare_cycles = int(tare_cycles)
        self.history = {k: [] for k in ("t", "p_true", "R_true", "f_true", "tau_c")}
        self._meas = None
        self.stopped = False

    @property
    def robot(self):
        """The simulated robot (``plant.loaded_robot``: the true arm with the tool as payload): the default step's model."""
        return self.h.robot

    def default_gains(self) -> dict:
        """Gains for this plant: the paper's, plus the tool behind the F/T sensor."""
        return {"tool_mass": self.h.tool_mass, "tool_com": self.h.tool_com.tolist()}

    def start(self):
        """Reset the plant at ``q0``, tare the F/T sensor at rest; returns the first Measurement."""
        self.h.reset(self.q0)
        w = self.h.tare_samples(self.tare_cycles) if self.tare_cycles > 0 else np.asarray(self.h.meas.wrench)[None]
        self._tare = w.mean(0)
        m0 = self.h.meas
        self._meas = self.h.step(np.zeros(6))
        self._record([])
        return m0

    def tare(self):
        return self._tare

    def read(self):
        return self._meas

    def _record(self, cs):
        p, R = self.h.flange()
        H, lab = self.history, self.h.labels
        H["t"].append(self.h.t); H["p_true"].append(p); H["R_true"].append(R)
        H["f_true"].append(sum((np.asarray(c.force, float) for c in cs if c.link == 0), np.zeros(3)))
        H["tau_c"].append(np.array(lab.tau_c, float))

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
    """Rotation (3, 3) of the F/T sensor frame in the base frame (numpy DH, no JAX dispatch per
    cycle; for the RTDE backend; equals ``urhrc.model.kinematics.sensor_pose(robot, q)[:3, :3]``)."""
    T = np.asarray(robot.base, float)
    dh = np.asarray(robot.dh, float)
    for i in range(dh.shape[0]):
        a, al, d, off = dh[i]
        T = T @ dh_transform(float(a), float(al), float(d), float(q[i] + off), xp=np)
    T = T @ np.asarray(robot.flange, float) @ np.asarray(robot.sensor, float)
    return T[:3, :3]


def simulate(h: PlantDriver, update, state, T, contacts_fn=lambda t, h: [],
             log_info=("r", "contact", "link", "f_e", "p", "reason", "moving")):
    """Closed loop of an in-process step against the plant, for ``T`` [s].

    Args:
      h: the plant (already :meth:`PlantDriver.reset`). update: ``(state, meas) -> (state, cmd,
        info)``, e.g. ``jax.jit(urhrc.hrc.hrc_step(...).update)``. state: its initial state.
      contacts_fn: ``(t, h) -> [Contact]`` the operator at time ``t`` (e.g. ``Fig14.contacts``).
      log_info: keys of ``info`` to record.

    Returns:
      ``(logs, state)``: ``logs`` a dict of arrays over the cycles, ``t`` (T,) [s], ``q`` (T, n)
      [rad], ``p_true`` (T, 3) [m] and ``R_true`` (T, 3, 3) the flange pose, ``cmd`` (T, n)
      [rad/s], ``tau_c`` (T, n) [N m] the true joint torques of body contacts (MuJoCo's
      ``mj_jac``), ``f_true`` (T, 3) [N] the true force on the part, and the ``log_info`` entries.
    """
    n = int(round(T / h.dt))
    meas = h.step(np.zeros(6))
    logs = {k: [] for k in ("t", "q", "p_true", "R_true", "cmd", "tau_c", "f_true") + tuple(log_info)}
    for _ in range(n):
        state, cmd_j, info = update(state, meas)
        cmd, sel = jax.device_get((cmd_j, {k: info[k] for k in log_info}))
        cs = contacts_fn(h.t, h)
        f_true = sum((np.asarray(c.force, float) for c in cs if c.link == 0), np.zeros(3))
        meas = h.step(cmd, cs)
        tau_c = sum((h.contact_torque(c) for c in cs if c.link > 0), np.zeros(6))
        p, R = h.flange()
        for k, v in (("t", h.t), ("q", h.q), ("p_true", p), ("R_true", R), ("cmd", cmd), ("tau_c", tau_c),
                     ("f_true", f_true)):
            logs[k].append(v)
        for k in log_info:
            logs[k].append(sel[k])
    return {k: np.asarray(v) for k, v in logs.items()}, state
