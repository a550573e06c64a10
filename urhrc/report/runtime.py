"""The figure of a simulated session (``urhrc run`` on the sim backend), like the paper's Fig. 14."""
from __future__ import annotations

import os

from .. import _interrupt
from ._mpl import pyplot

__all__ = ["fig14_figure"]


def fig14_figure(ds, H, phases, fig):
    """End-effector position, joints, the operator's force and the residual with its contact
    bands over a session, the scenario's phases shaded.

    Args:
      ds: the session log (:class:`urhrc.io.Dataset`, labels ``r`` (T, 6) [N m] and ``contact``).
      H: the plant's history (``SimBackend.arrays()``: ``t`` [s], ``p_true`` (T, 3) [m],
        ``f_true`` (T, 3) [N]).
      phases: name -> (t_start, t_end) [s] of the scenario's phases.
      fig: the PNG written (a Ctrl-C while it is written leaves no half-written file).
    """
    plt = pyplot()
    lab = ds.labels
    t = ds.t
    fig_, ax = plt.subplots(4, 1, figsize=(9, 10), sharex=True)
    n = min(len(H["t"]), len(t))
    for k, c in enumerate("xyz"):
        ax[0].plot(H["t"][:n], H["p_true"][:n, k], label=f"p_{c}")
    ax[0].set_ylabel("EE position [m]")
    for k in range(6):
        ax[1].plot(t, ds.q[:, k], label=f"q{k + 1}")
    ax[1].set_ylabel("joints [rad]")
    for k, c in enumerate("xyz"):
        ax[2].plot(H["t"][:n], H["f_true"][:n, k], label=f"f_{c}")
    ax[2].set_ylabel("operator force on part [N]")
    for k in range(6):
        ax[3].plot(t, lab["r"][:, k], label=f"r{k + 1}")
    c = lab["contact"].astype(bool)
    ax[3].fill_between(t, 0, 1, where=c, color="r", alpha=0.1, transform=ax[3].get_xaxis_transform(), label="contact")
    ax[3].set_ylabel("residual [N m]")
    ax[3].set_xlabel("t [s]")
    for a in ax:
        a.legend(loc="upper right", ncol=7, fontsize=7)
        a.grid(alpha=0.3)
        for (a0, a1), col in zip(phases.values(), ("C2", "C3", "C4")):
            a.axvspan(a0, a1, color=col, alpha=0.07)
    fig_.suptitle("urhrc run (sim): polishing 4-8 s, push 10-15 s, both 16-22 s")
    fig_.tight_layout()
    os.makedirs(os.path.dirname(os.path.abspath(fig)), exist_ok=True)
    with _interrupt.deferred():              # a Ctrl-C leaves no half-written PNG
        fig_.savefig(fig, dpi=110)
    plt.close(fig_)
    return fig
