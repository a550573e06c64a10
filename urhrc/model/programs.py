"""Compiled programs kept on disk between processes: no re-tracing in a fresh process.

JAX's persistent compilation cache skips XLA's compile in a fresh process, not the *tracing* of
the Python function and its lowering, which it needs to compute its key: a few seconds for the
closed-form rigid-body kernels (the link regressor's trace alone is ~2 s of CPU on the 2-core VM).
:func:`stored` wraps a function so that, when a persistent cache folder is set
(``jax_compilation_cache_dir``, which the ``urhrc`` command sets), its compiled executable is kept
in ``<that folder>/urhrc-programs`` under a key of everything the program depends on, and a fresh
process loads it instead of tracing:

* the function (module, name, ``name`` given) and the source of :mod:`urhrc.model` (every
  ``.py`` file of the package, plus the ``sources`` given): any edit makes a new key;
* the argument structure (pytree definition, static metadata such as a robot's name included)
  and every leaf's type (shape, dtype, weak type) under the current ``jax_enable_x64``;
* the JAX and jaxlib versions, the backend, its platform version and device kind, ``XLA_FLAGS``.

The values of the arguments are inputs of the program, never in it (every leaf is traced), so
one stored program serves every robot of one structure. The results are bit for bit those of
``jax.jit(fn)`` (the same traced program). Without a cache folder, or when anything of the store
fails (an unreadable or foreign blob, a read-only disk), the call is plain ``jax.jit(fn)``.
"""
from __future__ import annotations

import functools
import hashlib
import os
import pickle
from pathlib import Path

import jax
import numpy as np
import jaxlib
from jax.experimental import serialize_executable

from ..io.blobs import digest_files, read_blob, remove_blob, write_blob

__all__ = ["stored", "store_dir"]

_FORMAT = 1
_MODEL_SOURCES = tuple(sorted(str(p) for p in Path(__file__).resolve().parent.glob("*.py")))
_MEM: dict = {}


def store_dir() -> Path | None:
    """Where compiled programs are kept: ``<jax_compilation_cache_dir>/urhrc-programs``, or None
    (no persistent cache set, or ``URHRC_NO_PROGRAM_STORE`` set to anything but ``0``)."""
    d = _cache_dir()
    if not d or os.environ.get("URHRC_NO_PROGRAM_STORE", "0") not in ("", "0"):
        return None
    return Path(d) / "urhrc-programs"


def _cache_dir():
    return jax.config.jax_compilation_cache_dir


@functools.lru_cache(maxsize=None)
def _digest(sources: tuple) -> str:
    return digest_files(_MODEL_SOURCES + sources)


@functools.lru_cache(maxsize=None)
def _platform() -> tuple:
    dev = jax.devices()[0]
    return (jax.__version__, jaxlib.__version__, dev.platform, dev.device_kind,
            getattr(dev.client, "platform_version", ""), os.environ.get("XLA_FLAGS", ""))


def stored(fn, name: str, sources=()):
    """``jax.jit(fn)``, whose compiled program is kept on disk (see the module docstring).

    Args:
      fn: a pure function of pytrees of arrays (every leaf is traced).
      name: what the program is (part of its key and of the blob's file name).
      sources: further source files the program depends on (beyond :mod:`urhrc.model`).
    """
    jitted = jax.jit(fn)
    srcs = tuple(sorted(str(Path(s).resolve()) for s in sources))
    ident = (fn.__module__, getattr(fn, "__qualname__", ""), name)

    @functools.wraps(fn)
    def call(*args):
        folder = store_dir()
        if folder is None:
            return jitted(*args)
        leaves, tdef = jax.tree_util.tree_flatten(args)
        if any(isinstance(x, jax.core.Tracer) for x in leaves):      # called inside a trace: inline it
            return jitted(*args)
        try:
            types = tuple(str(jax.typeof(x)) for x in leaves)
        except TypeError:
            return jitted(*args)
        text = repr((_FORMAT, ident, str(tdef), types, bool(jax.config.jax_enable_x64), _platform(), _digest(srcs)))
        key = f"{name}-{hashlib.sha256(text.encode()).hexdigest()[:40]}"
        prog = _MEM.get(key)
        if prog is not None:
            return prog(*leaves)
        prog = _load(folder, key)
        if prog is not None:
            out = _run_checked(prog, leaves)
            if out is not None:
                _MEM[key] = prog
                return out
            remove_blob(folder, key)             # a stored program that does not run here: drop it
        prog = _compile(fn, tdef, leaves)
        out = prog(*leaves)
        if not _save(folder, key, prog, leaves, out):
            # an executable that JAX's persistent cache gave back does not survive serialisation
            # (XLA:CPU: "Function ... not found"): compile once more under a name of its own, which
            # the cache has not seen, and keep that one (else every fresh process re-traces)
            fresh = _compile(fn, tdef, leaves, unique=key + "_" + os.urandom(4).hex())
            _save(folder, key, fresh, leaves, out)
        _MEM[key] = prog
        return out

    call.jitted = jitted
    return call


def _load(folder, key):
    blob = read_blob(folder, key)
    if blob is None:
        return None
    try:
        payload, in_tree, out_tree = pickle.loads(blob)
        return serialize_executable.deserialize_and_load(payload, in_tree, out_tree)
    except Exception:            # noqa: BLE001 - a blob of another build or a truncated one: recompile
        return None


def _compile(fn, tdef, leaves, unique: str | None = None):
    """``fn`` compiled for these leaves; ``unique``: a name for the program (its module name, part of
    the persistent cache's key), so that the compile is not answered from that cache."""
    def flat(*xs):
        return fn(*jax.tree_util.tree_unflatten(tdef, xs))
    if unique is not None:
        flat.__name__ = flat.__qualname__ = "urhrc_program_" + "".join(c if c.isalnum() else "_" for c in unique)
    return jax.jit(flat).lower(*leaves).compile()


def _run_checked(prog, leaves):
    """``prog(*leaves)`` waited for, or None when it fails at run time (XLA:CPU has been seen to
    serialise an executable without one of its kernels: "Function ... not found")."""
    try:
        return jax.block_until_ready(prog(*leaves))
    except Exception:            # noqa: BLE001 - any failure of a stored program: compile it again
        return None


def _save(folder, key, prog, leaves, out) -> bool:
    """Keep ``prog`` on disk only if its serialised form loads back and gives ``out`` bit for bit
    on these arguments (a blob that would fail or differ in the next process is never written).
    Returns whether it passed that check (the write itself may still fail: a read-only disk)."""
    try:
        payload = serialize_executable.serialize(prog)
        back = serialize_executable.deserialize_and_load(*payload)
    except Exception:            # noqa: BLE001 - a program that cannot be serialised stays in memory only
        return False
    got = _run_checked(back, leaves)
    if got is None:
        return False
    a, b = jax.tree_util.tree_leaves(out), jax.tree_util.tree_leaves(got)
    if len(a) != len(b) or not all(np.array_equal(np.asarray(x), np.asarray(y), equal_nan=True) for x, y in zip(a, b)):
        return False
    write_blob(folder, key, pickle.dumps(payload))
    return True
