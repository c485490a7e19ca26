"""The link under real loopback TCP: fragmentation, disconnects, timeouts, threads, roles, allow-list.

No test asserts on wall-clock speed: "promptly" means the call ends with the right error well
inside a bounded wait (a thread join or the client's own generous timeout).
"""

from __future__ import annotations

import math
import socket
import threading
import time

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from libiiwa import Codec, LibIiwa, LinkClosed, LinkError, LinkTimeout
from libiiwa.link import Link, PeerFilter, read_exactly
from libiiwa.protocol import Command, Error, command_frame
from wire_peer import HOST, free_port

pytestmark = pytest.mark.timeout(60)

JOINTS = [0.1, -0.2, 0.3, -0.4, 0.5, -0.6, 0.7]


def echo_joints(command, index):
    """The peer answers a 102 with the commanded joints as its joint position."""
    if int(command[0]) == Command.JOINT_POSITION:
        return {"joint_position": command[1:8]}
    return None


def run_in_thread(target):
    """Run ``target`` in a daemon thread; return (thread, outcome) where outcome gets 'result'/'error'."""
    outcome = {}

    def body():
        try:
            outcome["result"] = target()
        except BaseException as error:  # noqa: BLE001
            outcome["error"] = error

    thread = threading.Thread(target=body, daemon=True)
    thread.start()
    return thread, outcome


# -- framing -----------------------------------------------------------------------------------------

@pytest.mark.parametrize("double", [False, True], ids=["float32", "float64"])
def test_replies_in_one_byte_pieces_still_work(wire, double):
    client, peer = wire(double_precision=double, piecewise=True, respond=echo_joints,
                        cartesian_position=[650.0, 0.0, 200.0])
    for i in range(3):
        assert client.command_joint_position(np.array(JOINTS) * (i + 1) / 3) is True
        state = client.state(refresh=False)
        assert state.joint_position == pytest.approx(np.array(JOINTS) * (i + 1) / 3, abs=1e-6)
        assert state.tcp_position == pytest.approx([0.65, 0.0, 0.2])
    assert peer.wait_for_replies(3) and peer.replies == 3


def test_a_delayed_reply_is_waited_for(wire):
    client, peer = wire(delay=0.05)
    assert client.command_stop() is True


def test_peer_closing_mid_frame_raises_link_closed(wire):
    client, peer = wire(close_mid_frame_on=1)
    assert client.command_stop() is True
    # the client's timeout is 5 s: a LinkTimeout here would mean it did not notice the close
    with pytest.raises(LinkClosed, match="mid-frame"):
        client.command_stop()
    with pytest.raises(LinkClosed):
        client.state()


def test_peer_closing_mid_frame_unblocks_a_client_without_timeout(wire):
    client, peer = wire(client_options={"timeout": None}, close_mid_frame_on=0)
    thread, outcome = run_in_thread(client.command_stop)
    thread.join(10.0)
    assert not thread.is_alive(), "the client kept waiting after the peer closed mid-frame"
    assert isinstance(outcome.get("error"), LinkClosed)
    assert isinstance(outcome["error"], LinkError) and isinstance(outcome["error"], ConnectionError)


def test_peer_closing_instead_of_replying_raises_link_closed(wire):
    client, peer = wire(close_before_reply_on=0)
    with pytest.raises(LinkClosed, match="between frames"):
        client.command_stop()


def test_silent_peer_times_out_and_the_link_is_closed_afterwards(wire):
    client, peer = wire(client_options={"timeout": 0.2}, silent=True)
    with pytest.raises(LinkTimeout) as caught:
        client.command_stop()
    assert isinstance(caught.value, TimeoutError) and isinstance(caught.value, LinkError)
    assert peer.codes() == [101]
    with pytest.raises(LinkClosed):
        client.state()
    assert peer.codes() == [101]          # nothing more was sent on the dead link
    assert peer.eof.wait(5.0)             # and the client really closed the socket


