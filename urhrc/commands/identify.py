"""``urhrc identify``: a model folder from the recordings you have.

    urhrc identify RECORDING... [--payload RECORDING... --payload-mass KG] --robot ur10e \\
                   [--validate RECORDING...] --out m/

Each positional (and ``--payload``) recording is classified by its motion: every joint at rest
-> static poses; one joint moving -> a single-joint run; several -> an excitation run. With
static poses with and without the payload (>= 20 each) the paper's procedure runs (Gaz,
Magrini, De Luca 2018, Sec. 4: gravity, drive gains, then friction on the single-joint runs);
otherwise the full identification (all inertials, gains, eq. (23) friction and rotor inertias by
Levenberg-Marquardt on the moving runs; the payload mass fixes the gains' scale, without it K_1
is held at its nominal value). Friction with memory (``memory_friction``, Dahl) is then fitted
per joint on what eq. (23) leaves at low speed and at rest (a second stage on the residual) and
kept where it helps. The command says which procedure ran and why, on stderr and in the report.

A nominal model folder (``--robot m/``) that carries effects (``Robot.effects``, e.g. written by
``urhrc diagnose --add``) keeps every one of them in the identified model, refitted: per-joint
kinds (stribeck, spring, cogging, ...) inside the full identification's LM with the rest, after a
search of their nonlinear parameters on the residual (diagnosis's ``fit_fixed``) between two LM
rounds; other kinds on the residual of all fit runs (the paper's procedure: of its single-joint
runs); ``memory_friction`` by its own stage, in place. Kinds the rigid-body fit owns (payload,
armature, tilt) or that the data cannot tell apart are kept at their given values, with an info
line saying why. stderr, the report and ``robot.json``'s provenance (``effects``) list the
parameters before and after.

The paper-style flags of earlier versions still work beside the positional files:
``--static`` (poses without payload), ``--static-payload``, ``--joint1``/``--joint1-payload``,
``--friction`` (single-joint runs).

Writes ``--out``/``robot.json`` (a model folder: ``urhrc.load_model``, ``--robot`` of every
command; provenance: procedure, input files, the fit/validation split), ``report.md`` and
``summary.json``. Input mistakes stop it before anything is written (exit 2, one line on
stderr). Progress goes to stderr (stage, LM iteration and cost) every ~2 s unless ``--quiet``;
WARNING lines (not converged, a model worse than the nominal one on validation data, gains or
masses far from nominal) are printed even then; ``--strict`` turns them into exit status 1.
"""
from __future__ import annotations

import argparse
import glob
import json
import sys
import warnings
from pathlib import Path

from urhrc.commands._common import reader_warnings

__all__ = ["main_identify", "build_parser"]


class _InputError(ValueError):
    """A mistake in the command line or its files (exit 2, nothing written)."""


def _files(patterns):
    out = []
    for p in patterns or []:
        g = sorted(glob.glob(p))
        out += g if g else [p]
    return out


