"""Synthetic recordings of a :class:`~urhrc.sim.truth.Truth` along a prescribed motion, and pushes
planted into recordings: the library's one generator of synthetic recordings.

:func:`record` is the simulated robot at perfect tracking: the joints follow ``q(t)`` exactly
(analytic ``qd``, ``qdd``) and the motor currents are what the true robot needs for it,
:func:`urhrc.model.evaluate.model_currents` of ``truth.robot`` (rigid body, eq. (23), and all of
its effects: stateful ones by one scan, measurement kinds, a delay), plus the truth's sensor
noise (:class:`~urhrc.sim.truth.Sensors`: Gaussian ``current_std``, ``q_std``, ``qd_std``; the
noise model of the plant, of :func:`~urhrc.sim.truth.paper_truth` and of the real UR10e's
measured table, :func:`~urhrc.sim.truth.ur10e_real_truth`). The servo's own dynamics and the
F/T sensor are the plant's (:class:`urhrc.sim.Plant`, :func:`urhrc.sim.experiment`).

On top of it (planted truths for tests, benchmarks and demos; nothing here is used by
identification, diagnosis or detection themselves):

* the paper's experiments of Sec. 4 as prescribed motions: :func:`static_poses_experiment`,
  :func:`joint1_experiment`, :func:`friction_experiment`, :func:`sinusoid_experiment`;
* :func:`exciting_trajectory`: sums of sines (the hidden-effect cases of
  :func:`urhrc.diagnose.hidden_effect_case`);
* :func:`plant_push`: a contact torque written into a recording at rest, with its labels.
  A position-controlled arm at rest answers a push ``tau_c`` with motor torque: at rest eq. (1)
  gives ``K i = g(q) + tau_f - tau_c``, so the push appears in the currents as ``-tau_c / K``
  (``tau_c``: :func:`urhrc.model.kinematics.contact_torque`). Optionally it adds what a real arm
  shows around a push (Sec. "planted pushes" of docs/detection_ur10e.md): the joints yield a
  little while the force changes (``qd``), spring back after the release (a short torque of the
  other sign while moving), and friction holds a different torque afterwards (an offset within
  the static friction band, reached with a time constant). The truth is returned as an event
  ``{"t_start", "t_end", "link"}``.
"""
from __future__ import annotations

import numpy as np

from ..io import Dataset
from ..model.evaluate import model_currents, rigid_torque
from ..model.kinematics import contact_torque
from ..model.robot import Robot

__all__ = ["record", "static_poses_experiment", "joint1_experiment", "friction_experiment",
           "sinusoid_experiment", "exciting_trajectory", "push_profile", "plant_push", "PAYLOAD_COM",
           "HOME"]

#: an asymmetric payload centre of mass [m] (flange frame), so that K_6 is observable
PAYLOAD_COM = (0.06, 0.05, 0.06)
#: the pose the exciting trajectories move around [rad]
HOME = np.array([0.0, -1.4, 1.5, -1.6, -1.5, 0.0])


def _second_derivative(x, t):
    d = lambda y: np.gradient(y, t, axis=0, edge_order=2)  # noqa: E731
    return d(d(np.asarray(x, float)))


