"""First-call (trace + compile + run) and warm-call time of ``urhrc.sim.scenarios``.

Each measurement runs in a fresh Python process without JAX's persistent compilation cache, so
the first call pays the whole compile, as ``urhrc tune`` does on a new size or duration. With
``--ref COMMIT`` the sampler of that commit (``git show COMMIT:urhrc/sim/scenarios.py``) is
timed too, in alternating blocks with the working tree's, and its scenarios are compared with
the working tree's (bit for bit, every field).

Usage::

    python benchmarks/bench_scenarios.py                     # the README's sizes
    python benchmarks/bench_scenarios.py --ref 77405dc --repeat 3
"""
from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile

ROOT = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..")
#: (scenarios, duration [s]) of `urhrc tune` in the README / docs
SIZES = [(96, 8.0), (32, 6.0)]

_CHILD = r"""
import hashlib, importlib.util, json, os, sys, time
import jax, numpy as np
import urhrc.sim
path, n, dur = sys.argv[1], int(sys.argv[2]), float(sys.argv[3])
spec = importlib.util.spec_from_file_location("urhrc.sim._bench_variant", path)
S = importlib.util.module_from_spec(spec); sys.modules[spec.name] = S; spec.loader.exec_module(S)
t = time.perf_counter(); s = jax.block_until_ready(S.scenarios(jax.random.key(0), n=n, duration=dur))
first = time.perf_counter() - t
t = time.perf_counter(); jax.block_until_ready(S.scenarios(jax.random.key(1), n=n, duration=dur))
warm = time.perf_counter() - t
h = hashlib.sha256()
for k in sorted(vars(s)):
    if k != "duration":
        h.update(k.encode()); h.update(np.ascontiguousarray(np.asarray(getattr(s, k))).tobytes())
print(json.dumps({"first": first, "warm": warm, "digest": h.hexdigest()[:16]}))
"""


def _load() -> str:
    return open("/proc/loadavg").read().split()[0] if os.path.exists("/proc/loadavg") else "?"


def _run(path: str, n: int, dur: float) -> dict:
    env = {k: v for k, v in os.environ.items() if k != "JAX_COMPILATION_CACHE_DIR"}
    env["URHRC_NO_CACHE"] = "1"
    out = subprocess.run([sys.executable, "-c", _CHILD, path, str(n), str(dur)], env=env, cwd=ROOT,
                         capture_output=True, text=True, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--ref", default=None, help="git commit whose sampler to time alongside")
    p.add_argument("--repeat", type=int, default=1, help="alternating blocks (median reported)")
    a = p.parse_args(argv)
    variants = {"tree": os.path.join(ROOT, "urhrc", "sim", "scenarios.py")}
    tmp = None
    if a.ref:
        src = subprocess.run(["git", "show", f"{a.ref}:urhrc/sim/scenarios.py"], cwd=ROOT, capture_output=True,
                             text=True, check=True).stdout
        with tempfile.NamedTemporaryFile("w", suffix="_scenarios.py", delete=False) as tmp:
            tmp.write(src)
        variants[a.ref] = tmp.name
    res: dict = {}
    loads = [_load()]
    try:
        for _ in range(a.repeat):
            for n, dur in SIZES:
                for name, path in variants.items():
                    res.setdefault((name, n, dur), []).append(_run(path, n, dur))
            loads.append(_load())
    finally:
        if tmp:
            os.unlink(tmp.name)
    print(f"load average (1 min) over the run: {', '.join(loads)}; {a.repeat} block(s), medians")
    print("| sampler | scenarios x duration | first call incl. compile [s] | warm call [ms] | same scenarios as tree |")
    print("|---|---|---|---|---|")
    for (name, n, dur), rows in res.items():
        same = all(r["digest"] == res[("tree", n, dur)][0]["digest"] for r in rows)
        print(f"| {name} | {n} x {dur:g} s | {statistics.median(r['first'] for r in rows):.2f} | "
              f"{1e3 * statistics.median(r['warm'] for r in rows):.1f} | {'yes' if same else 'NO'} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
