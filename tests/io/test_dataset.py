"""Tests of ``urhrc.io``: Dataset validation, exact round trips, bad-file errors, real logs."""

from __future__ import annotations

import dataclasses
import json
import warnings

import numpy as np
import pytest

from urhrc import io
from urhrc.io import DataFileError, DataFileWarning, Dataset, DatasetError
from urhrc.io.paths import data_root

RTDE_HEADER = (["timestamp"] + [f"actual_q_{k}" for k in range(6)]
               + [f"actual_qd_{k}" for k in range(6)] + [f"actual_current_{k}" for k in range(6)])


def make_dataset(N=200, n=6, seed=0, full=True) -> Dataset:
    rng = np.random.default_rng(seed)
    t = 1234.5 + np.arange(N) * 0.008 + rng.uniform(0, 1e-4, N)
    kw = dict(t=t, q=rng.uniform(-3, 3, (N, n)), qd=rng.normal(0, 1, (N, n)),
              current=rng.normal(0, 2, (N, n)))
    if full:
        kw.update(target_current=rng.normal(0, 2, (N, n)), target_torque=rng.normal(0, 20, (N, n)),
                  wrench=rng.normal(0, 10, (N, 6)), qdd=rng.normal(0, 5, (N, n)),
                  labels={"contact": rng.uniform(size=N) > 0.7,
                          "link": rng.integers(-1, 6, N),
                          "tau_c": rng.normal(size=(N, 6)),
                          "J": rng.normal(size=(N, 2, 3)).astype(np.float32),
                          "extra:target_q_0": rng.normal(size=N),
                          "extra:robot_mode": np.full(N, 7.0)},
                  robot="ur10e",
                  meta={"experiment": "unit test", "payload_mass": 2.805, "rate": 125,
                        "extra_columns": ["target_q_0", "robot_mode"], "nested": {"a": [1, 2.5, None]},
                        "flag": True})
    return Dataset(**kw)


def write(path, lines):
    path.write_text("\n".join(lines) + "\n")
    return path


def rtde_rows(N=50, dt=0.008, seed=1, extra=None):
    rng = np.random.default_rng(seed)
    data = np.column_stack([np.arange(N) * dt + 10.0, rng.uniform(-3, 3, (N, 6)),
                            rng.normal(0, 1, (N, 6)), rng.normal(0, 2, (N, 6))])
    return data


def write_rtde(path, data, header=RTDE_HEADER):
    return write(path, [",".join(header)] + [",".join(repr(float(x)) for x in r) for r in data])


# ====================================================================== Dataset
def test_dataset_properties_and_derivation():
    d = make_dataset()
    assert d.n_samples == 200 and d.n_joints == 6
    assert d.rate == pytest.approx(125, rel=0.02)
    assert d.duration == pytest.approx(d.t[-1] - d.t[0])
    s = d.slice(10, 20)
    assert s.n_samples == 10 and np.array_equal(s.q, d.q[10:20])
    assert np.array_equal(s.labels["tau_c"], d.labels["tau_c"][10:20])
    m = d.select(d.labels["contact"])
    assert m.n_samples == int(d.labels["contact"].sum()) and m.labels["J"].shape[1:] == (2, 3)
    assert d.select(np.array([3, 1])).t.tolist() == [d.t[3], d.t[1]]
    c = io.concatenate([d.slice(0, 50), d.slice(50, None)])
    assert c.meta.pop("segments") == [0, 50]
    assert dataclasses.replace(c, meta=d.meta).equals(d)
    r = Dataset.concatenate([d.slice(0, 5), d.slice(0, 5)], retime=True)
    assert np.all(np.diff(r.t) > 0)
    with pytest.raises(ValueError):  # read-only (frozen) arrays
        d.q[0, 0] = 1.0
    with pytest.raises(dataclasses.FrozenInstanceError):
        d.robot = "ur10"
    assert "n_samples=200" in repr(d)