def record(truth, t, q, qd, qdd, payload=None, seed=0, name="sim", labels=None, noise=True, *, rng=None,
           with_qdd: bool = False, meta: dict | None = None) -> Dataset:
    """A :class:`~urhrc.io.Dataset` of the true robot following ``q(t)`` exactly.

    Args:
      truth: the :class:`~urhrc.sim.truth.Truth` (its ``robot`` with its effects; its ``sensors``).
      t: (N,) [s]; q, qd, qdd: (N, n) the motion [rad, rad/s, rad/s^2].
      payload: ``(mass [kg], com (3,) [m])`` attached for this recording, or None.
      seed: seed of the sensor noise (ignored when ``rng`` is given).
      name: the experiment's name (``meta``); labels: the dataset's labels.
      noise: False gives the noise-free signals.
      rng: a ``numpy.random.Generator`` to draw the noise from (current, then q, then qd).
      with_qdd: keep ``qdd`` in the dataset.
      meta: entries added to (or replacing) the dataset's ``meta``.

    The currents are :func:`urhrc.model.evaluate.model_currents` of ``truth.robot`` (payload
    attached), its load-dependent effects seeing the rigid-body torque ``tau`` and elasticity its
    second time derivative (central differences), plus ``truth.sensors.current_std`` (n,) [A]
    white noise; ``q`` and ``qd`` get ``q_std`` and ``qd_std``. No quantisation.
    """
    robot: Robot = truth.robot
    if payload is not None:
        robot = robot.with_payload(*payload)
    t, q, qd, qdd = (np.asarray(x, np.float64) for x in (t, q, qd, qdd))
    tau = tau_dd = None
    if any("tau_dd" in e.type.needs for e in robot.effects):
        tau = rigid_torque(robot, q, qd, qdd)
        tau_dd = _second_derivative(tau, t)
    i = model_currents(robot, t, q, qd, qdd, tau, tau_dd)
    s = truth.sensors
    if noise:
        rng = np.random.default_rng(seed) if rng is None else rng
        i = i + rng.normal(size=i.shape) * np.asarray(s.current_std)
        qm = q + rng.normal(size=q.shape) * np.asarray(s.q_std)
        qdm = qd + rng.normal(size=q.shape) * np.asarray(s.qd_std)
    else:
        qm, qdm = q, qd
    m = {"experiment": name, "payload_mass": float(payload[0]) if payload else 0.0, "source": f"synthetic:{name}"}
    m.update(meta or {})
    return Dataset(t=t, q=qm, qd=qdm, current=i, qdd=qdd if with_qdd else None, labels=labels or {},
                   robot=robot.name, meta=m)


def static_poses_experiment(truth, n_poses=500, seed=0, payload=None, noise_seed=None,
                            samples_per_pose=25, fs=125.0) -> Dataset:
    """``n_poses`` random static configurations like the paper's 500 poses.

    Each pose is held for ``samples_per_pose`` samples (``labels['pose']`` tells them apart;
    :func:`urhrc.identify.paper.static_poses` averages them, as a controller reading the
    current "statically when each desired position was reached" would).
    """
    rng = np.random.default_rng(seed)
    qp = rng.uniform(-np.pi, np.pi, (n_poses, 6))
    q = np.repeat(qp, samples_per_pose, axis=0)
    z = np.zeros_like(q)
    pose = np.repeat(np.arange(n_poses), samples_per_pose)
    return record(truth, np.arange(len(q)) / fs, q, z, z, payload,
                    seed=seed + 1 if noise_seed is None else noise_seed, name="static_poses",
                    labels={"pose": pose})


def _cubic_moves(targets, durations, rest, fs):
    """Rest-to-rest quintic segments through ``targets`` (positions, velocities, accelerations)."""
    qs, vs, as_ = [], [], []
    q0 = targets[0]
    for q1, T in zip(targets[1:], durations):
        n = int(round(T * fs))
        s = np.arange(n) / fs / T
        d = q1 - q0
        # quintic (minimum jerk): continuous acceleration, as a real servo would produce
        qs.append(q0 + d * (10 * s ** 3 - 15 * s ** 4 + 6 * s ** 5))
        vs.append(d * (30 * s ** 2 - 60 * s ** 3 + 30 * s ** 4) / T)
        as_.append(d * (60 * s - 180 * s ** 2 + 120 * s ** 3) / T ** 2)
        nr = int(round(rest * fs))
        qs.append(np.full(nr, q1))
        vs.append(np.zeros(nr))
        as_.append(np.zeros(nr))
        q0 = q1
    q, v, a = (np.concatenate(x) for x in (qs, vs, as_))
    return np.arange(len(q)) / fs, q, v, a


