"""Transport roles and sessions of the emulator.

Roles: the daemon's ``--connect`` mode plays the real cabinet, dialling a listening workstation
(our ``LibIiwa.listen`` or a stand-in that talks like the original Python API) and redialling after
it leaves. Sessions (in-process ``Emulator``, manual clock unless the test needs a running one):
one peer at a time, a fresh session per peer, a vanished peer stops the arm.

Only 127.0.0.1; every socket and client has a timeout; daemons are killed by their fixture.
"""

from __future__ import annotations

import socket
import struct
import threading
import time

import numpy as np
import pytest

from cabinet_emulator import Emulator
from libiiwa import LibIiwa, LinkError
from libiiwa.errors import CommandRejected
from libiiwa.protocol import Command, ControlInterface, Error, ExecutionType, MotionType
from original_style_workstation import OriginalStyleWorkstation
from test_daemon import daemon  # noqa: F401  (the fixture)
from wire_peer import free_port

pytestmark = pytest.mark.timeout(60)

HOST = "127.0.0.1"
SERVED_WITHIN = 5.0    # s a new peer may wait to be served after the previous one left


def listen(port: int, **options) -> LibIiwa:
    options.setdefault("accept_timeout", 15.0)
    options.setdefault("timeout", 10.0)
    return LibIiwa.listen(HOST, port, **options)


def wait_until(condition, timeout: float, interval: float = 0.01) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if condition():
            return True
        time.sleep(interval)
    return condition()


# -- the cabinet's role: --connect ------------------------------------------------------------------

def test_connect_mode_dials_a_listening_libiiwa_started_after_it(daemon):
    port = free_port()
    d = daemon("--connect", f"{HOST}:{port}", "--clock", "fast")
    assert (d.role, d.host, d.port) == ("connecting to", HOST, port)
    time.sleep(0.5)                                   # it has been dialling nobody for a while
    with listen(port) as iiwa:
        state = iiwa.state()
        assert state.last_error == Error.NO_ERROR
        assert state.is_ready_to_move
        target = state.joint_position + [0, 0, 0, 0, 0, 0.15, 0]
        assert iiwa.command_joint_position(target)
        assert iiwa.wait_motion_done(timeout=20.0)
        assert np.allclose(iiwa.state().joint_position, target, atol=1e-3)


def test_connect_mode_redials_after_the_workstation_leaves(daemon):
    port = free_port()
    d = daemon("--connect", f"{HOST}:{port}", "--clock", "fast")
    with listen(port) as first:
        start = first.state().joint_position
        with pytest.raises(CommandRejected) as refused:
            first.set_tool(0)                         # no --tool: nothing to attach
        assert refused.value.error == Error.INVALID_CONFIGURATION_ERROR
        target = start + [0, 0, 0, 0, 0.2, 0, 0]
        assert first.command_joint_position(target)
        assert first.wait_motion_done(timeout=20.0)
    time.sleep(0.3)                                   # nobody listens: the daemon keeps redialling
    with listen(port) as second:                      # same port, a new LibIiwa.listen session
        state = second.state()
        assert state.last_error == Error.NO_ERROR     # fresh session
        assert np.allclose(state.joint_position, target, atol=1e-3)   # the arm stayed where it was
    assert d.process.poll() is None


