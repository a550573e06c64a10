"""Report of an identification: Table-1-like table, Figs. 4/7/8/9-like PNGs, Markdown, JSON
(``urhrc identify``'s ``report.md`` and ``summary.json``)."""
from __future__ import annotations

import json
from pathlib import Path

import jax
import numpy as np

from ..io.documents import jsonable as _j
from ..model import gravity_paper as gp
from ._mpl import pyplot as _plt
from ..identify.friction import friction_model
from ..identify.filtering import prepare
from ..identify.paper import predict_currents, static_poses

__all__ = ["table1", "table1_markdown", "figure_static", "figure_currents", "figure_friction",
           "write_report", "summary", "write_identify_report", "regime_table"]


_ext_coeffs = jax.jit(gp.extended_gravity_coefficients)


def table1(nominal, fit):
    """Rows ``(label, nominal, estimate, se)`` of Table 1 (extended gravity coefficients [A])."""
    with jax.enable_x64(True):
        nom = np.asarray(_ext_coeffs(nominal))
    return [(lab, float(nom[k]), float(fit.coeffs[k]), float(fit.se[k])) for k, lab in enumerate(fit.labels)]


def table1_markdown(rows):
    out = ["| coefficient | nominal [A] | estimated [A] | std. error [A] |", "|---|---:|---:|---:|"]
    out += [f"| {l} | {n:.4g} | {e:.4g} | {s:.2g} |" for l, n, e, s in rows]
    return "\n".join(out)


def figure_static(path, measured, nominal, estimated, title="Static poses (cf. Fig. 4)"):
    """Measured vs computed currents over a set of poses (N, 6) each."""
    plt = _plt()
    fig, ax = plt.subplots(3, 2, figsize=(10, 8), sharex=True)
    for j in range(6):
        a = ax.flat[j]
        a.plot(measured[:, j], "b.-", label="measured")
        a.plot(nominal[:, j], "r.-", label="nominal")
        a.plot(estimated[:, j], "g.-", label="identified")
        a.set_title(f"joint {j + 1}")
        a.set_ylabel("A")
    ax.flat[0].legend()
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=80)
    plt.close(fig)


def figure_currents(path, t, measured, curves: dict, title):
    """Measured vs model currents along a motion (cf. Figs. 7 and 9)."""
    plt = _plt()
    fig, ax = plt.subplots(3, 2, figsize=(11, 8), sharex=True)
    colors = ["b", "r", "m", "k"]
    for j in range(6):
        a = ax.flat[j]
        a.plot(t, measured[:, j], "g--", label="measured (filtered)")
        for c, (k, v) in zip(colors, curves.items()):
            a.plot(t, v[:, j], c, lw=1, label=k)
        a.set_title(f"joint {j + 1}")
        a.set_ylabel("A")
    ax.flat[0].legend(fontsize=7)
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=80)
    plt.close(fig)