def friction_experiment(truth, joint, n_samples=10000, fs=125.0, seed=0, base_pose=None) -> Dataset:
    """Joint ``joint`` (0-based) moving alone in rest-to-rest quintic moves of several speeds (Sec. 4.4)."""
    rng = np.random.default_rng(100 + joint + 7 * seed)
    base = np.array([0.0, -np.pi / 2, 0.0, -np.pi / 2, 0.0, 0.0]) if base_pose is None else np.asarray(base_pose)
    amp = 1.2
    targets, durs = [0.0], []
    total = 0.0
    k = 0
    while total * fs < n_samples:
        vmax = 0.05 + 0.95 * rng.uniform() ** 1.5           # [rad/s] peak speed of the move
        d = amp * (1 if k % 2 == 0 else -1) * rng.uniform(0.5, 1.0)
        tgt = np.clip(targets[-1] + d, -amp, amp)
        T = max(1.875 * abs(tgt - targets[-1]) / vmax, 4.0)   # slow: qdd < ~0.9 rad/s^2
        targets.append(tgt)
        durs.append(T)
        total += T + 0.4
        k += 1
    t, qj, vj, aj = _cubic_moves(np.array(targets), durs, 0.4, fs)
    t, qj, vj, aj = t[:n_samples], qj[:n_samples], vj[:n_samples], aj[:n_samples]
    q = np.tile(base, (len(t), 1))
    qd = np.zeros_like(q)
    qdd = np.zeros_like(q)
    q[:, joint] += qj
    qd[:, joint] = vj
    qdd[:, joint] = aj
    return record(truth, t, q, qd, qdd, seed=1000 + joint + seed, name=f"friction_joint_{joint + 1}")


def joint1_experiment(truth, payload=None, duration=60.0, fs=125.0, seed=0) -> Dataset:
    """Joint 1 alone, arm stretched almost parallel to the ground (for K_1, Sec. 4.3)."""
    t = np.arange(int(duration * fs)) / fs
    w = 2 * np.pi * np.array([0.1, 0.23, 0.37])
    A = np.array([1.0, 0.35, 0.15])
    q1 = (A[:, None] * np.sin(w[:, None] * t)).sum(0)
    v1 = (A[:, None] * w[:, None] * np.cos(w[:, None] * t)).sum(0)
    a1 = -(A[:, None] * w[:, None] ** 2 * np.sin(w[:, None] * t)).sum(0)
    q = np.tile(np.array([0.0, -0.1, 0.0, -np.pi / 2, 0.0, 0.0]), (len(t), 1))
    qd = np.zeros_like(q)
    qdd = np.zeros_like(q)
    q[:, 0], qd[:, 0], qdd[:, 0] = q1, v1, a1
    return record(truth, t, q, qd, qdd, payload, seed=2000 + seed + (0 if payload is None else 1),
                    name="joint1")


def sinusoid_experiment(truth, duration=80.0, fs=125.0, seed=0, payload=None) -> Dataset:
    """The paper's validation motion: q_j = -pi/2 + pi/4 sin(pi t/20) (j = 2, 4), pi/4 sin(...) else."""
    t = np.arange(int(duration * fs)) / fs
    w = np.pi / 20
    off = np.array([0.0, -np.pi / 2, 0.0, -np.pi / 2, 0.0, 0.0])
    s, c = np.sin(w * t)[:, None], np.cos(w * t)[:, None]
    q = off + np.pi / 4 * s
    qd = np.pi / 4 * w * c * np.ones(6)
    qdd = -np.pi / 4 * w ** 2 * s * np.ones(6)
    return record(truth, t, q, qd, qdd, payload, seed=3000 + seed, name="sinusoid")


def exciting_trajectory(rng, T=30.0, fs=100.0, n=6, f0=0.1, harmonics=5, amp=0.7, home=HOME):
    """Sums of sines around ``home``: ``t (N,), q, qd, qdd (N, n)`` (analytic derivatives)."""
    t = np.arange(int(round(T * fs))) / fs
    q = np.tile(home + rng.uniform(-0.3, 0.3, n), (len(t), 1))
    qd = np.zeros_like(q)
    qdd = np.zeros_like(q)
    for j in range(n):
        a = rng.uniform(0.2, 1.0, harmonics) / np.arange(1, harmonics + 1)
        a *= amp / a.sum()
        ph = rng.uniform(0, 2 * np.pi, harmonics)
        for k in range(harmonics):
            w = 2 * np.pi * f0 * (k + 1)
            q[:, j] += a[k] * np.sin(w * t + ph[k])
            qd[:, j] += a[k] * w * np.cos(w * t + ph[k])
            qdd[:, j] += -a[k] * w * w * np.sin(w * t + ph[k])
    return t, q, qd, qdd