def test_original_style_workstation_drives_the_connect_mode_daemon(daemon):
    with OriginalStyleWorkstation(HOST, 0, timeout=10.0) as workstation:
        daemon("--connect", f"{HOST}:{workstation.port}", "--clock", "fast")
        workstation.accept()

        state = workstation.poll()                    # 32 zero bytes out, one recv(304) of 152 bytes in
        assert len(state) == 38
        assert state[0] == 0.0                        # a poll answers status 0
        assert workstation.last_error == Error.NO_ERROR
        home = np.array(workstation.joint_position())
        assert np.all(np.isfinite(home))

        target = home + [0.3, 0, 0, 0, 0, 0, -0.3]
        assert workstation.command(Command.JOINT_POSITION, *target) is True
        assert workstation.has_active_motion()
        deadline = time.monotonic() + 20.0
        while True:                                   # poll until slot 37 (has active motion) reads 0
            workstation.poll()
            if not workstation.has_active_motion():
                break
            assert time.monotonic() < deadline, "the joint move did not end"
            time.sleep(0.01)
        assert np.allclose(workstation.joint_position(), target, atol=1e-3)

        outside = list(target)
        outside[0] = 3.0                              # beyond A1's ±170°
        assert workstation.command(Command.JOINT_POSITION, *outside) is False
        assert workstation.last_error == Error.VALUE_ERROR
        assert np.allclose(workstation.joint_position(), target, atol=1e-3)   # nothing moved

        workstation.poll()                            # the error code is sticky ...
        assert workstation.last_error == Error.VALUE_ERROR
        assert workstation.command(Command.SET_DESIRED_JOINT_VELOCITY_REL, 0.5) is True
        assert workstation.last_error == Error.VALUE_ERROR   # ... even across accepted commands
        assert workstation.command(Command.SET_TOOL, 0) is False   # no tools configured: −16
        assert workstation.last_error == Error.INVALID_CONFIGURATION_ERROR   # each refusal overwrites it
        assert workstation.command(999) is False                   # unknown code: no new error code
        assert workstation.last_error == Error.INVALID_CONFIGURATION_ERROR


def test_original_style_workstation_in_double_precision(daemon):
    with OriginalStyleWorkstation(HOST, 0, double_precision=True, timeout=10.0) as workstation:
        daemon("--connect", f"{HOST}:{workstation.port}", "--double", "--clock", "fast")
        workstation.accept()
        assert len(workstation.poll()) == 38          # one recv(304) now returns the whole 304 bytes
        assert workstation.last_error == Error.NO_ERROR


# -- sessions ---------------------------------------------------------------------------------------

def served_client(emulator: Emulator, **options) -> LibIiwa:
    """A client the emulator serves (its first poll answered), retrying while the last session winds up."""
    options.setdefault("timeout", 5.0)
    deadline = time.monotonic() + SERVED_WITHIN
    while True:
        iiwa = emulator.client(**options)
        try:
            iiwa.state()
            return iiwa
        except LinkError:
            iiwa.shutdown()
            if time.monotonic() > deadline:
                raise
            time.sleep(0.02)


def watch_peer_lost(emulator: Emulator) -> threading.Event:
    """An event set once the server has ended a session (after the cabinet's peer_lost())."""
    lost = threading.Event()
    peer_lost = emulator.cabinet.peer_lost

    def wrapped() -> None:
        peer_lost()
        lost.set()

    emulator.cabinet.peer_lost = wrapped
    return lost


def raw_exchange(sock: socket.socket, *values: float) -> tuple:
    """One float32 command frame out, one state frame read exactly."""
    sock.sendall(struct.pack("!8f", *(list(values) + [0.0] * (8 - len(values)))))
    reply = b""
    while len(reply) < 152:
        chunk = sock.recv(152 - len(reply))
        assert chunk, "the emulator closed the connection"
        reply += chunk
    return struct.unpack("!38f", reply)


def ptp_seconds(emulator: Emulator, iiwa: LibIiwa, target, step: float = 0.01) -> float:
    """Simulated time an asynchronous joint move to ``target`` takes (manual clock)."""
    began = emulator.arm.time
    assert iiwa.command_joint_position(target)
    assert iiwa.state().has_active_motion            # asynchronous: answered while moving
    while iiwa.state().has_active_motion:
        emulator.advance(step)
        assert emulator.arm.time - began < 30.0
    return emulator.arm.time - began


