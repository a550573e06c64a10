"""urhrc.tune.sharding on 4 host devices: sharded replay loss, gradient and metric sums equal the
single-device run to rounding (a subprocess sets XLA_FLAGS before importing jax; the single-device
reference is computed in this process, one device, while the subprocess runs).

The scenarios have test_tune's shapes (8 rows of 2 s at 125 Hz) and the reference is the same
jitted loss and gradient as its ``opt.value_and_grad_cached``, so the session's compilation cache
(tests/conftest.py) compiles the scenario sampler, the closed loop and the gradient once for both
files; the 4-device programs differ (XLA_FLAGS is part of the cache key)."""
from __future__ import annotations

import os
import pickle
import subprocess
import sys
import textwrap

import jax

jax.config.update("jax_enable_x64", True)

import numpy as np  # noqa: E402
import pytest  # noqa: E402

from urhrc import sim  # noqa: E402
from urhrc.tune import gains as gm  # noqa: E402
from urhrc.tune import objective as ob  # noqa: E402
from urhrc.tune import optimize as opt  # noqa: E402
from urhrc.tune import sharding as sh  # noqa: E402

pytestmark = pytest.mark.slow       # a 4-device subprocess and the tuner loss and gradient

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

CHILD = textwrap.dedent("""
    import os, sys, pickle
    os.environ["XLA_FLAGS"] = "--xla_force_host_platform_device_count=4 " + sys.argv[3]
    import jax
    jax.config.update("jax_enable_x64", True)
    import numpy as np
    from urhrc.tune import gains as gm, objective as ob, optimize as opt, sharding as sh
    assert len(jax.devices()) == 4, jax.devices()
    data = pickle.load(open(sys.argv[1], "rb"))
    prob = ob.problem(rate=125.0)
    base = gm.paper_gains()
    theta = opt.theta_from_gains(base)
    loss = opt.loss_fn(prob, base)
    mesh = sh.batch_mesh()
    ds = sh.shard_batch(data, mesh)
    assert len(ds.meas.q.sharding.device_set) == 4
    v4, g4 = sh.value_and_grad(loss, mesh)(theta, ds)
    params = opt.params_from_theta(prob, theta, base)
    s4 = sh.reduce_sums(lambda d: ob.replay_sums(prob, params, d), mesh)(ds)
    out = {"v": float(v4), "s": np.asarray(s4), "g": {k: np.asarray(v) for k, v in g4.items()}}
    pickle.dump(out, open(sys.argv[2], "wb"))
""")


def test_sharded_equals_single_device(tmp_path):
    prob = ob.problem(rate=125.0)
    scen = sim.scenarios(jax.random.key(5), n=8, duration=2.0)
    tr = ob.closed_loop(prob, scen, gm.paper_gains(), backend="mujoco")
    data = jax.tree_util.tree_map(np.asarray, ob.replay_data(prob, tr, scen))
    dpath, opath = tmp_path / "data.pkl", tmp_path / "out.pkl"
    with open(dpath, "wb") as f:
        pickle.dump(data, f)
    env = dict(os.environ, PYTHONPATH=ROOT + os.pathsep + os.environ.get("PYTHONPATH", ""))
    flags = env.pop("XLA_FLAGS", "")          # the session's compile flags (tests/conftest.py) pass on
    flags = " ".join(f for f in flags.split() if not f.startswith("--xla_force_host_platform_device_count"))
    log = open(tmp_path / "child.log", "w+")        # a file, not a pipe: nothing blocks the child
    child = subprocess.Popen([sys.executable, "-c", CHILD, str(dpath), str(opath), flags], env=env,
                             stdout=log, stderr=subprocess.STDOUT, text=True)
    try:
        # the single-device reference, in this process (one device), while the child runs
        base = gm.paper_gains()
        theta = opt.theta_from_gains(base)
        v1, g1 = sh.value_and_grad(opt.loss_fn(prob, base))(theta, data)
        params = opt.params_from_theta(prob, theta, base)
        s1 = np.asarray(sh.reduce_sums(lambda d: ob.replay_sums(prob, params, d))(data))
        v1, g1 = float(v1), {k: np.asarray(v) for k, v in g1.items()}
        child.wait(timeout=600)
    finally:
        if child.poll() is None:
            child.kill()
            child.wait()
        log.seek(0)
        err = log.read()
        log.close()
    assert child.returncode == 0, err[-3000:]
    out = pickle.load(open(opath, "rb"))
    v4, s4, g4 = out["v"], out["s"], out["g"]
    assert np.isfinite(v1) and abs(v1 - v4) <= 1e-10 * max(1.0, abs(v1))
    np.testing.assert_allclose(s4, s1, rtol=1e-10, atol=1e-12)
    assert sorted(g4) == sorted(g1)
    for k in g1:
        np.testing.assert_allclose(g4[k], g1[k], rtol=1e-9, atol=1e-12)
    assert any(np.abs(g1[k]).max() > 0 for k in g1)
