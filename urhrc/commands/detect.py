"""``urhrc detect RECORDING... --robot m/ [--gains g.json] [--events e.csv] [--out DIR] [--json]``.

Runs the step that ``urhrc export`` compiles over whole recordings (one jitted scan per
recording, at the recording's own rate), writes per row the residual, contact flag and isolated
link (``DIR/<name>.detect.csv``, readable by ``urhrc.io.load``) and a figure like the paper's
Figs. 11-13 (``DIR/<name>.detect.png``), and prints the contact episodes and, with ``--events``,
detection metrics. Exit status: 0 ok, 1 a ``--min-detection`` / ``--max-false`` bar missed,
2 an input mistake (one line on stderr).
"""
from __future__ import annotations

import json
import sys
from pathlib import Path


from urhrc.commands._common import reader_warnings


def detect_parser():
    from urhrc.commands._common import ArgumentParser          # one-line errors, exit 2, like every command
    p = ArgumentParser(prog="urhrc detect", description="contact detection over recordings, scored against labelled events")
    p.add_argument("recordings", nargs="+", metavar="RECORDING",
                   help="UR10e 31-column log, ur_rtde CSV or urhrc .csv/.npz")
    p.add_argument("--robot", required=True, help="ur10, ur10e or a model folder (robot.json), as `urhrc export --robot`")
    p.add_argument("--gains", default=None, help="gains JSON (default: the paper's)")
    p.add_argument("--events", action="append", default=None,
                   help="CSV t_start,t_end[,link] [s], once per recording in the same order")
    p.add_argument("--out", default="out/detect", help="folder for the per-row CSV and the figure (default out/detect)")
    p.add_argument("--rate", type=float, default=None, help="[Hz] must match the recording's own rate")
    p.add_argument("--json", action="store_true", help="print episodes and metrics as JSON")
    p.add_argument("--min-detection", type=float, default=None, help="exit 1 if the detection rate is below this")
    p.add_argument("--max-false", type=float, default=None,
                   help="exit 1 if the false-alarm time fraction is above this")
    p.add_argument("--no-figure", action="store_true", help="skip the figure")
    p.add_argument("--quiet", action="store_true", help="no progress messages on stderr")
    return p


def _fail(msg: str) -> int:
    print(f"urhrc detect: error: {msg}", file=sys.stderr)
    return 2


def _read_gains(path):
    if path is None:
        return {}
    from urhrc.io.documents import read_json
    g = read_json(path, "--gains file", "pass a gains JSON (urhrc.io.gains), or leave --gains out for the paper's")
    return {k: v for k, v in g.items() if not str(k).startswith("_")}


def _result_dataset(ds, res, name):
    import numpy as np
    from urhrc import io
    labels = {"r": res["r"], "contact": res["contact"].astype(bool), "link": res["link"].astype(np.int64),
              "threshold": res["th"], "baseline": res["baseline"], "reason": res["reason"].astype(np.int64)}
    meta = {"source": str(name), "what": "urhrc detect: residual r [N m], contact flag, isolated link (1..n, 0 none)"}
    return io.Dataset(t=ds.t, q=ds.q, qd=ds.qd, current=ds.current, labels=labels, robot=ds.robot, meta=meta)


def main_detect(argv=None) -> int:
    args = detect_parser().parse_args(argv)
    from urhrc.commands._common import starting
    starting("urhrc detect", args.quiet)
    import jax
    jax.config.update("jax_enable_x64", True)
    from urhrc import io
    from urhrc.io.events import read_events
    from urhrc.runtime.export import StepFileError
    from urhrc.detect import core
    if args.events is not None and len(args.events) != len(args.recordings):
        return _fail(f"--events given {len(args.events)} time(s) for {len(args.recordings)} recording(s); "
                     "fix: one events file per recording, in the same order")
    if args.min_detection is not None and args.events is None:
        return _fail("--min-detection needs --events (labelled contacts to detect); fix: add --events ev.csv or drop --min-detection")
    for name, v in (("--min-detection", args.min_detection), ("--max-false", args.max_false)):
        if v is not None and not 0.0 <= v <= 1.0:
            return _fail(f"{name} must be a fraction in [0, 1], got {v:g}")
    try:
        robot, gains = core.resolve(args.robot, _read_gains(args.gains))
        datasets, events = [], []
        for k, path in enumerate(args.recordings):
            if not Path(path).exists():
                raise ValueError(f"no such recording '{path}'; fix: check the path (a CSV or a urhrc log)")
            with reader_warnings("urhrc detect"):      # a dropped row is said, never silent
                ds = io.load(path)
            if ds.n_joints != robot.n:
                raise ValueError(f"'{path}' has {ds.n_joints} joints, robot '{robot.name}' has {robot.n}; "
                                 "fix: give --robot the model of the robot that recorded it")
            rate = core.recording_rate(ds.t, args.rate, name=f"'{path}'")
            datasets.append((path, ds, rate))
            events.append(read_events(args.events[k]) if args.events else [])
    except (core.DetectInputError, StepFileError, io.DataFileError, io.DatasetError, ValueError,
            FileNotFoundError) as exc:
        return _fail(str(exc).splitlines()[0])
    out_dir = Path(args.out)
    from urhrc._progress import Reporter
    with Reporter("urhrc detect", quiet=args.quiet) as rep:       # the inputs are checked: now the work
        return _detect(args, rep, robot, gains, datasets, events, out_dir)


