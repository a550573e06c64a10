"""A simulation matched to the robot: recordings replayed in the plant, and the residual's statistics.

* :func:`replay` makes the plant track recorded joint trajectories (one row per recording, the
  MuJoCo C or MJX backend of :func:`urhrc.sim.rollout`) with pushes planted as physical forces,
  and returns recording arrays (``t``, ``q``, ``qd``, ``current``, ``wrench``) like
  :func:`urhrc.detect.core.dataset_arrays` of a real log.
* :func:`push_events` draws the pushes of :mod:`urhrc.tune.realdata` (the same random stream as
  ``urhrc tune --real``) so that real and simulated rows get the same pushes.
* :func:`regimes`, :func:`residual_stats` and :func:`fit` turn residuals of contact-free
  recordings into per-joint, per-regime statistics and those into the parameters of
  :class:`urhrc.sim.errors.ModelErrors` (see :func:`fit` for the estimators).

Regimes (per sample, the arm as a whole; ``v = max_j |qd_j|``): ``moving`` (``v > v_slow``),
``slow`` (``v_rest < v <= v_slow``), ``settle`` (at rest, within ``settle`` s after a stop) and
``rest`` (at rest, later, or before any motion). Pure numpy except :func:`replay`.
"""
from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from scipy.signal import butter, filtfilt

from ..model.kinematics import frame_poses
from ..model.robot import static_band
from .recordings import draw_push
from .rollout import Controller, rollout
from .scenarios import SUSTAINED, quiet

#: the longest correlation time :func:`fit` gives [s] (slower wander is a random walk over the runs)
TAU_MAX = 5.0
#: regimes of :func:`regimes`
REGIMES = ("rest", "settle", "slow", "moving")
V_REST, V_SLOW, SETTLE, LAG, LAG2 = 0.005, 0.1, 1.0, 0.2, 1.0


def push_events(arrays: dict, robot, n: int, rng) -> list[dict]:
    """The ``n`` pushes :func:`urhrc.tune.realdata._pushes` plants into ``arrays`` (a recording at
    rest), drawn from ``rng`` in the same order, with everything :func:`replay` needs: ``t_start``,
    ``t_end``, ``link``, ``point`` (3,) (DH frame ``link``), ``force`` (3,) (base axes, [N]),
    ``rise``, ``hold``, ``fall`` and the planted after-effects' arguments (``kw``, for
    :func:`urhrc.sim.recordings.plant_push`, to plant them into the real rows)."""
    t = np.asarray(arrays["t"])
    T = t[-1] - t[0]
    band = np.asarray(static_band(robot))
    out = []
    for k in range(n):
        t0 = t[0] + 0.6 + k * (T - 1.2) / n
        p = draw_push(rng, band)
        link, point, force, kw = p["link"], p["point"], p["force"], p["kw"]
        out.append({"t0": float(t0), "t_start": float(t0), "t_end": float(t0 + kw["rise"] + kw["hold"] + kw["fall"]),
                    "link": link, "point": point, "force": force, "kw": kw})
    return out


