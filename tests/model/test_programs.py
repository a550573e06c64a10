"""Compiled programs kept on disk (urhrc.model.programs): the same numbers as jax.jit and as
eq. (23) in numpy, no trace when a fresh process (an emptied memory) finds the program on disk,
a new program for new argument types, a broken blob recompiled, nothing written without a folder."""
import jax
import numpy as np
import pytest

from urhrc.model import programs
from urhrc.model.catalog import ur10
from urhrc.model.evaluate import _friction, friction_currents


@pytest.fixture
def store(tmp_path, monkeypatch):
    monkeypatch.setattr(programs, "store_dir", lambda: tmp_path)
    monkeypatch.setattr(programs, "_MEM", {})
    return tmp_path


@pytest.fixture
def traces():
    """Names of the functions JAX traces for jit while the test runs."""
    got = []

    def on(event, dur, fun_name="", **kw):
        if event == "/jax/core/compile/jaxpr_trace_duration":
            got.append(fun_name)
    jax.monitoring.register_event_duration_secs_listener(on)
    yield got
    jax.monitoring.unregister_event_duration_listener(on)


def _eq23(robot, qd):
    f = robot.friction
    a, b, S, al, nu = (np.asarray(x, float) for x in (f.a, f.b, f.S, f.alpha, f.nu))
    return a * qd + b + S / (1.0 + np.exp(-al * (qd + nu)))


def test_stored_program_is_jit_and_eq23_and_loads_without_tracing(store, traces):
    robot = ur10()
    qd = np.random.default_rng(0).uniform(-2, 2, (300, 6))
    fn = programs.stored(_friction, "test_friction")
    with jax.enable_x64(True):
        got = np.asarray(fn(robot, qd))
        ref = np.asarray(jax.jit(_friction)(robot, qd))
    np.testing.assert_array_equal(got, ref)                          # the same program, bit for bit
    np.testing.assert_allclose(got, _eq23(robot, qd), rtol=1e-12, atol=1e-12)
    blobs = sorted(p.name for p in store.iterdir())
    assert len(blobs) == 1 and blobs[0].startswith("test_friction-") and traces.count("flat") == 1
    programs._MEM.clear()                                            # a fresh process: memory empty, disk kept
    with jax.enable_x64(True):
        again = np.asarray(fn(robot, qd))
    np.testing.assert_array_equal(again, ref)
    assert traces.count("flat") == 1, "loaded from disk, not traced again"
    with jax.enable_x64(True):                                       # other types: another program
        fn(robot, qd.astype(np.float32))
        fn(robot, qd[:10])
    assert len(list(store.iterdir())) == 3


def test_inside_a_trace_it_is_jit(store):
    robot = ur10()
    qd = np.linspace(-1, 1, 60).reshape(10, 6)
    fn = programs.stored(_friction, "test_friction")
    with jax.enable_x64(True):
        got = np.asarray(jax.jit(lambda v: fn(robot, v))(qd))
    np.testing.assert_allclose(got, _eq23(robot, qd), rtol=1e-12, atol=1e-12)
    assert not list(store.iterdir())


def test_broken_blob_is_recompiled(store):
    robot = ur10()
    qd = np.linspace(-1, 1, 60).reshape(10, 6)
    fn = programs.stored(_friction, "test_friction")
    with jax.enable_x64(True):
        fn(robot, qd)
        (blob,) = list(store.iterdir())
        blob.write_bytes(b"not a program")
        programs._MEM.clear()
        got = np.asarray(fn(robot, qd))
    np.testing.assert_allclose(got, _eq23(robot, qd), rtol=1e-12, atol=1e-12)


def test_no_folder_no_files(tmp_path, monkeypatch):
    monkeypatch.setattr(programs, "store_dir", lambda: None)
    monkeypatch.setattr(programs, "_MEM", {})
    robot = ur10()
    qd = np.linspace(-1, 1, 60).reshape(10, 6)
    with jax.enable_x64(True):
        got = friction_currents(robot, qd)
    np.testing.assert_allclose(got, _eq23(robot, qd), rtol=1e-12, atol=1e-12)
    assert not programs._MEM