def _detect(args, rep, robot, gains, datasets, events, out_dir) -> int:
    from urhrc import io
    from urhrc.hrc import scoring as score
    from urhrc.detect.workflow import detect_recordings
    det = detect_recordings(robot, gains, [ds for _, ds, _ in datasets], events=events,
                            names=[Path(p).name for p, _, _ in datasets], rates=[r for _, _, r in datasets],
                            stage=rep.stage)
    all_eps, recs = [], []
    for (path, ds, rate), d in zip(datasets, det.recordings):
        res, eps = d.result, d.episodes
        stem = Path(path).stem
        io.save(_result_dataset(ds, res, path), out_dir / f"{stem}.detect.csv")
        fig_path = None
        if not args.no_figure:
            from urhrc.report.detect import save_detection_figure
            fig_path = save_detection_figure(out_dir / f"{stem}.detect.png", ds.t, res, events[len(recs)],
                                             title=f"{Path(path).name}: robot {robot.name}, {rate:.4g} Hz")
        all_eps += [dict(e, file=str(path)) for e in eps]
        recs.append({"file": str(path), "rate_hz": rate, "rows": int(ds.n_samples), "episodes": eps, "metrics": d.metrics,
                     "csv": str(out_dir / f"{stem}.detect.csv"), "figure": None if fig_path is None else str(fig_path)})
    total = det.metrics
    missed = score.check_bars(total, args.min_detection, args.max_false)
    if args.json:
        doc = {"episodes": all_eps if len(recs) > 1 else recs[0]["episodes"], "metrics": total}
        if len(recs) > 1:
            doc["recordings"] = recs
        print(json.dumps(doc, indent=1))
    else:
        for rec in recs:
            _print_recording(rec)
        if len(recs) > 1:
            print("all recordings: " + _summary(total))
    for line in missed:
        print(f"urhrc detect: bar missed: {line}", file=sys.stderr)
    return 1 if missed else 0


def _summary(m) -> str:
    s = []
    if m["n_events"]:
        d = [f"{1e3 * x:.0f}" if x is not None else "miss" for x in m["delays_s"]]
        s.append(f"detected {m['detections']}/{m['n_events']} (delays [ms] {', '.join(d)})")
        if m["isolation_accuracy"] is not None:
            s.append(f"isolation {m['isolation_accuracy']:.2f}")
        if m.get("coverage") is not None:
            s.append(f"flag held {100 * m['coverage']:.0f} % of the contacts' time")
    s.append(f"false-alarm time {100 * m['false_alarm_fraction']:.1f} % of {m['time_without_event_s']:.1f} s "
             f"without an event ({m['false_episodes']} false episode(s))")
    return "; ".join(s)


def _print_recording(rec):
    print(f"{rec['file']}: {rec['rows']} rows at {rec['rate_hz']:.4g} Hz, {len(rec['episodes'])} contact episode(s)")
    for e in rec["episodes"]:
        print(f"  {e['t_start']:8.3f} - {e['t_end']:8.3f} s  link {e['link']}")
    print("  " + _summary(rec["metrics"]))
    print(f"  wrote {rec['csv']}" + (f", {rec['figure']}" if rec["figure"] else ""))


if __name__ == "__main__":
    sys.exit(main_detect(sys.argv[1:]))