def build_parser():
    from urhrc.commands._common import ArgumentParser           # one-line argparse errors, exit 2
    p = ArgumentParser(prog="urhrc identify", description="a model folder from the recordings you have (see the module docstring)",
                                formatter_class=argparse.RawDescriptionHelpFormatter,
                                epilog="example (the shared UR10e data): see docs/identification_ur10e.md")
    p.add_argument("recordings", nargs="*", metavar="RECORDING",
                   help="recordings without payload: excitation runs, single-joint runs, static poses (globs ok)")
    p.add_argument("--payload", nargs="+", metavar="RECORDING", help="recordings with the payload (globs ok)")
    p.add_argument("--payload-mass", type=float, help="payload mass [kg] (needed with --payload/--static-payload)")
    p.add_argument("--payload-com", type=float, nargs=3, metavar=("X", "Y", "Z"),
                   help="payload centre of mass in the flange frame [m] (default: estimated by the full "
                        "identification, 0 0 0 for the paper's)")
    p.add_argument("--robot", default="ur10", help="nominal model: ur10, ur10e or a model folder (default ur10)")
    p.add_argument("--validate", nargs="+", metavar="RECORDING", default=[],
                   help="recordings to predict, not fitted (globs ok)")
    p.add_argument("--out", required=True, help="output folder (robot.json, report.md, summary.json)")
    p.add_argument("--procedure", choices=("auto", "paper", "full"), default="auto",
                   help="auto (default): the paper's when static poses with and without payload are given")
    p.add_argument("--memory-friction", choices=("auto", "off"), default="auto",
                   help="fit friction with memory on the residual and keep it where it helps (default auto)")
    p.add_argument("--rest-value", choices=("fitted", "auto"), default="fitted",
                   help="eq. (23)'s value at rest: as fitted (default), or chosen per joint by leave-one-run-out "
                        "over the fit runs (urhrc.identify.rest; docs/identification_ur10e.md)")
    p.add_argument("--iters", type=int, default=80, help="full identification: most LM iterations (default 80)")
    p.add_argument("--stride", type=int, default=3, help="full identification: every n-th sample (default 3)")
    p.add_argument("--quiet", action="store_true", help="no progress on stderr (warnings still)")
    p.add_argument("--strict", action="store_true", help="exit 1 if any WARNING was given (the model is written)")
    g = p.add_argument_group("paper-style inputs (optional, beside the positional files)")
    g.add_argument("--static", nargs="+", help="static poses without payload")
    g.add_argument("--static-payload", nargs="+", help="the same poses with the payload")
    g.add_argument("--joint1", help="joint-1-only motion without payload (for K_1)")
    g.add_argument("--joint1-payload", help="the same motion with the payload")
    g.add_argument("--friction", nargs="+", help="single-joint motions (globs ok)")
    g.add_argument("--cutoff", type=float, default=1.0, help="paper: current filter cutoff [Hz] (paper: 1)")
    g.add_argument("--q-cutoff", type=float, default=2.0, help="paper: position filter cutoff [Hz]")
    g.add_argument("--order", type=int, default=4, help="paper: Butterworth order (paper: 4)")
    g.add_argument("--method", choices=("lm", "nelder-mead"), default="lm", help="paper: friction fit")
    return p


# ------------------------------------------------------------------ progress
class _Progress:
    """:class:`urhrc.identify.pipeline.Progress` on stderr through :class:`urhrc._progress.Reporter`:
    stage lines (a ticking status on a terminal, a heartbeat every ~2 s on a pipe), the LM's
    iterations as a bar with its ETA; WARNING lines even when quiet."""

    def __init__(self, quiet: bool, period: float = 2.0):
        from urhrc._progress import Reporter
        self.quiet, self.iters, self.warnings, self._bar = quiet, None, [], None
        self.rep = Reporter("urhrc identify", quiet=quiet, every=period).__enter__()

    def _close_bar(self):
        if self._bar is not None:
            self._bar.__exit__(None, None, None)
            self._bar = None

    def stage(self, name, announce: bool = True):
        self._close_bar()
        self.rep.begin(name, announce=announce)

    def info(self, msg):
        self.rep.say(msg)

    def warn(self, msg):
        from tqdm import tqdm
        self.warnings.append(msg)
        tqdm.write(f"urhrc identify: WARNING: {msg}", file=sys.stderr)
        sys.stderr.flush()

    def lm(self, k, cost, lam):          # called from inside the compiled LM loop
        if self.iters and self._bar is None:
            self._bar = self.rep.bar(int(self.iters), "LM iterations")
        if self._bar is not None:
            self._bar.update(max(int(k) - self._bar.n, 0), cost=float(cost))

    def close(self):
        self._close_bar()
        self.rep.end()
        self.rep.__exit__(None, None, None)


# ------------------------------------------------------------------ inputs
def _one_line(exc) -> str:
    return " ".join(str(exc).split())