def test_dataset_validation_names_field():
    d = make_dataset(full=False)
    with pytest.raises(DatasetError, match="'qd'.*fix") as e:
        Dataset(t=d.t, q=d.q, qd=d.qd[:, :5], current=d.current)
    assert e.value.field == "qd"
    with pytest.raises(DatasetError, match="'current'"):
        Dataset(t=d.t, q=d.q, qd=d.qd, current=d.current[:-1])
    with pytest.raises(DatasetError, match="'wrench'"):
        Dataset(t=d.t, q=d.q, qd=d.qd, current=d.current, wrench=d.q[:, :3])
    with pytest.raises(DatasetError, match="'t'"):
        Dataset(t=d.q, q=d.q, qd=d.qd, current=d.current)
    with pytest.raises(DatasetError, match="label 'x'"):
        Dataset(t=d.t, q=d.q, qd=d.qd, current=d.current, labels={"x": np.zeros(3)})
    with pytest.raises(DatasetError, match="object"):
        Dataset(t=d.t, q=d.q, qd=d.qd, current=d.current,
                labels={"x": np.array([{}] * d.n_samples, dtype=object)})
    with pytest.raises(DatasetError, match="JSON"):
        Dataset(t=d.t, q=d.q, qd=d.qd, current=d.current, meta={"x": object()})
    with pytest.raises(DatasetError, match="concatenate"):
        io.concatenate([d, make_dataset(n=5, full=False)])
    assert issubclass(DatasetError, ValueError) and issubclass(DataFileError, ValueError)


# ====================================================================== round trips
@pytest.mark.parametrize("ext", [".npz", ".csv"])
def test_round_trip_exact(tmp_path, ext):
    d = make_dataset()
    p = io.save(d, tmp_path / f"run{ext}")
    back = io.load(p)
    assert back.equals(d), (back, d)
    for k, v in d.labels.items():
        assert back.labels[k].dtype == v.dtype and back.labels[k].shape == v.shape
    assert back.meta == d.meta and back.robot == "ur10e"
    # also with special values in labels and minimal datasets
    m = make_dataset(full=False, n=6, seed=3)
    assert io.load(io.save(m, tmp_path / f"min{ext}")).equals(m)
    # a 3-joint arm keeps its joint count (stored in the file); asking for 6 fails
    m3 = make_dataset(n=3, seed=4)
    p3 = io.save(m3, tmp_path / f"three{ext}")
    assert io.load(p3).equals(m3)
    with pytest.raises(DataFileError, match="joints"):
        io.load(p3, n_joints=6)


def test_csv_is_ur_rtde_style(tmp_path):
    d = make_dataset()
    p = io.save(d, tmp_path / "run.csv")
    lines = p.read_text().splitlines()
    assert lines[0].startswith("# urhrc:")
    header = lines[1].split(",")
    assert header[:19] == RTDE_HEADER
    for col in ["target_current_5", "target_moment_0", "actual_TCP_force_5", "qdd_0",
                "target_q_0", "robot_mode", "label_contact", "label_tau_c_5", "label_J_5"]:
        assert col in header
    # without the comment line it is a plain ur_rtde file: values survive, extras come back
    p2 = io.save(d, tmp_path / "plain.csv", write_meta=False)
    with pytest.warns(DataFileWarning, match="extra"):
        back = io.load(p2)
    assert back.meta["extra_columns"] == ["target_q_0", "robot_mode"]
    assert np.array_equal(back.labels["extra:target_q_0"], d.labels["extra:target_q_0"])
    # the file holds t - t0 (the loader zeroes the clock): adding t0 back is exact to rounding
    np.testing.assert_allclose(back.t + back.meta["t0"], d.t, rtol=0, atol=1e-12 * max(1.0, abs(d.t).max()))
    for f in ("q", "qd", "current", "target_current", "target_torque", "wrench", "qdd"):
        assert np.array_equal(getattr(back, f), getattr(d, f)), f
    assert np.array_equal(back.labels["tau_c"], d.labels["tau_c"])
    assert np.array_equal(back.labels["contact"], d.labels["contact"].astype(float))
    # and saving the foreign-loaded dataset writes the extra columns back
    p3 = io.save(back, tmp_path / "again.csv", write_meta=False)
    assert p3.read_text().splitlines()[0] == p2.read_text().splitlines()[0]


