"""The hidden-effect set of :mod:`urhrc.diagnose.hidden_set`, cached, and the confusion matrix of
``urhrc diagnose`` on it (issue 25; the figures are in docs/diagnosis.md).

The simulated robot is ``paper_truth(ur10(), seed=0)`` on :class:`urhrc.sim.Plant` (MuJoCo C,
the UR-like servo and sensors of ``urhrc simulate``). Every case plants one or two effects of
the registry (every kind but ``sigmoid``, which is eq. (23) itself, in every model) in its truth,
on several joints, and records three excitation runs of 20 s at 100 Hz
(``urhrc.sim.experiments.experiment("excitation", ...)``):

* ``A`` around the paper's home pose (the one recording diagnosed alone),
* ``B`` around another pose (``center=CENTER_B``, 10 s: the second recording "in other poses"),
* ``C`` around a third pose (``CENTER_C``, 10 s), never diagnosed: the held-out recording on
  which ``--add`` of the first finding must lower the error.

The plant refuses a time delay and joint elasticity (they need a plant model of their own);
those two are applied to its recordings afterwards through the registry
(:func:`urhrc.diagnose.candidates.effect_current` on the exact model). Sizes: the RMS current of
each effect on the joint it acts on most is a drawn 5-12 times that joint's noise floor,
measured on a clean sizing run (seed 999). Everything is drawn from :data:`SEED` and the case
index; the list, the seeds and the split below were fixed before any result was looked at.

Two nominal models: ``identified`` (``urhrc identify --procedure paper`` on clean recordings of
the same simulated robot: static poses and joint-1 runs with and without a 4 kg payload,
single-joint friction runs of every joint), and ``exact`` (the truth without the hidden effects).

Split: cases with ``index % 3 == 2`` (7 effect cases and one clean one) are the held-out part,
never used to choose a threshold of the rule; the others are the tuning part.

    python benchmarks/hidden_set.py generate [--cache /tmp/urhrc_hidden]      # once (~15 min on 2 cores)
    python benchmarks/hidden_set.py evaluate [--part tune|heldout|all] [--write]
"""
from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from urhrc.diagnose.hidden_set import (CASES, SEED, heldout, draw_effects, exact_model, _plant,  # noqa: E402
                                      _excitation, _post_hoc, POST_HOC, CENTER_B, CENTER_C, DURATION,
                                      DURATION_BC)

CACHE = Path("/tmp/urhrc_hidden")


def generate(cache: Path, cases=None, ident=True, reverse=False):
    from urhrc import io
    from urhrc.diagnose.compare import context, noise_floor
    from urhrc.model.store import save_model
    from urhrc.sim.experiments import experiment
    cache.mkdir(parents=True, exist_ok=True)
    exact = exact_model()
    save_model(exact, cache / "nominal_exact", provenance={"hidden_set": "paper_truth(ur10, seed=0).loaded_robot()"})
    plant0, _ = _plant()
    t0 = time.time()
    if ident and not (cache / "nominal_identified" / "robot.json").exists():
        d = cache / "ident"
        d.mkdir(exist_ok=True)
        runs = {"static.npz": ("static_poses", dict(n_poses=150, seed=11)),
                "static_4kg.npz": ("static_poses", dict(n_poses=150, seed=11, payload=4.0)),
                "joint1.npz": ("joint1", dict(seed=12)), "joint1_4kg.npz": ("joint1", dict(seed=12, payload=4.0))}
        runs.update({f"friction{j}.npz": ("friction", dict(joint=j, seed=20 + j)) for j in range(1, 7)})
        for name, (exp, kw) in runs.items():
            if not (d / name).exists():
                io.save(experiment(exp, plant0, **kw), d / name)
                print(f"  {name} ({time.time() - t0:.0f} s)", flush=True)
        cmd = [sys.executable, "-m", "urhrc", "identify", "--procedure", "paper", "--robot", "ur10",
               "--static", str(d / "static.npz"), "--static-payload", str(d / "static_4kg.npz"),
               "--joint1", str(d / "joint1.npz"), "--joint1-payload", str(d / "joint1_4kg.npz"),
               "--friction", *[str(d / f"friction{j}.npz") for j in range(1, 7)],
               "--payload-mass", "4", "--payload-com", "0", "0", "0.05", "--memory-friction", "off",
               "--out", str(cache / "nominal_identified"), "--quiet"]
        print(" ".join(cmd), flush=True)
        subprocess.run(cmd, check=True, cwd=ROOT, env={**__import__("os").environ, "PYTHONPATH": str(ROOT)})
    sizing = _excitation(plant0, 999)
    ctx = context(exact, sizing)
    sigma = noise_floor(ctx.r)
    manifest = {"seed": SEED, "sigma": sigma.tolist(), "cases": []}
    order = list(range(len(CASES)) if cases is None else cases)
    for i in (order[::-1] if reverse else order):
        effects = draw_effects(i, ctx, sigma)
        plant, _ = _plant([e for e in effects if e.kind not in POST_HOC])
        recs = {}
        for tag, seed, center in (("A", 100 + i, None), ("B", 200 + i, CENTER_B), ("C", 300 + i, CENTER_C)):
            f = cache / f"case{i:02d}_{tag}.npz"
            if not f.exists():
                dur = DURATION if tag == "A" else DURATION_BC
                io.save(_post_hoc(_excitation(plant, seed, center, dur), effects, exact), f)
            recs[tag] = str(f)
        manifest["cases"].append({"index": i, "heldout": heldout(i), "effects": [e.describe() for e in effects],
                                  "truth": [[e.kind, e.joint] for e in effects], "recordings": recs})
        print(f"case {i:2d} {'held-out' if heldout(i) else 'tuning  '} "
              f"{', '.join(e.describe() for e in effects) or 'clean'} ({time.time() - t0:.0f} s)", flush=True)
    manifest["cases"].sort(key=lambda c: c["index"])
    (cache / ("manifest.json" if not reverse else "manifest_reverse.json")).write_text(json.dumps(manifest, indent=1))


