"""The ur_rtde connection fails fast and clearly, and a connection lost mid-session stops the loop.

Every socket here is on 127.0.0.1 (local listeners that refuse, stay silent, never accept, answer
wrongly or close): nothing is sent anywhere else. An "unreachable" robot is a listener whose
accept queue is full, so that the TCP handshake never completes.
"""
from __future__ import annotations

import json
import os
import socket
import struct
import subprocess
import sys
import threading
import time
import zipfile

import numpy as np
import pytest

import urhrc
from urhrc import io
from urhrc.runtime import Loop
from urhrc.runtime import safety as sf
from urhrc.runtime.backends import ConnectionLost, RobotConnectionError, RTDEBackend, probe_controller

HOST = "127.0.0.1"
REPO = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
V_REQUEST = b"\x00\x05V\x00\x02"        # RTDE_REQUEST_PROTOCOL_VERSION: size 5, type 'V' (86), version 2


# ------------------------------------------------------------------------------ local listeners
class Listener:
    """A TCP listener on 127.0.0.1 running ``handler(conn, index)`` per accepted connection in a
    thread (``handler=None``: accept and hold, never answer; ``accept=False``: never accept, with a
    full accept queue: a client's TCP handshake does not complete)."""

    def __init__(self, handler=None, port=0, accept=True):
        self.sock = socket.socket()
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        self.sock.bind((HOST, port))
        self.port = self.sock.getsockname()[1]
        self.handler, self.conns, self.received = handler, [], []
        self._fill = []
        if not accept:
            self.sock.listen(0)
            c = socket.create_connection((HOST, self.port), timeout=1)   # fills the queue of 1
            self._fill.append(c)
            return
        self.sock.listen(8)
        self.sock.settimeout(0.2)
        self._stop = False
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def _run(self):
        k = 0
        while not self._stop:
            try:
                c, _ = self.sock.accept()
            except socket.timeout:
                continue
            except OSError:
                return
            c.settimeout(10)
            self.conns.append(c)
            if self.handler is not None:
                threading.Thread(target=self._serve, args=(c, k), daemon=True).start()
            k += 1

    def _serve(self, c, k):
        try:
            self.handler(self, c, k)
        except OSError:
            pass

    def close(self):
        self._stop = True
        if self._fill:
            self._fill[0].close()
        else:
            self.thread.join(2.0)           # its accept() wakes within 0.2 s and sees _stop
        for c in self.conns:
            c.close()
        self.sock.close()


def _read_packet(c):
    hdr = b""
    while len(hdr) < 3:
        b = c.recv(3 - len(hdr))
        if not b:
            return None
        hdr += b
    size, typ = struct.unpack(">HB", hdr)
    body = b""
    while len(body) < size - 3:
        body += c.recv(size - 3 - len(body))
    return hdr + body


def rtde_reply(accepted=1, typ=86):
    def handler(lst, c, k):
        pkt = _read_packet(c)
        lst.received.append(pkt)
        c.sendall(struct.pack(">HBB", 4, typ, accepted))
        time.sleep(0.5)
    return handler


def dashboard(lst, c, k):
    c.sendall(b"Connected: Universal Robots Dashboard Server\n")
    time.sleep(2)


def _elapsed(f):
    t0 = time.monotonic()
    try:
        f()
    except RobotConnectionError as exc:
        return time.monotonic() - t0, str(exc)
    raise AssertionError("no RobotConnectionError")


def _free_port():
    s = socket.socket()
    s.bind((HOST, 0))
    port = s.getsockname()[1]
    s.close()
    return port


def _one_line_naming(msg, port):
    assert "\n" not in msg
    assert f"{HOST}:{port}" in msg and "remote control" in msg and "firewall" in msg, msg


# ------------------------------------------------------------------------------ the probe
def test_probe_refused_port_fails_at_once():
    port = _free_port()
    dt, msg = _elapsed(lambda: probe_controller(HOST, 2.0, {"rtde": port}))
    assert dt < 1.0 and "refused" in msg
    _one_line_naming(msg, port)


def test_probe_silent_listener_times_out():
    """A controller that accepts the TCP connection and never answers the RTDE handshake."""
    lst = Listener(None)
    try:
        dt, msg = _elapsed(lambda: probe_controller(HOST, 0.5, {"rtde": lst.port}))
    finally:
        lst.close()
    assert 0.45 < dt < 2.0, dt
    assert "did not come within 0.5 s" in msg
    _one_line_naming(msg, lst.port)


