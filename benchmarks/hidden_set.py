"""A hidden-effect set for ``urhrc diagnose``, made with the one plant of ``urhrc.sim``, and its
confusion matrix (issue 25; the figures are in docs/diagnosis.md).

The simulated robot is ``paper_truth(ur10(), seed=0)`` on :class:`urhrc.sim.Plant` (MuJoCo C,
the UR-like servo and sensors of ``urhrc simulate``). Every case plants one or two effects of
the registry (every kind but ``sigmoid``, which is eq. (23) itself, in every model) in its truth,
on several joints, and records three excitation runs of 20 s at 100 Hz
(``urhrc.sim.experiments.experiment("excitation", ...)``):

* ``A`` around the paper's home pose (the one recording diagnosed alone),
* ``B`` around another pose (``center=CENTER_B``: the second recording "in other poses"),
* ``C`` around a third pose (``CENTER_C``), never diagnosed: the held-out recording on which
  ``--add`` of the first finding must lower the error.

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

SEED = 2512
CACHE = Path("/tmp/urhrc_hidden")
CENTER_B = (0.8, -1.0, -1.0, -1.0, 0.9, 1.0)
CENTER_C = (-0.8, -2.0, 1.0, -2.2, -0.9, -1.0)
DURATION, RATE = 20.0, 100.0

#: (kinds with 1-based joints; None for coupled kinds), fixed before any result was seen
CASES = [
    [("viscous", 3)], [("coulomb", 2)], [("stribeck", 5)], [("load_friction", 2)],
    [("drift_friction", 4)], [("armature", 3)], [("cogging", 1)], [("spring", 2)],
    [("current_offset", 2)], [("gain_error", 1)], [("deadzone", 4)], [("payload", None)],
    [("tilt", None)], [("joint_elasticity", 2)], [("delay", None)], [("memory_friction", 6)],
    [("backlash", 3)], [("spring", 5)], [("armature", 2)],
    [("current_offset", 6), ("viscous", 1)], [("tilt", None), ("stribeck", 3)],
    [("gain_error", 3), ("cogging", 5)],
    [], [], [],
]
POST_HOC = ("delay", "joint_elasticity")       # the plant cannot simulate them


def heldout(i):
    return i % 3 == 2


def _shape(kind, j, rng):
    """A unit-size effect of ``kind`` on 0-based joint ``j`` with a drawn shape, and its size names."""
    from urhrc.model.effects import PAYLOAD_PARAMS, make
    from urhrc.model import dynamics as dyn
    if kind == "viscous":
        return make(kind, j, fv=1.0), ("fv",)
    if kind == "coulomb":
        return make(kind, j, fc_pos=1.0, fc_neg=rng.uniform(0.4, 1.6), v_eps=float(rng.choice([0.003, 0.01, 0.03]))), \
            ("fc_pos", "fc_neg")
    if kind == "stribeck":
        return make(kind, j, fs=1.0, vs=rng.uniform(0.03, 0.2)), ("fs",)
    if kind == "load_friction":
        return make(kind, j, mu=1.0), ("mu",)
    if kind == "drift_friction":
        return make(kind, j, fv0=-rng.uniform(0, 0.5) * DURATION, rate=1.0), ("fv0", "rate")
    if kind == "armature":
        return make(kind, j, Ia=1.0), ("Ia",)
    if kind == "cogging":
        ph = rng.uniform(0, 2 * np.pi)
        return make(kind, j, A=np.cos(ph), B=np.sin(ph), period=2 * np.pi / int(rng.integers(3, 30))), ("A", "B")
    if kind == "spring":
        return make(kind, j, k=1.0, q0=float(rng.uniform(-0.5, 0.5))), ("k",)   # q0 set from the run below
    if kind == "current_offset":
        return make(kind, j, c=float(rng.choice([-1.0, 1.0]))), ("c",)
    if kind == "gain_error":
        return make(kind, j, e=float(rng.choice([-1.0, 1.0]))), ("e",)
    if kind == "deadzone":
        return make(kind, j, width=0.05), ("width",)
    if kind == "payload":
        m = rng.uniform(1.0, 4.0)
        com = np.array([rng.uniform(-0.05, 0.05), rng.uniform(-0.05, 0.05), rng.uniform(0.02, 0.12)])
        pi = np.asarray(dyn.inertia_to_params(m, com, np.diag(rng.uniform(0.002, 0.01, 3)))) / m
        return make(kind, -1, **dict(zip(PAYLOAD_PARAMS, pi.tolist()))), PAYLOAD_PARAMS
    if kind == "tilt":
        a = rng.uniform(0, 2 * np.pi)
        return make(kind, -1, rx=0.01 * np.cos(a), ry=0.01 * np.sin(a)), ("rx", "ry")
    if kind == "joint_elasticity":
        return make(kind, j, c=float(rng.choice([-1.0, 1.0]))), ("c",)
    if kind == "delay":
        return make(kind, -1, d=float(rng.choice([-1.0, 1.0])) * 0.01), ("d",)
    if kind == "memory_friction":
        return make(kind, j, fh=1.0, delta=float(rng.uniform(0.001, 0.004)), alpha=45.0), ("fh",)
    if kind == "backlash":
        return make(kind, j, fb=1.0, beta=float(rng.uniform(0.002, 0.01)), alpha=45.0), ("fb",)
    raise KeyError(kind)


def _scaled(e, names, s):
    from urhrc.model.effects import make
    return make(e.kind, e.joint, **{k: float(np.asarray(v)) * (s if k in names else 1.0) for k, v in e.params.items()})


def draw_effects(i, ctx, sigma):
    """Case ``i``'s effects, each sized on the clean sizing run's context ``ctx`` (exact model)."""
    from urhrc.diagnose.candidates import effect_current
    from urhrc.model.effects import make
    rng = np.random.default_rng([SEED, i])
    out = []
    for kind, j1 in CASES[i]:
        j = -1 if j1 is None else j1 - 1
        e, names = _shape(kind, j, rng)
        if kind == "spring":
            e = make(kind, j, k=1.0, q0=float(np.mean(ctx.q[:, j]) + float(np.asarray(e.params["q0"]))))
        target = rng.uniform(5.0, 12.0)
        s = 1.0
        for _ in range(1 if e.type.linear else 5):
            z = np.sqrt(np.mean(effect_current(_scaled(e, names, s), ctx) ** 2, 0)) / sigma
            s *= target / max(z.max(), 1e-12)
            if kind == "delay":
                s = float(np.clip(s, -5.0, 5.0))       # |d| <= 50 ms
        out.append(_scaled(e, names, s))
    return out


def _plant(effects=()):
    from urhrc import ur10
    from urhrc.sim.plant import Plant
    from urhrc.sim.truth import paper_truth
    truth = paper_truth(ur10().rigid(), noise=1.0, seed=0)
    if effects:
        truth = truth.with_effects(*effects)
    return Plant(ur10().rigid(), truth), truth


def exact_model():
    """The truth without hidden effects, as a model (the tool merged into its payload)."""
    return _plant()[1].loaded_robot().replace(name="ur10")


def _excitation(plant, seed, center=None):
    from urhrc.sim.experiments import experiment
    return experiment("excitation", plant, duration=DURATION, rate=RATE, seed=seed, center=center)


def _post_hoc(ds, effects, exact):
    """Apply the effects the plant cannot simulate to a recording through the registry."""
    from urhrc import io
    from urhrc.diagnose.candidates import effect_current
    from urhrc.diagnose.compare import context
    late = [e for e in effects if e.kind in POST_HOC]
    if not late:
        return ds
    cur = np.asarray(ds.current, float).copy()
    ctx = context(exact, ds)
    for e in late:
        cur = cur + effect_current(e, ctx)
    return io.Dataset(t=ds.t, q=ds.q, qd=ds.qd, current=cur, wrench=ds.wrench, qdd=ds.qdd, labels=ds.labels,
                      robot=ds.robot, meta=dict(ds.meta, post_hoc=[e.describe() for e in late]))


def generate(cache: Path, cases=None, ident=True):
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
    for i in range(len(CASES)) if cases is None else cases:
        effects = draw_effects(i, ctx, sigma)
        plant, _ = _plant([e for e in effects if e.kind not in POST_HOC])
        recs = {}
        for tag, seed, center in (("A", 100 + i, None), ("B", 200 + i, CENTER_B), ("C", 300 + i, CENTER_C)):
            f = cache / f"case{i:02d}_{tag}.npz"
            if not f.exists():
                io.save(_post_hoc(_excitation(plant, seed, center), effects, exact), f)
            recs[tag] = str(f)
        manifest["cases"].append({"index": i, "heldout": heldout(i), "effects": [e.describe() for e in effects],
                                  "truth": [[e.kind, e.joint] for e in effects], "recordings": recs})
        print(f"case {i:2d} {'held-out' if heldout(i) else 'tuning  '} "
              f"{', '.join(e.describe() for e in effects) or 'clean'} ({time.time() - t0:.0f} s)", flush=True)
    (cache / "manifest.json").write_text(json.dumps(manifest, indent=1))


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
    a = ap.parse_args(argv)
    import jax
    jax.config.update("jax_enable_x64", True)
    if a.what == "generate":
        generate(a.cache)
    else:
        evaluate(a.cache, a.part, a.write)


if __name__ == "__main__":
    main()