@settings(max_examples=60, deadline=None)
@given(st.binary(min_size=1, max_size=160), st.data())
def test_a_frame_in_any_pieces_is_read_whole_and_the_next_bytes_are_left(frame, data):
    cuts = sorted(data.draw(st.sets(st.integers(1, len(frame) - 1), max_size=8)) if len(frame) > 1 else set())
    pieces = [frame[a:b] for a, b in zip([0, *cuts], [*cuts, len(frame)])]
    a, b = socket.socketpair()
    with a, b:
        def send():
            for piece in pieces:
                b.sendall(piece)
                threading.Event().wait(0.0005)   # let the reader see each piece on its own
            b.sendall(b"next")
        thread = threading.Thread(target=send, daemon=True)
        thread.start()
        assert read_exactly(a, len(frame), time.monotonic() + 10) == frame
        assert read_exactly(a, 4) == b"next"
        thread.join(5.0)


class _CountingSocket:
    """A real socket that counts how often its timeout is set (each set is a system call)."""

    def __init__(self, sock):
        self._sock, self.timeouts_set = sock, 0

    def settimeout(self, value):
        self.timeouts_set += 1
        self._sock.settimeout(value)

    def __getattr__(self, name):
        return getattr(self._sock, name)


def test_a_bounded_link_sets_its_socket_timeout_once_not_per_exchange():
    codec = Codec()
    with socket.create_server((HOST, 0)) as server:
        client_end = socket.create_connection(server.getsockname())
        peer, _ = server.accept()
        with peer, client_end:
            def answer():
                for _ in range(20):
                    read_exactly(peer, codec.command_size)
                    peer.sendall(codec.encode_state(np.zeros(38)))
            thread = threading.Thread(target=answer, daemon=True)
            thread.start()
            counted = _CountingSocket(client_end)
            link = Link(counted, codec, timeout=5.0)
            for _ in range(20):
                link.exchange(command_frame(Command.EMPTY))
            thread.join(5.0)
            assert counted.timeouts_set == 1
            assert client_end.gettimeout() == 5.0


@pytest.mark.parametrize("spin", [0.0, 0.05])
def test_an_exchange_looks_for_its_reply_only_right_after_the_last_and_reads_it_exactly(monkeypatch, spin):
    """With a reply spin an exchange that follows the last reply within the spin looks (select
    without a timeout) for its reply before it blocks on the socket; the first exchange, and one
    after a longer pause (the daemon asleep again), do not. The reply (the second one 200 ms late,
    past the spin) is read whole either way."""
    import libiiwa.link as link_module
    codec, looks, real_select = Codec(), [], link_module.select.select

    def recording(readers, writers, errors, timeout=None):
        looks.append(timeout)
        return real_select(readers, writers, errors, timeout)
    monkeypatch.setattr(link_module.select, "select", recording)
    with socket.create_server((HOST, 0)) as server:
        client_end = socket.create_connection(server.getsockname())
        peer, _ = server.accept()
        with peer, client_end:
            reply = np.arange(38, dtype=float)

            def answer():
                for delay in (0.0, 0.2, 0.0):
                    read_exactly(peer, codec.command_size)
                    time.sleep(delay)
                    peer.sendall(codec.encode_state(reply))
            thread = threading.Thread(target=answer, daemon=True)
            thread.start()
            link = Link(client_end, codec, timeout=5.0)
            link.reply_spin = spin
            looked = []
            for pause in (0.0, 0.0, 0.3):        # the first exchange, one right after, one after a pause
                time.sleep(pause)
                before = len(looks)
                assert np.array_equal(link.exchange(command_frame(Command.EMPTY)),
                                      codec.decode_state(codec.encode_state(reply)))
                looked.append(len(looks) > before)
            thread.join(5.0)
    assert looked == ([False, True, False] if spin else [False, False, False])
    assert all(timeout == 0 for timeout in looks)


