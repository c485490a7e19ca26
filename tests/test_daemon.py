"""The emulator daemon as a user starts it: ``python -m cabinet_emulator`` / ``iiwa-emulator``.

Every daemon is a subprocess on 127.0.0.1 with an OS-assigned port (``--port 0``; the port is read
from the ready line it prints), bounded by timeouts and killed at the end of its test whatever
happens. ``Daemon`` and the ``daemon`` fixture are reused by test_roles_and_sessions.py.
"""

from __future__ import annotations

import os
import queue
import re
import shutil
import signal
import socket
import struct
import subprocess
import sys
import tempfile
import threading
import time
from typing import List, Optional

import numpy as np
import pytest

from libiiwa import LibIiwa, LinkError
from libiiwa.errors import CommandRejected
from libiiwa.protocol import Error

pytestmark = pytest.mark.timeout(60)

HOST = "127.0.0.1"
READY = re.compile(r"iiwa-emulator ready \((listening on|connecting to) (.+):(\d+)\)")
START_TIMEOUT = 20.0   # s; start-up measures ~0.5 s, but a loaded CI machine may be slower
EXIT_TIMEOUT = 10.0    # s for a clean shutdown after a signal


class Daemon:
    """One daemon subprocess: ``start()`` waits for its ready line; ``kill()`` always ends it."""

    def __init__(self, *args: str, script: Optional[str] = None) -> None:
        program = [script] if script else [sys.executable, "-m", "cabinet_emulator"]
        self.argv = program + list(args)
        self.process: Optional[subprocess.Popen] = None
        self.role = self.host = None
        self.port = 0
        self.startup_seconds = float("nan")
        self._lines: "queue.Queue[Optional[str]]" = queue.Queue()
        self._stderr = tempfile.TemporaryFile(mode="w+")   # a file, so a chatty log can never block it

    def launch(self) -> "Daemon":
        self._began = time.monotonic()
        self.process = subprocess.Popen(self.argv, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                                        stderr=self._stderr, text=True, cwd=os.path.dirname(__file__))
        self._reader = threading.Thread(target=self._read_stdout, daemon=True)
        self._reader.start()
        return self

    def _read_stdout(self) -> None:
        for line in self.process.stdout:
            self._lines.put(line)
        self._lines.put(None)

    def start(self, timeout: float = START_TIMEOUT) -> "Daemon":
        """Launch and wait for the ready line; fails the test with the daemon's log otherwise."""
        self.launch()
        deadline = time.monotonic() + timeout
        while True:
            try:
                line = self._lines.get(timeout=max(0.0, deadline - time.monotonic()))
            except queue.Empty:
                pytest.fail(f"no ready line within {timeout} s; log:\n{self.log()}")
            if line is None:
                pytest.fail(f"the daemon exited ({self.process.wait(5)}) before it was ready; log:\n{self.log()}")
            match = READY.search(line)
            if match:
                self.startup_seconds = time.monotonic() - self._began
                self.role, self.host, self.port = match.group(1), match.group(2), int(match.group(3))
                return self

    def wait(self, timeout: float = EXIT_TIMEOUT) -> int:
        return self.process.wait(timeout)

    def stop(self, sig: int = signal.SIGTERM, timeout: float = EXIT_TIMEOUT) -> int:
        self.process.send_signal(sig)
        return self.wait(timeout)

    def log(self) -> str:
        self._stderr.flush()
        self._stderr.seek(0)
        return self._stderr.read()

    def kill(self) -> None:
        if self.process is not None:
            if self.process.poll() is None:
                self.process.kill()
                self.process.wait(5)
            self._reader.join(2.0)
            self.process.stdout.close()
        self._stderr.close()


@pytest.fixture
def daemon():
    """``daemon(*args, script=None, start=True)`` → a started Daemon, killed after the test."""
    started: List[Daemon] = []

    def make(*args: str, script: Optional[str] = None, start: bool = True) -> Daemon:
        d = Daemon(*args, script=script)
        started.append(d)
        return d.start() if start else d.launch()

    yield make
    for d in started:
        d.kill()


def client(d: Daemon, **options) -> LibIiwa:
    options.setdefault("timeout", 10.0)
    options.setdefault("connect_timeout", 5.0)
    return LibIiwa.connect(HOST, d.port, **options)


def listening_ports(path: str = "/proc/net/tcp") -> List[tuple]:
    """(local address, port) of every listening TCP socket in /proc/net/tcp (Linux, IPv4)."""
    found = []
    with open(path) as table:
        next(table)
        for row in table:
            fields = row.split()
            local, state = fields[1], fields[3]
            if state != "0A":   # TCP_LISTEN
                continue
            address, port = local.split(":")
            ip = socket.inet_ntoa(struct.pack("<I", int(address, 16)))
            found.append((ip, int(port, 16)))
    return found