def test_npz_has_no_pickle(tmp_path):
    p = io.save(make_dataset(), tmp_path / "run.npz")
    with np.load(p, allow_pickle=False) as z:
        hdr = json.loads(z["__urhrc__"].tobytes().decode())
        assert hdr["robot"] == "ur10e"
        for k in z.files:
            assert z[k].dtype != object


def test_foreign_rtde_csv(tmp_path):
    data = rtde_rows(N=40)
    hdr = RTDE_HEADER + ["robot_mode", "label_contact"]
    data = np.column_stack([data, np.full(40, 7.0), (np.arange(40) > 20).astype(float)])
    p = write_rtde(tmp_path / "rec.csv", data, hdr)
    with pytest.warns(DataFileWarning, match="robot_mode"):
        d = io.load(p, robot="ur5e")
    assert d.robot == "ur5e" and d.t[0] == 0.0 and d.meta["t0"] == 10.0
    assert d.meta["extra_columns"] == ["robot_mode"]
    assert np.array_equal(d.labels["contact"], data[:, -1])
    assert d.rate == pytest.approx(125)
    assert d.target_current is None and d.wrench is None


def test_whitespace_delimited_and_format_detection(tmp_path):
    data = rtde_rows(N=10)
    p = write(tmp_path / "rec.txt", [" ".join(RTDE_HEADER)] + [" ".join(map(repr, r.tolist())) for r in data])
    assert io.detect_format(p) == "rtde_csv"
    assert io.load(p).n_samples == 10


# ====================================================================== bad files
def err(path, **kw) -> DataFileError:
    with pytest.raises(DataFileError) as e:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", DataFileWarning)
            io.load(path, **kw)
    assert e.value.path == str(path) and str(path) in str(e.value)
    assert "fix:" in str(e.value)
    return e.value


def test_missing_required_column(tmp_path):
    hdr = [h for h in RTDE_HEADER if not h.startswith("actual_current")]
    p = write_rtde(tmp_path / "a.csv", rtde_rows()[:, :13], hdr)
    e = err(p)
    assert e.column == "actual_current_0" and "actual_current_0" in str(e) and "missing" in str(e)
    p = write_rtde(tmp_path / "b.csv", rtde_rows()[:, 1:], RTDE_HEADER[1:])
    assert err(p).column == "timestamp"


def test_wrong_number_of_joints(tmp_path):
    keep = [i for i, h in enumerate(RTDE_HEADER) if not h.endswith("_5")]
    p = write_rtde(tmp_path / "five.csv", rtde_rows()[:, keep], [RTDE_HEADER[i] for i in keep])
    e = err(p)
    assert "joints" in str(e) and e.column == "actual_q_5" and "expected 6" in str(e)
    assert "found 5" in str(e)
    # inconsistent: q has 6 columns, qd lacks one
    keep = [i for i, h in enumerate(RTDE_HEADER) if h != "actual_qd_3"]
    p = write_rtde(tmp_path / "gap.csv", rtde_rows()[:, keep], [RTDE_HEADER[i] for i in keep])
    e = err(p)
    assert e.column == "actual_qd_3" and "missing actual_qd_3" in str(e)
    # header-less file with a wrong column count
    p = write(tmp_path / "c25.csv", [",".join(["0.1"] * 25)] * 3)
    assert "25 columns" in str(err(p))