def replay(plant, recordings: list[dict], pushes: list[list[dict]] | None = None, *, dt: float = 0.002,
           decimation: int = 5, kp: float = 0.0, seed: int = 0, backend: str = "mujoco",
           max_contacts: int = 3, smooth_hz: float | None = 3.0) -> list[dict]:
    """The plant tracking recorded trajectories, one batch row per recording.

    Args:
      plant: :class:`urhrc.sim.Plant`.
      recordings: dicts with ``t`` (N,) and ``q`` (N, 6) at the control rate ``1 / (dt decimation)``
        (the recording's rate; rows of other lengths are padded with their last pose).
      pushes: per recording, events of :func:`push_events` (applied as a force at ``point`` of
        ``link`` with the raised-cosine profile, the direction fixed in the link frame of the start
        pose), or None.
      kp: position gain [1/s] of the tracker ``qd_cmd = (q_k+1 - q_k) / T + kp (q_k - q_meas)``.
        Default 0: the plant's servo tracks the (smoothed) recorded trajectory as the UR's own
        position controller tracks its program. A gain on the *measured* position feeds the
        encoders' noise into the command: at 5 1/s the simulated arm at rest jittered at 1-3e-4
        rad/s RMS per joint, its largest joint speed over 0.5 mrad/s on 10-20 % of the rest ticks
        (the real UR10e reports 0 there, 1e-4 rad/s steps), which a detector's motion memory
        (``v_rest``) reads as motion (2026-12-22, docs/tuning.md).
      smooth_hz: the recorded ``q`` is low-passed at this frequency first (4th-order Butterworth,
        zero phase; None: as recorded). The recorded positions carry the encoders' noise
        (2-5e-5 rad): differenced at 100 Hz that is a 3-7 mrad/s command, above the 5 mrad/s at
        which the arm counts as at rest.

    Returns:
      per recording, a dict ``t, q, qd, current, wrench`` (measured, its own length) and
      ``contact`` (the true contact flag).
    """
    Tc = dt * decimation
    B = len(recordings)
    lens = [len(r["t"]) for r in recordings]
    for r in recordings:
        rate = 1.0 / float(np.median(np.diff(r["t"])))
        if abs(rate * Tc - 1.0) > 0.05:
            raise ValueError(f"replay: a recording at {rate:.4g} Hz, the plant's control rate is {1 / Tc:.4g} Hz; "
                             "fix: dt * decimation = 1 / rate")
    N = max(lens)

    def smooth(q):
        q = np.asarray(q, float)
        if smooth_hz is None or len(q) < 30:
            return q
        b, a = butter(4, smooth_hz * 2 * Tc)
        return filtfilt(b, a, q - q[0], axis=0) + q[0]
    Q = np.stack([np.concatenate([smooth(r["q"]), np.repeat(smooth(r["q"])[-1:], N + 1 - len(r["q"]), 0)])
                  for r in recordings])
    q0 = Q[:, 0]
    scen = quiet(q0, N * Tc, kp=kp, seed=seed)
    C = max_contacts
    link = np.zeros((B, C), np.int32)
    point = np.zeros((B, C, 3))
    dirl = np.zeros((B, C, 3)); dirl[..., 2] = 1.0
    mag = np.zeros((B, C)); t0 = np.zeros((B, C)); rise = np.ones((B, C)); hold = np.zeros((B, C))
    fall = np.ones((B, C))
    for b, evs in enumerate(pushes or []):
        if len(evs) > C:
            raise ValueError(f"replay: {len(evs)} pushes in recording {b}, at most max_contacts = {C}")
        poses = np.asarray(frame_poses(plant.truth.robot, jnp.asarray(q0[b])))
        for c, ev in enumerate(evs):
            F = np.asarray(ev["force"], float)
            R = poses[ev["link"]][:3, :3]
            link[b, c] = ev["link"]
            point[b, c] = ev["point"]
            dirl[b, c] = R.T @ F / np.linalg.norm(F)
            mag[b, c] = np.linalg.norm(F)
            t0[b, c] = ev["t0"] - recordings[b]["t"][0]
            rise[b, c], hold[b, c], fall[b, c] = ev["kw"]["rise"], ev["kw"]["hold"], ev["kw"]["fall"]
    dtp = scen.ref_c.dtype
    scen = scen.replace(contact_link=jnp.asarray(link), contact_point=jnp.asarray(point, dtp),
                        contact_dir=jnp.asarray(dirl, dtp), contact_mag=jnp.asarray(mag, dtp),
                        contact_profile=jnp.full((B, C), SUSTAINED, jnp.int32), contact_t0=jnp.asarray(t0, dtp),
                        contact_rise=jnp.asarray(rise, dtp), contact_hold=jnp.asarray(hold, dtp),
                        contact_fall=jnp.asarray(fall, dtp))
    Qj = jnp.asarray(Q, dtp)

    def factory(s):
        traj = Qj[s.index]

        def init(q, qd):
            return jnp.zeros((), jnp.int32)

        def update(k, meas):
            a, b = traj[jnp.minimum(k, N)], traj[jnp.minimum(k + 1, N)]
            return k + 1, (b - a) / Tc + s.kp * (a - meas.q), {}
        return Controller(init, update)
    tr = rollout(plant, scen, factory, dt, decimation=decimation, backend=backend)
    m = jax.device_get(tr.meas)
    out = []
    for b, r in enumerate(recordings):
        n = lens[b]
        out.append({"t": np.asarray(r["t"], float)[:n], "q": np.asarray(m.q[b, :n], float),
                    "qd": np.asarray(m.qd[b, :n], float), "current": np.asarray(m.current[b, :n], float),
                    "wrench": np.zeros((n, 6)), "contact": np.asarray(tr.labels.contact[b, :n])})
    return out


# ------------------------------------------------------------------------------ statistics
def regimes(t, qd, v_rest: float = V_REST, v_slow: float = V_SLOW, settle: float = SETTLE) -> np.ndarray:
    """(N,) regime index into :data:`REGIMES` per sample (see the module docstring)."""
    t = np.asarray(t, float)
    v = np.max(np.abs(np.asarray(qd, float)), axis=1)
    reg = np.where(v > v_slow, 3, np.where(v > v_rest, 2, 0))
    last_stop = -np.inf
    moving_prev = False
    for k in range(len(t)):
        mv = v[k] > v_rest
        if moving_prev and not mv:
            last_stop = t[k]
        if not mv and t[k] - last_stop <= settle:
            reg[k] = 1
        moving_prev = mv
    return reg