def listeners_on(port: int) -> List[str]:
    return [ip for ip, p in listening_ports() if p == port]


# -- start-up -------------------------------------------------------------------------------------

def test_module_daemon_starts_prints_ready_and_serves(daemon):
    d = daemon("--port", "0")
    assert (d.role, d.host) == ("listening on", HOST)
    assert 0 < d.port < 65536
    with client(d) as iiwa:
        state = iiwa.state()
    assert state.last_error == Error.NO_ERROR
    assert not state.command_status           # a poll answers status 0
    assert state.is_ready_to_move
    assert d.startup_seconds < START_TIMEOUT


def test_console_script_starts_and_serves(daemon):
    script = shutil.which("iiwa-emulator", path=os.path.dirname(sys.executable))
    if script is None:
        pytest.skip("the iiwa-emulator console script is not installed next to this Python")
    d = daemon("--port", "0", "--clock", "fast", script=script)
    assert d.host == HOST
    with client(d) as iiwa:
        assert iiwa.state().last_error == Error.NO_ERROR


def test_default_bind_is_loopback_only(daemon):
    d = daemon("--port", "0")
    assert d.host == HOST
    if os.path.exists("/proc/net/tcp"):
        assert listeners_on(d.port) == [HOST]
    if os.path.exists("/proc/net/tcp6"):
        with open("/proc/net/tcp6") as table:   # no IPv6 (or dual-stack ::) listener on the port either
            assert not any(row.split()[1].endswith(f":{d.port:04X}") and row.split()[3] == "0A"
                           for row in list(table)[1:])
    # Another local address: on Linux all of 127/8 is local, but a socket bound to 127.0.0.1 is
    # reachable only there (a 0.0.0.0 bind would answer on 127.0.0.2 too).
    with pytest.raises(OSError):
        socket.create_connection(("127.0.0.2", d.port), timeout=2.0).close()


# -- frames and clocks ------------------------------------------------------------------------------

def test_double_serves_float64_frames(daemon):
    d = daemon("--port", "0", "--double", "--clock", "fast")
    with socket.create_connection((HOST, d.port), timeout=5.0) as raw:
        raw.sendall(struct.pack("!8d", *[0.0] * 8))            # a 64-byte poll
        reply = b""
        while len(reply) < 304:
            chunk = raw.recv(304 - len(reply))
            assert chunk, "the daemon closed the connection"
            reply += chunk
        raw.settimeout(0.3)
        with pytest.raises(socket.timeout):                    # nothing beyond the 304 bytes
            raw.recv(1)
        state = struct.unpack("!38d", reply)
        assert state[34] == Error.NO_ERROR
        assert np.all(np.abs(state[1:8]) < 3.1)
    with client(d, double_precision=True) as iiwa:
        before = iiwa.state()
        target = before.joint_position + [0.1, 0, 0, 0, 0, 0, 0]
        assert iiwa.command_joint_position(target)
        assert iiwa.wait_motion_done(timeout=20.0)
        assert np.allclose(iiwa.state().joint_position, target, atol=1e-3)


def test_default_float32_daemon_answers_152_bytes(daemon):
    d = daemon("--port", "0", "--clock", "fast")
    with socket.create_connection((HOST, d.port), timeout=5.0) as raw:
        raw.sendall(struct.pack("!8f", *[0.0] * 8))
        reply = b""
        while len(reply) < 152:
            chunk = raw.recv(152 - len(reply))
            assert chunk
            reply += chunk
        raw.settimeout(0.3)
        with pytest.raises(socket.timeout):
            raw.recv(1)
        assert struct.unpack("!38f", reply)[34] == Error.NO_ERROR


@pytest.mark.parametrize("clock", ["realtime", "fast"])
def test_both_clocks_serve_and_move(daemon, clock):
    d = daemon("--port", "0", "--clock", clock)
    with client(d) as iiwa:
        start = iiwa.state().joint_position
        target = start + [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.2]
        assert iiwa.command_joint_position(target)
        assert iiwa.state().has_active_motion
        assert iiwa.wait_motion_done(timeout=20.0)
        assert np.allclose(iiwa.state().joint_position, target, atol=1e-3)


# -- shutdown ---------------------------------------------------------------------------------------

