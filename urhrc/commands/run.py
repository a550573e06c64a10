"""``urhrc run``: the HRC loop on a simulated UR10, a robot through ur_rtde, or a replayed recording.

    urhrc export --robot ur10_identified/ --gains gains.json --out step.urhrc [--rate 500]
    urhrc run                                   # export a default step on the fly, simulated UR10
    urhrc run --step step.urhrc                 # the simulated UR10 with a scripted operator
    urhrc run --step step.urhrc --robot ur_rtde://192.168.1.10 --rate 500 --log session.csv
    urhrc run --step step.urhrc --robot replay://session.csv

``urhrc run`` writes its session log to ``<--out>/session.csv`` (default ``out/``) for every
backend and prints where. A robot (``ur_rtde://HOST``) is probed first (RTDE handshake,
dashboard and script ports, ``--connect-timeout`` seconds, default 3); one that is off,
unreachable, refusing or silent is refused with one line and exit 2. A replayed file must have
the step's rate (a mismatch is refused: export a step with ``--rate`` of the recording). Ctrl-C
winds the loop down and exits 130 (:mod:`urhrc._interrupt`).
"""
from __future__ import annotations

import os
import sys
import time

from urhrc.commands._common import ArgumentParser, positive, reader_warnings


def _say(quiet):
    """Progress on stderr (flushed), or nothing with --quiet."""
    return (lambda *m: None) if quiet else (lambda *m: print(*m, file=sys.stderr, flush=True))


def _step_header(path) -> dict:
    """The header of a step file, or a one-line StepFileError naming what the path is instead."""
    import zipfile
    from urhrc.runtime.export import StepFileError, read_header
    p = str(path)
    if not os.path.exists(p):
        raise StepFileError(f"--step '{p}': no such file; fix: write one with `urhrc export --out {p}`")
    if os.path.isdir(p):
        what = "a model folder" if os.path.exists(os.path.join(p, "robot.json")) else "a folder"
        raise StepFileError(f"--step '{p}' is {what}, not a step file; fix: `urhrc export --robot {p} "
                            "--out step.urhrc` and pass step.urhrc")
    try:
        h = read_header(p)
    except (zipfile.BadZipFile, KeyError, OSError, ValueError):
        raise StepFileError(f"--step '{p}' is not a urhrc step file; fix: pass a file written by "
                            "`urhrc export`") from None
    if not isinstance(h, dict) or "rate_hz" not in h:
        raise StepFileError(f"--step '{p}' is not a urhrc step file; fix: pass a file written by `urhrc export`")
    return h


def _check_backend_spec(spec):
    """Refuse a --robot that is none of sim, ur_rtde://HOST, replay://FILE (or an existing file)."""
    from urhrc.runtime.export import StepFileError
    if spec in (None, "sim") or spec.startswith("sim://"):
        return
    if spec.startswith("ur_rtde://"):
        from urhrc.runtime.backends import rtde_host
        try:
            rtde_host(spec)                      # ur_rtde://HOST:PORT is refused (ur_rtde takes no port)
        except ValueError as exc:
            raise StepFileError(str(exc)) from None
        return
    if spec.startswith("replay://"):
        f = spec[len("replay://"):]
        if not os.path.isfile(f):
            raise StepFileError(f"--robot {spec}: no such recording '{f}'; fix: give an existing log or CSV")
        return
    if os.path.isfile(spec):
        return
    raise StepFileError(f"--robot {spec!r}: not a backend; use sim, ur_rtde://<robot ip> or replay://<file> "
                        "(the model goes into the step: `urhrc export --robot`)")


def _x64():
    import jax
    jax.config.update("jax_enable_x64", True)


def run_parser(p=None):
    p = p or ArgumentParser(prog="urhrc run", description="run the HRC loop")
    p.add_argument("--step", default=None, help="step file from `urhrc export` (default: export one for the sim)")
    p.add_argument("--robot", default="sim", help="sim (default), ur_rtde://<ip> or replay://<file>")
    p.add_argument("--rate", type=positive(float), default=None, help="[Hz] (must match the step)")
    p.add_argument("--log", default=None, help="session log CSV (default <out>/session.csv, every backend)")
    p.add_argument("--duration", type=positive(float), default=24.0, help="sim session length [s]")
    p.add_argument("--realtime", action="store_true", help="pace the sim at the control rate")
    p.add_argument("--fig", default=None, help="Fig. 14-like PNG (default out/fig14.png for sim)")
    p.add_argument("--out", default="out", help="folder for the default log and figure")
    p.add_argument("--connect-timeout", type=positive(float), default=3.0, metavar="S",
                   help="[s] a robot (ur_rtde://) that does not answer within this is refused (default 3)")
    p.add_argument("--quiet", action="store_true", help="no start-up progress messages on stderr")
    return p


