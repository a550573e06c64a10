"""Reading and writing measurement files: :func:`load` and :func:`save`.

Formats
-------
``"rtde_csv"``
    The CSV that ``ur_rtde``'s ``RTDEReceiveInterface.startFileRecording`` writes: one
    header row, columns ``timestamp``, ``actual_q_k``, ``actual_qd_k``,
    ``actual_current_k`` (required, k = 0..n-1) and optionally ``target_current_k``,
    ``target_moment_k`` (target torques), ``actual_TCP_force_k`` (wrench, k = 0..5) and
    ``qdd_k``. Columns ``label_<name>`` / ``label_<name>_<k>`` are labels. Any other
    column is kept as ``labels['extra:<name>']`` (names in ``meta['extra_columns']``) and
    written back on save. Comma, semicolon, tab or whitespace separated. Files written by
    :func:`save` start with one ``# urhrc: {json}`` comment line (robot, meta, label dtypes
    and shapes), which makes the round trip exact; such files are read back verbatim
    (no time shift, no meta annotations).
``"ur10e_real_csv"`` (read only)
    The header-less 31-column logs of a real UR10e (``/work/shared/data/ur10e-real``):
    time, q(6), qd(6), measured currents(6), target currents(6), target torques(6). An
    older 19-column variant (time, q, qd, currents) is read too. ``robot = "ur10e"``.
``"npz"``
    ``numpy.savez`` archive, loaded with ``allow_pickle=False``; arrays under ``t``,
    ``q``, ... and ``label_<i>``, and a JSON header (robot, meta, label names) as a uint8
    array under ``__urhrc__``. Exact round trip of everything. No pickle anywhere.

Load-time checks (on foreign and own files alike)
------------------------------------------------
missing / inconsistent joint columns, unparsable values, ragged rows (a truncated last
line is dropped with a warning), non-finite values (``on_nonfinite="error"|"drop"``),
time going backwards, gaps (dt > 5 x median dt: warning and ``meta['gaps']``), and with
``check_units=True``: q in degrees (|q| > 4 pi), qd in deg/s (|qd| > 4 pi rad/s),
currents in mA (|i| > 100 A), time in ms/us/ns (median dt > 0.5 s). Every error is a
:class:`~urhrc.io.errors.DataFileError` naming the file, column and row with a fix hint.

Foreign CSV files get ``t`` shifted to start at 0 (``zero_time=True``), with the absolute
first time stamp in ``meta['t0']``, and ``meta['source']`` / ``meta['format']`` set.
"""

from __future__ import annotations

import json
import math
import os
import re
import warnings
from pathlib import Path

import numpy as np

from .dataset import Dataset
from .errors import DataFileError, DataFileWarning, DatasetError

__all__ = ["load", "save", "detect_format", "read_csv", "write_csv", "read_npz", "write_npz",
           "RTDE_COLUMNS", "UR10E_REAL_COLUMNS", "FORMATS"]

FORMATS = ("rtde_csv", "ur10e_real_csv", "npz")

#: Dataset field -> ur_rtde column prefix (columns are ``<prefix>_<k>``)
RTDE_COLUMNS = {
    "q": "actual_q",
    "qd": "actual_qd",
    "current": "actual_current",
    "target_current": "target_current",
    "target_torque": "target_moment",
    "wrench": "actual_TCP_force",
    "qdd": "qdd",
}
_TIME_NAMES = ("timestamp", "time", "t")
_REQUIRED = ("q", "qd", "current")
_FIELD_ORDER = ("t", "q", "qd", "current", "target_current", "target_torque", "wrench", "qdd")
_WHAT = {"t": "time", "q": "joint position", "qd": "joint velocity", "current": "motor current",
         "target_current": "target current", "target_torque": "target torque",
         "wrench": "TCP force/torque", "qdd": "joint acceleration"}


