"""Comparison of a model with a recording: predicted against measured current per joint.

:func:`context` evaluates the model (rigid body + eq. (23) friction + the model's effects) along
a recording once and keeps everything attribution needs; :func:`compare` gives the error
statistics and what the error is seen against (velocity and its sign, speed, acceleration,
position, time, load), the error's spectrum against position and its cross-correlation with
velocity and acceleration. All currents in [A], per joint.
"""
from __future__ import annotations

import dataclasses

import numpy as np

from ..identify.filtering import differentiate, lowpass
from ..model.effects import EffectInput
from ..model.evaluate import gravity_jacobian_batch, model_currents, payload_regressor, rigid_torque

# ------------------------------------------------------------------ signal helpers

def noise_floor(r):
    """Noise level (n,) [A] from the high-frequency part of the error.

    Robust first-difference estimate ``1.4826 MAD(diff r) / sqrt(2)``: white measurement noise
    passes into first differences with variance ``2 sigma^2``, smooth model errors hardly do.
    """
    d = np.diff(np.asarray(r, float), axis=0)
    mad = np.median(np.abs(d - np.median(d, axis=0)), axis=0)
    return np.maximum(1.4826 * mad / np.sqrt(2.0), 1e-6)


# ------------------------------------------------------------------ context


@dataclasses.dataclass
class Context:
    """The model evaluated along one recording (all (N, n) unless noted)."""

    t: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    qdd: np.ndarray
    current: np.ndarray          # measured [A]
    K: np.ndarray                # (n,) drive gains [N m/A]
    tau: np.ndarray              # rigid-body torque of the model [N m]
    tau_dd: np.ndarray           # its second time derivative [N m/s^2]
    i_model: np.ndarray          # model's current (rigid + friction + effects) [A]
    robot: object
    effects: tuple
    fs: float
    _cache: dict = dataclasses.field(default_factory=dict)

    @property
    def r(self):
        """The error: measured minus predicted current [A]."""
        return self.current - self.i_model

    @property
    def n(self):
        return self.q.shape[1]

    @property
    def N(self):
        return self.q.shape[0]

    def inputs(self, joint=None):
        """Batched :class:`EffectInput` (all joints, or joint ``joint``'s columns)."""
        if joint is None:
            return EffectInput(q=self.q, qd=self.qd, qdd=self.qdd, t=self.t, tau=self.tau,
                               drive_gain=self.K, robot=self.robot, tau_dd=self.tau_dd)
        j = joint
        return EffectInput(q=self.q[:, j], qd=self.qd[:, j], qdd=self.qdd[:, j], t=self.t,
                           tau=self.tau[:, j], drive_gain=self.K[j], robot=self.robot,
                           tau_dd=self.tau_dd[:, j])

    def payload_regressor(self):
        if "payload" not in self._cache:
            self._cache["payload"] = payload_regressor(self.robot, self.q, self.qd, self.qdd)
        return self._cache["payload"]

    def gravity_jacobian(self):
        if "gjac" not in self._cache:
            self._cache["gjac"] = gravity_jacobian_batch(self.robot, self.q)
        return self._cache["gjac"]


def trajectory(data, cutoff: float | None = None):
    """``t, q, qd, qdd`` of a dataset; qdd (and a smooth qd) estimated when not recorded."""
    t = np.asarray(data.t, float)
    q = np.asarray(data.q, float)
    fs = 1.0 / float(np.median(np.diff(t)))
    if data.qdd is not None:
        return t, q, np.asarray(data.qd, float), np.asarray(data.qdd, float), fs
    c = cutoff or min(5.0, 0.2 * fs)
    qd = lowpass(np.asarray(data.qd, float), fs, c)
    qdd = differentiate(qd, t)
    return t, q, qd, qdd, fs


def context(robot, data, cutoff: float | None = None) -> Context:
    """Evaluate the model ``robot`` (with its effects) along ``data`` (a :class:`urhrc.io.Dataset`).

    The model's current is :func:`urhrc.model.evaluate.model_currents`: the rigid body (its
    rigid-body effects folded in) and eq. (23), then the torque effects (stateful ones by a scan
    over the recording), the measurement effects and a delay last: the same effects, in the
    same order, as the residual and the plant apply.
    """
    t, q, qd, qdd, fs = trajectory(data, cutoff)
    K = np.asarray(robot.drive_gain, float)
    tau = rigid_torque(robot, q, qd, qdd)
    # measured qdd is smooth already; estimated qdd (no data.qdd) gets a 5 Hz low-pass first
    tau_s = tau if data.qdd is not None or len(t) <= 30 else lowpass(tau, fs, min(5.0, 0.2 * fs))
    tau_dd = differentiate(differentiate(tau_s, t), t)
    t0 = t - t[0]
    i_model = model_currents(robot, t0, q, qd, qdd, tau, tau_dd)
    return Context(t=t0, q=q, qd=qd, qdd=qdd, current=np.asarray(data.current, float), K=K,
                   tau=tau, tau_dd=tau_dd, i_model=i_model, robot=robot, effects=tuple(robot.effects), fs=fs)


