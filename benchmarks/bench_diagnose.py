"""Wall time of ``urhrc diagnose`` of one recording: the diagnosis and its report (figures,
Markdown, JSON), first call (compilation included) and later calls, against the old path.

The old path is the scoring (:mod:`urhrc.diagnose.transfer`) and the report's figures
(:mod:`urhrc.report.diagnose`) as committed at ``--old-rev`` (default 6a82338, before they were
batched), loaded from git into this process and swapped in for the same recording; the rest of
the library is shared. Same run, alternating blocks (new, old, new, old, ...). Agreement: the
two reports' JSON compared number by number (max relative difference, and whether the verdict,
findings and ranking order are identical).

Recording: ``urhrc simulate excitation --duration 50 --rate 100`` (5,000 rows; made once in a
temporary folder, or ``--recording``). Robot ``ur10`` (or ``--robot``).

    python benchmarks/bench_diagnose.py [--reps 2] [--duration 50] [--rate 100] [--no-old]

``--fresh N`` (issue 25 item 4) times the command itself instead: ``urhrc diagnose REC --robot M``
in N fresh processes one after another, sharing one persistent compilation cache (a new folder:
the first run fills it, the later ones find it warm), on a 20 s, 100 Hz recording of the plant
with a spring planted on joint 2, and the exact model of the plant (``hidden_set.exact_model``):
the time until the answer is printed, and until the process ends (the report written); then
in one process ``diagnose()`` warm and ``write_diagnosis``. Alternating is not needed (one path).

    python benchmarks/bench_diagnose.py --fresh 3
"""
from __future__ import annotations

import argparse
import importlib.util
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from urhrc import io  # noqa: E402
from urhrc.model.store import resolve_model  # noqa: E402
import urhrc.diagnose  # noqa: E402,F401
import urhrc.report.diagnose  # noqa: E402,F401

ATTR = sys.modules["urhrc.diagnose.attribution"]
DIAG = sys.modules["urhrc.diagnose"]
REPORT = sys.modules["urhrc.report.diagnose"]


def _old_module(rev, path, package, name):
    """``path`` at git ``rev`` as a module of ``package`` (its relative imports resolve there)."""
    src = subprocess.run(["git", "-C", str(ROOT), "show", f"{rev}:{path}"], check=True,
                         capture_output=True, text=True).stdout
    spec = importlib.util.spec_from_loader(f"{package}._old_{name}", loader=None)
    mod = importlib.util.module_from_spec(spec)
    mod.__package__ = package
    sys.modules[spec.name] = mod
    exec(compile(src, f"{rev}:{path}", "exec"), mod.__dict__)
    return mod


class Path_:
    """Swap the scoring and the figures of the old revision in and out."""

    def __init__(self, rev):
        self.t = _old_module(rev, "urhrc/diagnose/transfer.py", "urhrc.diagnose", "transfer")
        self.r = _old_module(rev, "urhrc/report/diagnose.py", "urhrc.report", "diagnose")
        self.new = (ATTR.score, ATTR.refit_gains, REPORT.diagnosis_figures)

    def use(self, old):
        if old:
            ATTR.score = lambda b, J, c, r, s, u, p, cache=None: self.t.score(b, J, c, r, s, u, p)
            ATTR.refit_gains = lambda c, r, s, u, cache=None: self.t.refit_gains(c, r, s, u)
            REPORT.diagnosis_figures = self.r.diagnosis_figures
        else:
            ATTR.score, ATTR.refit_gains, REPORT.diagnosis_figures = self.new


def one(model, data, out):
    t0 = time.perf_counter()
    rep = DIAG.diagnose(model, data, names=["rec.csv"])
    t1 = time.perf_counter()
    REPORT.write_diagnosis(rep, out)
    t2 = time.perf_counter()
    pngs = {p.name: p.stat().st_size for p in Path(out).glob("*.png")}
    return t1 - t0, t2 - t1, rep, pngs


def _nums(x, path=""):
    if isinstance(x, dict):
        for k, v in x.items():
            yield from _nums(v, f"{path}.{k}")
    elif isinstance(x, list):
        for i, v in enumerate(x):
            yield from _nums(v, f"{path}[{i}]")
    else:
        yield path, x


def agreement(a, b):
    """``(same structure and non-numbers, max relative difference of the numbers)``."""
    da, db = dict(_nums(json.loads(a.to_json()))), dict(_nums(json.loads(b.to_json())))
    if da.keys() != db.keys():
        return False, float("nan")
    same, rel = True, 0.0
    for k in da:
        x, y = da[k], db[k]
        if isinstance(x, (int, float)) and not isinstance(x, bool) and isinstance(y, (int, float)):
            if x != y:
                rel = max(rel, abs(x - y) / max(abs(x), abs(y), 1e-12))
        elif x != y:
            same = False
    return same, rel