def _real_columns(n_cols: int) -> list[str]:
    groups = ["q", "qd", "current", "target_current", "target_torque"][: (n_cols - 1) // 6]
    return ["time"] + [f"{g}_{k + 1}" for g in groups for k in range(6)]     # joints from 1, as users count


#: canonical column names of the header-less 31-column UR10e log
UR10E_REAL_COLUMNS = tuple(_real_columns(31))
_MAGIC = "# urhrc:"
_CSV_VERSION = 1
_NPZ_VERSION = 1
_DEG_LIMIT = 4 * math.pi
_AMP_LIMIT = 100.0


# ====================================================================== public API
def detect_format(path) -> str:
    """Guess the format of ``path`` from its extension and content.

    Returns one of :data:`FORMATS`. Raises :class:`DataFileError` for an empty file or one
    that is neither a zip (npz) nor a text CSV.
    """
    path = Path(path)
    with open(path, "rb") as fh:
        head = fh.read(65536)
    if not head.strip():
        raise DataFileError("file is empty", path,
                            hint="check the recording finished and the path is right")
    if head[:4] == b"PK\x03\x04" or path.suffix.lower() == ".npz":
        return "npz"
    try:
        text = head.decode("utf-8")
    except UnicodeDecodeError:
        # may be a multi-byte character cut at the 64 kB boundary
        try:
            text = head[:-4].decode("utf-8")
        except UnicodeDecodeError:
            raise DataFileError("file is neither a text CSV nor an .npz archive", path,
                                hint="pass a ur_rtde CSV, a UR10e log or an .npz written by "
                                     "urhrc.io.save") from None
    for line in text.splitlines():
        s = line.strip()
        if not s or s.startswith("#"):
            continue
        toks = _split(s, _delimiter(s))
        return "ur10e_real_csv" if all(_is_number(x) for x in toks) else "rtde_csv"
    raise DataFileError("file has no data lines (only comments/blank lines)", path,
                        hint="check the recording finished")


def load(path, robot: str | None = None, *, format: str | None = None,
         on_nonfinite: str = "error", check_units: bool = True, zero_time: bool = True,
         n_joints: int | None = None, skip_rows: int = 0) -> Dataset:
    """Load a measurement file into a :class:`Dataset` (format detected from extension/content).

    Parameters
    ----------
    path : str or Path
    robot : str, optional
        Expected robot. If the file names another robot -> :class:`DataFileError`; if the
        file does not know (``"unknown"``), the result gets this robot.
    format : {"rtde_csv", "ur10e_real_csv", "npz"}, optional
        Skip detection.
    on_nonfinite : {"error", "drop"}
        NaN/inf in t, q, qd, currents, torques, wrench or qdd: raise (naming the first bad
        row and column) or drop those rows (count in ``meta['nonfinite_rows_dropped']``).
    check_units : bool
        Raise on values that look like degrees, deg/s, mA or ms.
    zero_time : bool
        Shift foreign CSV times to start at 0 (absolute start in ``meta['t0']``).
    n_joints : int, optional
        Expected joint count; default 6 for foreign files, the stored count for own files.
    skip_rows : int
        Drop this many data rows at the start before any check (some real logs begin with
        a few corrupt rows); recorded in ``meta['skipped_rows']``. Row numbers in errors
        still count from the first data row of the file.
    """
    if on_nonfinite not in ("error", "drop"):
        raise ValueError(f"on_nonfinite must be 'error' or 'drop', got {on_nonfinite!r}")
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"no such measurement file: '{path}'; fix: check the path")
    if path.is_dir():
        raise DataFileError("is a directory, not a measurement file", path,
                            hint="pass one of the .csv/.npz files inside it")
    fmt = format or detect_format(path)
    opts = dict(on_nonfinite=on_nonfinite, check_units=check_units, zero_time=zero_time,
                n_joints=n_joints, robot=robot, skip_rows=int(skip_rows))
    if skip_rows < 0:
        raise ValueError(f"skip_rows must be >= 0, got {skip_rows}")
    if fmt == "npz":
        return read_npz(path, **opts)
    if fmt in ("rtde_csv", "ur10e_real_csv", "csv"):
        return read_csv(path, **opts)
    raise ValueError(f"unknown format {format!r}; use one of {FORMATS}")


def save(data: Dataset, path, *, format: str | None = None, write_meta: bool = True) -> Path:
    """Write ``data`` to ``path``; the format follows the extension (``.npz`` or ``.csv``).

    ``format`` overrides (``"npz"`` or ``"rtde_csv"``). ``write_meta=False`` leaves out the
    ``# urhrc:`` comment line of CSV files (a plain ur_rtde-style file; robot, meta and
    label dtypes are then lost). The file is written atomically. Returns the path.
    """
    if not isinstance(data, Dataset):
        raise TypeError(f"save() needs a urhrc.io.Dataset, got {type(data).__name__}")
    path = Path(path)
    if data.n_samples == 0:
        raise DataFileError("dataset has no samples; nothing to save", path,
                            hint="check the slice/select that produced it")
    fmt = format
    if fmt is None:
        ext = path.suffix.lower()
        if ext == ".npz":
            fmt = "npz"
        elif ext in (".csv", ".txt", ".tsv"):
            fmt = "rtde_csv"
        else:
            raise DataFileError(f"cannot tell the format from extension '{ext}'", path,
                                hint="use a .npz or .csv file name, or pass format='npz'|'rtde_csv'")
    if fmt == "npz":
        write_npz(data, path)
    elif fmt in ("rtde_csv", "csv"):
        write_csv(data, path, write_meta=write_meta)
    elif fmt == "ur10e_real_csv":
        raise DataFileError("writing the header-less UR10e log format is not supported", path,
                            hint="save as .csv (ur_rtde style) or .npz")
    else:
        raise ValueError(f"unknown format {format!r}; use 'npz' or 'rtde_csv'")
    return path