# ------------------------------------------------------------------ comparison


def binned(x, y, bins=15):
    """Mean of y in quantile bins of x: (centres, means)."""
    qs = np.unique(np.quantile(x, np.linspace(0, 1, bins + 1)))
    if len(qs) < 3:
        return np.array([float(np.mean(x))]), np.array([float(np.mean(y))])
    idx = np.clip(np.searchsorted(qs, x, side="right") - 1, 0, len(qs) - 2)
    c = np.array([x[idx == k].mean() if np.any(idx == k) else np.nan for k in range(len(qs) - 1)])
    m = np.array([y[idx == k].mean() if np.any(idx == k) else np.nan for k in range(len(qs) - 1)])
    return c, m


def position_spectrum(q, r, n_grid=512):
    """Amplitude of the error against position: (cycles per revolution (F,), amplitude (F,) [A]).

    The error is averaged in position bins over the range the joint covered and Fourier
    transformed, so a position-periodic ripple (cogging) shows as a peak.
    """
    lo, hi = float(np.min(q)), float(np.max(q))
    if hi - lo < 1e-3:
        return np.zeros(1), np.zeros(1)
    edges = np.linspace(lo, hi, n_grid + 1)
    idx = np.clip(np.searchsorted(edges, q, side="right") - 1, 0, n_grid - 1)
    s = np.bincount(idx, r, n_grid)
    c = np.bincount(idx, None, n_grid)
    ok = c > 0
    grid = np.interp(np.arange(n_grid), np.flatnonzero(ok), s[ok] / c[ok])
    grid = grid - grid.mean()
    amp = 2 * np.abs(np.fft.rfft(grid * np.hanning(n_grid))) / (0.5 * n_grid)
    cyc_per_rad = np.fft.rfftfreq(n_grid, (hi - lo) / n_grid)
    return cyc_per_rad * 2 * np.pi, amp


def xcorr_lag(r, x, fs, max_lag_s=0.2):
    """Lag [s] and normalised value of the largest cross-correlation of ``r`` with ``x``."""
    r = r - r.mean()
    x = x - x.mean()
    L = max(1, int(round(max_lag_s * fs)))
    den = np.sqrt(np.sum(r * r) * np.sum(x * x)) + 1e-300
    best = (0.0, 0.0)
    for k in range(-L, L + 1):
        if k >= 0:
            v = np.sum(r[k:] * x[:len(x) - k])
        else:
            v = np.sum(r[:k] * x[-k:])
        v /= den
        if abs(v) > abs(best[1]):
            best = (k / fs, v)
    return best


def compare(ctx: Context) -> dict:
    """Error statistics and views of the error per joint (JSON-able numbers).

    Returns a dict with per-joint lists: ``rms``, ``mean``, ``max_abs``, ``noise``,
    ``rms_over_noise``, ``current_rms``, ``corr`` (correlation of the error with velocity,
    sign of velocity, speed, acceleration, position, time, load), ``xcorr_qd`` /
    ``xcorr_qdd`` (lag [s], value), and ``spectrum_peak`` (cycles/rev, amplitude [A]).
    """
    r = ctx.r
    sig = noise_floor(r)
    out = {"rms": [], "mean": [], "max_abs": [], "noise": sig.tolist(), "rms_over_noise": [],
           "current_rms": [], "corr": [], "xcorr_qd": [], "xcorr_qdd": [], "spectrum_peak": []}
    for j in range(ctx.n):
        rj = r[:, j]
        rms = float(np.sqrt(np.mean(rj ** 2)))
        out["rms"].append(rms)
        out["mean"].append(float(rj.mean()))
        out["max_abs"].append(float(np.max(np.abs(rj))))
        out["rms_over_noise"].append(rms / float(sig[j]))
        out["current_rms"].append(float(np.sqrt(np.mean(ctx.current[:, j] ** 2))))
        feats = {"velocity": ctx.qd[:, j], "velocity sign": np.sign(ctx.qd[:, j]),
                 "speed": np.abs(ctx.qd[:, j]), "acceleration": ctx.qdd[:, j],
                 "position": ctx.q[:, j], "time": ctx.t, "load": ctx.tau[:, j]}
        cj = {}
        for k, v in feats.items():
            sv = np.std(v)
            cj[k] = 0.0 if sv < 1e-12 or np.std(rj) < 1e-12 else float(np.corrcoef(rj, v)[0, 1])
        out["corr"].append(cj)
        out["xcorr_qd"].append(list(xcorr_lag(rj, ctx.qd[:, j], ctx.fs)))
        out["xcorr_qdd"].append(list(xcorr_lag(rj, ctx.qdd[:, j], ctx.fs)))
        f, a = position_spectrum(ctx.q[:, j], rj)
        k = int(np.argmax(a[1:]) + 1) if len(a) > 1 else 0
        out["spectrum_peak"].append([float(f[k]), float(a[k])])
    return out