def push_profile(t, t0, rise, hold, fall):
    """(N,) in [0, 1]: raised-cosine rise over ``rise`` s from ``t0``, ``hold`` s at 1, fall over ``fall`` s."""
    t = np.asarray(t, float)
    u = np.zeros_like(t)
    a, b, c = t0 + rise, t0 + rise + hold, t0 + rise + hold + fall
    up = (t >= t0) & (t < a)
    u[up] = 0.5 - 0.5 * np.cos(np.pi * (t[up] - t0) / rise)
    u[(t >= a) & (t < b)] = 1.0
    dn = (t >= b) & (t < c)
    u[dn] = 0.5 + 0.5 * np.cos(np.pi * (t[dn] - b) / fall)
    return u


#: The planted hand push (:func:`draw_push`), chosen from sources that are not the labelled push
#: recording ``push_pose_1`` (the held-out judge of ``urhrc tune --check``; see docs/tuning.md,
#: "Planted pushes like a hand's"):
#:
#: * ``rise`` 0.05-0.20 s (onset to peak, raised cosine). Fast voluntary arm contractions reach
#:   their peak in a time nearly independent of the force (Freund & Buedingen, Exp. Brain Res. 31,
#:   1978: the rate of rise scales with the amplitude; ~0.1 s onset-to-peak for fast isometric
#:   contractions, e.g. Perceptual and Motor Skills 61, 1985). A deliberate push need not be the
#:   fastest: up to 2x that. Below: the hand-arm itself is no slower filter than ~20 ms (ISO/TS
#:   15066 Annex A body model of the hand: effective mass 0.6 kg, spring 75 N/mm, period
#:   2 pi sqrt(m / k) = 18 ms).
#: * ``fall`` 0.05-0.20 s: letting go is a relaxation of the same muscles, on the same time scale.
#: * ``hold`` 0.3-1.5 s: a short nudge to a quasi-static push (ISO/TS 15066 transient vs
#:   quasi-static contact); the paper's reorienting pushes (Fig. 14, 10-15 s and 16-22 s) last
#:   seconds, longer than the 14-s rest rows can hold three of.
#: * ``force`` 20-70 N, uniform magnitude, uniform direction: the paper's polishing forces are
#:   ~20 N with peaks to 35 N (Sec. 2), and a push on the structure must lift ``||r||`` over its
#:   r_th = 10 N m at lever arms of 0.3-1 m (>= 10-33 N); 70 N is about half the ISO/TS
#:   15066 quasi-static limit for the hand (135-140 N).
#: * ``link`` 2-6 uniform, ``point`` uniform in +-0.3 m of the link's DH frame (the paper pushes
#:   on the forearm and upper arm, Figs. 10 and 12).
#:
#: The after-release terms (held friction offset, spring-back, yield) are those of the earlier
#: procedure (docs/detection_ur10e.md), unchanged. Before 2026-12-22 05:15 UTC the draw was
#: rise 0.15-0.35 s, hold 0.3-0.8 s, fall 0.08-0.2 s.
HUMAN_PUSH = {"force": (20.0, 70.0), "links": (2, 6), "point": 0.3, "rise": (0.05, 0.20),
              "hold": (0.3, 1.5), "fall": (0.05, 0.20), "tremor": 0.05}