def fresh(n_runs, tmp):
    """``urhrc diagnose`` in fresh processes with a warm persistent cache (see the module docstring)."""
    from urhrc.diagnose.hidden_set import exact_model
    from urhrc.model.store import save_model
    rec, model_dir, cache = tmp / "rec.csv", tmp / "model", tmp / "jax-cache"
    env = {**{k: v for k, v in os.environ.items() if not k.startswith("JAX_")}, "PYTHONPATH": str(ROOT),
           "XDG_CACHE_HOME": str(cache)}      # the command's own cache logic: XDG_CACHE_HOME/urhrc/jax
    subprocess.run([sys.executable, "-m", "urhrc", "simulate", "excitation", "--duration", "20", "--rate", "100",
                    "--effect", "spring:joint=2,k=30,q0=-1.3", "--out", str(rec), "--quiet"], check=True, env=env,
                   capture_output=True)
    save_model(exact_model(), model_dir)
    print(f"fresh processes: urhrc diagnose {rec.name} (20 s, 100 Hz) --robot <exact model>, one cache {cache.name}; "
          f"{os.cpu_count()} cores")
    print("| run | cache | answer printed [s] | process ends [s] | load (1 min) |")
    print("|---|---|---|---|---|")
    for k in range(n_runs):
        t0 = time.perf_counter()
        p = subprocess.Popen([sys.executable, "-m", "urhrc", "diagnose", str(rec), "--robot", str(model_dir),
                              "--report", str(tmp / f"rep{k}"), "--quiet"], stdout=subprocess.PIPE, text=True,
                             env=env)
        t_answer, first = None, None
        for line in p.stdout:
            if t_answer is None and (line[:2] == "1." or "nothing" in line):
                t_answer, first = time.perf_counter() - t0, line.strip()
        p.wait()
        print(f"| {k + 1} | {'cold' if k == 0 else 'warm'} | {t_answer:.2f} | {time.perf_counter() - t0:.2f} | "
              f"{os.getloadavg()[0]:.2f} |", flush=True)
    print(f"answer: {first[:160]}")
    import jax
    jax.config.update("jax_enable_x64", True)
    model, data = resolve_model(str(model_dir)), io.load(str(rec))
    times = [one(model, data, tmp / f"inproc{k}")[:2] for k in range(3)]
    print("in one process: diagnose() " + ", ".join(f"{d:.2f}" for d, _ in times) + " s; write_diagnosis "
          + ", ".join(f"{r:.2f}" for _, r in times) + f" s (calls 1-3); load {os.getloadavg()[0]:.2f}")


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--fresh", type=int, default=0, help="time the command in N fresh processes instead")
    ap.add_argument("--recording", help="a recording (default: simulate one)")
    ap.add_argument("--robot", default="ur10")
    ap.add_argument("--duration", type=float, default=50.0)
    ap.add_argument("--rate", type=float, default=100.0)
    ap.add_argument("--reps", type=int, default=2, help="alternating blocks after the first call")
    ap.add_argument("--old-rev", default="6a82338")
    ap.add_argument("--no-old", action="store_true")
    a = ap.parse_args()
    tmp = Path(tempfile.mkdtemp(prefix="bench_diagnose_"))
    if a.fresh:
        return fresh(a.fresh, tmp)
    rec = a.recording
    if rec is None:
        rec = str(tmp / "rec.csv")
        subprocess.run(["urhrc", "simulate", "excitation", "--duration", str(a.duration), "--rate", str(a.rate),
                        "--out", rec, "--quiet"], check=True, capture_output=True)
    model, data = resolve_model(a.robot), io.load(rec)
    paths = None if a.no_old else Path_(a.old_rev)
    rows = []
    load0 = os.getloadavg()
    d, r, rep_new, pngs = one(model, data, tmp / "first")
    rows.append(("new", "first call", d, r, os.getloadavg()[0]))
    reps = {}
    for k in range(a.reps):
        for old in ([False] if paths is None else [False, True]):
            if paths is not None:
                paths.use(old)
            d, r, rep, png = one(model, data, tmp / f"{'old' if old else 'new'}{k}")
            reps[old] = (rep, png)
            rows.append(("old" if old else "new", f"call {k + 2}", d, r, os.getloadavg()[0]))
    if paths is not None:
        paths.use(False)
    print(f"recording: {len(data.t)} rows, {float(data.t[-1] - data.t[0]):.1f} s at {a.rate:g} Hz "
          f"({Path(rec).name}); robot {a.robot}; load average before {load0[0]:.2f}")
    print("| path | call | diagnose() [s] | report + figures [s] | total [s] | load (1 min) |")
    print("|---|---|---|---|---|---|")
    for path, call, d, r, ld in rows:
        print(f"| {path} | {call} | {d:.2f} | {r:.2f} | {d + r:.2f} | {ld:.2f} |")
    for path in ("new", "old"):
        later = [(d, r) for p, c, d, r, _ in rows if p == path and c != "first call"]
        if later:
            print(f"{path}: best later call {min(d + r for d, r in later):.2f} s (diagnose "
                  f"{min(d for d, _ in later):.2f}, report {min(r for _, r in later):.2f})")
    print("PNG sizes [kB]: " + ", ".join(f"{k} {v / 1e3:.0f}" for k, v in sorted(reps[False][1].items())))
    if paths is not None:
        same, rel = agreement(reps[False][0], reps[True][0])
        print(f"agreement new vs old: verdict/findings/ranking text identical: {same}; max relative difference "
              f"of the numbers: {rel:.1e}; verdict {reps[False][0].verdict!r} vs {reps[True][0].verdict!r}")
        print("PNG sizes old [kB]: " + ", ".join(f"{k} {v / 1e3:.0f}" for k, v in sorted(reps[True][1].items())))
    print(f"load average after {os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main()
