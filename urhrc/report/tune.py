"""The files of a gains sweep (:func:`urhrc.tune.run_sweep`): results as JSON and CSV, the
Pareto front as Markdown and a figure."""
from __future__ import annotations

import csv
import json
import os

import numpy as np

from ..io.documents import jsonable
from ..tune.sweep import pareto
from ._mpl import pyplot

__all__ = ["write_sweep", "pareto_figure", "search_front_figure"]


def pareto_figure(P, front, detection_rate, names, path):
    """False alarms per hour against median delay for every point of a sweep, coloured by
    detection rate, with the Pareto front.

    Args:
      P: (n, 2) false alarms per hour (contact-free) [1/h], median detection delay [ms].
      front: indices of the Pareto-optimal points.
      detection_rate: (n,) fraction of contacts detected.
      names: the swept gains (for the title).
      path: the PNG written.
    """
    plt = pyplot()
    P, front = np.asarray(P), np.asarray(front, int)
    fig, ax = plt.subplots(figsize=(6, 4.5))
    sc = ax.scatter(P[:, 0], P[:, 1], c=np.asarray(detection_rate), cmap="viridis", s=22)
    if front.size:
        ax.plot(P[front, 0], P[front, 1], "r-o", ms=4, lw=1.2, label="Pareto front")
    fig.colorbar(sc, label="detection rate")
    ax.set_xlabel("false alarms per hour (contact-free)")
    ax.set_ylabel("detection delay, median [ms]")
    ax.set_title("sweep " + ", ".join(names))
    if front.size:
        ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def write_sweep(results: list, out_dir: str, meta: dict | None = None) -> dict:
    """``results.json``, ``results.csv``, ``pareto.png`` and ``summary.md`` in ``out_dir``; returns paths."""
    os.makedirs(out_dir, exist_ok=True)
    names = list(results[0]["point"])
    keys = ("detection_rate", "false_alarms_per_hour", "delay_median_ms", "delay_p95_ms", "isolation_accuracy",
            "false_alarms_per_hour_motion", "false_alarms_per_hour_polishing")
    P = np.array([[r["metrics"]["false_alarms_per_hour"], r["metrics"]["delay_median_ms"]] for r in results])
    front = pareto(P)
    paths = {"json": os.path.join(out_dir, "results.json"), "csv": os.path.join(out_dir, "results.csv"),
             "png": os.path.join(out_dir, "pareto.png"), "md": os.path.join(out_dir, "summary.md")}
    with open(paths["json"], "w") as f:
        json.dump(jsonable({"meta": meta or {}, "pareto": front.tolist(), "results": results}), f, indent=2)
    with open(paths["csv"], "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(names + list(keys) + ["pareto"])
        for i, r in enumerate(results):
            w.writerow([r["point"][k] for k in names] + [r["metrics"].get(k) for k in keys] + [int(i in front)])
    lines = ["| " + " | ".join(names) + " | det. rate | FA/h | delay p50 [ms] | delay p95 [ms] |",
             "|" + "---:|" * (len(names) + 4)]
    for i in front:
        r = results[i]
        m = r["metrics"]
        lines.append("| " + " | ".join(f"{r['point'][k]:.3g}" for k in names)
                     + f" | {m['detection_rate']:.3f} | {m['false_alarms_per_hour']:.1f} | {m['delay_median_ms']:.0f} | {m['delay_p95_ms']:.0f} |")
    with open(paths["md"], "w") as f:
        f.write("# Pareto front: false alarms vs detection delay\n\n" + "\n".join(lines) + "\n")
    try:
        pareto_figure(P, front, np.array([r["metrics"]["detection_rate"] for r in results]), names, paths["png"])
    except Exception as e:  # noqa: BLE001 - figures are optional
        paths["png"] = f"(no figure: {e})"
    return paths


def search_front_figure(false_alarm, delay_ms, misses, front, pick, path, title="search: every candidate"):
    """Median delay against false-alarm time for every candidate of a search
    (:func:`urhrc.tune.search.search`), coloured by missed pushes, with the Pareto front and the pick.

    Args:
      false_alarm: (N,) false-alarm time (fraction; the worst recording's). delay_ms: (N,) [ms].
      misses: (N,) missed events. front: indices of the front. pick: index of the pick.
      path: the PNG written.
    """
    plt = pyplot()
    fa, d = 100 * np.asarray(false_alarm, float), np.asarray(delay_ms, float)
    front = np.asarray(front, int)
    fig, ax = plt.subplots(figsize=(6, 4.5))
    sc = ax.scatter(np.maximum(fa, 1e-3), d, c=np.asarray(misses), cmap="viridis_r", s=8, alpha=0.6)
    if front.size:
        ax.plot(np.maximum(fa[front], 1e-3), d[front], "r-o", ms=4, lw=1.2, label="Pareto front (fewest misses)")
    ax.plot([max(fa[pick], 1e-3)], [d[pick]], "k*", ms=14, label="pick")
    fig.colorbar(sc, label="missed pushes")
    ax.set_xscale("log")
    ax.set_xlabel("false-alarm time, worst recording [%]")
    ax.set_ylabel("detection delay, median [ms]")
    ax.set_title(title)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path
