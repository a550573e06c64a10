"""The urhrc command's persistent JAX compilation cache (urhrc.cli.compilation_cache_dir): where it
lives, how to turn it off, and that a command fills it (and, turned off, writes nothing)."""
import os
import subprocess
import sys

import pytest

from urhrc.cli import compilation_cache_dir


def test_where_the_cache_lives():
    assert compilation_cache_dir({"JAX_COMPILATION_CACHE_DIR": "/a/b"}) == "/a/b"          # JAX's own: as is
    assert compilation_cache_dir({"JAX_COMPILATION_CACHE_DIR": "/a/b", "URHRC_NO_CACHE": "1"}) == "/a/b"
    assert compilation_cache_dir({"URHRC_NO_CACHE": "1"}) is None
    assert compilation_cache_dir({"XDG_CACHE_HOME": "/x", "URHRC_NO_CACHE": "0"}) == os.path.join("/x", "urhrc", "jax")
    assert compilation_cache_dir({}) == os.path.join(os.path.expanduser("~"), ".cache", "urhrc", "jax")


def _demo(tmp_path, **extra):
    env = {k: v for k, v in os.environ.items()
           if k not in ("JAX_COMPILATION_CACHE_DIR", "JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS", "URHRC_NO_CACHE")}
    env.update(XDG_CACHE_HOME=str(tmp_path), **extra)
    r = subprocess.run([sys.executable, "-m", "urhrc", "demo", "--duration", "0.5", "--quiet"], cwd=tmp_path,
                       env=env, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-2000:]


@pytest.mark.slow
def test_a_command_fills_the_cache_unless_told_not_to(tmp_path):
    on, off = tmp_path / "on", tmp_path / "off"
    on.mkdir()
    off.mkdir()
    _demo(on)
    assert len(os.listdir(on / "urhrc" / "jax")) >= 1          # the demo's programs, for the next command
    _demo(off, URHRC_NO_CACHE="1")
    assert not (off / "urhrc").exists()