def test_one_peer_at_a_time():
    with Emulator() as emulator:
        first = emulator.client(timeout=5.0)
        home = first.state().joint_position

        second = emulator.client(timeout=5.0)
        with pytest.raises(LinkError):               # closed at once: its first request fails
            second.state()
        with socket.create_connection(emulator.address, timeout=5.0) as idle:
            assert idle.recv(1) == b""               # closed without sending anything

        assert first.set_desired_joint_velocity_rel(0.5)   # the first peer is still served
        assert first.command_joint_position(home + [0.1, 0, 0, 0, 0, 0, 0])
        emulator.advance(2.0)
        assert np.allclose(first.state().joint_position, home + [0.1, 0, 0, 0, 0, 0, 0], atol=1e-4)
        assert emulator.server.sessions == 1

        first.shutdown()
        third = served_client(emulator)
        assert third.state().last_error == Error.NO_ERROR
        assert emulator.server.sessions == 2


def test_a_new_peer_gets_a_fresh_session_and_the_arm_stays():
    probe = np.eye(4)
    probe[2, 3] = 0.1                                # a 100 mm tool along the flange z
    with Emulator(tools=[("probe", probe)]) as emulator:
        first = emulator.client(timeout=5.0)
        home = first.state().joint_position
        assert first.set_desired_joint_velocity_rel(0.25)
        slow = ptp_seconds(emulator, first, home + [1.0, 0, 0, 0, 0, 0, 0])
        assert first.set_tool(0)
        assert first.set_motion_type(MotionType.CIRC)
        with pytest.raises(CommandRejected) as refused:           # 103 is no CIRC motion
            first.command_cartesian_pose(first.state().tcp_position)
        assert refused.value.error == Error.INVALID_CONFIGURATION_ERROR
        assert first.set_execution_type(ExecutionType.SYNCHRONOUS)
        left = first.state()
        first.shutdown()

        second = served_client(emulator)
        state = second.state()
        assert state.last_error == Error.NO_ERROR                 # last error back to −10
        assert np.allclose(state.joint_position, left.joint_position, atol=1e-4)   # the arm stayed
        assert not state.has_active_motion
        assert np.linalg.norm(state.tcp_position - left.tcp_position) == pytest.approx(0.1, abs=1e-4)  # no tool
        fast = ptp_seconds(emulator, second, home)                # asynchronous again, full speed again
        assert fast < 0.6 * slow
        assert second.command_cartesian_pose(second.state().tcp_position)   # motion type PTP again
        emulator.advance(1.0)
        settings = emulator.cabinet.settings
        assert (settings.motion_type, settings.execution_type, settings.joint_velocity_rel, settings.tool) == \
            (MotionType.PTP, ExecutionType.ASYNCHRONOUS, 1.0, -1)


def test_a_peer_vanishing_mid_asynchronous_motion_stops_the_arm():
    with Emulator() as emulator:
        lost = watch_peer_lost(emulator)
        first = emulator.client(timeout=5.0)
        start = first.state().joint_position
        target = start + [1.0, 0, 0, 0, 0, 0, 0]
        assert first.command_joint_position(target)
        emulator.advance(0.3)
        moving = first.state()
        assert moving.has_active_motion and abs(moving.joint_velocity[0]) > 0.1
        first.shutdown()
        assert lost.wait(5.0)

        emulator.advance(2.0)                         # far longer than the rest of the planned motion
        assert not emulator.arm.motion_active
        stopped = emulator.arm.q.copy()
        assert abs(stopped[0] - target[0]) > 0.2      # braked, did not go on to the target
        assert stopped[0] > moving.joint_position[0]  # (braking carries it a little further)

        second = served_client(emulator)
        state = second.state()
        assert not state.has_active_motion
        assert np.abs(state.joint_velocity).max() < 1e-3
        assert np.allclose(state.joint_position, stopped, atol=1e-4)
        emulator.advance(1.0)
        assert np.allclose(second.state().joint_position, stopped, atol=1e-4)   # at rest