def _segments(mask):
    """[(a, b)] half-open runs of True in ``mask``."""
    m = np.concatenate([[False], np.asarray(mask, bool), [False]])
    d = np.flatnonzero(np.diff(m.astype(int)))
    return list(zip(d[::2], d[1::2]))


def residual_stats(rows: list[dict], skip: float = 0.3, lag: float = LAG, min_run: float = 0.3, **kw) -> dict:
    """Per regime and joint, the statistics of residuals of contact-free recordings.

    Args:
      rows: dicts with ``t`` (N,), ``qd`` (N, 6) and ``r`` (N, 6) [N m] (the residual, e.g.
        ``urhrc detect``'s ``r`` at one G); the first ``skip`` s of each are dropped.
      lag: [s] of the increment statistic (from runs longer than ``2 lag``); min_run: [s] the
        shortest run of one regime that counts.

    Returns:
      ``{regime: {"n", "std" (6,), "inc" (6,), "speed" (6,)}, "levels": {"std", "n"}}``:
      ``std`` the standard deviation of ``r`` about each run's mean (runs of one regime, at least
      ``min_run`` long), ``inc`` / ``inc2`` the RMS change of ``r`` over ``lag`` / 1 s within those
      runs (longer than twice the lag), ``speed`` the
      mean ``|qd_j|``, ``inv_len`` the sample-weighted mean of 1 / run length [1/s]; ``levels``: the spread (RMS about 0) of the mean residual of every rest run
      of at least 1 s (the held levels).
    """
    acc = {k: {"dev": [], "inc": [], "inc2": [], "sp": [], "inv": []} for k in REGIMES}
    levels = []
    for row in rows:
        t = np.asarray(row["t"], float)
        t = t - t[0]
        r = np.asarray(row["r"], float)
        qd = np.asarray(row["qd"], float)
        reg = regimes(t, qd, **kw)
        ok = t > skip
        h = float(np.median(np.diff(t)))
        L = max(1, int(round(lag / h)))
        L2 = max(1, int(round(LAG2 / h)))
        for i, name in enumerate(REGIMES):
            for a, b in _segments((reg == i) & ok):
                if (b - a) * h < min_run:
                    continue
                seg = r[a:b]
                acc[name]["dev"].append(seg - seg.mean(0))
                if b - a > 2 * L:
                    acc[name]["inc"].append(seg[L:] - seg[:-L])
                if b - a > 2 * L2:
                    acc[name]["inc2"].append(seg[L2:] - seg[:-L2])
                acc[name]["sp"].append(np.abs(qd[a:b]))
                acc[name]["inv"].append(np.full(b - a, 1.0 / ((b - a) * h)))
        for a, b in _segments((reg <= 1) & ok):
            if (b - a) * h >= 1.0:
                levels.append(np.mean(r[a:b], 0))
    out = {}
    for name in REGIMES:
        d = acc[name]
        if not d["dev"]:
            out[name] = {"n": 0, "std": [float("nan")] * 6, "inc": [float("nan")] * 6, "inc2": [float("nan")] * 6,
                         "speed": [float("nan")] * 6,
                         "inv_len": float("nan")}
            continue
        dev, sp = np.concatenate(d["dev"]), np.concatenate(d["sp"])
        inc = np.concatenate(d["inc"]) if d["inc"] else np.full((1, 6), np.nan)
        inc2 = np.concatenate(d["inc2"]) if d["inc2"] else np.full((1, 6), np.nan)
        out[name] = {"n": int(len(dev)), "std": np.sqrt(np.mean(dev ** 2, 0)).tolist(),
                     "inc": np.sqrt(np.mean(inc ** 2, 0)).tolist(), "inc2": np.sqrt(np.mean(inc2 ** 2, 0)).tolist(),
                     "speed": np.mean(sp, 0).tolist(),
                     "inv_len": float(np.mean(np.concatenate(d["inv"])))}
    lv = np.array(levels) if levels else np.full((1, 6), np.nan)
    out["levels"] = {"n": int(len(levels)), "std": np.sqrt(np.mean(lv ** 2, 0)).tolist()}
    return out


def _excess(real, base):
    """The part of a standard deviation the base simulation lacks: ``sqrt(max(real^2 - base^2, 0))``."""
    real, base = np.asarray(real, float), np.asarray(base, float)
    return np.sqrt(np.maximum(real ** 2 - np.nan_to_num(base) ** 2, 0.0))


def _tau(std, inc, lag):
    """OU correlation time from ``Var(x(t+L) - x(t)) = 2 sigma^2 (1 - exp(-L / tau))`` [s]."""
    ratio = np.clip(np.asarray(inc, float) ** 2 / np.maximum(2 * np.asarray(std, float) ** 2, 1e-12), 1e-3, 0.999)
    return -lag / np.log(1.0 - ratio)


