"""The layer order of docs/ARCHITECTURE.md, checked: import-linter's contracts (pyproject.toml
``[tool.importlinter]``: layers, no cycle inside a package) and, by reading every module's
imports, no private name or private module imported from another package.

Every import counts, those inside functions too. The reference is the written order; a planted
wrong-way import must break it (the linter is not vacuous).
"""
import ast
import os
import pathlib
import re
import shutil
import subprocess
import sys

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]
PKG = ROOT / "urhrc"


def _lint(cwd):
    exe = shutil.which("lint-imports")
    if exe is None:
        pytest.skip("import-linter is not installed (pip install -e '.[test]')")
    return subprocess.run([exe, "--no-cache"], cwd=cwd, capture_output=True, text=True, timeout=300)


def test_layers_and_no_cycles():
    r = _lint(ROOT)
    assert r.returncode == 0, r.stdout[-4000:] + r.stderr[-2000:]
    assert "2 kept, 0 broken" in r.stdout


def test_a_wrong_way_import_breaks_the_contract(tmp_path):
    """A copy of the package with ``urhrc.model`` importing ``urhrc.hrc``: the linter must refuse it."""
    shutil.copytree(PKG, tmp_path / "urhrc", ignore=shutil.ignore_patterns("__pycache__"))
    shutil.copy(ROOT / "pyproject.toml", tmp_path / "pyproject.toml")
    f = tmp_path / "urhrc" / "model" / "small.py"
    f.write_text(f.read_text() + "\nfrom ..hrc import types as _wrong_way  # noqa\n")
    r = subprocess.run([shutil.which("lint-imports") or "lint-imports", "--no-cache"], cwd=tmp_path,
                       capture_output=True, text=True, timeout=300,
                       env={**os.environ, "PYTHONPATH": str(tmp_path)})
    assert r.returncode != 0 and "urhrc.model is not allowed to import urhrc.hrc" in r.stdout, r.stdout[-3000:]


def _imports(f: pathlib.Path, text: str | None = None):
    """``(line, module imported from, name)`` of every import into urhrc in ``f`` (or ``text`` read as ``f``)."""
    parts = list(f.relative_to(ROOT).with_suffix("").parts)
    is_pkg = parts[-1] == "__init__"
    if is_pkg:
        parts = parts[:-1]
    for node in ast.walk(ast.parse(f.read_text(encoding="utf-8") if text is None else text)):
        if isinstance(node, ast.ImportFrom):
            if node.level:
                base = parts if is_pkg else parts[:-1]
                base = base[:len(base) - (node.level - 1)]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            if target == "urhrc" or target.startswith("urhrc."):
                for a in node.names:
                    yield node.lineno, target, a.name
        elif isinstance(node, ast.Import):
            for a in node.names:
                if a.name.startswith("urhrc."):
                    yield node.lineno, a.name, None


def _package(parts):
    """The subpackage (``model``, ``hrc``, ...) of a dotted name's parts, or None for urhrc itself."""
    return parts[1] if len(parts) > 1 and not parts[1].startswith("_") else None


def test_no_private_name_across_packages():
    bad = []
    for f in sorted(PKG.rglob("*.py")):
        rel = f.relative_to(ROOT).with_suffix("").parts
        own = _package(rel if rel[-1] != "__init__" else rel[:-1]) if len(rel) > 2 or rel[-1] == "__init__" else None
        for line, target, name in _imports(f):
            t = target.split(".")
            where = _package(t)
            if where is None or where == own:
                continue
            path = t[2:] + ([name] if name else [])
            if any(p.startswith("_") and not p.startswith("__") for p in path):
                bad.append(f"{f.relative_to(ROOT)}:{line}: from {target} import {name}")
    assert not bad, "private names imported across packages (make them public or move them):\n" + "\n".join(bad)


def test_the_private_name_check_sees_one():
    got = list(_imports(PKG / "commands" / "run.py", "from ..runtime.export import _private\nfrom . import _common\n"))
    assert [(t, n) for _, t, n in got] == [("urhrc.runtime.export", "_private"), ("urhrc.commands", "_common")]


#: what "touches a file" means here (the calls, not json.dumps of a string)
_FILE_CALLS = re.compile(r"\bopen\(|np\.save|np\.load|json\.dump\(|json\.load\(|\.write_text\(|\.read_text\(|"
                         r"\.write_bytes\(|\.read_bytes\(|savefig\(|\.mkdir\(|mkstemp\(")
#: the layers that touch files (docs/ARCHITECTURE.md)
_IO_LAYERS = ("io", "commands", "report", "runtime")
#: modules outside them that still do (docs/ARCHITECTURE.md, "Still open"): this list may only shrink
_STILL_OPEN: set = set()


def test_files_are_touched_only_in_the_io_layers():
    touching = set()
    for f in sorted(PKG.rglob("*.py")):
        rel = f.relative_to(ROOT)
        if len(rel.parts) > 2 and rel.parts[1] in _IO_LAYERS or rel.name == "_malloc.py":
            continue            # (_malloc: runtime's allocator, outside the package so it loads before JAX)
        if _FILE_CALLS.search(f.read_text(encoding="utf-8")):
            touching.add(str(rel))
    assert touching <= _STILL_OPEN, f"new modules touching files outside io/commands/report/runtime: {sorted(touching - _STILL_OPEN)}"
    assert touching == _STILL_OPEN, f"fixed, take them off _STILL_OPEN: {sorted(_STILL_OPEN - touching)}"