# ====================================================================== helpers
def _is_number(tok: str) -> bool:
    try:
        float(tok)
        return True
    except ValueError:
        return False


def _delimiter(line: str) -> str | None:
    for d in (",", ";", "\t"):
        if d in line:
            return d
    return None  # whitespace


def _split(line: str, delim: str | None) -> list[str]:
    return [x.strip() for x in line.split(delim)] if delim else line.split()


def _atomic_write(path: Path, writer):
    """Write through a temporary file in the same folder, renamed over ``path``. The temporary is
    created with mode 0666 less the umask, as ``open`` would (``tempfile.mkstemp`` gives 0600: a
    recording others could not read)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    while True:
        tmp = str(path.parent / f"{path.name}.{os.urandom(4).hex()}.tmp")
        try:
            fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_BINARY", 0), 0o666)
            break
        except FileExistsError:
            continue
    try:
        with os.fdopen(fd, "wb") as fh:
            writer(fh)
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        raise


def _joint_group(path, names: list[str], prefix: str, expected: int | None, required: bool,
                 what: str):
    """Column indices of ``<prefix>_0..<prefix>_{n-1}``; None if absent and optional."""
    pat = re.compile(re.escape(prefix) + r"_(\d+)$")
    found = {}
    for ci, nm in enumerate(names):
        m = pat.match(nm)
        if m:
            found[int(m.group(1))] = ci
    if not found:
        if required:
            n = expected or 6
            raise DataFileError(f"missing required {what} columns {prefix}_0..{prefix}_{n - 1}",
                                path, column=f"{prefix}_0",
                                hint=f"record '{prefix}' with ur_rtde (header has: "
                                     f"{', '.join(names[:12])}{', ...' if len(names) > 12 else ''})")
        return None
    n_found = max(found) + 1
    n = expected if expected is not None else n_found
    missing = [k for k in range(max(n, n_found)) if k not in found]
    if missing or n_found != n:
        if missing:
            col = f"{prefix}_{missing[0]}"
            msg = (f"found {len(found)} {what} columns "
                   f"({', '.join(f'{prefix}_{k}' for k in sorted(found))}), expected {n}; missing "
                   f"{', '.join(f'{prefix}_{k}' for k in missing)}")
        else:
            col = f"{prefix}_{n_found - 1}"
            msg = f"found {n_found} {what} columns {prefix}_0..{prefix}_{n_found - 1}, expected {n} joints"
        raise DataFileError(f"wrong number of joints: {msg}", path, column=col,
                            hint=f"record all {n} joints (UR arms have 6), or pass n_joints=")
    return [found[k] for k in range(n)]


def _parse_matrix(path, rows: list[list[str]], lines: list[int], names: list[str]):
    """Float matrix from token rows; precise error on the first unparsable cell."""
    try:
        return np.array(rows, dtype=str).astype(np.float64) if rows else np.zeros((0, len(names)))
    except ValueError:
        pass
    for r, toks in enumerate(rows):
        for c, tok in enumerate(toks):
            try:
                float(tok)
            except ValueError:
                raise DataFileError(f"value {tok!r} in column {c + 1} is not a number", path,
                                    column=names[c], row=r, line=lines[r],
                                    hint="fix or delete that line (empty cells are not allowed)"
                                    ) from None
    raise DataFileError("could not parse numbers", path)  # pragma: no cover


def _read_lines(path):
    try:
        text = Path(path).read_text(encoding="utf-8")
    except UnicodeDecodeError:
        raise DataFileError("file is not UTF-8 text", path,
                            hint="pass a CSV text file or an .npz written by urhrc.io.save") from None
    header_json, data = None, []
    for ln, line in enumerate(text.splitlines(), start=1):
        s = line.strip()
        if not s:
            continue
        if s.startswith("#"):
            if s.startswith(_MAGIC) and header_json is None and not data:
                try:
                    header_json = json.loads(s[len(_MAGIC):])
                except json.JSONDecodeError as exc:
                    raise DataFileError(f"corrupt '{_MAGIC}' metadata line ({exc})", path, line=ln,
                                        hint="delete that comment line to read it as a plain "
                                             "ur_rtde CSV") from None
            continue
        data.append((ln, s))
    if not data:
        raise DataFileError("file is empty (no data lines)", path,
                            hint="check the recording finished and the path is right")
    return header_json, data


# ====================================================================== CSV reading
def read_csv(path, *, robot=None, on_nonfinite="error", check_units=True, zero_time=True,
             n_joints=None, skip_rows=0) -> Dataset:
    """Read a ur_rtde CSV (with header) or a header-less UR10e log; see :func:`load`."""
    path = Path(path)
    own, data = _read_lines(path)
    delim = _delimiter(data[0][1])
    first = _split(data[0][1], delim)
    has_header = not all(_is_number(x) for x in first)
    if has_header:
        names = first
        body = data[1:]
        if names and names[-1] == "":  # trailing delimiter
            names = names[:-1]
        if not body:
            raise DataFileError("file has a header but no data rows", path, line=data[0][0],
                                hint="check the recording ran (startFileRecording ... stopFileRecording)")
        seen = set()
        for nm in names:
            if nm == "":
                raise DataFileError("header has an empty column name", path, line=data[0][0],
                                    hint="name every column in the header row")
            if nm in seen:
                raise DataFileError("duplicate column name in header", path, column=nm,
                                    line=data[0][0], hint="rename or remove one of them")
            seen.add(nm)
    else:
        body = data
        names = None
    ncol = len(names) if names is not None else len(first)
    rows, lines, meta_extra = [], [], {}
    for i, (ln, s) in enumerate(body):
        toks = _split(s, delim)
        if len(toks) == ncol + 1 and toks[-1] == "":
            toks = toks[:-1]
        if len(toks) != ncol:
            if i == len(body) - 1 and len(toks) < ncol:
                warnings.warn(f"{path}: last line {ln} (data row {i + 1}) has {len(toks)} of {ncol} fields "
                              f"(recording cut off?); left out of what is read, {i} complete rows kept "
                              "(the file is unchanged)", DataFileWarning, stacklevel=3)
                meta_extra["truncated_rows_dropped"] = 1
                break
            raise DataFileError(f"line has {len(toks)} fields, expected {ncol}", path, row=i, line=ln,
                                hint="fix or delete that line (is the delimiter consistent?)")
        rows.append(toks)
        lines.append(ln)
    if not rows:
        raise DataFileError("no complete data rows", path, hint="check the recording finished")

    if names is None:
        if ncol not in (31, 19):
            raise DataFileError(f"header-less CSV with {ncol} columns; the UR10e log format has 31 "
                                "(time, q, qd, current, target current, target torque) or 19", path,
                                hint="add a header row with ur_rtde names (timestamp, actual_q_0, ...)")
        names = _real_columns(ncol)
        mat = _parse_matrix(path, rows, lines, names)
        fields = {"t": mat[:, 0]}
        cols = {"t": ["time"]}
        for gi, g in enumerate(["q", "qd", "current", "target_current", "target_torque"][: (ncol - 1) // 6]):
            fields[g] = mat[:, 1 + 6 * gi: 7 + 6 * gi]
            cols[g] = names[1 + 6 * gi: 7 + 6 * gi]
        if n_joints is not None and n_joints != 6:
            raise DataFileError(f"UR10e log has 6 joints, n_joints={n_joints} requested", path,
                                hint="drop n_joints= or pass 6")
        meta = {"source": str(path), "format": "ur10e_real_csv"}
        meta.update(meta_extra)
        return _finish(path, fields, cols, lines, {}, "ur10e", meta, own=False, robot=robot,
                       on_nonfinite=on_nonfinite, check_units=check_units, zero_time=zero_time,
                       skip_rows=skip_rows)

    # ---------------------------------------------------------------- with header
    mat = _parse_matrix(path, rows, lines, names)
    if own is not None and own.get("format") != "urhrc-csv":
        own = None
    expected = n_joints if n_joints is not None else (own.get("n_joints", 6) if own else 6)
    used = set()
    tcol = next((names.index(c) for c in _TIME_NAMES if c in names), None)
    if tcol is None:
        raise DataFileError("missing required time column 'timestamp'", path, column="timestamp",
                            hint="record 'timestamp' with ur_rtde (header has: "
                                 f"{', '.join(names[:12])}{', ...' if len(names) > 12 else ''})")
    used.add(tcol)
    fields, cols = {"t": mat[:, tcol]}, {"t": [names[tcol]]}
    for fname, prefix in RTDE_COLUMNS.items():
        exp = 6 if fname == "wrench" else expected
        idx = _joint_group(path, names, prefix, exp, fname in _REQUIRED, _WHAT[fname])
        if idx is not None:
            fields[fname] = mat[:, idx]
            cols[fname] = [names[i] for i in idx]
            used.update(idx)

    labels = {}
    if own is not None:
        for lname, spec in own.get("labels", {}).items():
            try:
                idx = [names.index(c) for c in spec["columns"]]
            except ValueError:
                missing = [c for c in spec["columns"] if c not in names]
                raise DataFileError(f"label '{lname}' column missing", path, column=missing[0],
                                    hint="restore the column or delete the '# urhrc:' line") from None
            used.update(idx)
            arr = mat[:, idx]
            dtype = np.dtype(spec["dtype"])
            shape = (arr.shape[0],) + tuple(spec["shape"])
            labels[lname] = arr.astype(dtype).reshape(shape)
        meta = dict(own.get("meta", {}))
        file_robot = own.get("robot", "unknown")
        meta.update(meta_extra)
        extra_names = [names[i] for i in range(len(names)) if i not in used]
        if extra_names:  # columns added by hand after saving: keep them like a foreign file
            warnings.warn(f"{path}: kept {len(extra_names)} unexpected column(s) "
                          f"{extra_names} as labels 'extra:<name>'", DataFileWarning, stacklevel=3)
            for nm in extra_names:
                labels[f"extra:{nm}"] = mat[:, names.index(nm)]
    else:
        lab_idx = [i for i, nm in enumerate(names) if nm.startswith("label_") and i not in used]
        bases = {names[i][len("label_"):]: i for i in lab_idx}
        groups: dict[str, dict[int, int]] = {}
        for base, i in bases.items():
            m = re.match(r"(.+)_(\d+)$", base)
            if m:
                groups.setdefault(m.group(1), {})[int(m.group(2))] = i
        wide = {g: d for g, d in groups.items()
                if g not in bases and len(d) >= 2 and sorted(d) == list(range(len(d)))}
        member = {i: g for g, d in wide.items() for i in d.values()}
        for i in lab_idx:  # keep the column order of the file
            if i in member:
                g = member[i]
                if g not in labels:
                    labels[g] = mat[:, [wide[g][k] for k in range(len(wide[g]))]]
            else:
                labels[names[i][len("label_"):]] = mat[:, i]
        used.update(lab_idx)
        extra_names = [names[i] for i in range(len(names)) if i not in used]
        meta = {"source": str(path), "format": "rtde_csv"}
        if extra_names:
            warnings.warn(f"{path}: kept {len(extra_names)} unexpected column(s) "
                          f"{extra_names[:8]}{' ...' if len(extra_names) > 8 else ''} as labels "
                          "'extra:<name>' (names in meta['extra_columns'])", DataFileWarning,
                          stacklevel=3)
            meta["extra_columns"] = extra_names
            for nm in extra_names:
                labels[f"extra:{nm}"] = mat[:, names.index(nm)]
        file_robot = "unknown"
        meta.update(meta_extra)
    return _finish(path, fields, cols, lines, labels, file_robot, meta, own=own is not None,
                   robot=robot, on_nonfinite=on_nonfinite, check_units=check_units,
                   zero_time=zero_time, skip_rows=skip_rows)


# ====================================================================== checks
def _first_bad(mask: np.ndarray):
    """(row, col) of the first True of a (N, k) mask in row-major order, or None."""
    if not mask.any():
        return None
    flat = int(np.argmax(mask.reshape(mask.shape[0], -1).any(axis=1)))
    col = int(np.argmax(mask.reshape(mask.shape[0], -1)[flat]))
    return flat, col


def _finish(path, fields, cols, lines, labels, file_robot, meta, *, own, robot, on_nonfinite,
            check_units, zero_time, skip_rows=0) -> Dataset:
    path = Path(path)
    N = fields["t"].shape[0]
    lines = np.asarray(lines if lines is not None else np.full(N, -1), dtype=np.int64)
    rows = np.arange(N)
    if skip_rows:
        if skip_rows >= N:
            raise DataFileError(f"skip_rows={skip_rows} leaves nothing of {N} rows", path,
                                hint="pass a smaller skip_rows")
        fields = {k: np.asarray(v)[skip_rows:] for k, v in fields.items()}
        labels = {k: np.asarray(v)[skip_rows:] for k, v in labels.items()}
        rows, lines = rows[skip_rows:], lines[skip_rows:]
        meta["skipped_rows"] = int(skip_rows) + int(meta.get("skipped_rows", 0))
        N -= skip_rows
    line_of = lambda r: (int(lines[r]) if lines[r] >= 0 else None)  # noqa: E731

    # ---- robot
    file_robot = file_robot or "unknown"
    if robot is not None:
        if file_robot.lower() != "unknown" and file_robot.lower() != robot.lower():
            raise DataFileError(f"file holds data of robot '{file_robot}' but robot='{robot}' was "
                                "requested", path, hint=f"pass robot='{file_robot}' or the right file")
        if file_robot.lower() == "unknown":
            file_robot = robot

    # ---- non-finite
    bad_rows = np.zeros(N, dtype=bool)
    first = None
    for name in _FIELD_ORDER:
        if name not in fields:
            continue
        arr = fields[name].reshape(N, -1)
        bad = ~np.isfinite(arr)
        if bad.any():
            bad_rows |= bad.any(axis=1)
            r, c = _first_bad(bad)
            if first is None or r < first[0]:
                first = (r, cols[name][c], arr[r, c])
    if first is not None:
        if on_nonfinite == "error":
            r, c, v = first
            raise DataFileError(f"non-finite value {v} ({int(bad_rows.sum())} bad rows in all)", path,
                                column=c, row=r, line=line_of(r),
                                hint="fix the file, or load(..., on_nonfinite='drop') to remove "
                                     "those rows")
        keep = ~bad_rows
        fields = {k: v[keep] for k, v in fields.items()}
        labels = {k: v[keep] for k, v in labels.items()}
        rows, lines = rows[keep], lines[keep]
        meta["nonfinite_rows_dropped"] = int(bad_rows.sum()) + int(meta.get("nonfinite_rows_dropped", 0))
        N = int(keep.sum())
        if N == 0:
            raise DataFileError("every row has a non-finite value; nothing left after dropping", path,
                                hint="check the recording")

    # ---- units
    if check_units:
        checks = [("q", _DEG_LIMIT, "rad", "looks like degrees (|q| > 4 pi)",
                   "convert with np.deg2rad (ur_rtde's actual_q is in rad)"),
                  ("qd", _DEG_LIMIT, "rad/s", "looks like deg/s (|qd| > 4 pi rad/s)",
                   "convert with np.deg2rad"),
                  ("current", _AMP_LIMIT, "A", "looks like mA (|i| > 100 A)",
                   "divide by 1000 to get A"),
                  ("target_current", _AMP_LIMIT, "A", "looks like mA (|i| > 100 A)",
                   "divide by 1000 to get A")]
        for name, lim, unit, msg, hint in checks:
            if name not in fields:
                continue
            over = np.abs(fields[name]) > lim
            hit = _first_bad(over)
            if hit is not None:
                r, c = hit
                v = fields[name][r, c]
                n_bad = int(over.reshape(N, -1).any(axis=1).sum())
                if n_bad <= max(3, N // 100):
                    hint += (f"; only {n_bad} of {N} rows are affected: if they are corrupt "
                             "samples (e.g. at the start of the log) skip them with skip_rows=")
                raise DataFileError(f"value {v:g} {msg}; expected {unit}", path, column=cols[name][c],
                                    row=int(rows[r]), line=line_of(r), hint=hint)

    # ---- time
    t = fields["t"]
    tname = cols["t"][0]
    dt = np.diff(t)
    back = np.nonzero(dt < 0)[0]
    if own and back.size and meta.get("segments"):
        # a file urhrc wrote from io.concatenate: each part may restart its clock at its start
        # row (meta['segments']), e.g. joined static-pose sets
        starts = {int(s) for s in meta["segments"]}
        back = back[[int(b) + 1 not in starts for b in back]]
    if back.size:
        r = int(back[0]) + 1
        n_back = f"{back.size} times in all" if back.size > 1 else "once"
        raise DataFileError(f"time goes backwards ({float(t[r - 1]):g} -> {float(t[r]):g} s, "
                            f"{n_back})", path, column=tname, row=int(rows[r]),
                            line=line_of(r),
                            hint="sort by time or split the file into runs (several recordings "
                                 "appended?), then urhrc.io.concatenate them")
    pos = dt[dt > 0]
    if pos.size:
        med = float(np.median(pos))
        if check_units and med > 0.5 and not own:     # own files are in seconds (static poses ~1 s apart)
            unit = "milliseconds" if med <= 100 else "micro- or nanoseconds"
            raise DataFileError(f"median time step {med:g} looks like {unit}, not seconds", path,
                                column=tname, hint="divide the time column by 1000 (ms) or 1e6/1e9 "
                                "(us/ns), or pass check_units=False for a really slow log")
        gap_idx = np.nonzero(dt > 5 * med)[0]
        if gap_idx.size:
            gaps = [[int(rows[i + 1]), float(dt[i])] for i in gap_idx]
            warnings.warn(f"{path}: {len(gaps)} time gap(s) > 5x median dt ({med:g} s), first at row "
                          f"{gaps[0][0]} ({gaps[0][1]:g} s); see meta['gaps']", DataFileWarning,
                          stacklevel=4)
            if not own:
                meta["gaps"] = gaps
        n_dup = int(np.sum(dt == 0))
        if n_dup and not own:
            meta["duplicate_times"] = n_dup
    if zero_time and not own and N:
        t0 = float(t[0])
        meta["t0"] = t0
        fields["t"] = t - t0

    try:
        return Dataset(**fields, labels=labels, robot=file_robot, meta=meta)
    except DatasetError as exc:
        raise DataFileError(str(exc), path) from exc


# ====================================================================== CSV writing
def _fmt_column(arr: np.ndarray) -> list[str]:
    if arr.dtype == bool:
        return ["1" if x else "0" for x in arr.tolist()]
    if arr.dtype.kind in "iu":
        return [str(x) for x in arr.tolist()]
    return [repr(x) for x in arr.astype(np.float64).tolist()]  # shortest exact repr


_BAD_NAME = re.compile(r"[,;\t\n\r\"#]|^\s|\s$")


def write_csv(data: Dataset, path, *, write_meta: bool = True) -> None:
    """Write a ur_rtde-style CSV (see module docstring); exact round trip via :func:`read_csv`."""
    path = Path(path)
    n = data.n_joints
    names, columns = ["timestamp"], [data.t]
    for fname, prefix in RTDE_COLUMNS.items():
        arr = getattr(data, fname)
        if arr is None:
            continue
        for k in range(arr.shape[1]):
            names.append(f"{prefix}_{k}")
            columns.append(arr[:, k])
    extra_order = [e for e in data.meta.get("extra_columns", []) if f"extra:{e}" in data.labels] \
        if isinstance(data.meta.get("extra_columns"), list) else []
    extra_order += [k[len("extra:"):] for k in data.labels
                    if k.startswith("extra:") and k[len("extra:"):] not in extra_order]
    spec = {}
    for e in extra_order:
        key = f"extra:{e}"
        arr = data.labels[key]
        spec[key] = _label_columns(path, key, arr, [e] if arr.ndim == 1 else None)
        names += spec[key]["columns"]
        columns += _label_data(arr)
    for key, arr in data.labels.items():
        if key.startswith("extra:"):
            continue
        spec[key] = _label_columns(path, key, arr, None)
        names += spec[key]["columns"]
        columns += _label_data(arr)
    seen = set()
    for nm in names:
        if _BAD_NAME.search(nm):
            raise DataFileError("column name contains a delimiter, quote, '#' or edge whitespace",
                                path, column=nm, hint="rename the label, or save as .npz")
        if nm in seen:
            raise DataFileError("two fields/labels would be written to the same column", path,
                                column=nm, hint="rename one label, or save as .npz")
        seen.add(nm)
    header = {"format": "urhrc-csv", "version": _CSV_VERSION, "robot": data.robot,
              "n_joints": n, "meta": data.meta, "labels": spec}
    text_cols = [_fmt_column(np.asarray(c)) for c in columns]
    out = []
    if write_meta:
        out.append(_MAGIC + " " + json.dumps(header, separators=(",", ":")))
    out.append(",".join(names))
    out.extend(",".join(r) for r in zip(*text_cols))
    payload = ("\n".join(out) + "\n").encode("utf-8")
    _atomic_write(path, lambda fh: fh.write(payload))


def _label_columns(path, key, arr, cols):
    if arr.dtype.kind not in "biuf":
        raise DataFileError(f"label '{key}' has dtype {arr.dtype}, which CSV cannot hold", path,
                            column=key, hint="save as .npz, or convert the label to numbers")
    if cols is None:
        base = key[len("extra:"):] if key.startswith("extra:") else f"label_{key}"
        width = int(np.prod(arr.shape[1:])) if arr.ndim > 1 else 1
        cols = [base] if arr.ndim == 1 else [f"{base}_{k}" for k in range(width)]
    return {"columns": cols, "dtype": arr.dtype.str, "shape": list(arr.shape[1:])}


def _label_data(arr):
    flat = arr.reshape(arr.shape[0], -1)
    return [flat[:, k] for k in range(flat.shape[1])]


# ====================================================================== NPZ
def write_npz(data: Dataset, path) -> None:
    """Write an ``.npz`` archive (no pickle; exact round trip via :func:`read_npz`)."""
    path = Path(path)
    arrays = dict(data.array_fields())
    label_names = list(data.labels)
    for i, k in enumerate(label_names):
        arrays[f"label_{i}"] = data.labels[k]
    header = {"format": "urhrc-npz", "version": _NPZ_VERSION, "robot": data.robot,
              "meta": data.meta, "fields": [k for k in arrays if not k.startswith("label_")],
              "labels": label_names}
    arrays["__urhrc__"] = np.frombuffer(json.dumps(header).encode("utf-8"), dtype=np.uint8)
    _atomic_write(path, lambda fh: np.savez(fh, **arrays))


def read_npz(path, *, robot=None, on_nonfinite="error", check_units=True, zero_time=True,
             n_joints=None, skip_rows=0) -> Dataset:
    """Read an ``.npz`` written by :func:`write_npz` (or any npz with t, q, qd, current)."""
    path = Path(path)
    with open(path, "rb") as fh:
        try:
            z = np.load(fh, allow_pickle=False)
        except Exception as exc:  # zipfile.BadZipFile, OSError, EOFError, ValueError (pickle)
            raise DataFileError(f"not a readable .npz archive ({type(exc).__name__}: {exc})", path,
                                hint="check the file is complete, or pass format= for a CSV") from None
        if not hasattr(z, "files"):
            raise DataFileError("file holds a single .npy array, not an .npz archive", path,
                                hint="save datasets with urhrc.io.save(ds, 'x.npz')")
        with z:
            fields, labels, meta, file_robot, own = _npz_contents(path, z)
    q = np.asarray(fields["q"])
    if q.ndim == 2:
        exp = n_joints if n_joints is not None else (q.shape[1] if own else 6)
        if q.shape[1] != exp:
            raise DataFileError(f"wrong number of joints: q has {q.shape[1]} columns, expected {exp}",
                                path, column="q", hint="pass n_joints= if this arm really has "
                                                       f"{q.shape[1]} joints")
    cols = {}
    for k, v in fields.items():
        v = np.asarray(v)
        if v.ndim == 0 or v.shape[0] == 0:
            raise DataFileError(f"npz array '{k}' holds no samples (shape {v.shape})", path, column=k,
                                hint="write a non-empty dataset with urhrc.io.save")
        cols[k] = [k] if v.ndim == 1 else [f"{k}_{j}" for j in range(int(np.prod(v.shape[1:])))]
    try:
        return _finish(path, fields, cols, None, labels, file_robot, meta, own=own, robot=robot,
                       on_nonfinite=on_nonfinite, check_units=check_units,
                       zero_time=zero_time and not own, skip_rows=skip_rows)
    except (IndexError, AttributeError) as exc:
        raise DataFileError(f"npz arrays have inconsistent shapes ({exc})", path) from None


def _npz_contents(path, z):
    keys = set(z.files)
    try:
        if "__urhrc__" in keys:
            header = json.loads(z["__urhrc__"].tobytes().decode("utf-8"))
            own = True
            fields = {k: z[k] for k in header["fields"]}
            labels = {name: z[f"label_{i}"] for i, name in enumerate(header["labels"])}
            meta, file_robot = header.get("meta", {}), header.get("robot", "unknown")
        else:
            own = False
            missing = [k for k in ("t", "q", "qd", "current") if k not in keys]
            if missing:
                raise DataFileError(f"npz lacks array '{missing[0]}' (has {sorted(keys)})", path,
                                    column=missing[0],
                                    hint="write it with urhrc.io.save or include t, q, qd, current")
            fields = {k: z[k] for k in _FIELD_ORDER if k in keys}
            labels = {k[len("label:"):]: z[k] for k in keys if k.startswith("label:")}
            meta, file_robot = {"source": str(path), "format": "npz"}, "unknown"
    except (ValueError, KeyError, TypeError) as exc:
        if isinstance(exc, DataFileError):
            raise
        raise DataFileError(f"npz content unreadable ({type(exc).__name__}: {exc}); object "
                            "arrays are refused (no pickle)", path,
                            hint="re-save it with urhrc.io.save") from None
    return fields, labels, meta, file_robot, own
