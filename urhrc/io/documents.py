"""Versioned JSON documents: the model folder and the gains file (the exported step is a zip, see
:mod:`urhrc.runtime.export`, and reuses :func:`canonical` for its hash).

Every document is a JSON object with ``"format"`` (what kind of file it is), ``"version"``, the
``"body"`` key the format names (``"robot"`` for a model, the top level for gains) and, for a
model, ``"sha256"``: the hash of the canonical JSON of its body, checked on load. Readers accept
every version up to their own and name the file, the field and the fix when they refuse one.

* Model folder ``<dir>/robot.json``: format ``"urhrc-model"`` (version 2: the rigid body, its
  effects, units and provenance). Version 1 files (``"urhrc-robot"``, written before effects
  lived on the robot, with an optional top-level ``"effects"`` list) are read too.
* Gains file ``*.json``: format ``"urhrc-gains"``, version 1, the one schema of
  :data:`urhrc.io.gains.SCHEMA` that tune, sweep, regress, export and run share.

Only numpy and the standard library are imported here.
"""
from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path

import numpy as np

__all__ = ["DocumentError", "canonical", "sha256", "model_file", "read_json", "write_json",
           "read_model_document", "write_model_document", "MODEL_FORMAT", "MODEL_VERSION"]

MODEL_FORMAT = "urhrc-model"
MODEL_VERSION = 2
_MODEL_FORMATS = {"urhrc-model": 2, "urhrc-robot": 1}
MODEL_FILENAME = "robot.json"


class DocumentError(ValueError):
    """A model, gains or step file that is missing, of the wrong kind, too new or corrupt."""


def jsonable(x):
    """``x`` with numpy scalars and arrays as Python numbers and lists, dict keys as strings, and
    NaN / inf as ``None`` (JSON has no NaN): what every JSON file urhrc writes goes through."""
    if isinstance(x, dict):
        return {str(k): jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [jsonable(v) for v in x]
    if isinstance(x, np.ndarray):
        return jsonable(x.tolist())
    if isinstance(x, (bool, np.bool_)):
        return bool(x)
    if isinstance(x, (int, np.integer)):
        return int(x)
    if isinstance(x, (float, np.floating)):
        return float(x) if np.isfinite(x) else None
    return x


def canonical(d) -> bytes:
    """Canonical JSON bytes (sorted keys, no spaces): what hashes are taken over."""
    return json.dumps(d, sort_keys=True, separators=(",", ":")).encode("utf-8")


def sha256(d) -> str:
    return hashlib.sha256(canonical(d)).hexdigest()


def model_file(path) -> Path:
    """``<folder>/robot.json`` for a folder (or a path without suffix), the path itself for a .json."""
    p = Path(path)
    return p / MODEL_FILENAME if (p.is_dir() or p.suffix == "") else p


def read_json(path, what: str, fix: str) -> dict:
    """A JSON object from ``path``; :class:`DocumentError` naming ``what`` and ``fix`` otherwise."""
    p = Path(path)
    if not p.is_file():
        raise DocumentError(f"{what} '{p}' does not exist; fix: {fix}")
    try:
        doc = json.loads(p.read_text(encoding="utf-8"))
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise DocumentError(f"{what} '{p}' is not valid JSON ({exc}); fix: {fix}") from None
    if not isinstance(doc, dict):
        raise DocumentError(f"{what} '{p}' must hold a JSON object, not a {type(doc).__name__}; fix: {fix}")
    return doc


def load_json(path):
    """The JSON value in the file ``path`` (as ``json.load``; its errors as they are: FileNotFoundError,
    OSError, ValueError), for callers that word their own one-line error."""
    return json.loads(Path(str(path)).read_text(encoding="utf-8"))


def dump_json(path, doc, indent: int = 1) -> Path:
    """Write ``doc`` as JSON (``indent``, a final newline) to ``path``, in place; returns the path."""
    p = Path(str(path))
    p.write_text(json.dumps(doc, indent=indent) + "\n", encoding="utf-8")
    return p


def write_json(path, doc: dict) -> Path:
    """Write ``doc`` atomically (a temporary file renamed over ``path``); returns the path."""
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    tmp = p.with_name(p.name + ".tmp")
    tmp.write_text(json.dumps(doc, indent=1) + "\n", encoding="utf-8")
    os.replace(tmp, p)
    return p


def write_model_document(path, body: dict, units: dict, provenance: dict | None = None) -> Path:
    """Write a model folder's ``robot.json`` (format ``urhrc-model`` v2); returns the file."""
    doc = {"format": MODEL_FORMAT, "version": MODEL_VERSION, "sha256": sha256(body), "units": units,
           "robot": body, "provenance": provenance or {}}
    return write_json(model_file(path), doc)


def read_model_document(path, check_hash: bool = True) -> dict:
    """The document of a model folder (or its ``robot.json``), checked: ``{"robot": body with
    "effects", "provenance": {...}, "version": int, "file": str}``.

    Raises:
      DocumentError: missing file, not a model file, too new, or a hash mismatch.
    """
    f = model_file(path)
    fix = "pass a folder written by `urhrc identify --out` or `urhrc diagnose --add ... --out`, or ur10 / ur10e"
    if not f.is_file():
        raise DocumentError(f"no model at '{f}'; fix: {fix}")
    doc = read_json(f, "model file", fix)
    fmt = doc.get("format")
    if fmt not in _MODEL_FORMATS:
        kind = {"urhrc-gains": "a gains file", "urhrc-step": "an exported step"}.get(fmt, f"format {fmt!r}")
        raise DocumentError(f"'{f}' is {kind}, not a urhrc model; fix: {fix}")
    try:
        version = int(doc.get("version", -1))
    except (TypeError, ValueError):
        version = -1
    if version < 1:
        raise DocumentError(f"'{f}': field 'version' is {doc.get('version')!r}; fix: re-save the model")
    if version > _MODEL_FORMATS[fmt]:
        raise DocumentError(f"'{f}' has version {version}, this urhrc reads {fmt} up to version "
                            f"{_MODEL_FORMATS[fmt]}; fix: upgrade urhrc")
    body = doc.get("robot")
    if not isinstance(body, dict):
        raise DocumentError(f"'{f}' lacks its 'robot' object; fix: {fix}")
    if check_hash and sha256(body) != doc.get("sha256"):
        raise DocumentError(f"'{f}': sha256 mismatch (file edited or corrupt); fix: re-save it, or load it "
                            "with check_hash=False to accept the edit")
    body = dict(body)
    if fmt == "urhrc-robot":                 # v1: effects lived beside the robot, outside its hash
        body.setdefault("effects", doc.get("effects", []))
    return {"robot": body, "provenance": doc.get("provenance", {}) or {}, "version": version, "file": str(f)}
