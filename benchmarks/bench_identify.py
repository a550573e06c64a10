"""Benchmark: the paper's whole identification pipeline on paper-sized synthetic data.

500 + 500 static poses, joint-1 payload twin, six joints of 10k friction samples each; CPU.
Times are after compilation (a first warm-up run compiles everything). The friction fit is
timed for the JAX Levenberg-Marquardt (all joints at once) and scipy's Nelder-Mead on the
same residual data from the same start, with both costs. The rigid-body inverse dynamics the
pipeline evaluates on every sample (eq. 22) is timed for the batched Newton-Euler
(``urhrc.model.dynamics.rnea_batch``, used by ``urhrc.identify``) against ``jax.vmap`` of the
autodiff ``inverse_dynamics`` on the same samples.

    python benchmarks/bench_identify.py [--append]   # --append: add the table to RESULTS.md
"""
from __future__ import annotations

import argparse
import platform
import time
from pathlib import Path

import jax
import numpy as np

import urhrc
from urhrc.identify import fit_friction_lm, fit_friction_nm, identify_paper
from urhrc.sim import recordings as syn
from urhrc.sim.truth import paper_truth
from _util import ratio as _x



def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--append", action="store_true")
    ap.add_argument("--repeats", type=int, default=3)
    a = ap.parse_args(argv)
    tr = paper_truth()
    m, com = 4.002, syn.PAYLOAD_COM
    st = syn.static_poses_experiment(tr, 500, seed=0)
    stl = syn.static_poses_experiment(tr, 500, seed=0, payload=(m, com), noise_seed=7)
    j1, j1l = syn.joint1_experiment(tr), syn.joint1_experiment(tr, payload=(m, com))
    fx = [syn.friction_experiment(tr, j, n_samples=10000) for j in range(6)]
    nom = urhrc.ur10()
    run = lambda: identify_paper(nom, st, stl, m, com, None, j1, j1l, fx)  # noqa: E731
    run()                                             # compile
    tt = []
    for _ in range(a.repeats):
        t0 = time.perf_counter()
        res = run()
        tt.append(time.perf_counter() - t0)
    qds = [d[0] for d in res.friction_data]
    rs = [d[1] for d in res.friction_data]
    fit_friction_lm(qds, rs)
    t_lm = []
    for _ in range(a.repeats):
        t0 = time.perf_counter()
        lm = fit_friction_lm(qds, rs)
        t_lm.append(time.perf_counter() - t0)
    t0 = time.perf_counter()
    nm = fit_friction_nm(qds, rs)
    t_nm = time.perf_counter() - t0
    n_fr = sum(len(v) for v in qds)
    # inverse dynamics on the friction experiments' samples: RNEA vs vmapped autodiff
    from urhrc.model.evaluate import rigid_torque
    from urhrc.identify.filtering import prepare
    with jax.enable_x64(True):
        ps = [prepare(d) for d in fx]
        Q, QD, QDD = (np.concatenate([getattr(p, f) for p in ps]) for f in ("q", "qd", "qdd"))
        ad = jax.jit(jax.vmap(lambda a, b, c: urhrc.inverse_dynamics(nom, a, b, c)))
        args = [jax.numpy.asarray(x) for x in (Q, QD, QDD)]
        ref = np.asarray(ad(*args))
        t0 = time.perf_counter()
        ref = np.asarray(ad(*args))
        t_ad = time.perf_counter() - t0
        got = rigid_torque(nom, Q, QD, QDD)
        t_rn = []
        for _ in range(a.repeats):
            t0 = time.perf_counter()
            got = rigid_torque(nom, Q, QD, QDD)
            t_rn.append(time.perf_counter() - t0)
        id_err = float(np.abs(got - ref).max() / np.abs(ref).max())
    rows = [
        ("device", f"{jax.devices()[0].platform} ({platform.processor() or platform.machine()}), "
                   f"{jax.local_device_count()} device, XLA threads = all cores"),
        ("sizes", f"{res.gravity.n_poses} + {res.gravity_loaded.n_poses} static poses "
                  f"({st.n_samples} + {stl.n_samples} samples), joint-1 pair {j1.n_samples} x 2, "
                  f"friction {n_fr} samples (6 joints)"),
        ("dtype", "float64"),
        ("pipeline (median of %d), s" % a.repeats, f"{np.median(tt):.3f}"),
        ("  of which " + ", ".join(f"{k} {v:.3f}" for k, v in res.timings.items() if k != "total"), ""),
        (f"inverse dynamics, {len(Q)} samples: vmap(autodiff inverse_dynamics), s", f"{t_ad:.3f}"),
        ("inverse dynamics, same samples: rnea_batch (padded chunks, median), s",
         f"{np.median(t_rn):.4f} ({_x(t_ad / np.median(t_rn))}; max rel. difference {id_err:.1e})"),
        ("friction LM (JAX, 6 joints vmapped, iterations to convergence "
         f"{int(lm.evals.min())}-{int(lm.evals.max())}, median), s", f"{np.median(t_lm):.4f}"),
        ("friction Nelder-Mead (scipy), s", f"{t_nm:.4f}"),
        ("speed-up LM / NM", _x(t_nm / np.median(t_lm))),
        ("cost LM (sum over joints) [A^2]", f"{lm.cost.sum():.6f}"),
        ("cost NM (sum over joints) [A^2]", f"{nm.cost.sum():.6f}"),
        ("LM cost <= NM cost on every joint", str(bool(np.all(lm.cost <= nm.cost * (1 + 1e-9))))),
    ]
    table = "| quantity | value |\n|---|---|\n" + "\n".join(f"| {k} | {v} |" for k, v in rows)
    print(table)
    if a.append:
        f = Path(__file__).with_name("RESULTS.md")
        text = f.read_text() if f.exists() else "# Benchmark results\n"
        block = f"\n## bench_identify\n\n{time.strftime('%Y-%m-%d')}, `python benchmarks/bench_identify.py`\n\n{table}\n"
        if "## bench_identify" in text:
            head, rest = text.split("## bench_identify", 1)
            nxt = rest.find("\n## ")
            text = head.rstrip() + "\n" + block + (rest[nxt:] if nxt >= 0 else "")
        else:
            text = text.rstrip() + "\n" + block
        f.write_text(text)


if __name__ == "__main__":
    main()
