"""``import urhrc`` stays light: heavy dependencies load on first use only (pyproject's promise)."""
from __future__ import annotations

import subprocess
import sys


def _loaded_after(code):
    out = subprocess.run([sys.executable, "-c", code + "\nimport sys\nprint(' '.join(m for m in "
                          "('jax', 'mujoco', 'optax', 'scipy', 'matplotlib', 'pinocchio') if m in sys.modules))"],
                         capture_output=True, text=True, check=True).stdout.split()
    return set(out)


def test_import_urhrc_loads_no_heavy_dependency():
    assert _loaded_after("import urhrc") == set()


def test_model_layer_does_not_load_mujoco_optax_scipy():
    loaded = _loaded_after("import urhrc\nr = urhrc.ur10()\nurhrc.mass_matrix(r, [0.0] * 6)")
    assert "jax" in loaded
    assert not loaded & {"mujoco", "optax", "scipy", "matplotlib"}, loaded


def test_lazy_names_resolve():
    out = subprocess.run([sys.executable, "-c", "import urhrc.diagnose.compare, urhrc\n"
                          "print(type(urhrc.diagnose).__name__, urhrc.diagnose_model is urhrc.diagnose.diagnose, "
                          "urhrc.make_effect.__name__, 'ur10' in dir(urhrc))"],
                         capture_output=True, text=True, check=True).stdout.split()
    assert out == ["module", "True", "make", "True"]     # urhrc.diagnose is one thing: the package


def test_every_public_name_resolves_to_what_the_table_says():
    import importlib

    import urhrc
    for name, (mod, attr) in urhrc._PUBLIC.items():
        assert getattr(urhrc, name) is getattr(importlib.import_module(mod, "urhrc"), attr), name