@pytest.mark.parametrize("bad", ["nan", "inf", "-inf"])
def test_nonfinite_error_and_drop(tmp_path, bad):
    data = rtde_rows(N=30).astype(object)
    data[7, 14] = bad  # column 14 = actual_current_0
    data[12, 3] = bad
    p = write(tmp_path / "nf.csv", [",".join(RTDE_HEADER)] + [",".join(str(x) for x in r) for r in data])
    e = err(p)
    assert e.row == 7 and e.column == RTDE_HEADER[14] and "row 7" in str(e) and RTDE_HEADER[14] in str(e)
    assert "line 9" in str(e) and "non-finite" in str(e)
    d = io.load(p, on_nonfinite="drop")
    assert d.n_samples == 28 and d.meta["nonfinite_rows_dropped"] == 2 and np.isfinite(d.q).all()


def test_unparsable_and_ragged_rows(tmp_path):
    data = rtde_rows(N=10)
    lines = [",".join(RTDE_HEADER)] + [",".join(map(repr, r.tolist())) for r in data]
    lines[4] = lines[4].replace(lines[4].split(",")[2], "abc", 1)
    e = err(write(tmp_path / "txt.csv", lines))
    assert e.row == 3 and e.column == "actual_q_1" and "'abc'" in str(e)
    lines = [",".join(RTDE_HEADER)] + [",".join(map(repr, r.tolist())) for r in data]
    lines[3] = ",".join(lines[3].split(",")[:10])
    e = err(write(tmp_path / "ragged.csv", lines))
    assert e.row == 2 and "10 fields, expected 19" in str(e)
    # a cut-off last line is dropped with a warning
    lines = [",".join(RTDE_HEADER)] + [",".join(map(repr, r.tolist())) for r in data]
    lines[-1] = ",".join(lines[-1].split(",")[:7])
    with pytest.warns(DataFileWarning, match="cut off"):
        d = io.load(write(tmp_path / "cut.csv", lines))
    assert d.n_samples == 9 and d.meta["truncated_rows_dropped"] == 1


def test_time_backwards_and_gaps(tmp_path):
    data = rtde_rows(N=30)
    data[17, 0] = data[15, 0]
    e = err(write_rtde(tmp_path / "back.csv", data))
    assert e.row == 17 and e.column == "timestamp" and "backwards" in str(e)
    data = rtde_rows(N=30)
    data[20:, 0] += 1.0
    with pytest.warns(DataFileWarning, match="gap"):
        d = io.load(write_rtde(tmp_path / "gap.csv", data))
    assert len(d.meta["gaps"]) == 1 and d.meta["gaps"][0][0] == 20
    assert d.meta["gaps"][0][1] == pytest.approx(1.008)


def test_implausible_units(tmp_path):
    data = rtde_rows(N=30)
    data[:, 1:7] = np.rad2deg(data[:, 1:7])  # degrees
    e = err(write_rtde(tmp_path / "deg.csv", data))
    assert "degrees" in str(e) and "np.deg2rad" in str(e) and e.column.startswith("actual_q_")
    assert e.row == int(np.nonzero((np.abs(data[:, 1:7]) > 4 * np.pi).any(1))[0][0])
    data = rtde_rows(N=30)
    data[:, 13:19] *= 1000.0  # mA
    data[:5, 13:19] = 0.0
    e = err(write_rtde(tmp_path / "ma.csv", data))
    assert "mA" in str(e) and e.column.startswith("actual_current_") and e.row >= 5
    data = rtde_rows(N=30, dt=8.0)  # ms
    e = err(write_rtde(tmp_path / "ms.csv", data))
    assert "milliseconds" in str(e) and e.column == "timestamp"
    assert io.load(tmp_path / "ms.csv", check_units=False).dt == pytest.approx(8.0)