@pytest.mark.parametrize("space", ["joint", "cartesian"])
def test_a_peer_vanishing_mid_servo_stream_stops_the_arm_and_drops_the_servo(space):
    with Emulator() as emulator:
        lost = watch_peer_lost(emulator)
        first = emulator.client(timeout=5.0)
        assert first.set_control_interface(ControlInterface.SERVO)
        if space == "cartesian":
            assert first.set_motion_type(MotionType.LIN)
        start = first.state()
        # Targets streamed every 10 ms, as a teleoperation loop would (1 rad/s on A1, or 0.2 m/s
        # along Y), then one far ahead (+0.5 rad, or +10 cm) that the arm is on its way to.
        def target(step):
            if space == "joint":
                return first.command_joint_position(start.joint_position + [step, 0, 0, 0, 0, 0, 0])
            return first.command_cartesian_pose(start.tcp_position + [0.0, 0.2 * step, 0.0])
        for k in range(1, 31):
            assert target(0.01 * k)
            emulator.advance(0.01)
        assert target(0.8)
        emulator.advance(0.05)
        moving = first.state()
        assert moving.has_active_motion and np.abs(moving.joint_velocity).max() > 0.05
        first.shutdown()
        assert lost.wait(5.0)

        emulator.advance(2.0)
        assert not emulator.arm.motion_active                 # the servo motion is gone, not holding on
        stopped = emulator.arm.q.copy()
        assert np.abs(emulator.arm.qd).max() < 1e-3
        # Braked where it was, not gone on to the last target (0.8 rad / 16 cm from the start):
        # measured 0.23 → 0.48 rad (braking from A1's full speed) and 3.7 → 5.4 cm.
        if space == "joint":
            travelled = stopped[0] - start.joint_position[0]
            assert moving.joint_position[0] - start.joint_position[0] < travelled < 0.6
        else:
            travelled = emulator.model.tcp_pose(stopped)[0][1] - start.tcp_position[1]
            assert moving.tcp_position[1] - start.tcp_position[1] < travelled < 0.12

        second = served_client(emulator)
        state = second.state()
        assert not state.has_active_motion and state.last_error == Error.NO_ERROR
        assert emulator.cabinet.settings.control_interface == ControlInterface.STANDARD   # dropped
        assert np.allclose(state.joint_position, stopped, atol=1e-4)
        assert second.command_joint_position(start.joint_position)   # a standard motion again
        emulator.advance(3.0)
        assert not second.state().has_active_motion
        assert np.allclose(second.state().joint_position, start.joint_position, atol=1e-4)


def test_a_peer_vanishing_mid_synchronous_motion_stops_the_arm_and_the_next_is_served():
    # With the manual clock the synchronous motion would run inside handle(); a running clock
    # leaves the server waiting for the motion while the peer goes away.
    with Emulator(clock="realtime") as emulator:
        lost = watch_peer_lost(emulator)
        with socket.create_connection(emulator.address, timeout=5.0) as raw:
            start = np.array(raw_exchange(raw)[1:8])
            assert raw_exchange(raw, Command.SET_EXECUTION_TYPE, ExecutionType.SYNCHRONOUS)[0] == 1.0
            target = start + [1.5, 0, 0, 0, 0, 0, 0]          # ~1.5 s of motion
            raw.sendall(struct.pack("!8f", Command.JOINT_POSITION, *target))
        gone = time.monotonic()                               # closed right after sending
        assert lost.wait(5.0)
        noticed = time.monotonic() - gone
        assert noticed < 1.0                                  # well before the motion would have ended
        assert emulator.cabinet.settings.last_error == Error.SYNCHRONOUS_MOTION_ERROR
        assert wait_until(lambda: not emulator.arm.motion_active, 5.0)
        stopped = emulator.arm.q.copy()
        assert abs(stopped[0] - start[0]) < 0.2              # stopped near the start (measured: < 1e-6 rad)

        second = served_client(emulator)
        state = second.state()
        assert state.last_error == Error.NO_ERROR             # a fresh session
        assert not state.has_active_motion
        assert np.abs(state.joint_velocity).max() < 1e-2
        assert np.allclose(state.joint_position, stopped, atol=1e-3)


