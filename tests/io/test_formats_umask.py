"""Files urhrc writes honour the umask, as ``open`` does (issue 26.7: recordings written by
``simulate`` and ``detect`` came out 0600 under umask 0022, through ``tempfile.mkstemp`` in the
atomic write of io/formats.py). Reference: the mode a plain ``open(path, "w")`` gets under the
same umask. Every writer in io/: recordings (.csv, .npz), JSON documents (model, gains)."""
import os

import numpy as np
import pytest

import urhrc
from urhrc import io
from urhrc.io import gains as gio


@pytest.fixture(params=[0o022, 0o002, 0o077])
def umask(request):
    old = os.umask(request.param)
    yield request.param
    os.umask(old)


def _mode(p):
    return os.stat(p).st_mode & 0o777


def test_every_writer_gives_what_open_gives(umask, tmp_path):
    with open(tmp_path / "plain.txt", "w") as f:
        f.write("x")
    want = _mode(tmp_path / "plain.txt")
    assert want == 0o666 & ~umask
    n = 20
    ds = io.Dataset(t=np.arange(n) / 125.0, q=np.zeros((n, 6)), qd=np.zeros((n, 6)), current=np.zeros((n, 6)))
    written = [io.save(ds, tmp_path / "rec.csv"), io.save(ds, tmp_path / "rec.npz"),
               gio.save(tmp_path / "gains.json", gio.paper()),
               urhrc.save_model(urhrc.ur10(), tmp_path / "model")]
    written[-1] = tmp_path / "model" / "robot.json"
    for p in written:
        assert _mode(p) == want, (p, oct(_mode(p)), oct(want))
    io.save(ds, tmp_path / "rec.csv")                     # rewritten over an existing file: same mode
    assert _mode(tmp_path / "rec.csv") == want
    assert sorted(os.listdir(tmp_path)) == ["gains.json", "model", "plain.txt", "rec.csv", "rec.npz"]  # no temporaries left