def test_empty_and_wrong_files(tmp_path):
    (tmp_path / "empty.csv").write_text("")
    assert "empty" in str(err(tmp_path / "empty.csv"))
    (tmp_path / "hdr.csv").write_text(",".join(RTDE_HEADER) + "\n")
    assert "no data rows" in str(err(tmp_path / "hdr.csv"))
    (tmp_path / "junk.bin").write_bytes(bytes(range(256)) * 4)
    assert "neither" in str(err(tmp_path / "junk.bin")) or "UTF-8" in str(err(tmp_path / "junk.bin"))
    (tmp_path / "broken.npz").write_bytes(b"PK\x03\x04garbage")
    assert "npz" in str(err(tmp_path / "broken.npz"))
    np.savez(tmp_path / "pickled.npz", t=np.zeros(3), q=np.array([{}] * 3, dtype=object),
             qd=np.zeros((3, 6)), current=np.zeros((3, 6)))
    assert "pickle" in str(err(tmp_path / "pickled.npz"))
    (tmp_path / "text.npz").write_text("hello\n")
    assert "npz" in str(err(tmp_path / "text.npz"))
    np.savez(tmp_path / "other.npz", x=np.zeros(3))
    assert err(tmp_path / "other.npz").column == "t"
    with pytest.raises(FileNotFoundError):
        io.load(tmp_path / "nope.csv")
    with pytest.raises(DataFileError, match="no samples"):
        io.save(make_dataset().slice(0, 0), tmp_path / "e.npz")
    with pytest.raises(DataFileError, match="extension"):
        io.save(make_dataset(), tmp_path / "x.h5")
    with pytest.raises(DataFileError, match="npz"):  # str labels need npz
        d = make_dataset(full=False)
        io.save(dataclasses.replace(d, labels={"s": np.array(["a"] * d.n_samples)}), tmp_path / "s.csv")


def test_robot_mismatch(tmp_path):
    p = io.save(make_dataset(), tmp_path / "r.npz")
    assert io.load(p, robot="UR10e").robot == "ur10e"
    e = err(p, robot="ur10")
    assert "ur10e" in str(e) and "ur10" in str(e)


# ====================================================================== real UR10e logs
def real_dir():
    d = data_root() / "ur10e-real"
    if not d.is_dir():
        pytest.skip(f"real UR10e logs not found at {d} (set URHRC_DATA to the folder holding "
                    "ur10e-real/)")
    return d


def test_data_root_env(monkeypatch, tmp_path):
    monkeypatch.setenv("URHRC_DATA", str(tmp_path))
    assert data_root() == tmp_path.resolve()
    monkeypatch.delenv("URHRC_DATA")
    assert data_root().parts[-2:] == ("shared", "data")


def test_real_ur10e_file(tmp_path):
    p = real_dir() / "validation" / "ur-20_01_17-p1.csv"
    if not p.exists():
        pytest.skip(f"{p} missing")
    assert io.detect_format(p) == "ur10e_real_csv"
    d = io.load(p, robot="ur10e")
    assert d.robot == "ur10e" and d.n_joints == 6 and d.n_samples > 500
    assert d.t[0] == 0.0 and d.meta["t0"] > 0
    assert d.rate == pytest.approx(100, rel=0.05)
    for f in ("q", "qd", "current", "target_current", "target_torque"):
        assert np.isfinite(getattr(d, f)).all(), f
    assert d.wrench is None and d.qdd is None
    assert io.load(io.save(d, tmp_path / "p1.npz")).equals(d)
    assert io.load(io.save(d, tmp_path / "p1.csv")).equals(d)
    with pytest.raises(DataFileError, match="ur10e"):
        io.load(p, robot="ur10")


def test_real_corrupt_start_needs_skip_rows():
    p = real_dir() / "identification" / "ur-20_02_19_15harm50secLoad.csv"
    if not p.exists():
        pytest.skip(f"{p} missing")
    e = err(p)
    assert e.row == 1 and "skip_rows" in str(e)
    with pytest.warns(DataFileWarning, match="cut off"):
        d = io.load(p, skip_rows=10)
    assert d.meta["skipped_rows"] == 10 and d.rate == pytest.approx(100, rel=0.05)