def test_closing_the_emulator_during_a_synchronous_motion_ends_its_server_thread_cleanly():
    """stop() wakes the server's loop while it runs the motion that owes its peer a reply: the
    loop ends the session (the arm stops) and its thread ends, without an exception."""
    failures = []
    previous, threading.excepthook = threading.excepthook, failures.append
    try:
        before = set(threading.enumerate())     # (earlier tests' emulators may still be closing)
        emulator = Emulator(clock="realtime").start()
        raw = socket.create_connection(emulator.address, timeout=5.0)
        try:
            start = np.array(raw_exchange(raw)[1:8])
            assert raw_exchange(raw, Command.SET_EXECUTION_TYPE, ExecutionType.SYNCHRONOUS)[0] == 1.0
            raw.sendall(struct.pack("!8f", Command.JOINT_POSITION, *(start + [1.5, 0, 0, 0, 0, 0, 0])))
            assert wait_until(lambda: emulator.arm.motion_active, 5.0)
            serving = [t for t in threading.enumerate() if t not in before]
            # one thread serves the socket and keeps the time, and it is the only one this emulator started
            assert [t.name for t in serving] == ["cabinet-server"]
            emulator.close()
            serving[0].join(5.0)
            assert not serving[0].is_alive()
            assert emulator.cabinet.settings.last_error == Error.SYNCHRONOUS_MOTION_ERROR
        finally:
            raw.close()
    finally:
        threading.excepthook = previous
    assert not failures, [f.exc_value for f in failures]


@pytest.mark.parametrize("sent", [1, 16, 31])
def test_a_peer_vanishing_mid_frame_leaves_the_emulator_serving(sent):
    with Emulator() as emulator:
        lost = watch_peer_lost(emulator)
        before = emulator.arm.q.copy()
        frame = struct.pack("!8f", Command.JOINT_POSITION, *(before + [0.5, 0, 0, 0, 0, 0, 0]))
        with socket.create_connection(emulator.address, timeout=5.0) as raw:
            raw_exchange(raw)                                 # one whole exchange first
            raw.sendall(frame[:sent])
        assert lost.wait(5.0)
        emulator.advance(1.0)
        assert not emulator.arm.motion_active                 # the half command did nothing
        assert np.allclose(emulator.arm.q, before, atol=1e-4)

        iiwa = served_client(emulator)
        assert iiwa.state().last_error == Error.NO_ERROR
        assert iiwa.command_joint_position(before + [0.1, 0, 0, 0, 0, 0, 0])
        emulator.advance(1.5)
        assert np.allclose(iiwa.state().joint_position, before + [0.1, 0, 0, 0, 0, 0, 0], atol=1e-4)


@pytest.mark.parametrize("leave", ["shutdown", "reset"])
def test_the_port_is_free_for_the_next_peer_at_once(leave):
    """A workstation that reconnects right after leaving is served, not refused as a second peer."""
    with Emulator() as emulator:
        waits = []
        for _ in range(40):
            with socket.create_connection(emulator.address, timeout=5.0) as raw:
                assert raw_exchange(raw)[34] == Error.NO_ERROR
                if leave == "reset":                          # leave with a TCP reset, not a FIN
                    raw.setsockopt(socket.SOL_SOCKET, socket.SO_LINGER, struct.pack("ii", 1, 0))
            left = time.monotonic()
            iiwa = emulator.client(timeout=5.0)
            iiwa.state()                                      # served at the first attempt
            waits.append(time.monotonic() - left)
            iiwa.shutdown()
        assert emulator.server.sessions == 80
        assert max(waits) < SERVED_WITHIN


# -- one thread serves and keeps time -------------------------------------------------------------

@pytest.mark.parametrize("clock", ["manual", "realtime", "fast"])
def test_one_thread_serves_the_socket_and_keeps_the_time(clock):
    """No hand-off between threads on a poll: the emulator starts exactly one thread, whatever
    the clock, and it answers peers and runs the ticks."""
    before = set(threading.enumerate())
    with Emulator(clock=clock) as emulator:
        started = set(threading.enumerate()) - before
        assert [t.name for t in started] == ["cabinet-server"]
        iiwa = emulator.client(timeout=5.0)
        begin = iiwa.state().joint_position
        assert iiwa.command_joint_position(begin + [0.2, 0, 0, 0, 0, 0, 0])
        if clock == "manual":
            emulator.advance(2.0)
        else:
            assert wait_until(lambda: not iiwa.state().has_active_motion, 20.0)
        assert np.allclose(iiwa.state().joint_position, begin + [0.2, 0, 0, 0, 0, 0, 0], atol=1e-4)
        assert set(threading.enumerate()) - before == started