def test_looking_rests_after_looks_in_vain_longer_each_time_and_starts_afresh_after_a_find():
    """Looking (the client's rule): MISSES looks in a row that find nothing make it rest for
    FIRST_REST frames, the next time twice as long, up to MAX_REST; a look that finds starts afresh."""
    from itertools import groupby
    from libiiwa.link import Looking

    def pattern(looking, frames, finds=False):
        looked = []
        for _ in range(frames):
            wanted = looking.wanted()
            looked.append(wanted)
            if wanted:
                looking.found(finds)
        return [(k, len(list(g))) for k, g in groupby(looked)]

    looking = Looking()
    runs = pattern(looking, 40_000)              # a peer that never answers while one looks
    assert all(n == Looking.MISSES for k, n in runs if k)
    rests = [n for k, n in runs if not k][:-1]   # (the last rest is cut off)
    doubling = [min(Looking.FIRST_REST * 2 ** i, Looking.MAX_REST) for i in range(len(rests))]
    assert rests == doubling and rests[-1] == Looking.MAX_REST
    assert pattern(Looking(), 1000, finds=True) == [(True, 1000)]   # looks that find never rest
    looking = Looking()                          # two rests (16, 32 frames), then a look that finds
    pattern(looking, 2 * Looking.MISSES + 3 * Looking.FIRST_REST)
    assert looking.wanted()
    looking.found(True)
    assert pattern(looking, Looking.MISSES + Looking.FIRST_REST + 1)[:2] == \
        [(True, Looking.MISSES), (False, Looking.FIRST_REST)]   # the first rest again, not 64


def test_a_client_whose_looks_find_nothing_stops_looking_for_a_while():
    """A peer that answers only after the client's look has ended (as one sharing the client's
    one CPU does): after Looking.MISSES such exchanges the link stops looking for a while, and the
    replies are read whole throughout. LibIiwa.reply_spin is bounded."""
    import libiiwa.link as link_module
    codec = Codec()
    with socket.create_server((HOST, 0)) as server:
        client_end = socket.create_connection(server.getsockname())
        peer, _ = server.accept()
        with peer, client_end:
            exchanges = link_module.Looking.MISSES + 6

            def answer():
                for _ in range(exchanges):
                    read_exactly(peer, codec.command_size)
                    time.sleep(0.03)             # past the client's 20 ms look
                    peer.sendall(codec.encode_state(np.zeros(38)))
            thread = threading.Thread(target=answer, daemon=True)
            thread.start()
            link = Link(client_end, codec, timeout=5.0)
            link.reply_spin = 0.1                # the window in which an exchange follows the last reply
            looks = []
            real = link_module._await_readable

            def counted(sock, spin):
                looks.append(spin)
                return real(sock, 0.02)
            link_module._await_readable, saved = counted, real
            try:
                for _ in range(exchanges):
                    assert link.exchange(command_frame(Command.EMPTY)).shape == (38,)
            finally:
                link_module._await_readable = saved
            thread.join(5.0)
    # the first exchange follows no reply; then MISSES looks in vain, then a rest
    assert len(looks) == link_module.Looking.MISSES
    client = LibIiwa(run_without_communication=True)
    assert client.reply_spin == 0.0
    client.reply_spin = 0.001           # no socket: nothing to look on, accepted
    for bad in (-1e-6, math.nan, 1.0):
        with pytest.raises(ValueError, match="reply_spin"):
            client.reply_spin = bad


def test_timeout_counts_the_whole_reply_not_each_piece():
    """A peer trickling bytes slower than the deadline allows still times out."""
    a, b = socket.socketpair()
    with a, b:
        deadline_reached = threading.Event()

        def trickle():
            for _ in range(200):
                if deadline_reached.wait(0.01):
                    return
                try:
                    b.sendall(b"\0")
                except OSError:
                    return

        thread = threading.Thread(target=trickle, daemon=True)
        thread.start()
        with pytest.raises(LinkTimeout, match="of 152 bytes"):
            read_exactly(a, 152, time.monotonic() + 0.1)
        deadline_reached.set()
        thread.join(5.0)