# ------------------------------------------------------------------ evaluation

def _match(f, truth):
    return any(f.kind == k and (j < 0 or f.joint == j) for k, j in truth)


def evaluate_case(c, models, datas, C):
    """Diagnose one case: one recording, two recordings, and the add on the held-out one."""
    from urhrc.diagnose import add_effect, before_after, diagnose
    out = {}
    truth = [tuple(x) for x in c["truth"]]
    for mname, model in models.items():
        r = {}
        for tag, data in (("one", datas[0]), ("two", datas)):
            t0 = time.perf_counter()
            rep = diagnose(model, data, names=["A.npz", "B.npz"][:len(data) if isinstance(data, list) else 1])
            dt = time.perf_counter() - t0
            f = rep.findings[0] if rep.findings else None
            r[tag] = {"first": None if f is None else f"{f.kind}@{'all' if f.joint < 0 else f.joint + 1}",
                      "tied": None if f is None else bool(getattr(f, "tied", False)),
                      "confidence": None if f is None else f.confidence,
                      "right": bool(f is not None and _match(f, truth)), "n_findings": len(rep.findings),
                      "findings": [x.sentence() for x in rep.findings], "seconds": round(dt, 2)}
            if tag == "two" and f is not None:
                m2 = add_effect(model, data, f)
                ba = before_after(model, m2, C)
                J = list(range(6)) if f.joint < 0 else [f.joint]
                b = float(np.sqrt(np.mean(np.square(ba["rms_before"])[J])))
                a = float(np.sqrt(np.mean(np.square(ba["rms_after"])[J])))
                r["add"] = {"rms_before": b, "rms_after": a, "falls": bool(a < b)}
        out[mname] = r
    return out


def evaluate(cache: Path, part="all", write=False):
    from urhrc import io
    from urhrc.model.store import load_model
    man = json.loads((cache / "manifest.json").read_text())
    models = {"identified": load_model(cache / "nominal_identified"), "exact": load_model(cache / "nominal_exact")}
    res = []
    for c in man["cases"]:
        if part != "all" and heldout(c["index"]) != (part == "heldout"):
            continue
        A, B, C = (io.load(c["recordings"][k]) for k in "ABC")
        r = evaluate_case(c, models, [A, B], C)
        r["case"] = c
        res.append(r)
        line = " | ".join(f"{m}: one {r[m]['one']['first']}{'(tied)' if r[m]['one']['tied'] else ''} "
                          f"{'OK' if r[m]['one']['right'] else '--'}, two {r[m]['two']['first']} "
                          f"{'OK' if r[m]['two']['right'] else '--'}"
                          + (f", add {r[m]['add']['rms_before']:.3f}->{r[m]['add']['rms_after']:.3f}" if "add" in r[m] else "")
                          for m in models)
        print(f"{c['index']:2d} {'H' if c['heldout'] else 'T'} {', '.join(c['effects']) or 'clean'}: {line}", flush=True)
    (cache / f"results_{part}.json").write_text(json.dumps(res, indent=1))
    print(summary(res))
    return res


def summary(res):
    lines = []
    for part in ("tuning", "held-out", "all"):
        rs = [r for r in res if part == "all" or r["case"]["heldout"] == (part == "held-out")]
        eff = [r for r in rs if r["case"]["truth"]]
        clean = [r for r in rs if not r["case"]["truth"]]
        if not rs:
            continue
        row = [f"{part}:"]
        for m in ("identified", "exact"):
            one = sum(r[m]["one"]["right"] for r in eff)
            two = sum(r[m]["two"]["right"] for r in eff)
            fp = sum(r[m]["one"]["n_findings"] > 0 or r[m]["two"]["n_findings"] > 0 for r in clean)
            adds = [r[m]["add"]["falls"] for r in eff if r[m]["two"]["right"] and "add" in r[m]]
            row.append(f"{m}: one {one}/{len(eff)}, two {two}/{len(eff)}, clean false {fp}/{len(clean)}, "
                       f"add falls {sum(adds)}/{len(adds)}")
        lines.append("  ".join(row))
    return "\n".join(lines)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("what", choices=("generate", "evaluate"))
    ap.add_argument("--cache", type=Path, default=CACHE)
    ap.add_argument("--part", choices=("tune", "heldout", "all"), default="all")
    ap.add_argument("--write", action="store_true")
    ap.add_argument("--reverse", action="store_true", help="generate: the cases last to first, no identification "
                    "(a second process beside the first)")
    a = ap.parse_args(argv)
    import jax
    jax.config.update("jax_enable_x64", True)
    if a.what == "generate":
        generate(a.cache, ident=not a.reverse, reverse=a.reverse)
    else:
        evaluate(a.cache, a.part, a.write)


if __name__ == "__main__":
    main()