def _sniff(path: Path, flag: str):
    """Refuse files that are not recordings (model folders, gains, step files) with a hint."""
    if path.is_dir():
        if (path / "robot.json").exists():
            raise _InputError(f"{flag} {str(path)!r} is a model folder, not a recording; fix: give it as --robot, "
                              "and recordings (.csv, .npz) as inputs")
        raise _InputError(f"{flag} {str(path)!r} is a folder; fix: give recording files (globs ok: 'dir/*.csv')")
    with open(path, "rb") as f:
        head = f.read(4096)
    text = head.lstrip()
    if path.suffix.lower() == ".json" or text[:1] == b"{":
        fmt = "JSON"
        try:
            fmt = json.loads(path.read_text(encoding="utf-8")).get("format", "JSON")
        except (ValueError, AttributeError, UnicodeDecodeError):
            pass
        raise _InputError(f"{flag} {str(path)!r} is a {fmt} file, not a recording; fix: pass measurement files "
                          "(.csv as ur_rtde or the UR10e logs write them, or .npz from urhrc.io.save)")


def _load(path, flag, prog):
    from urhrc import io
    p = Path(path)
    if not p.exists():
        raise _InputError(f"{flag} {path!r}: no such file; fix: check the path (globs are expanded)")
    _sniff(p, flag)
    with reader_warnings("urhrc identify"):          # a dropped row is said, never silent (even --quiet)
        try:
            ds = io.load(p)
        except (io.DataFileError, io.DatasetError, ValueError, OSError) as exc:
            raise _InputError(f"{flag} {path!r}: {_one_line(exc)}") from None
    return ds


def _inputs(a, prog):
    """Everything the command needs, loaded and checked before any computation or file is written."""
    from urhrc.model.robot import RobotDescriptionError
    from urhrc.model.store import resolve_model
    from urhrc.identify import check_robot_name
    from urhrc.identify.errors import IdentificationError
    from urhrc.identify.workflow import classify
    try:
        nominal = resolve_model(a.robot)
    except (RobotDescriptionError, OSError, ValueError) as exc:
        raise _InputError(_one_line(exc)) from None
    out = Path(a.out)
    if out.exists() and not out.is_dir():
        raise _InputError(f"--out {a.out!r} is a file; fix: give a folder (it is created)")
    if a.iters < 1 or a.stride < 1:
        raise _InputError(f"--iters and --stride must be >= 1, got {a.iters}, {a.stride}")
    items = []                  # (path, ds, kind, joints, loaded, role)
    groups = [(a.recordings, "RECORDING", False, None), (a.payload, "--payload", True, None),
              (a.static, "--static", False, "static"), (a.static_payload, "--static-payload", True, "static"),
              ([a.joint1] if a.joint1 else [], "--joint1", False, "single"),
              ([a.joint1_payload] if a.joint1_payload else [], "--joint1-payload", True, "single"),
              (a.friction, "--friction", False, "single")]
    for pats, flag, loaded, want in groups:
        for f in _files(pats):
            ds = _load(f, flag, prog)
            try:
                check_robot_name(nominal, ds, f"{flag} {f}")
            except IdentificationError as exc:
                raise _InputError(_one_line(exc)) from None
            kind, joints = classify(ds)
            if want == "static" and kind != "static":
                raise _InputError(f"{flag} {f!r}: joints {_j(joints)} move, it is not a static-pose recording; "
                                  "fix: give it as a positional RECORDING (it is classified by its motion)")
            if want == "single" and kind == "static":
                raise _InputError(f"{flag} {f!r}: no joint moves; fix: give single-joint runs")
            items.append((f, ds, kind, joints, loaded))
    if not items:
        raise _InputError("no recordings given; fix: urhrc identify RECORDING... --robot ur10e --out m/")
    if any(it[4] for it in items) and not a.payload_mass:
        raise _InputError("payload recordings need --payload-mass KG (the payload's mass fixes the gains' scale)")
    if a.payload_mass is not None and not (a.payload_mass > 0):
        raise _InputError(f"--payload-mass must be > 0 [kg], got {a.payload_mass}")
    if a.payload_mass and not any(it[4] for it in items):
        raise _InputError("--payload-mass is given but no payload recording; fix: add --payload RECORDING...")
    fitted = {str(Path(it[0]).resolve()) for it in items}
    val = []
    for f in _files(a.validate):
        ds = _load(f, "--validate", prog)
        try:
            check_robot_name(nominal, ds, f"--validate {f}")
        except IdentificationError as exc:
            raise _InputError(_one_line(exc)) from None
        if str(Path(f).resolve()) in fitted:
            raise _InputError(f"--validate {f!r} is also a fit input; fix: validate on recordings you did not fit")
        val.append((f, ds, classify(ds)[0]))
    return nominal, items, val