@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT], ids=["SIGTERM", "SIGINT"])
def test_signal_shuts_down_cleanly(daemon, sig):
    d = daemon("--port", "0")
    began = time.monotonic()
    assert d.stop(sig) == 0
    assert time.monotonic() - began < EXIT_TIMEOUT
    assert "Traceback" not in d.log()
    if os.path.exists("/proc/net/tcp"):
        assert listeners_on(d.port) == []


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT], ids=["SIGTERM", "SIGINT"])
def test_signal_with_a_peer_moving_the_arm_shuts_down_cleanly(daemon, sig):
    d = daemon("--port", "0")
    iiwa = client(d)
    try:
        target = iiwa.state().joint_position + [1.0, 0, 0, 0, 0, 0, 0]
        assert iiwa.command_joint_position(target)            # a ~1 s motion, still running
        assert d.stop(sig) == 0
        with pytest.raises(LinkError):                        # the session is gone with the daemon
            iiwa.state()
    finally:
        iiwa.shutdown()
    assert "Traceback" not in d.log()


# -- bad configuration ------------------------------------------------------------------------------

@pytest.mark.parametrize("args", [
    ["--connect", "nohost"],
    ["--connect", "127.0.0.1:"],
    ["--connect", "127.0.0.1:http"],
    ["--connect", "127.0.0.1:0"],
    ["--connect", "127.0.0.1:99999"],
    ["--timestep", "0"],
    ["--timestep", "-0.001"],
    ["--timestep", "0.5"],
    ["--timestep", "nan"],
    ["--timestep", "fast"],
    ["--sensor-filter", "-0.01"],
    ["--sensor-filter", "inf"],
    ["--sensor-filter", "nan"],
    ["--spin-us", "-1"],
    ["--spin-us", "nan"],
    ["--spin-us", "5000"],
    ["--port", "70000"],
    ["--allow", "not-an-address"],
    ["--tool", "gripper:1,2"],
    ["--clock", "manual"],
], ids=lambda a: " ".join(a))
def test_bad_arguments_are_usage_errors(daemon, args):
    d = daemon("--port", "0", *args, start=False)
    assert d.wait(START_TIMEOUT) == 2
    log = d.log()
    assert "usage: iiwa-emulator" in log and "error:" in log
    assert "Traceback" not in log


def test_port_in_use_exits_with_a_clear_message(daemon):
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as holder:
        holder.bind((HOST, 0))
        holder.listen(1)
        port = holder.getsockname()[1]
        d = daemon("--port", str(port), start=False)
        code = d.wait(START_TIMEOUT)
    log = d.log()
    assert code != 0
    assert f"cannot listen on {HOST}:{port}" in log
    assert "in use" in log.lower()
    assert "Traceback" not in log


# -- tools and peers --------------------------------------------------------------------------------

def test_tool_option_makes_tool_zero_attachable(daemon):
    d = daemon("--port", "0", "--tool", "probe:0,0,100")
    with client(d) as iiwa:
        flange = iiwa.state().tcp_position
        assert iiwa.set_tool(0)
        tcp = iiwa.state().tcp_position
        assert np.linalg.norm(tcp - flange) == pytest.approx(0.100, abs=1e-4)   # 100 mm along the flange z
        with pytest.raises(CommandRejected) as refused:                        # only one tool configured
            iiwa.set_tool(1)
        assert refused.value.error == Error.VALUE_ERROR
        assert np.allclose(iiwa.state().tcp_position, tcp, atol=1e-6)   # refused before detaching, as the original
        assert iiwa.set_tool(-1)                                        # −1 only detaches
        assert np.allclose(iiwa.state().tcp_position, flange, atol=1e-6)


def test_without_tools_tool_zero_is_refused(daemon):
    d = daemon("--port", "0", "--clock", "fast")
    with client(d) as iiwa:
        with pytest.raises(CommandRejected) as refused:
            iiwa.set_tool(0)
        assert refused.value.error == Error.INVALID_CONFIGURATION_ERROR


def test_allow_list_refuses_a_loopback_peer_outside_it(daemon):
    d = daemon("--port", "0", "--allow", "10.0.0.0/8")
    iiwa = client(d)
    try:
        with pytest.raises(LinkError):
            iiwa.state()
    finally:
        iiwa.shutdown()
    assert "not on the allow-list" in d.log()
    with client(d) as again:                                # the daemon still runs and refuses again
        with pytest.raises(LinkError):
            again.state()
    assert d.process.poll() is None


@pytest.mark.parametrize("allowed", ["127.0.0.1", "127.0.0.0/8"])
def test_allow_list_serves_a_peer_on_it(daemon, allowed):
    d = daemon("--port", "0", "--allow", "10.0.0.0/8", "--allow", allowed, "--clock", "fast")
    with client(d) as iiwa:
        assert iiwa.state().last_error == Error.NO_ERROR