@pytest.mark.parametrize("spin", [0.0, 0.05])
def test_after_a_reply_the_loop_looks_for_the_next_frame_before_it_sleeps(monkeypatch, spin):
    """With a spin (the daemon's), the loop's waits after a reply are looks (select with no
    timeout) until the spin ends, then it sleeps again (manual clock: until a command); without
    one it sleeps at once. The answers are the same either way."""
    import select as select_module
    from cabinet_emulator.server import CabinetServer
    from libiiwa.protocol import Codec

    waits, real_select, served = [], select_module.select, {}

    def recording(readers, writers, errors, timeout=None):
        if threading.current_thread().name == "cabinet-server":   # not the client's looks for its reply
            waits.append((timeout, served["server"].frames))       # and how many frames it had answered
        return real_select(readers, writers, errors, timeout)
    with Emulator(clock="manual") as emulator:
        assert emulator.client(timeout=5.0).reply_spin == 0.0    # its server shares this process's GIL
        emulator.server.stop()                  # (joins its thread: only the server below selects now)
        monkeypatch.setattr(select_module, "select", recording)
        server = served["server"] = CabinetServer(emulator.cabinet, Codec(False), port=0, spin=spin)
        server.bind()
        server.start()
        try:
            with LibIiwa.connect(*server.address, timeout=5.0) as iiwa:
                state = iiwa.state()
                assert state.is_ready_to_move and state.joint_position.shape == (7,)
                # the waits after the answer, until the loop sleeps again
                assert wait_until(lambda: any(t is None and frames == 1 for t, frames in waits), 5.0)
                after = [t for t, frames in waits if frames == 1]
        finally:
            server.stop()
    looks = [w for w in after if w == 0.0]
    assert (len(looks) > 0) == (spin > 0), after[:10]
    assert after[-1] is None                  # asleep again until the next command


def test_a_server_refuses_a_spin_that_is_no_time():
    from cabinet_emulator.server import CabinetServer
    from libiiwa.protocol import Codec
    for spin in (-1e-6, float("nan"), float("inf")):
        with pytest.raises(ValueError, match="spin"):
            CabinetServer(None, Codec(False), spin=spin)


def test_a_second_peer_is_refused_while_a_synchronous_motion_runs():
    """The loop reads no command while a synchronous motion owes its reply, but it still refuses
    a second peer at once, not when the motion has ended."""
    with Emulator(clock="realtime") as emulator:
        with socket.create_connection(emulator.address, timeout=5.0) as first:
            start = np.array(raw_exchange(first)[1:8])
            assert raw_exchange(first, Command.SET_EXECUTION_TYPE, ExecutionType.SYNCHRONOUS)[0] == 1.0
            target = start + [1.5, 0, 0, 0, 0, 0, 0]          # ~1.5 s of motion
            first.sendall(struct.pack("!8f", Command.JOINT_POSITION, *target))
            assert wait_until(lambda: emulator.arm.motion_active, 5.0)
            with socket.create_connection(emulator.address, timeout=5.0) as second:
                assert second.recv(1) == b""                  # closed without an answer
            assert emulator.arm.motion_active                 # refused while the motion still ran
            reply = b""
            while len(reply) < 152:                           # the first peer's reply: at the end
                chunk = first.recv(152 - len(reply))
                assert chunk
                reply += chunk
            state = struct.unpack("!38f", reply)
            assert state[0] == 1.0 and state[37] == 0.0       # accepted, no motion active any more
            assert np.allclose(state[1:8], target, atol=1e-3)
        assert emulator.server.sessions == 1


