"""eq. (23)'s value at rest on the real UR10e: the per-joint choice of urhrc.identify.rest, scored.

Starts from the model folder of the documented command (docs/identification_ur10e.md, `urhrc
identify ... --out ur10e_identified/`), takes its rigid body and eq. (23) (memory friction
dropped), chooses the value at rest per joint by leave-one-recording-out over the six unloaded
fit runs (`fit_rest`), refits friction with memory on top, and prints the three-regime RMS
current error on the held-out recordings (15-harmonic run, joint-3 run, static poses p1-p7)
for: nominal, eq. (23) only and eq. (23) + memory (the folder's model), the choice + memory,
and, for comparison only (not admissible: it is what the held-out data would pick), nu = 0 on
every joint + memory.

    python examples/rest_value_ur10e.py ur10e_identified/ [../shared/data/ur10e-real]
"""
import sys
from pathlib import Path

import numpy as np

from urhrc import io
from urhrc.identify.filtering import prepare
from urhrc.identify.full import EXCITATION_FILTER
from urhrc.identify.rest import CHOICES, _candidates, _with_friction, fit_rest, rest_residuals
from urhrc.identify.workflow import fit_memory_friction, regime_errors
from urhrc.model.store import load_model, resolve_model

today = load_model(sys.argv[1])
root = Path(sys.argv[2] if len(sys.argv) > 2 else io.ur10e_real_dir())
eq23 = today.replace(effects=())
fit = [root / "identification/ur-20_02_19_14harm50sec.csv"]
fit += [root / f"jointwise/ur-20_01_22-joint_{j}.csv" for j in (1, 2, 4, 5, 6)]
prep = [prepare(io.load(f), EXCITATION_FILTER, trim=1.0) for f in fit]

rf = fit_rest(eq23, prep)
print("choice per joint:", ", ".join(f"J{j + 1} {c}" for j, c in enumerate(rf.choice)))
for name, s in (("slow+rest", rf.score), ("moving", rf.moving)):
    print(f"leave-one-run-out RMS [A] on the fit runs, {name} (rows: " + ", ".join(CHOICES) + "):")
    print("  ratio of mean squares to fitted:", np.round(s / s[0], 3).tolist())
    print(np.round(np.sqrt(s / len(prep)), 3))
print("eq. (23) at qd = 0 [A] (rows: " + ", ".join(CHOICES) + "):\n", np.round(rf.rest_value, 3))
fr = rf.robot.friction
print("chosen eq. (23):", {k: np.round(np.asarray(getattr(fr, k)), 4).tolist() for k in ("a", "b", "S", "alpha", "nu")})
mf = fit_memory_friction(rf.robot, prep)
print("memory friction kept on joints", [j + 1 for j in range(6) if mf.accepted[j]], "fh [A]", np.round(mf.fh, 3).tolist())
mine = rf.robot.replace(effects=mf.effects)

e = rest_residuals(eq23, prep)
cands = [_candidates(eq23.friction, e, [p.qd for p in prep], j) for j in range(6)]
centre = _with_friction(eq23, [cands[j][CHOICES.index('centre')] for j in range(6)])
centre = centre.replace(effects=fit_memory_friction(centre, prep).effects)

models = {"nominal": resolve_model("ur10e"), "eq23": eq23, "eq23+memory": today, "rest+memory": mine,
          "nu=0+memory (not admissible)": centre}
sets = [(f, io.load(root / f)) for f in ("identification/ur-20_02_19_15harm50sec.csv",
                                         "jointwise/ur-20_01_22-joint_3.csv")]
sets.append(("validation/ur-20_01_17-p1..p7.csv",
             io.concatenate([io.load(root / f"validation/ur-20_01_17-p{i}.csv") for i in range(1, 8)])))
for name, ds in sets:
    err = regime_errors(ds, models, EXCITATION_FILTER)
    print(f"\n{name}")
    for reg in ("moving", "slow", "rest"):
        for m in models:
            print(f"  {reg:6s} {m:30s}", " ".join(f"{x:6.3f}" for x in err[m][reg]))
    print(f"  {'noise':6s} {'':30s}", " ".join(f"{x:6.3f}" for x in err["noise"]))