def figure_friction(path, data, theta):
    """Friction data (residual currents vs velocity) and fitted eq. (23) per joint (cf. Fig. 8)."""
    plt = _plt()
    fig, ax = plt.subplots(3, 2, figsize=(10, 8))
    for j in range(6):
        a = ax.flat[j]
        if data[j] is not None:
            v, r = data[j][0], data[j][1]
            k = max(1, len(v) // 3000)
            a.plot(v[::k], r[::k], "g.", ms=1)
            vv = np.linspace(v.min(), v.max(), 400)
            a.plot(vv, friction_model(theta[j], vv), "b")
        a.set_title(f"joint {j + 1}")
        a.set_xlabel("qd [rad/s]")
        a.set_ylabel("A")
    fig.suptitle("Friction, eq. (23) (cf. Fig. 8)")
    fig.tight_layout()
    fig.savefig(path, dpi=80)
    plt.close(fig)


def summary(result, validation: dict | None = None) -> dict:
    """JSON-able summary of a :class:`~urhrc.identify.paper.PaperResult`."""
    r = result
    out = {"robot": r.robot.name, "drive_gain": r.robot.drive_gain,
           "drive_gain_se": np.concatenate([[r.k1.se if r.k1 else np.nan],
                                            r.gains.se[1:] if r.gains else np.full(5, np.nan)]),
           "gravity": {"labels": list(r.gravity.labels), "coeffs": r.gravity.coeffs, "se": r.gravity.se,
                       "offset": r.gravity.offset, "residual_std": r.gravity.residual_std,
                       "cond": r.gravity.cond, "n_poses": r.gravity.n_poses},
           "xi": r.xi, "xi_se": r.xi_se, "timings_s": r.timings}
    if r.friction is not None:
        out["friction"] = {"names": ["a", "b", "S", "alpha", "nu"], "theta": r.friction.theta,
                           "se": r.friction.se, "rms": r.friction.rms, "cost": r.friction.cost,
                           "method": r.friction.method}
    if r.friction_nm is not None:
        out["friction_nelder_mead"] = {"theta": r.friction_nm.theta, "cost": r.friction_nm.cost}
    if validation:
        out["validation"] = validation
    return _j(out)


def write_report(out_dir, result, validation_sets: dict | None = None, title="Identification report"):
    """Write ``report.md``, ``summary.json`` and PNG figures into ``out_dir``.

    Args:
      result: :class:`~urhrc.identify.paper.PaperResult`.
      validation_sets: ``{name: urhrc.io.Dataset}`` motions to compare measured and computed
        currents on (nominal; identified without friction; with friction).
    Returns:
      the summary dict.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    rows = table1(result.nominal, result.gravity)
    md = [f"# {title}", "", f"Robot `{result.robot.name}`; {result.gravity.n_poses} static poses.", "",
          "## Drive gains [N m/A]", "", "| joint | nominal | estimated | std. error |", "|---|---:|---:|---:|"]
    s = summary(result)
    for j in range(6):
        se = s["drive_gain_se"][j]
        md.append(f"| {j + 1} | {float(result.nominal.drive_gain[j]):.4f} | {float(result.robot.drive_gain[j]):.4f} | "
                  f"{'-' if se is None else f'{se:.3g}'} |")
    md += ["", "## Extended gravity coefficients (cf. Table 1)", "", table1_markdown(rows), ""]
    if result.friction is not None:
        md += ["## Friction, eq. (23)", "", "| joint | a | b | S | alpha | nu | RMS [A] |", "|---|---:|---:|---:|---:|---:|---:|"]
        for j in range(6):
            th, se = result.friction.theta[j], result.friction.se[j]
            md.append(f"| {j + 1} | " + " | ".join(f"{th[k]:.4g} ± {se[k]:.2g}" for k in range(5))
                      + f" | {result.friction.rms[j]:.3g} |")
        figure_friction(out / "fig8_friction.png", result.friction_data, result.friction.theta)
        md += ["", "![friction](fig8_friction.png)", ""]
    val = {}
    for name, ds in (validation_sets or {}).items():
        static = bool(np.all(np.abs(ds.qd) < 0.02))
        if static:
            q, i = static_poses(ds)
            z = np.zeros_like(q)
            cur = {"nominal": predict_currents(result.nominal, q, z, z, friction=False),
                   "identified": predict_currents(result.robot, q, z, z, result.gravity, friction=False)
                   + result.gravity.offset}
            figure_static(out / f"fig4_{name}.png", i, cur["nominal"], cur["identified"])
            md += [f"## Validation `{name}` (static)", "", f"![{name}](fig4_{name}.png)", ""]
            meas = i
        else:
            p = prepare(ds)
            cur = {"nominal": predict_currents(result.nominal, p.q, p.qd, p.qdd, friction=False),
                   "identified, no friction": predict_currents(result.robot, p.q, p.qd, p.qdd, result.gravity, friction=False),
                   "identified, with friction": predict_currents(result.robot, p.q, p.qd, p.qdd, result.gravity)}
            figure_currents(out / f"fig7_{name}.png", p.t, p.current,
                            {k: cur[k] for k in list(cur)[:2]}, "Without friction (cf. Fig. 7)")
            figure_currents(out / f"fig9_{name}.png", p.t, p.current,
                            {"identified": cur["identified, with friction"], "nominal": cur["nominal"]},
                            "With friction (cf. Fig. 9)")
            md += [f"## Validation `{name}`", "", f"![{name}](fig7_{name}.png)", f"![{name}](fig9_{name}.png)", ""]
            meas = p.current
        val[name] = {k: np.sqrt(np.mean(np.square(v - meas), axis=0)).tolist() for k, v in cur.items()}  # RMS
        md += ["| model | " + " | ".join(f"J{j + 1}" for j in range(6)) + " |", "|---|" + "---:|" * 6]
        md += [f"| {k} | " + " | ".join(f"{x:.3f}" for x in v) + " |" for k, v in val[name].items()]
        md += ["", "(RMS current error [A])", ""]
    s = summary(result, val)
    (out / "report.md").write_text("\n".join(md) + "\n", encoding="utf-8")
    (out / "summary.json").write_text(json.dumps(s, indent=1) + "\n", encoding="utf-8")
    return s


# ------------------------------------------------------------------ urhrc identify's report
_MODEL_LABEL = {"nominal": "nominal", "eq23": "eq. (23) only", "eq23+effects": "eq. (23) + the model's effects",
                "eq23+memory": "eq. (23) + effects + memory friction"}
_MODELS = ("nominal", "eq23", "eq23+effects", "eq23+memory")


def regime_table(err: dict) -> list:
    """Markdown rows of :func:`urhrc.identify.workflow.regime_errors`: RMS current error [A] per
    joint, per model and regime (moving |qd| > 0.05 rad/s, slow, at rest |qd| < 0.002 rad/s, and
    at rest after the joint's first motion in the recording), with the sample counts and the
    current's noise at rest."""
    J = " | ".join(f"J{j + 1}" for j in range(6))
    out = [f"| regime | model | {J} |", "|---|---|" + "---:|" * 6]
    f = lambda v: "-" if v is None or not np.isfinite(v) else f"{v:.3f}"      # noqa: E731
    for reg in ("moving", "slow", "rest", "rest_after_motion"):
        if not any(err["n"].get(reg, ())):
            continue
        label = "rest, after a recorded motion" if reg == "rest_after_motion" else reg
        for m in _MODELS:
            if m in err:
                out.append(f"| {label} | {_MODEL_LABEL[m]} | " + " | ".join(f(v) for v in err[m][reg]) + " |")
        out.append(f"| {label} | (samples) | " + " | ".join(str(int(v)) for v in err["n"][reg]) + " |")
    out.append("| rest | (current noise) | " + " | ".join(f(v) for v in err["noise"]) + " |")
    return out


def write_identify_report(out_dir, nominal, result, provenance):
    """``report.md`` and ``summary.json`` of ``urhrc identify`` (both procedures).

    Args:
      nominal: the nominal robot; result: the :class:`urhrc.identify.pipeline.IdentifyResult`;
        provenance: what the model folder stores.
    Returns:
      the summary dict.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    rec = result
    warnings, val_err = rec.warnings, rec.validation
    r, e23 = rec.robot, rec.eq23_robot
    md = ["# Identification report (`urhrc identify`)", "", f"Robot `{r.name}`.", "",
          f"**Procedure: {rec.method}.** {rec.why}", ""]
    if warnings:
        md += ["## WARNINGS", ""] + [f"- **WARNING**: {w}" for w in warnings] + [""]
    md += ["## Inputs", "", "| file | classified as | moving joints | payload | used for |", "|---|---|---|---|---|"]
    fit = set(map(str, provenance["split"]["fit"]))
    for f, kind, js, ld in rec.inputs:
        use = "fit" if str(f) in fit else "not fitted (predicted below)" if kind == "static" else "not used"
        md.append(f"| `{Path(f).name}` | {kind} | {', '.join(str(j + 1) for j in js) or '-'} | "
                  f"{'yes' if ld else 'no'} | {use} |")
    for f in provenance["split"]["validate"]:
        md.append(f"| `{Path(f).name}` | (validation) | | | validation only |")
    c = rec.convergence or {}
    md += ["", "## Convergence", "", f"- {c.get('reason', '-')}"]
    if "iterations" in c and rec.method == "full":
        md += [f"- {c['iterations']} LM iterations of at most {c['max_iterations']} ({c['accepted_steps']} accepted), "
               f"cost {c['cost0']:.6g} -> {c['cost']:.6g}; converged: {'yes' if c['converged'] else '**NO**'}"]
    md += ["", "## Drive gains [N m/A]", "", "| joint | nominal | identified | std. error |", "|---|---:|---:|---:|"]
    se = np.asarray(rec.K_se if rec.K_se is not None else np.full(6, np.nan), float)
    for j in range(6):
        md.append(f"| {j + 1} | {float(nominal.drive_gain[j]):.4f} | {float(r.drive_gain[j]):.4f} | "
                  f"{'-' if not np.isfinite(se[j]) else f'{se[j]:.2g}'} |")
    md += ["", "## Link masses [kg]", "", "| link | nominal | identified |", "|---|---:|---:|"]
    md += [f"| {j + 1} | {float(nominal.mass[j]):.3f} | {float(r.mass[j]):.3f} |" for j in range(6)]
    if rec.method == "paper":
        md += ["", "## Extended gravity coefficients (cf. Table 1)", "",
               table1_markdown(table1(nominal, rec.paper.gravity))]
    fr = e23.friction
    md += ["", "## Friction, eq. (23) (current units)", "", "| joint | a [A s/rad] | b [A] | S [A] | alpha [s/rad] | nu [rad/s] |",
           "|---|---:|---:|---:|---:|---:|"]
    md += [f"| {j + 1} | {fr.a[j]:.4g} | {fr.b[j]:.4g} | {fr.S[j]:.4g} | {fr.alpha[j]:.4g} | {fr.nu[j]:.4g} |"
           for j in range(6)]
    mf = rec.memory
    if mf is not None:
        md += ["", "## Friction with memory (`memory_friction`, Dahl; second stage on the residual)", "",
               "Fitted per joint on the slow and rest samples (|qd| <= 0.05 rad/s) of the fit runs; kept "
               "where it lowers their RMS by more than 10 %.", "",
               "| joint | kept | fh [A] | delta [rad] | alpha [s/rad] | RMS before [A] | RMS after [A] |",
               "|---|---|---:|---:|---:|---:|---:|"]
        md += [f"| {j + 1} | {'yes' if mf.accepted[j] else 'no'} | {mf.fh[j]:.4g} | {mf.delta[j]:.3g} | "
               f"{mf.alpha[j]:.3g} | {mf.rms_before[j]:.3f} | {mf.rms_after[j]:.3f} |" for j in range(6)]
    rows = list(rec.effect_rows)
    if rows:
        md += ["", "## The nominal model's effects", "",
               "Every effect the nominal model carries is kept. Per-joint kinds are fitted inside the LM together "
               "with the rigid body and eq. (23), after a search of their nonlinear parameters on the residual "
               "(diagnosis's fitter); other kinds are refitted on the residual of all fit runs; `memory_friction` "
               "by its own stage; kinds the data cannot tell apart are kept as given (why below).", "",
               "| effect | joint | action | given | identified (± std. error) | why held |", "|---|---|---|---|---|---|"]
        for r_ in rows:
            se = r_.get("se") or {}
            after = ", ".join(f"{k}={v:.4g}" + (f" ± {se[k]:.2g}" if k in se else "") for k, v in r_["after"].items())
            before = ", ".join(f"{k}={v:.4g}" for k, v in r_["before"].items())
            md.append(f"| {r_['kind']} | {'all' if r_['joint'] < 0 else r_['joint'] + 1} | {r_['action']} | {before} | "
                      f"{after} | {r_['why'] if r_['action'] != 'refitted' else ''} |")
        if rec.effects_rms is not None:
            b, a = rec.effects_rms
            md += ["", "Residual RMS on the fit runs [A], effects as given -> identified: "
                   + ", ".join(f"J{j + 1} {b[j]:.3f} -> {a[j]:.3f}" for j in range(len(b)))]
    figs = sorted(f.name for f in out.glob("fig*.png"))
    if figs:
        md += ["", "## Figures", ""] + [f"![{f}]({f})" for f in figs]
    if val_err:
        md += ["", "## Prediction of recordings not fitted", "",
               "RMS current error [A] per joint; the measured current filtered like the fit data (4 Hz, "
               "zero-phase); regimes from each joint's own controller velocity.", ""]
        for name, err in val_err.items():
            md += [f"### `{name}`", ""] + regime_table(err) + [""]
    summ = {"method": rec.method, "why": rec.why, "robot": r.name, "drive_gain": r.drive_gain,
            "drive_gain_se": se, "nominal_drive_gain": nominal.drive_gain, "mass": r.mass,
            "convergence": c, "friction": {k: getattr(fr, k) for k in ("a", "b", "S", "alpha", "nu")},
            "memory_friction": None if mf is None else {"fh": mf.fh, "delta": mf.delta, "alpha": mf.alpha,
                                                        "kept": mf.accepted.tolist(), "rms_before": mf.rms_before,
                                                        "rms_after": mf.rms_after},
            "validation": val_err, "warnings": list(warnings), "split": provenance["split"],
            "effects": provenance.get("effects", [])}
    summ = _j(summ)
    (out / "report.md").write_text("\n".join(md) + "\n", encoding="utf-8")
    (out / "summary.json").write_text(json.dumps(summ, indent=1) + "\n", encoding="utf-8")
    return summ
