"""An effect spec whose joint is outside 1..6 is a one-line error with the 1-based range, the same
from every command that takes one (issue 26.7: ``diagnose --add memory_friction:joint=9`` ended
in an IndexError traceback and ``joint=0`` in a fit on "all joints" of a one-joint kind)."""
import numpy as np
import pytest

from urhrc import io
from urhrc.cli import main
from urhrc.model.store import effect_from_spec


@pytest.fixture(scope="module")
def rec(tmp_path_factory):
    d = tmp_path_factory.mktemp("rec")
    n = 50
    ds = io.Dataset(t=np.arange(n) / 125.0, q=np.zeros((n, 6)) + [0, -1.57, 0, -1.57, 0, 0],
                    qd=np.zeros((n, 6)), current=np.zeros((n, 6)))
    io.save(ds, d / "rec.csv")
    return d


@pytest.mark.parametrize("joint", [0, 7, 9, -1])
def test_the_validator_names_the_1_based_range(joint):
    with pytest.raises(ValueError, match=r"joint=-?\d+ is out of range; the robot has joints 1\.\.6"):
        effect_from_spec(f"memory_friction:joint={joint}")
    assert effect_from_spec("memory_friction:joint=6")[1] == 5          # 1-based in, 0-based out
    assert effect_from_spec("payload")[1] == -1                        # coupled kinds: no joint


@pytest.mark.parametrize("cmd", ["diagnose", "simulate", "tune"])
@pytest.mark.parametrize("joint", [0, 9])
def test_every_command_answers_in_one_line(cmd, joint, rec, capsys):
    spec = f"memory_friction:joint={joint}"
    argv = {"diagnose": ["diagnose", str(rec / "rec.csv"), "--robot", "ur10", "--add", spec,
                         "--out", str(rec / "m2")],
            "simulate": ["simulate", "excitation", "--duration", "1", "--effect", spec, "--out", str(rec / "s.csv")],
            "tune": ["tune", "--plant-effect", spec, "--scenarios", "1", "--iters", "1", "--out",
                     str(rec / "g.json")]}[cmd]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err and len(err.strip().splitlines()) == 1, err
    assert f"joint={joint} is out of range; the robot has joints 1..6" in err, err
    assert not (rec / "m2").exists() and not (rec / "s.csv").exists() and not (rec / "g.json").exists()