def test_probe_unreachable_host_times_out():
    """Unreachable, simulated on 127.0.0.1: a listener whose TCP handshake never completes."""
    lst = Listener(None, accept=False)
    try:
        dt, msg = _elapsed(lambda: probe_controller(HOST, 0.5, {"rtde": lst.port}))
    finally:
        lst.close()
    assert 0.45 < dt < 2.0, dt
    assert "no TCP connection within 0.5 s" in msg
    _one_line_naming(msg, lst.port)


@pytest.mark.parametrize("case", ["ok", "refused_v2", "not_rtde", "closes"])
def test_probe_rtde_handshake(case):
    """The probe sends RTDE_REQUEST_PROTOCOL_VERSION (the RTDE spec's bytes) and reads the reply."""
    handler = {"ok": rtde_reply(1), "refused_v2": rtde_reply(0), "not_rtde": rtde_reply(1, typ=77),
               "closes": lambda lst, c, k: (lst.received.append(_read_packet(c)), c.close())}[case]
    rt, db, sc = Listener(handler), Listener(dashboard), Listener(None)
    ports = {"rtde": rt.port, "dashboard": db.port, "script": sc.port}
    try:
        if case == "ok":
            out = probe_controller(HOST, 2.0, ports)
            assert out["rtde_protocol"] == 2 and out["dashboard"].startswith("Connected: Universal Robots")
        else:
            dt, msg = _elapsed(lambda: probe_controller(HOST, 2.0, ports))
            assert dt < 1.5
            _one_line_naming(msg, rt.port)
            want = {"refused_v2": "refused RTDE protocol version 2", "not_rtde": "not an RTDE reply",
                    "closes": "closed the connection during the reply"}[case]
            assert want in msg, msg
        time.sleep(0.05)
        assert rt.received == [V_REQUEST]
    finally:
        for x in (rt, db, sc):
            x.close()


def test_probe_dashboard_and_script_ports():
    rt = Listener(rtde_reply(1))
    silent_db, sc = Listener(None), Listener(None)
    try:
        dt, msg = _elapsed(lambda: probe_controller(HOST, 0.5, {"rtde": rt.port, "dashboard": silent_db.port,
                                                                 "script": sc.port}))
        assert dt < 1.5 and "dashboard" in msg and "welcome line" in msg
        _one_line_naming(msg, silent_db.port)
        db = Listener(dashboard)
        closed = _free_port()
        dt, msg = _elapsed(lambda: probe_controller(HOST, 1.0, {"rtde": rt.port, "dashboard": db.port,
                                                                 "script": closed}))
        db.close()
        assert "script interface" in msg and "refused" in msg
        _one_line_naming(msg, closed)
    finally:
        for x in (rt, silent_db, sc):
            x.close()


# ------------------------------------------------------------------------------ the command
def _port_free(port):
    s = socket.socket()
    s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    try:
        s.bind((HOST, port))
    except OSError:
        return False
    finally:
        s.close()
    return True


def _header_only_step(tmp_path):
    """A step file's header (the rate) without the step: ``urhrc run`` probes the robot before it
    loads the step, so a refused connection never gets to the rest."""
    p = tmp_path / "header_only.urhrc"
    with zipfile.ZipFile(p, "w") as z:
        z.writestr("header.json", json.dumps({"rate_hz": 125.0}))
    return p


