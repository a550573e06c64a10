"""``ur_rtde://HOST:PORT`` is refused in one line (issue 26.7: it was taken as the host name
"127.0.0.1:31999" and ended in "unknown host"). ur_rtde's interfaces take no RTDE port (its
``RTDEReceiveInterface(hostname, frequency, variables, verbose, use_upper_range_registers,
rt_priority)``): the controller's ports are fixed (30004, 29999, 30003)."""
import pytest

from urhrc.cli import main
from urhrc.runtime.backends import make_backend, rtde_host


@pytest.mark.parametrize("spec, host", [("ur_rtde://192.168.1.10", "192.168.1.10"), ("ur_rtde://ur10e.lab", "ur10e.lab"),
                                        ("ur_rtde://[fe80::1]", "fe80::1"), ("ur_rtde://fe80::1", "fe80::1")])
def test_a_host_alone_is_the_host(spec, host):
    assert rtde_host(spec) == host


@pytest.mark.parametrize("spec, host", [("ur_rtde://127.0.0.1:31999", "127.0.0.1"), ("ur_rtde://[::1]:30004", "::1")])
def test_a_port_is_refused_in_one_line(spec, host, tmp_path, capsys):
    with pytest.raises(ValueError, match=rf"ur_rtde takes no port .*fix: give the host alone, ur_rtde://{host.replace('.', '[.]')} "):
        rtde_host(spec)
    with pytest.raises(ValueError, match="takes no port"):
        make_backend(spec, 500.0)                    # the library refuses it too, before any connection
    assert main(["run", "--robot", spec, "--step", str(tmp_path / "none.urhrc"), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err, err
    assert err.startswith(f"urhrc run: error: --robot {spec}: ur_rtde takes no port"), err
    assert not (tmp_path / "o").exists()