def test_store_folder_follows_the_persistent_cache(monkeypatch):
    monkeypatch.setattr(programs, "_cache_dir", lambda: "/some/cache")
    monkeypatch.delenv("URHRC_NO_PROGRAM_STORE", raising=False)
    assert str(programs.store_dir()) == "/some/cache/urhrc-programs"
    monkeypatch.setenv("URHRC_NO_PROGRAM_STORE", "1")
    assert programs.store_dir() is None
    monkeypatch.setattr(programs, "_cache_dir", lambda: None)
    monkeypatch.delenv("URHRC_NO_PROGRAM_STORE")
    assert programs.store_dir() is None


def test_a_stored_program_that_fails_to_run_is_dropped_and_recompiled(store, monkeypatch):
    """A blob that loads but fails when run (XLA:CPU has serialised an executable without one of
    its kernels: "Function ... not found") is removed, the call compiles and answers eq. (23)."""
    robot = ur10()
    qd = np.random.default_rng(1).uniform(-2, 2, (50, 6))
    fn = programs.stored(_friction, "test_broken")
    with jax.enable_x64(True):
        ref = np.asarray(fn(robot, qd))
    (blob,) = list(store.iterdir())
    programs._MEM.clear()

    def broken(*args):
        raise jax.errors.JaxRuntimeError("NOT_FOUND: Function broadcast_select_fusion not found (type id: 1)")
    monkeypatch.setattr(programs, "_load", lambda folder, key: broken)
    with jax.enable_x64(True):
        got = np.asarray(fn(robot, qd))
    np.testing.assert_array_equal(got, ref)
    np.testing.assert_allclose(got, _eq23(robot, qd), rtol=1e-12, atol=1e-12)
    assert blob.exists()                           # removed, then written again from the fresh compile


def test_a_program_whose_serialised_form_fails_is_never_written(store, monkeypatch):
    """The blob is written only after its serialised form, loaded back, gives the same numbers."""
    robot = ur10()
    qd = np.random.default_rng(2).uniform(-2, 2, (50, 6))
    monkeypatch.setattr(programs, "_run_checked", lambda prog, leaves: None)
    fn = programs.stored(_friction, "test_unwritten")
    with jax.enable_x64(True):
        got = np.asarray(fn(robot, qd))
    np.testing.assert_allclose(got, _eq23(robot, qd), rtol=1e-12, atol=1e-12)
    assert list(store.iterdir()) == []


_CHILD = """
import sys, jax, numpy as np
jax.config.update("jax_enable_x64", True)
jax.config.update("jax_compilation_cache_dir", sys.argv[1])
jax.config.update("jax_persistent_cache_min_compile_time_secs", 0)
jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)
from urhrc.model import programs
from urhrc.model.catalog import ur10
from urhrc.model.evaluate import _friction
qd = np.linspace(-2, 2, 42).reshape(7, 6)
out = np.asarray(programs.stored(_friction, "test_cache_hit")(ur10(), qd))
print("BLOBS", len(list(programs.store_dir().glob("test_cache_hit-*"))), repr(out.tobytes().hex()[:64]))
"""


def test_a_program_the_persistent_cache_answers_is_still_stored(tmp_path):
    """A fresh process whose compile is answered by JAX's persistent cache (the blob was removed, or
    a source edit changed the program's key but not its text) still stores the program: the
    executable JAX's cache gives back does not survive serialisation on XLA:CPU, so the store
    compiles once more under a name of its own. Same numbers in both processes."""
    import os
    import subprocess
    import sys
    env = {k: v for k, v in os.environ.items() if k not in ("JAX_COMPILATION_CACHE_DIR", "URHRC_NO_PROGRAM_STORE")}
    cache = tmp_path / "cache"
    run = lambda: subprocess.run([sys.executable, "-c", _CHILD, str(cache)], env=env, capture_output=True,  # noqa: E731
                                 text=True, timeout=300)
    first = run()
    assert first.returncode == 0, first.stderr[-2000:]
    assert first.stdout.split()[-2] == "1", first.stdout
    for blob in (cache / "urhrc-programs").glob("test_cache_hit-*"):
        blob.unlink()                              # the persistent cache keeps the program's text
    second = run()
    assert second.returncode == 0, second.stderr[-2000:]
    assert second.stdout.split()[-2] == "1", second.stdout        # stored again
    assert second.stdout.split()[-1] == first.stdout.split()[-1]  # the same numbers
