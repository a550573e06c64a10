"""The figure of ``urhrc detect``, like the paper's Figs. 11-13."""
from __future__ import annotations

import numpy as np

from ._mpl import pyplot

__all__ = ["detection_figure", "save_detection_figure"]


def detection_figure(t, out: dict, events: list[dict] | None = None, title: str = ""):
    """Residual per joint with its thresholds, contact bands, isolated link and labelled events.

    Args:
      t: (N,) [s]. out: :func:`urhrc.detect.core.run_detection` results (``r``, ``th``,
        ``baseline``, ``contact``, ``link``). events: labelled events (shaded green), or None.

    Returns:
      a matplotlib Figure (the caller saves it).
    """
    plt = pyplot()
    r, th, b = out["r"], out["th"], out["baseline"]
    n = r.shape[1]
    c = np.asarray(out["contact"], bool)
    fig, axes = plt.subplots(n + 1, 1, figsize=(9, 1.45 * (n + 1) + 0.6), sharex=True)

    def bands(ax):
        for ev in events or []:
            ax.axvspan(ev["t_start"], ev["t_end"], color="tab:green", alpha=0.18, lw=0)
        d = np.diff(np.concatenate([[0], c.astype(np.int8), [0]]))
        for a, e in zip(np.flatnonzero(d == 1), np.flatnonzero(d == -1)):
            ax.axvspan(t[a], t[min(e, len(t) - 1)], color="tab:red", alpha=0.15, lw=0)

    for j in range(n):
        ax = axes[j]
        bands(ax)
        ax.plot(t, r[:, j], lw=0.8, color="k", label="r")
        ax.plot(t, b[:, j] + th[:, j], lw=0.6, color="tab:red", ls="--", label="threshold")
        ax.plot(t, b[:, j] - th[:, j], lw=0.6, color="tab:red", ls="--")
        if np.any(b[:, j] != 0):
            ax.plot(t, b[:, j], lw=0.6, color="tab:blue", label="baseline")
        ax.set_ylabel(f"$r_{j + 1}$ [N m]", fontsize=8)
        ax.tick_params(labelsize=7)
    axes[0].legend(fontsize=7, loc="upper right", ncol=3)
    ax = axes[n]
    bands(ax)
    ax.step(t, out["link"], where="post", color="tab:purple", lw=0.9)
    ax.set_ylim(-0.3, n + 0.5)
    ax.set_yticks(range(0, n + 1))
    ax.set_ylabel("link", fontsize=8)
    ax.set_xlabel("t [s]  (red: contact flagged, green: labelled event)", fontsize=8)
    ax.tick_params(labelsize=7)
    if title:
        fig.suptitle(title, fontsize=9)
    fig.tight_layout()
    return fig


def save_detection_figure(path, t, out: dict, events: list[dict] | None = None, title: str = ""):
    """:func:`detection_figure` written to ``path`` (PNG) and closed; returns ``path``."""
    fig = detection_figure(t, out, events, title)
    fig.savefig(path, dpi=110)
    pyplot().close(fig)
    return path