def draw_push(rng, band, spec=None) -> dict:
    """One hand push drawn from ``spec`` (default :data:`HUMAN_PUSH`): ``{"link", "point", "force",
    "kw"}``, ``kw`` the remaining arguments of :func:`plant_push` (profile and after-release terms,
    ``band``: (n,) the static friction band ``K S / 2`` [N m] that scales the held offset)."""
    s = HUMAN_PUSH if spec is None else spec
    d = rng.standard_normal(3)
    force = d / np.linalg.norm(d) * rng.uniform(*s["force"])
    link = int(rng.integers(s["links"][0], s["links"][1] + 1))
    point = rng.uniform(-s["point"], s["point"], 3)
    band = np.asarray(band, float)
    kw = dict(rise=rng.uniform(*s["rise"]), hold=rng.uniform(*s["hold"]), fall=rng.uniform(*s["fall"]),
              offset=0.5 * band * rng.uniform(-1.0, 1.0, band.shape),
              offset_tau=rng.uniform(0.2, 1.5), rebound=rng.uniform(0.0, 0.3),
              rebound_tau=rng.uniform(0.08, 0.3), yield_speed=rng.uniform(0.0, 0.01),
              tremor=s["tremor"], seed=int(rng.integers(1 << 30)))
    return {"link": link, "point": point, "force": force, "kw": kw}


def plant_push(arrays: dict, robot, t0: float, link: int, point, force, rise=0.25, hold=0.5, fall=0.12,
               offset=None, offset_tau=0.5, rebound=0.0, rebound_tau=0.15, yield_speed=0.0,
               tremor=0.0, seed=0):
    """A copy of ``arrays`` (``t``, ``q``, ``qd``, ``current``, ...) with a push planted at ``t0``.

    Args:
      arrays: recording arrays (:func:`urhrc.detect.core.dataset_arrays`), robot at rest.
      robot: the model whose drive gains turn torque into current.
      t0: onset [s]. link: 1..n. point: (3,) [m] in DH frame ``link``. force: (3,) [N], base axes.
      rise, hold, fall: the push profile [s] (:func:`push_profile`).
      offset: (n,) torque friction holds after the push [N m] (None: none), reached with
        time constant ``offset_tau`` [s].
      rebound: spring-back after the release, a fraction of the peak torque of the other sign,
        decaying with ``rebound_tau`` [s], while the joints move back at ``yield_speed``.
      yield_speed: joint speed [rad/s] while the force changes (and during the rebound), on the
        joints the push loads.
      tremor: relative force fluctuation of a hand (white noise, low-passed at ~3 Hz).

    Returns:
      ``(arrays, event)``: the event is ``{"t_start": t0, "t_end": end of the fall, "link": link,
      "tau": the peak joint torque (n,) [N m] the push applies}``.
    """
    t = np.asarray(arrays["t"], float)
    q0 = np.asarray(arrays["q"][0])
    tau = np.asarray(contact_torque(robot, q0, int(link), np.asarray(point, float), np.asarray(force, float)))
    u = push_profile(t, t0, rise, hold, fall)
    rng = np.random.default_rng(seed)
    if tremor > 0:
        w = rng.standard_normal(len(t))
        dt = float(np.median(np.diff(t)))
        a = 1 - np.exp(-2 * np.pi * 3.0 * dt)
        for k in range(1, len(w)):
            w[k] = w[k - 1] + a * (w[k] - w[k - 1])
        u = u * (1 + tremor * w / (np.std(w) + 1e-12))
    t_end = t0 + rise + hold + fall
    tau_t = u[:, None] * tau[None, :]
    after = np.clip(t - t_end, 0, None)
    post = t >= t_end
    if rebound > 0:
        tau_t = tau_t - (post * rebound * np.exp(-after / rebound_tau))[:, None] * tau[None, :]
    if offset is not None:
        tau_t = tau_t + (post * (1 - np.exp(-after / offset_tau)))[:, None] * np.asarray(offset)[None, :]
    K = np.asarray(robot.drive_gain, float)
    out = {k: np.array(v, copy=True) for k, v in arrays.items()}
    out["current"] = out["current"] - tau_t / K
    if yield_speed > 0:
        du = np.gradient(push_profile(t, t0, rise, hold, fall), t)
        loaded = np.abs(tau) > 0.1 * np.max(np.abs(tau))
        s = np.clip(du / (np.max(np.abs(du)) + 1e-12), -1, 1)
        if rebound > 0:
            s = s - post * np.exp(-after / rebound_tau)
        out["qd"] = out["qd"] + yield_speed * s[:, None] * (loaded * np.sign(tau))[None, :]
    return out, {"t_start": float(t0), "t_end": float(t_end), "link": int(link), "tau": tau.tolist()}
