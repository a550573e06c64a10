"""``urhrc diagnose``: where and why the model is wrong, and what to add.

    urhrc diagnose a.csv b.csv c.csv --robot ur10_identified/
    urhrc diagnose a.csv b.csv c.csv --robot ur10_identified/ --add stribeck:joint=3 --out ur10_v2/
    urhrc diagnose a.csv b.csv c.csv --robot ur10_v2/

With several recordings each candidate is fitted on all but one and scored on the one left out
(transfer checked; a candidate that makes one worse is rejected, with a message); with one
recording, on held-out time blocks of it (transfer unchecked). ``--add`` fits the effect on all
given recordings together. Joints on the command line are 1-based, as printed.
"""
from __future__ import annotations

import sys
from pathlib import Path


def _robot(arg):
    from urhrc.model.store import resolve_model
    return resolve_model(arg)


def main_diagnose(argv=None) -> int:
    from urhrc.commands._common import ArgumentParser, positive, reader_warnings
    ap = ArgumentParser(prog="urhrc diagnose", description=__doc__.split("\n")[0])
    ap.add_argument("recording", nargs="+", help="recording file(s) (ur_rtde CSV, UR10e log, .npz)")
    ap.add_argument("--robot", required=True, help="model folder (robot.json [+ effects]) or ur10/ur10e")
    ap.add_argument("--add", action="append", default=[], metavar="KIND[:joint=J][,NAME=VALUE]",
                    help="add this effect (parameters given are held fixed, the others fitted), refit it "
                         "and save the new model (repeatable)")
    ap.add_argument("--out", help="folder for the new model (with --add) and the report")
    ap.add_argument("--report", help="folder for the report (default: --out or ./diagnosis)")
    ap.add_argument("--json", action="store_true", help="print the machine-readable result")
    ap.add_argument("--max-effects", type=positive(int), default=3, help="how many effects to look for (> 0)")
    ap.add_argument("--trim", type=positive(float, zero=True), default=0.0,
                    help="seconds dropped at both ends of each recording")
    ap.add_argument("--quiet", action="store_true", help="no progress messages on stderr")
    a = ap.parse_args(argv)
    from urhrc import io
    from urhrc.diagnose import add_effect, before_after, diagnose, save_model
    from urhrc.report.diagnose import before_after_figure, before_after_table, write_diagnosis
    from urhrc.model.store import effect_from_spec
    try:                                  # every input checked before anything is computed or written
        model = _robot(a.robot)
        adds = [effect_from_spec(spec, n_joints=model.n) for spec in a.add]
        with reader_warnings("urhrc diagnose"):       # a dropped row is said, never silent
            parts = [io.load(f) for f in a.recording]
    except (ValueError, OSError) as exc:
        print(f"urhrc diagnose: error: {exc}", file=sys.stderr)
        return 2
    if a.trim > 0:
        trimmed = []
        for f, d in zip(a.recording, parts):
            idx = ((d.t >= d.t[0] + a.trim) & (d.t <= d.t[-1] - a.trim)).nonzero()[0]
            if idx.size < 2:
                print(f"urhrc diagnose: error: --trim {a.trim} s leaves nothing of {f}; fix: a smaller --trim",
                      file=sys.stderr)
                return 2
            trimmed.append(d.slice(int(idx[0]), int(idx[-1]) + 1))
        parts = trimmed
    names = [Path(f).name for f in a.recording]
    if len(set(names)) < len(names):
        names = list(a.recording)
    data = parts[0] if len(parts) == 1 else parts
    report_dir = Path(a.report or a.out or "diagnosis")
    from urhrc._progress import Reporter
    with Reporter("urhrc diagnose", quiet=a.quiet) as prog:      # the inputs are checked: now the work
        if a.add:
            new = model
            for spec, (kind, joint, fixed) in zip(a.add, adds):
                with prog.stage(f"adding {spec}: fitting it on {len(parts)} recording(s)"):
                    new = add_effect(new, data, kind, joint=None if joint < 0 else joint, **fixed)
            out = Path(a.out or "model_v2")
            f = save_model(new, out, provenance={"diagnose": {"added": a.add, "recordings": a.recording}})
            with prog.stage("scoring the model before and after"):
                ba = before_after(model, new, data)
                report_dir.mkdir(parents=True, exist_ok=True)
                before_after_figure(ba, report_dir / "before_after.png")
            print(f"added {', '.join(e.describe() for e in new.effects[len(model.effects):])}")
            print(before_after_table(ba))
            print(f"saved the new model to {f}")
            model = new
        how = ("each candidate fitted on all but one recording, scored on the one left out" if len(parts) > 1
               else "one recording: candidates scored on held-out time blocks")
        with prog.stage(f"diagnosing {len(parts)} recording(s) ({how}; the first fits compile)"):
            rep = diagnose(model, data, max_effects=a.max_effects, names=names)
        if rep.ctx is not None:
            with prog.stage("writing the report and its figures"):
                md = write_diagnosis(rep, report_dir)
    if a.json:
        print(rep.to_json())
    else:
        print(rep.text())
        if rep.ctx is not None:
            print(f"report: {md}")
    return 0 if rep.verdict != "bad input" else 1


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main_diagnose())