def fit(real: dict, base: dict, lag: float = LAG, release: dict | None = None) -> dict:
    """Parameters of :class:`urhrc.sim.errors.ModelErrors` (a dict for ``ModelErrors.from_table``).

    ``real``: :func:`residual_stats` of the real recordings; ``base``: of the same trajectories
    replayed in the plant *without* the processes (its own model error and sensor noise). Each
    standard deviation the processes must add is the part of the real one the base lacks
    (``sqrt(real^2 - base^2)``, per joint and regime, for the spread and the increments alike); the
    correlation times come from those increments over ``lag`` (``inc^2 = 2 sigma^2 (1 - exp(-lag /
    tau))``, OU, at ``lag`` and 1 s: two equations for sigma and tau; tau at most ``TAU_MAX``):

    * ``rest_std``, ``rest_tau``: regime ``rest``; ``settle_std``: ``settle`` (at least ``rest_std``);
      ``settle_time``: the ``settle`` window (1 s);
    * ``move_std0``, ``move_std1``: the line through (mean speed, std) of ``slow`` and ``moving``
      (slope >= 0; intercept >= 0 and lowered until the line exceeds neither point),
      ``move_tau``: regime ``moving``;
    * ``hold_std``: the spread of the held levels, ``hold_tau`` = ``rest_tau``.

    ``release`` (the release's parameters) is not fitted: contact-free recordings hold no push.
    Default: the ranges :func:`urhrc.sim.recordings.plant_push` plants in ``urhrc tune --real``
    (offset up to +-0.25 band with 0.2-1.5 s, spring-back 0-30 % with 0.08-0.3 s: the midpoints
    of the time constants), ``release_on`` 2 N m.
    """
    R = {k: {kk: np.asarray(v, float) for kk, v in real[k].items() if kk != "n"} for k in real}
    Bs = {k: {kk: np.asarray(v, float) for kk, v in base[k].items() if kk != "n"} for k in base}

    def ou(k):
        """(sigma, tau) of regime k's excess from its structure function at two lags,
        ``D(L) = inc(L)^2 = 2 sigma^2 (1 - exp(-L / tau))`` at ``lag`` and 1 s (run means do not
        enter it). Where the 1-s increments are missing (short runs), the spread about the run means
        and the ``lag`` increments (:func:`_tau`) instead."""
        dev = _excess(R[k]["std"], Bs[k]["std"])
        d1 = _excess(R[k]["inc"], Bs[k]["inc"]) ** 2
        d2 = _excess(R[k].get("inc2", np.full(6, np.nan)), Bs[k].get("inc2", np.full(6, np.nan))) ** 2
        taus = np.geomspace(0.01, TAU_MAX, 400)
        ratio = (1 - np.exp(-LAG2 / taus)) / (1 - np.exp(-lag / taus))       # rises from 1 to LAG2 / lag
        rho = np.where(d1 > 0, d2 / np.maximum(d1, 1e-300), np.nan)
        tau = np.interp(np.clip(rho, 1.0, ratio[-1]), ratio, taus)
        sig = np.sqrt(d1 / (2 * (1 - np.exp(-lag / tau))))
        bad = ~np.isfinite(sig) | ~np.isfinite(rho)
        tau = np.where(bad, _tau(dev, np.sqrt(d1), lag), tau)
        sig = np.where(bad, dev, sig)
        return np.nan_to_num(sig), tau
    rest, tau_rest = ou("rest")
    settle = np.maximum(ou("settle")[0], rest)
    s_slow = ou("slow")[0]
    s_mov, tau_move = ou("moving")
    v_slow, v_mov = R["slow"]["speed"], R["moving"]["speed"]
    slope = np.maximum((s_mov - s_slow) / np.maximum(v_mov - v_slow, 1e-6), 0.0)
    s0 = np.maximum(np.minimum(s_slow - slope * v_slow, s_mov - slope * v_mov), 0.0)   # exceeds neither
    hold = _excess(R["levels"]["std"], Bs["levels"]["std"])
    rel = {"release_on": [2.0] * 6, "release_offset": [0.25] * 6, "release_tau": [0.85] * 6,
           "rebound_max": [0.3] * 6, "rebound_tau": [0.19] * 6}
    rel.update(release or {})
    r6 = lambda x: [float(f"{float(v):.4g}") for v in np.broadcast_to(x, (6,))]  # noqa: E731
    out = {"rest_std": r6(rest), "rest_tau": r6(tau_rest), "settle_std": r6(settle), "settle_time": r6(SETTLE),
           "move_std0": r6(s0), "move_std1": r6(slope), "move_tau": r6(tau_move),
           "hold_std": r6(hold), "hold_tau": r6(tau_rest)}
    out.update({k: r6(v) for k, v in rel.items()})
    return out