def test_shutdown_is_idempotent_and_later_calls_raise_link_closed(wire):
    client, peer = wire()
    client.command_stop()
    client.shutdown()
    client.shutdown()
    assert peer.eof.wait(5.0)
    with pytest.raises(LinkClosed):
        client.command_stop()
    with pytest.raises(LinkClosed):
        client.state()


def test_context_manager_closes(make_peer):
    peer = make_peer().listen()
    with LibIiwa.connect(HOST, peer.port, timeout=5.0) as client:
        client.command_stop()
    assert peer.eof.wait(5.0)


# -- concurrency -------------------------------------------------------------------------------------

def test_two_threads_on_one_link_always_get_their_own_reply(wire):
    client, peer = wire(respond=lambda command, i: {"joint_position": command[1:8]})
    link = client._link
    failures = []

    def hammer(thread_id):
        for k in range(500):
            values = [thread_id, k, k * 0.5, -k, thread_id * 1000 + k, 0.25, -0.75]
            state = link.exchange(command_frame(Command.JOINT_POSITION, *values))
            if state[1:8].tolist() != values:
                failures.append((thread_id, k, state[1:8].tolist()))

    threads = [threading.Thread(target=hammer, args=(t,), daemon=True) for t in (1, 2)]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join(30.0)
    assert not any(t.is_alive() for t in threads)
    assert failures == []
    assert len(peer.commands) == 1000


def test_two_threads_on_one_client_get_their_own_reply(wire):
    """Public API: the peer's status depends on the command's arguments, so a reply delivered to the
    wrong caller shows up as a wrong boolean (strict=False returns the status)."""

    def respond(command, i):
        if int(command[0]) == Command.JOINT_POSITION:        # thread A: status from k = q1 × 1000
            return {"status": float(round(command[1] * 1000) % 2 == 0)}
        return {"status": float(round(command[1]) % 3 != 0)}  # thread B: 221 with translational x = k

    client, peer = wire(client_options={"strict": False}, respond=respond)
    failures = []

    def joints():
        for k in range(500):
            if client.command_joint_position([k / 1000, 0, 0, 0, 0, 0, 0]) is not (k % 2 == 0):
                failures.append(("A", k))

    def stiffness():
        for k in range(500):
            if client.set_cartesian_stiffness([k, 0, 0]) is not (k % 3 != 0):
                failures.append(("B", k))

    threads = [threading.Thread(target=f, daemon=True) for f in (joints, stiffness)]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join(30.0)
    assert not any(t.is_alive() for t in threads)
    assert failures == []
    assert sorted(peer.codes()) == [102] * 500 + [221] * 500


# -- roles -------------------------------------------------------------------------------------------

@pytest.mark.parametrize("double", [False, True], ids=["float32", "float64"])
def test_listening_client_with_a_cabinet_that_connects(make_peer, double):
    port = free_port()
    peer = make_peer(double_precision=double, respond=echo_joints).connect_to(port)
    client = LibIiwa(HOST, port, double_precision=double, accept_timeout=10.0, timeout=5.0)
    try:
        assert client.role == "listen"
        assert client.command_joint_position(JOINTS) is True
        assert client.state(refresh=False).joint_position == pytest.approx(JOINTS, abs=1e-6)
        assert peer.codes() == [102]
        # the client accepted one connection and stopped listening
        with pytest.raises(OSError):
            socket.create_connection((HOST, port), timeout=1.0).close()
    finally:
        client.shutdown()
    assert peer.eof.wait(5.0)


def test_listen_classmethod(make_peer):
    port = free_port()
    peer = make_peer().connect_to(port)
    with LibIiwa.listen(HOST, port, accept_timeout=10.0, timeout=5.0) as client:
        assert client.command_stop() is True
    assert peer.codes() == [101]