def test_a_peer_that_reads_no_replies_stops_neither_the_clock_nor_the_next_peer():
    """Commands sent without reading a reply fill the socket's buffers: the loop then waits to
    send and reads no more of that peer, but time goes on, and once it leaves the next is served."""
    with Emulator(clock="fast") as emulator:
        flood = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        flood.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)   # before connecting, to count
        flood.connect(emulator.address)
        flood.setblocking(False)
        commands = bytes(32) * 64                             # polls
        deadline = time.monotonic() + 30.0
        while not emulator.server._unsent:                    # until a reply waits for room
            assert time.monotonic() < deadline, "the emulator never had to wait to send a reply"
            try:
                flood.send(commands)
            except BlockingIOError:
                time.sleep(0.01)
        now = emulator.world.time
        assert wait_until(lambda: emulator.world.time > now + 0.1, 20.0)   # simulated time goes on
        flood.close()
        iiwa = served_client(emulator)
        assert iiwa.state().last_error == Error.NO_ERROR
        assert emulator.server.sessions == 2


def test_an_inline_peer_on_a_running_clock_waits_for_its_synchronous_motion():
    """In-process peers are for the manual clock, but on a running one a synchronous motion's
    reply still comes when the motion has ended (the caller keeps time with the server)."""
    with Emulator(clock="fast") as emulator:
        iiwa = emulator.client(inline=True)
        start = iiwa.state().joint_position
        assert iiwa.set_execution_type(ExecutionType.SYNCHRONOUS)
        assert iiwa.command_joint_position(start + [0.3, 0, 0, 0, 0, 0, 0])
        state = iiwa.state()
        assert not state.has_active_motion
        assert np.allclose(state.joint_position, start + [0.3, 0, 0, 0, 0, 0, 0], atol=1e-3)


_LEFT_RUNNING = """
import sys
sys.path.insert(0, sys.argv[1])
from cabinet_emulator import Emulator
emulator = Emulator(clock="manual").start()
iiwa = emulator.client()
from libiiwa import ControlInterface
iiwa.set_control_interface(ControlInterface.CONTROL_INTERFACE_SERVO)   # a joint servo keeps a Ruckig plan alive
iiwa.command_joint_position(emulator.arm.q + 0.01)
emulator.advance(0.05)
print("left running", flush=True)
"""


def test_an_emulator_left_running_at_exit_is_stopped_and_frees_what_it_holds():
    """A script that ends without closing its in-process emulator (its loop in a daemon thread,
    a servo plan alive) exits at once and cleanly: no extension module reports leaked objects."""
    import os
    import subprocess
    import sys
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    done = subprocess.run([sys.executable, "-c", _LEFT_RUNNING, root], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr[-2000:]
    assert "left running" in done.stdout
    assert "leaked" not in done.stderr, done.stderr[-2000:]


def test_the_fast_clock_runs_the_arms_compiled_loops_and_a_replaced_tick_one_at_a_time():
    """The fast clock ticks a few at a time through the arm's compiled loops (a PTP here); a test
    that replaces the clock's tick still sees every tick."""
    with Emulator(clock="fast") as emulator:
        looped, arm = [0], emulator.arm
        loop = arm._loop_joint_ticks

        def counting(count):
            done = loop(count)
            looped[0] += done
            return done
        arm._loop_joint_ticks = counting
        iiwa = served_client(emulator)
        start = iiwa.state().joint_position
        assert iiwa.command_joint_position(start + [0.2, 0, 0, 0, 0, 0, 0])
        assert wait_until(lambda: looped[0] > 200, 20.0), "the fast clock did not use the arm's loop"
        seen, clock = [0], emulator.cabinet.clock
        given = clock.tick

        def one(given=given):
            seen[0] += 1
            given()
        with emulator.cabinet.lock:
            clock.tick = one
        now = emulator.world.time
        assert wait_until(lambda: emulator.world.time > now + 0.2, 20.0)
        with emulator.cabinet.lock:
            clock.tick = given
            ticks = seen[0]
        assert ticks >= 200, ticks
