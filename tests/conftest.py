"""Shared pytest setup: float64 JAX everywhere (float32 tests cast explicitly), and one JAX
compilation cache for the test session.

The cache is a fresh temporary folder made by the first pytest process (the xdist controller, or
the only process with ``-n 0``) before JAX is imported; the workers and the commands the tests
run as subprocesses inherit it, so a program compiled once (the exported step, the plant) is
not compiled again in another process. It is removed at the end of the session; a cache folder
given in ``JAX_COMPILATION_CACHE_DIR`` is used as is. Tests that time compilation run their
subprocesses without it (``NO_CACHE_ENV``).

XLA:CPU compiles the suite's programs with its elemental IR emitters instead of the fusion
emitters (``TEST_XLA_FLAGS``, appended to ``XLA_FLAGS`` before JAX is imported, inherited by the
subprocesses): most of the suite's time is compiling once-run programs, and this flag cuts it by
about a third (the gradient of test_step's 150-step closed loop: 15.6 -> 9.4 s to compile,
2026-12-22). The numbers the tests check are the same program's to rounding (the same HLO after
the same fusion passes, emitted by another code generator: the plant's recordings came out
identical); no test times the compiled code (benchmarks/ do, with JAX's defaults). LLVM at -O0
would halve the compile time, but it changes rounding (no FMA contraction) enough for a simulated
excitation with stick-slip friction to take another path (its currents' sum moved 2.5 %): not
used.
``URHRC_TEST_XLA_DEFAULTS=1`` runs the suite with XLA's default flags.
"""
import os
import shutil
import tempfile

#: XLA:CPU flags for the test session (see the module docstring)
TEST_XLA_FLAGS = "--xla_cpu_use_fusion_emitters=false"
if os.environ.get("URHRC_TEST_XLA_DEFAULTS", "0") in ("", "0") and TEST_XLA_FLAGS not in os.environ.get("XLA_FLAGS", ""):
    os.environ["XLA_FLAGS"] = (os.environ.get("XLA_FLAGS", "") + " " + TEST_XLA_FLAGS).strip()

_OWN_CACHE = None
if not os.environ.get("JAX_COMPILATION_CACHE_DIR"):
    _OWN_CACHE = tempfile.mkdtemp(prefix="urhrc-test-jax-cache-")
    os.environ["JAX_COMPILATION_CACHE_DIR"] = _OWN_CACHE
    os.environ.setdefault("JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS", "0.3")

import jax  # noqa: E402
import pytest  # noqa: E402

jax.config.update("jax_enable_x64", True)

#: the environment for a subprocess whose compilation time a test measures (no shared cache)
NO_CACHE_ENV = {**{k: v for k, v in os.environ.items()
                   if k not in ("JAX_COMPILATION_CACHE_DIR", "JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS")},
                "URHRC_NO_CACHE": "1"}       # nor the urhrc command's own cache (urhrc.cli.compilation_cache_dir)


@pytest.fixture(scope="module")
def x64():
    """float64 JAX for a module (``pytestmark = pytest.mark.usefixtures("x64")``), restored after it."""
    old = jax.config.jax_enable_x64
    jax.config.update("jax_enable_x64", True)
    yield
    jax.config.update("jax_enable_x64", old)


#: the test files that take longest (CPU seconds, slowest first; measured with --durations=0 and
#: the per-test CPU time, docs in README "Tests"). pytest-xdist (``--dist loadfile
#: --no-loadscope-reorder``) hands files out in collection order, so these are collected first and
#: the two workers finish together instead of one worker starting a long file last.
LONGEST_FIRST = (
    "tests/e2e/test_chain.py",
    "tests/model/test_dynamics.py",
    "tests/hrc/test_one_model.py",
    "tests/hrc/test_residual.py",
    "tests/identify/test_paper.py",
    "tests/runtime/test_runtime.py",
    "tests/sim/test_plant.py",
    "tests/diagnose/test_transfer.py",
    "tests/tune/test_gate.py",
    "tests/diagnose/test_diagnose.py",
    "tests/detect/test_core.py",
)


def pytest_collection_modifyitems(config, items):
    rank = {f: i for i, f in enumerate(LONGEST_FIRST)}
    items.sort(key=lambda item: rank.get(item.nodeid.split("::")[0], len(rank)))   # stable: file order otherwise


def pytest_unconfigure(config):
    if _OWN_CACHE is not None and not os.environ.get("PYTEST_XDIST_WORKER"):
        shutil.rmtree(_OWN_CACHE, ignore_errors=True)