def test_connecting_client_with_a_listening_daemon(make_peer):
    peer = make_peer(respond=echo_joints).listen()
    with LibIiwa.connect(HOST, peer.port, timeout=5.0) as client:
        assert client.role == "connect"
        assert client.command_joint_position(JOINTS) is True
        assert client._link.peer == (HOST, peer.port)
    assert peer.codes() == [102]


def test_connect_to_nobody_times_out():
    with pytest.raises(LinkTimeout, match="could not connect"):
        LibIiwa.connect(HOST, free_port(), connect_timeout=0.3)


def test_listen_without_a_cabinet_times_out():
    with pytest.raises(LinkTimeout, match="no cabinet connected"):
        LibIiwa(HOST, free_port(), accept_timeout=0.2)


def test_bad_role_is_refused():
    with pytest.raises(ValueError, match="role"):
        LibIiwa(HOST, 1, role="both")


# -- allow-list --------------------------------------------------------------------------------------

def test_a_peer_not_on_the_allow_list_is_refused_and_the_client_keeps_waiting(make_peer):
    port = free_port()
    peer = make_peer().connect_to(port)
    thread, outcome = run_in_thread(
        lambda: LibIiwa(HOST, port, allowed_peers=["10.0.0.0/8"], accept_timeout=1.0, timeout=5.0))
    assert peer.connected.wait(5.0)             # the TCP connection itself got through...
    assert peer.eof.wait(5.0)                   # ...and was closed by the client without a word
    assert peer.commands == []
    thread.join(10.0)
    assert not thread.is_alive()
    assert isinstance(outcome.get("error"), LinkTimeout), outcome   # still waiting until accept_timeout


@pytest.mark.parametrize("allowed", [["127.0.0.1"], ["127.0.0.0/8"], ["10.0.0.0/8", "127.0.0.1/32"]])
def test_a_peer_on_the_allow_list_is_accepted(make_peer, allowed):
    port = free_port()
    peer = make_peer().connect_to(port)
    with LibIiwa(HOST, port, allowed_peers=allowed, accept_timeout=10.0, timeout=5.0) as client:
        assert client.command_stop() is True
    assert peer.codes() == [101]


def test_peer_filter():
    assert PeerFilter().allows("192.0.2.1") and not PeerFilter()
    only = PeerFilter(["127.0.0.1", "10.0.0.0/8", "fd00::/8"])
    assert only.allows("127.0.0.1") and only.allows("10.1.2.3") and only.allows("fd00::1")
    assert only.allows("::ffff:127.0.0.1")            # IPv4-mapped IPv6 is the IPv4 address
    assert not only.allows("127.0.0.2") and not only.allows("192.168.0.1") and not only.allows("::1")
    with pytest.raises(ValueError):
        PeerFilter(["not an address"])


# -- precision, socket options, closing from another thread -------------------------------------------

def test_double_precision_end_to_end(make_peer):
    exact = [0.1, 1 / 3, -math.pi / 7, 0.123456789012345, 1e-9 + 0.5, -2 / 3, math.e / 10]
    reply = np.zeros(38)
    reply[0], reply[34] = 1.0, Error.NO_ERROR
    reply[1:8] = [v / 3 for v in exact]
    reply[22:25] = [650.000000123, -0.1, 1234.5678901234]
    peer = make_peer(double_precision=True, respond=lambda c, i: reply).listen()
    with LibIiwa.connect(HOST, peer.port, double_precision=True, timeout=5.0) as client:
        assert client.command_joint_position(exact) is True
        state = client.state(refresh=False)
    assert peer.frame_sizes == [64]
    assert peer.commands[0][1:8].tolist() == exact                      # every bit of every double
    assert state.joint_position.tolist() == [v / 3 for v in exact]
    assert state.tcp_position.tolist() == (reply[22:25] / 1000.0).tolist()
    # the same values in float32 would not survive
    assert Codec(False).decode_command(Codec(False).encode_command([0, *exact]))[1:].tolist() != exact