def main_run(argv=None) -> int:
    args = run_parser().parse_args(argv)
    say = _say(args.quiet)
    from urhrc.runtime.export import StepFileError
    # input mistakes first: one line, exit 2, before JAX starts and before anything is written
    try:
        _check_backend_spec(args.robot)
        header = _step_header(args.step) if args.step is not None else None
        if header is None and args.robot not in (None, "sim"):
            raise StepFileError(f"--robot {args.robot}: a real or replayed robot needs --step (from `urhrc export`)")
    except StepFileError as exc:
        print(f"urhrc run: error: {exc}", file=sys.stderr)
        return 2
    from urhrc.runtime.loop import low_latency_jax
    low_latency_jax()
    _x64()
    from urhrc import _interrupt
    from urhrc.runtime.backends import RobotConnectionError, make_backend, probe_controller, rtde_host
    from urhrc.runtime.export import export_step, load_step
    from urhrc.runtime.loop import Loop
    from urhrc.runtime.simbackend import SimBackend
    sim = args.robot in (None, "sim")
    backend = loop = None

    def on_ctrl_c():
        # a Ctrl-C once a backend exists: before the loop has started nothing was sent, so close the
        # backend and end; once it runs, the loop ramps its command to zero and returns
        if loop is not None and loop.state is not None:
            loop.request_stop()
            return
        if backend is not None:
            try:
                backend.close()
            except Exception:  # noqa: BLE001
                pass
        _interrupt.hard_exit()
    try:
        if args.step is None:
            if not sim:
                raise StepFileError("a real or replayed robot needs --step (from `urhrc export`)")
            rate = args.rate or 500.0
            say(f"urhrc run: building the simulated UR10 (MuJoCo) at {rate:g} Hz")
            backend = SimBackend(rate=rate, duration=args.duration, realtime=args.realtime)
            t0 = time.time()
            say("urhrc run: exporting and compiling a default step for it (5-20 s)")
            step = export_step(backend.robot, backend.default_gains(), rate)
            print(f"exported a default step for the simulated UR10 ({rate:g} Hz) in {time.time() - t0:.1f} s")
        else:
            rate = args.rate or float(header["rate_hz"])
            if args.robot.startswith("ur_rtde://"):
                # fail fast, before seconds of loading the step, and before ur_rtde touches the robot
                # (at most --connect-timeout s, silent: a refusal stays one line)
                probe_controller(rtde_host(args.robot), args.connect_timeout)
            say(f"urhrc run: loading and compiling the step {args.step} ({rate:g} Hz)")
            step = load_step(args.step, rate=rate)
            with reader_warnings("urhrc run"):       # replay: a dropped row is said in one line
                backend = make_backend(args.robot, rate, duration=args.duration, realtime=args.realtime,
                                       robot=step.robot, connect_timeout=args.connect_timeout)
            if isinstance(backend, SimBackend):
                from urhrc.runtime.export import _robot_matches
                if _robot_matches(backend.robot, step.header):
                    print(f"note: the step's model ('{step.header['robot_name']}') is not the simulated robot "
                          "(paper_truth with its tool): expect model-error residuals and false contacts; "
                          "`urhrc run` without --step uses the simulated robot's own model", file=sys.stderr)
    except (StepFileError, FileNotFoundError, ValueError, ImportError, RobotConnectionError) as exc:
        print(f"urhrc run: error: {exc}", file=sys.stderr)
        return 2
    log = args.log or _default_log(args.out, args.robot)
    say(f"urhrc run: starting the loop on {args.robot} (the first cycles warm up the step)")
    with _interrupt.graceful(on_ctrl_c):
        loop = Loop(step, backend, rate=rate, log=log, realtime=args.realtime or None)
        t0 = time.time()
        try:
            s = loop.run()
        except RobotConnectionError as exc:     # connected, but the state stream never came
            print(f"urhrc run: error: {exc}", file=sys.stderr)
            return 2
    cu = sorted(s.compute_us[10:]) or [0.0]
    from urhrc.runtime.malloc import describe
    print(f"{s.cycles} cycles in {time.time() - t0:.1f} s wall; compute p50 {cu[len(cu) // 2]:.0f} us, "
          f"p99 {cu[int(0.99 * (len(cu) - 1))]:.0f} us ({describe()})"
          + (f"; STOP: {s.stop_text}" if s.stop_reason else ""))
    if getattr(backend, "name", "") == "replay":
        print(f"replayed {min(loop.cycles + 1, backend.N)} of {backend.N} rows (row 1 initialised the step)")
    if log and os.path.exists(log):
        print(f"log: {log}")
    if _interrupt.interrupted():
        return _interrupt.EXIT_CODE          # (no figure for an interrupted session)
    if sim and isinstance(backend, SimBackend):
        _sim_report(backend, log, args.fig or os.path.join(args.out, "fig14.png"))
    return 0 if s.stop_reason == 0 else 1


def _default_log(out, robot_spec):
    """``<out>/session.csv`` for every backend; ``<out>/session-replay.csv`` when the default would
    overwrite the file being replayed."""
    log = os.path.join(out, "session.csv")
    src = robot_spec[len("replay://"):] if robot_spec and robot_spec.startswith("replay://") else robot_spec
    try:
        if src and os.path.exists(src) and os.path.samefile(src, log):
            log = os.path.join(out, "session-replay.csv")
    except OSError:
        pass
    return log


def _sim_report(backend, log, fig):
    from urhrc import io
    from urhrc.runtime.simbackend import FIG14_PHASES, phase_summary
    ds = io.load(log)
    H = backend.arrays()
    lab = ds.labels
    for name, (a, b) in FIG14_PHASES.items():
        if a >= backend.duration:
            continue
        ph = phase_summary(H, a - 0.1, b + 0.9, lab["contact"], lab["link"], ds.t)
        if ph:
            print(f"{name:10s} {a:4.0f}-{b:<4.0f}s: EE position change {ph['dp_mm']:5.2f} mm, orientation change "
                  f"{ph['rot_deg']:5.1f} deg, contact {'yes' if ph['contact'] else 'no '}, isolated link {ph['link']}")
    from urhrc.report.runtime import fig14_figure
    fig14_figure(ds, H, FIG14_PHASES, fig)
    print(f"figure: {fig}")


if __name__ == "__main__":
    sys.exit(main_run(sys.argv[1:]))
