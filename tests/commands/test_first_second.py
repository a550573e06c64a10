"""The first second of every command: arguments parsed and a usage error answered, or the first
line printed, before the heavy imports (JAX, MuJoCo, SciPy) run.

Measured as a user sees it: a fresh ``python -m urhrc`` process, stderr on a pipe (usage errors)
or on a pseudo-terminal (the first line). The bound is 2 s, generous for a loaded 2-core machine;
on a quiet machine each answers in 0.2-0.4 s (docs/ARCHITECTURE.md, the README).
"""
import os
import pty
import select
import subprocess
import sys
import time

import pytest

from urhrc.cli import COMMANDS

BOUND = 2.0     # [s]
ENV = dict(os.environ)      # `urhrc run` re-executes itself with mimalloc, as for a user


def _run(args):
    t0 = time.perf_counter()
    r = subprocess.run([sys.executable, "-m", "urhrc", *args], capture_output=True, text=True, timeout=120, env=ENV)
    return r, time.perf_counter() - t0


@pytest.mark.parametrize("cmd", sorted(COMMANDS))
def test_usage_error_in_under_a_second(cmd):
    r, dt = _run([cmd, "--no-such-option"])
    assert r.returncode == 2, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"urhrc {cmd}: error:"), r.stderr
    assert dt < BOUND, f"urhrc {cmd} --no-such-option answered in {dt:.2f} s"


@pytest.mark.parametrize("args, word", [(["run", "--connect-timeout", "-1"], "--connect-timeout"),
                                        (["run", "--rate", "0"], "--rate"),
                                        (["identify", "x.csv"], "--out")])
def test_bad_values_answer_at_once(args, word):
    r, dt = _run(args)
    assert r.returncode == 2 and word in r.stderr and len(r.stderr.strip().splitlines()) == 1, r.stderr
    assert dt < BOUND, f"urhrc {' '.join(args)} answered in {dt:.2f} s"


def _first_line_on_a_terminal(args):
    """Seconds until the command's first stderr line, its stderr a pseudo-terminal; then it is stopped."""
    master, slave = pty.openpty()
    t0 = time.perf_counter()
    p = subprocess.Popen([sys.executable, "-m", "urhrc", *args], stdout=subprocess.DEVNULL, stderr=slave, env=ENV)
    os.close(slave)
    buf = b""
    try:
        while b"\n" not in buf and time.perf_counter() - t0 < 60:
            ready, _, _ = select.select([master], [], [], 0.05)
            if ready:
                try:
                    buf += os.read(master, 1024)
                except OSError:
                    break
        return time.perf_counter() - t0, buf.decode(errors="replace").splitlines()[0] if buf else ""
    finally:
        p.kill()
        p.wait()
        os.close(master)


@pytest.mark.parametrize("args", [["run", "--duration", "1"], ["export", "--out", "never.urhrc"],
                                  ["detect", "no_such.csv", "--robot", "ur10e"],
                                  ["identify", "no_such.csv", "--out", "never/"]])
def test_first_line_in_under_a_second(args, tmp_path):
    args = [a if not a.startswith("never") else str(tmp_path / a) for a in args]
    dt, line = _first_line_on_a_terminal(args)
    assert line.startswith(f"urhrc {args[0]}: loading"), line
    assert dt < BOUND, f"urhrc {args[0]}: first line after {dt:.2f} s"


def test_simulate_lists_the_library_experiments():
    from urhrc.commands.simulate import EXPERIMENTS
    from urhrc.sim.experiments import EXPERIMENTS as LIB
    assert tuple(EXPERIMENTS) == tuple(LIB)