def test_default_precision_is_float32_frames(wire):
    client, peer = wire()
    client.command_stop()
    assert peer.frame_sizes == [32] and client.codec.state_size == 152


@pytest.mark.parametrize("role", ["listen", "connect"])
def test_tcp_nodelay_is_set(make_peer, role):
    if role == "connect":
        peer = make_peer().listen()
        client = LibIiwa.connect(HOST, peer.port, timeout=5.0)
    else:
        port = free_port()
        peer = make_peer().connect_to(port)
        client = LibIiwa(HOST, port, accept_timeout=10.0, timeout=5.0)
    with client:
        assert client._link._sock.getsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY) != 0


def test_close_from_another_thread_unblocks_a_waiting_request(wire):
    # a synchronous motion may take minutes: the request has no timeout and the peer never answers
    client, peer = wire(client_options={"timeout": None}, silent=True)
    thread, outcome = run_in_thread(lambda: client.command_joint_position(JOINTS))
    assert peer.wait_for_commands(1)
    assert thread.is_alive()
    client.shutdown()
    thread.join(10.0)
    assert not thread.is_alive(), "shutdown() did not unblock the waiting request"
    assert isinstance(outcome.get("error"), LinkError)
    assert "closed while waiting" in str(outcome["error"])
    with pytest.raises(LinkClosed):
        client.command_stop()


def test_link_close_from_another_thread_unblocks_exchange(make_peer):
    peer = make_peer(silent=True).listen()
    link = Link.connect(HOST, peer.port, Codec(False), timeout=None)
    thread, outcome = run_in_thread(lambda: link.exchange(command_frame(Command.STOP)))
    assert peer.wait_for_commands(1)
    link.close()
    thread.join(10.0)
    assert not thread.is_alive() and isinstance(outcome.get("error"), LinkClosed)
    assert "closed while waiting" in str(outcome["error"])      # not blamed on the peer
    assert link.closed
    with pytest.raises(LinkClosed, match="closed by the user"):
        link.exchange(command_frame(Command.STOP))


def test_last_round_trip_is_measured(wire):
    client, _ = wire()
    assert math.isnan(client.last_round_trip)
    client.command_stop()
    assert client.last_round_trip > 0


# ------------------------------------------------------------------------------ in-process links

@pytest.mark.parametrize("double", [False, True])
def test_a_call_link_carries_the_wire_frames_in_the_calling_thread(double):
    from libiiwa.link import CallLink

    codec = Codec(double)
    seen = []

    def answer(frame: bytes) -> bytes:
        seen.append((frame, threading.current_thread()))
        reply = np.zeros(38)
        reply[0] = 1.0                     # status: accepted
        reply[1:8] = codec.decode_command(frame)[1:8]
        return codec.encode_state(reply)

    closed = []
    iiwa = LibIiwa.over(CallLink(answer, codec, on_close=lambda: closed.append(True)))
    assert iiwa.codec.double_precision is double
    assert iiwa.command_joint_position([0.1, 0.2, 0.3, -0.4, 0.5, 0.6, 0.7])
    frame, thread = seen[-1]
    assert frame == codec.encode_command(command_frame(Command.JOINT_POSITION, 0.1, 0.2, 0.3, -0.4, 0.5, 0.6, 0.7))
    assert thread is threading.current_thread()
    np.testing.assert_allclose(iiwa.state(refresh=False).joint_position, [0.1, 0.2, 0.3, -0.4, 0.5, 0.6, 0.7], atol=1e-6)
    iiwa.shutdown()
    assert closed == [True]
    with pytest.raises(LinkClosed, match="shut down"):
        iiwa.state()


def test_a_call_link_whose_peer_answers_a_wrong_size_is_closed():
    from libiiwa.link import CallLink

    codec = Codec(False)
    iiwa = LibIiwa.over(CallLink(lambda frame: b"\0" * 10, codec))
    with pytest.raises(LinkClosed, match="10 bytes"):
        iiwa.state()
    with pytest.raises(LinkClosed):
        iiwa.state()