@pytest.mark.parametrize("case", ["refused", "silent"])
def test_urhrc_run_refuses_a_robot_that_does_not_answer(tmp_path, case):
    """``urhrc run --robot ur_rtde://127.0.0.1``: a refused or silent RTDE port ends in one line on
    stderr naming host and port, exit 2, no traceback, within the connect timeout."""
    if not _port_free(30004):
        pytest.skip("127.0.0.1:30004 is in use on this machine")
    lst = Listener(None, port=30004) if case == "silent" else None
    env = dict(os.environ, URHRC_MALLOC="system")
    try:
        t0 = time.monotonic()
        r = subprocess.run([sys.executable, "-m", "urhrc", "run", "--step", str(_header_only_step(tmp_path)),
                            "--robot", f"ur_rtde://{HOST}", "--connect-timeout", "1", "--out", str(tmp_path)],
                           capture_output=True, text=True, timeout=60, cwd=REPO, env=env)
        wall = time.monotonic() - t0
    finally:
        if lst is not None:
            lst.close()
    lines = [x for x in r.stderr.splitlines() if x.strip()]
    assert r.returncode == 2, r.stderr
    assert "Traceback" not in r.stderr and len(lines) == 1, r.stderr
    assert lines[0].startswith("urhrc run: error: cannot connect to the robot at 127.0.0.1:30004"), lines
    assert ("refused" if case == "refused" else "did not come within 1 s") in lines[0]
    assert wall < 50
    assert not (tmp_path / "session.csv").exists()


def test_ur_rtde_constructors_are_bounded(tmp_path):
    """A controller that passes the probe, then fails ur_rtde's own connection: answering its
    handshake and closing (mid-stream), or never answering it. ur_rtde's constructors block in C++
    with the GIL held; the SIGALRM bound cuts the silent one after the timeout. Both end in one
    RobotConnectionError line."""
    pytest.importorskip("rtde_receive")
    if not all(_port_free(p) for p in (30004, 29999, 30003)):
        pytest.skip("127.0.0.1:30004/29999/30003 in use on this machine")

    def rtde(lst, c, k):
        # connections: 0 probe, 1 ur_rtde (answer, then close), 2 probe, 3 ur_rtde (no answer)
        lst.received.append(_read_packet(c))
        if k in (0, 1, 2):
            c.sendall(struct.pack(">HBB", 4, 86, 1))
        if k == 1:
            time.sleep(0.05)
            c.close()
            return
        time.sleep(5)
    code = ("import time\nfrom urhrc.runtime.backends import connect_ur_rtde, RobotConnectionError\n"
            "for k in range(2):\n    t0 = time.monotonic()\n    try:\n"
            "        connect_ur_rtde('127.0.0.1', 125.0, timeout=1.0, construct_timeout=1.0)\n"
            "    except RobotConnectionError as e:\n        print('ERR %.2f %s' % (time.monotonic() - t0, e))\n")
    ls = [Listener(rtde, 30004), Listener(dashboard, 29999), Listener(None, 30003)]
    try:
        r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60, cwd=REPO)
    finally:
        for x in ls:
            x.close()
    out = [x for x in r.stdout.splitlines() if x.startswith("ERR ")]
    assert len(out) == 2, (r.stdout, r.stderr[-2000:])
    assert ls[0].received == [V_REQUEST] * 4      # each time the probe's, then ur_rtde's own
    for line, m in zip(out, ("close", "silent")):
        dt, msg = float(line.split()[1]), line.split(" ", 2)[2]
        _one_line_naming(msg, 30004)
        assert "RTDEReceiveInterface" in msg
        if m == "silent":
            assert "got no answer within 1 s" in msg and 0.9 < dt < 4.0, (dt, msg)
        else:
            assert "failed (read:" in msg and dt < 3.0, (dt, msg)


# ------------------------------------------------------------------------------ mid-session
class PlantedStep:
    """A stand-in for the exported step with a planted command (``cmd`` [rad/s] every cycle,
    reason 0): these tests are about the loop and the backend, not the HRC law."""

    def __init__(self, robot, rate, cmd):
        self.robot, self.rate, self.dt = robot, float(rate), 1.0 / float(rate)
        self.layout, self.dtype, self.sha256 = {"meas_size": 1}, np.float64, "planted"
        self.cmd = np.asarray(cmd, float)

    def init(self, q, qd, w, t):
        return 0

    def pack(self, meas, now=None, out=None):
        return out

    def update(self, state, flat):
        return state + 1, None

    def unpack(self, out):
        return {"qd_cmd": self.cmd.copy(), "reason": 0}


