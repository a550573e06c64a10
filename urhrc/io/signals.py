"""Recorded signals: the zero-phase Butterworth low-pass and the numerical derivative that
identification (:mod:`urhrc.identify.filtering`, paper Sec. 4.2 and 4.4) and diagnosis both apply
to recordings. Pure numpy/scipy; it sits in the lowest layer so that every layer filters a
recording the same way.
"""
from __future__ import annotations

import numpy as np
from scipy import signal

__all__ = ["SignalError", "lowpass", "differentiate"]


class SignalError(ValueError):
    """A signal cannot be filtered as asked (rate, cutoff or length); the message says the fix."""


def lowpass(x, fs: float, cutoff: float = 1.0, order: int = 4, axis: int = 0):
    """Zero-phase Butterworth low-pass of ``x`` along ``axis`` (``filtfilt``, Gustafsson's initial
    conditions).

    Args:
      x: samples (N, ...); fs: sampling rate [Hz]; cutoff [Hz] (below fs / 2); order: filter order.
    Returns:
      filtered array, same shape.
    Raises:
      SignalError: a rate that is not positive, a cutoff at or above Nyquist, too few samples.
    """
    x = np.asarray(x, float)
    if not np.isfinite(fs) or fs <= 0:
        raise SignalError(f"sampling rate {fs} Hz is not positive; fix: pass time stamps that increase")
    if cutoff >= 0.5 * fs:
        raise SignalError(f"filter cutoff {cutoff} Hz is not below the Nyquist frequency {0.5 * fs} Hz; "
                          "fix: lower the cutoff")
    b, a = signal.butter(order, cutoff / (0.5 * fs))
    padlen = 3 * max(len(a), len(b))
    if x.shape[axis] <= padlen:
        raise SignalError(f"only {x.shape[axis]} samples: too few to filter (need > {padlen}); "
                          "fix: record longer experiments")
    return signal.filtfilt(b, a, x, axis=axis, method="gust")


def differentiate(x, t):
    """Second-order central differences of ``x`` (N, ...) w.r.t. ``t`` (N,) (one-sided at ends)."""
    return np.gradient(np.asarray(x, float), np.asarray(t, float), axis=0, edge_order=2)