def _j(joints):
    return ", ".join(str(j + 1) for j in joints)


def _name(path):
    return Path(path).name


def main_identify(argv=None) -> int:
    """Entry point; returns the exit status (2: input or identification error, one line on stderr)."""
    a = build_parser().parse_args(argv)
    from urhrc.commands._common import starting
    starting("urhrc identify", a.quiet, "JAX and SciPy")
    from urhrc.identify.errors import IdentificationError
    prog = _Progress(a.quiet)
    try:
        return _main(a, prog, list(sys.argv[1:] if argv is None else argv))
    except (_InputError, IdentificationError) as exc:
        prog.close()
        print(f"urhrc identify: error: {_one_line(exc)}", file=sys.stderr)
        return 2
    finally:
        prog.close()


def _options(a):
    from urhrc.identify.pipeline import IdentifyOptions
    return IdentifyOptions(procedure=a.procedure, memory_friction=a.memory_friction, rest_value=a.rest_value,
                           iters=a.iters, stride=a.stride, payload_com=tuple(a.payload_com) if a.payload_com else None,
                           cutoff=a.cutoff, q_cutoff=a.q_cutoff, order=a.order, friction_method=a.method,
                           joint1=a.joint1, joint1_payload=a.joint1_payload, friction=tuple(_files(a.friction)))


def _main(a, prog, argv) -> int:
    from urhrc.model.store import save_model
    from urhrc.identify.pipeline import identify_model
    from urhrc.report.identify import write_identify_report
    prog.stage("loading and checking the recordings", announce=False)   # an input error is the only line
    nominal, items, val = _inputs(a, prog)
    for f, ds, kind, joints, loaded in items:
        what = {"static": "static poses", "single": f"single-joint run (joint {_j(joints)})",
                "excitation": f"excitation run (joints {_j(joints)})"}[kind]
        prog.info(f"{_name(f)}: {what}{', with payload' if loaded else ''}; {ds.n_samples} samples, {ds.duration:.1f} s")
    res = identify_model([it[1] for it in items if not it[4]], nominal=nominal,
                         payload=[it[1] for it in items if it[4]], payload_mass=a.payload_mass,
                         validate=[ds for _, ds, _ in val], names=[it[0] for it in items if not it[4]],
                         payload_names=[it[0] for it in items if it[4]], validate_names=[f for f, _, _ in val],
                         options=_options(a), progress=prog)
    prog.stage("writing the model folder and the report")
    prov = {"command": "urhrc identify " + " ".join(argv), "method": res.method, "why": res.why,
            "inputs": [{"file": str(f), "kind": k, "moving_joints": [j + 1 for j in js], "payload": bool(ld)}
                       for f, k, js, ld in res.inputs],
            "split": {"fit": [str(f) for f in res.fit], "unused": [str(f) for f in res.unused],
                      "validate": [str(f) for f, _, _ in val]},
            "payload_mass": a.payload_mass, "convergence": res.convergence, "warnings": list(res.warnings),
            "effects": [{"kind": r["kind"], "joint": r["joint"] + 1, "action": r["action"], "why": r["why"],
                         "before": r["before"], "after": r["after"], "se": r.get("se") or {}}
                        for r in res.effect_rows]}
    save_model(res.robot, a.out, provenance=prov)
    if res.method == "paper":       # the paper's figures (Figs. 4, 7-9 like); report.md is replaced below
        from urhrc.report.identify import write_report
        write_report(a.out, res.paper, {Path(f).stem: ds for f, ds, kind in val if kind != "static"})
    write_identify_report(a.out, nominal, res, prov)
    prog.close()
    n_w = len(res.warnings)
    print(f"identified model ({res.method}) written to {Path(a.out) / 'robot.json'} (report.md, summary.json)"
          + (f"; {n_w} WARNING(s), see above and report.md" if n_w else ""))
    return 1 if (a.strict and n_w) else 0


if __name__ == "__main__":
    sys.exit(main_identify())