class Receive:
    """ur_rtde's receive interface, faked: a new sample per time-stamp read; ``connected``,
    ``fail`` (reads raise as ur_rtde does on a dead socket) and ``silent_reads`` (time stamp 0:
    no state received yet) are set by the test."""

    def __init__(self, events, q0):
        self.events, self.q, self.t = events, np.asarray(q0, float), 0.0
        self.connected, self.fail, self.silent_reads = True, False, 0

    def isConnected(self):
        return self.connected

    def getTimestamp(self):
        if self.fail:
            raise RuntimeError("read: Connection reset by peer")
        if self.silent_reads > 0:
            self.silent_reads -= 1
            self.events.append(("t0",))
            return 0.0
        self.t += 0.008
        self.events.append(("state", self.t))
        return self.t

    def getActualQ(self):
        return self.q.tolist()

    def getActualQd(self):
        return [0.0] * 6

    def getActualCurrent(self):
        return [0.0] * 6

    def getActualTCPForce(self):
        return [0.0] * 6

    def getSafetyMode(self):
        return 1


class Control:
    def __init__(self, events):
        self.events = events

    def isConnected(self):
        return True

    def __getattr__(self, name):          # setWatchdog, kickWatchdog, speedJ, speedStop, stopScript
        if name.startswith("_"):
            raise AttributeError(name)
        return lambda *a: self.events.append((name,) + a)


def _backend(events, timeout=1.0):
    robot = urhrc.ur10()
    q0 = 0.5 * (np.asarray(robot.q_min) + np.asarray(robot.q_max)) + 0.1
    rcv, ctl = Receive(events, q0), Control(events)
    be = RTDEBackend("127.0.0.1", rate=125, robot=None, rtde_control=ctl, rtde_receive=rcv,
                     install_signals=False, connect_timeout=timeout)
    return robot, rcv, be


@pytest.mark.parametrize("how", ["isConnected", "read_raises"])
def test_connection_lost_mid_session_stops_within_one_cycle(tmp_path, how):
    events = []
    robot, rcv, be = _backend(events)
    K = 30
    step = PlantedStep(robot, 125, np.full(6, 0.02))

    def lose(loop, res):
        if loop.cycles == K:
            events.append(("LOST",))
            if how == "isConnected":
                rcv.connected = False
            else:
                rcv.fail = True
    log = tmp_path / "lost.csv"
    s = Loop(step, be, log=log, clock=lambda: rcv.t, sleep_until=lambda t: None).run(max_cycles=200,
                                                                                    on_cycle=lose)
    assert s.stop_reason == sf.CONNECTION_LOST and "connection to the robot was lost" in s.stop_text
    names = [e[0] for e in events]
    assert names.count("speedJ") == K
    after = names[names.index("LOST") + 1:]
    assert not set(after) & {"speedJ", "speedStop", "kickWatchdog", "stopScript", "setWatchdog"}, after
    assert be.lost and be._closed
    lab = io.load(log).labels
    assert len(lab["reason"]) == K + 2                        # start row, K cycles, the loss
    assert lab["reason"][-1] == sf.CONNECTION_LOST and lab["stopped"][-1] == 1
    assert (lab["reason"][1:K + 1] == 0).all()


def test_no_command_before_the_state_stream_is_live():
    events = []
    _, rcv, be = _backend(events, timeout=0.3)
    rcv.silent_reads = 10 ** 9                # connected, but no state ever arrives
    t0 = time.monotonic()
    with pytest.raises(RobotConnectionError, match=r"127.0.0.1:30004.*no state sample arrived within 0.3 s"):
        be.start()
    assert 0.25 < time.monotonic() - t0 < 1.5
    assert {e[0] for e in events} == {"t0"}            # not one command (not even the watchdog)
    be.close()
    assert {e[0] for e in events} == {"t0"}
    events2 = []
    _, rcv2, be2 = _backend(events2)
    rcv2.silent_reads = 5                     # the stream comes up after 5 empty reads
    m = be2.start()
    first_cmd = next(i for i, e in enumerate(events2) if e[0] not in ("t0", "state"))
    assert events2[first_cmd][0] == "setWatchdog"
    assert [e[0] for e in events2[:first_cmd]].count("t0") == 5 and events2[first_cmd - 1][0] == "state"
    assert float(np.asarray(m.t)) > 0
    be2.close()


def test_read_failure_raises_connection_lost():
    events = []
    _, rcv, be = _backend(events)
    be.start()
    rcv.fail = True
    with pytest.raises(ConnectionLost, match="was lost"):
        be.read()
    n = len(events)
    be.send(np.zeros(6))
    be.stop()
    be.close()
    assert len(events) == n                   # nothing is sent on a lost connection
