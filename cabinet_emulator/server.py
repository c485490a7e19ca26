"""Transport of the emulated cabinet: exact framing, one peer at a time, listen or connect.

The server never knows what a command means: it reads exactly one command frame, hands the decoded
values to the cabinet, and sends back the state frame the cabinet returns. Like the real
application it waits as long as it takes for the next command (there is no watchdog), and when the
peer goes away it stops the arm and serves the next peer with fresh settings.

It is one thread, an event loop that keeps the cabinet's time too: it waits on its sockets until
the next control tick is due, runs the ticks, and waits again. A command that arrives is read and
answered by the thread that was waiting for it, so a poll costs what a loopback echo costs plus
the cabinet's few microseconds, with no hand-off between threads (on a VM, waking a thread on the
other vCPU costs tens of microseconds each way). A synchronous motion's reply is sent when the ticks
have run it to its end; meanwhile the loop reads no command (as the cabinet), but notices a peer
that leaves and refuses any other that connects.
"""

from __future__ import annotations

import atexit
import errno
import logging
import math
import select
import socket
import threading
import time
import weakref
from typing import Iterable, Optional, Tuple

from libiiwa.link import CallLink, PeerFilter, listening_socket
from libiiwa.protocol import Codec

__all__ = ["CabinetServer"]

log = logging.getLogger("cabinet_emulator.server")

#: The connect role gives up a dial after this long [s] and tries again.
DIAL_TIMEOUT = 2.0
#: Command frames read at once: a peer that sends frames back to back gets them answered back to
#: back, not one per batch of ticks.
READ_AHEAD = 16


#: Servers serving in a thread of their own (start()); their threads hold them while they run.
_SERVING_IN_THREADS: "weakref.WeakSet[CabinetServer]" = weakref.WeakSet()


@atexit.register
def _stop_threads_at_exit() -> None:
    """An in-process emulator left running when the interpreter exits is stopped here. Its loop
    thread is a daemon thread, which Python would freeze mid-loop: whatever it holds would never be
    freed, and the extension modules would report those objects as leaked."""
    for server in list(_SERVING_IN_THREADS):
        server.stop()


def _peer_gone(sock: socket.socket) -> bool:
    """True once the peer has closed its end (checked without consuming any command bytes or waiting)."""
    try:
        return sock.recv(1, socket.MSG_PEEK | socket.MSG_DONTWAIT) == b""
    except (BlockingIOError, InterruptedError):
        return False
    except (OSError, ValueError):   # ValueError: the socket was closed here, fd −1
        return True


class _InlinePeer:
    """Stands for an in-process peer where the server keeps its peer's socket: dropping it (the
    server stops) closes the peer's link, as closing a socket ends a TCP peer's."""

    link: Optional[CallLink] = None

    def shutdown(self, how) -> None:
        pass

    def close(self) -> None:
        if self.link is not None:
            self.link.close("the emulator stopped serving")


class CabinetServer:
    """Serves a Cabinet over TCP.

    Listen role (default): bind ``host:port`` (127.0.0.1 unless told otherwise) and serve one
    peer at a time; a second peer that connects meanwhile is closed at once. Connect role
    (``connect=(host, port)``): dial a listening workstation like the real cabinet does, retrying
    until it is there and again after it goes away.

    ``start()`` runs the loop in a thread of its own (an in-process emulator), ``serve_forever()``
    in the calling one (the daemon) until ``stop()``, which any thread or a signal handler may call.
    """

    def __init__(self, cabinet, codec: Codec, host: str = "127.0.0.1", port: int = 12225,
                 connect: Optional[Tuple[str, int]] = None, allowed_peers: Optional[Iterable[str]] = None,
                 retry_interval: float = 0.2, spin: float = 0.0) -> None:
        self.cabinet = cabinet
        #: After answering a frame, how long [s] the loop looks for the next one without sleeping
        #: (up to the next tick): a peer that exchanges back to back then finds it awake. On a VM
        #: that halts an idle vCPU, waking the loop costs more than a poll's work (see
        #: benchmarks/README.md); the daemon spins, an in-process server (a thread of the user's
        #: process, sharing its GIL) does not.
        self.spin = float(spin)
        if not (math.isfinite(self.spin) and self.spin >= 0):
            raise ValueError(f"spin must be a time ≥ 0 s, got {spin!r}")
        self._spin_until = 0.0
        self.codec = codec
        self.host, self.port = host, port
        self.connect_to = connect
        self.peers = PeerFilter(allowed_peers)
        self.retry_interval = retry_interval
        self._listener: Optional[socket.socket] = None
        #: The peer being served: its socket, an in-process peer, or None.
        self._peer = None
        self._peer_lock = threading.Lock()   # the loop and an in-process peer's thread claim the slot
        self._stopping = threading.Event()
        self._wake_up: Optional[Tuple[socket.socket, socket.socket]] = None   # stop() writes to [1]
        self._thread: Optional[threading.Thread] = None
        self._serving = threading.Event()    # the loop runs (in _thread or a serve_forever caller)
        self.sessions = 0          # peers served so far
        self.frames = 0            # command frames answered
        # The socket peer's session (touched by the loop thread only):
        self._address = None
        self._received = b""       # command bytes read but not answered yet (see _serve_received)
        self._unsent = b""         # the part of a reply the socket did not take yet
        self._owed = False         # a synchronous motion's reply is owed
        self._held = False         # owed, with bytes waiting: do not select on the peer until answered
        # The connect role's dial:
        self._readers: list = []       # what the loop selects on (see _rewatch)
        self._writers: list = []
        self._dialing: Optional[socket.socket] = None
        self._dial_deadline = 0.0
        self._redial_at = 0.0

    # -- life cycle -----------------------------------------------------------------------------

    def bind(self) -> Tuple[str, int]:
        """Listen role: bind now (so the port is known before serving); returns the address."""
        if self.connect_to is None and self._listener is None:
            listener = listening_socket(self.host, self.port, backlog=4)
            listener.setblocking(False)
            self._listener = listener
            self.port = listener.getsockname()[1]
            log.info("cabinet emulator listening on %s:%d", self.host, self.port)
        return self.host, self.port

    @property
    def address(self) -> Tuple[str, int]:
        return self.host, self.port

    def _prepare(self) -> None:
        self.bind()
        if self._wake_up is None:
            self._wake_up = socket.socketpair()
            for end in self._wake_up:
                end.setblocking(False)
        self._serving.set()

    def start(self) -> None:
        """Serve in a thread of its own."""
        self._prepare()
        self._thread = threading.Thread(target=self._loop, name="cabinet-server", daemon=True)
        self._thread.start()
        _SERVING_IN_THREADS.add(self)

    def serve_forever(self) -> None:
        """Serve in the calling thread until stop()."""
        self._prepare()
        self._loop()

    def stop(self) -> None:
        self._stopping.set()
        if self._serving.is_set():
            try:
                self._wake_up[1].send(b"\0")
            except OSError:
                pass      # the loop is already winding up, or its wake-up buffer is full anyway
            thread = self._thread
            if thread is not None and thread is not threading.current_thread():
                thread.join(timeout=5.0)
            # Called in the loop's own thread (a signal handler of serve_forever): it ends itself.
        else:
            self._close_all()

    # -- the loop -------------------------------------------------------------------------------

    def _loop(self) -> None:
        keep_time, wake_up, select_ = self.cabinet.keep_time, self._wake_up[0], select.select
        self._rewatch()
        try:
            while not self._stopping.is_set():
                wait = keep_time()
                if self._owed:
                    reply = self.cabinet.owed_reply()
                    if reply is not None:
                        self._owed = self._held = False
                        self._rewatch()
                        self._answer(reply)
                        self._serve_received()     # commands that came during the motion
                if self.connect_to is not None:
                    wait = self._dial(wait)
                peer = self._peer
                if self._spin_until and (wait is None or wait > 0):
                    if time.perf_counter() < self._spin_until:
                        wait = 0.0          # look, do not sleep
                    else:
                        self._spin_until = 0.0
                try:
                    readable, writable, _ = select_(self._readers, self._writers, (), wait)
                except (OSError, ValueError) as error:   # a socket closed under it: look again
                    log.debug("select: %s", error)
                    self._rewatch()
                    continue
                for sock in readable:          # the peer first: it may have left
                    if sock is peer and peer is self._peer:
                        self._read(peer)
                    elif sock is self._listener:
                        self._accept()
                    elif sock is wake_up:
                        try:
                            wake_up.recv(64)
                        except OSError:
                            pass
                for sock in writable:
                    if sock is peer and peer is self._peer:
                        self._flush()
                    elif sock is self._dialing:
                        self._dialed()
        finally:
            self._close_all()
            self._serving.clear()

    def _rewatch(self) -> None:
        """The sockets the loop waits on, after a change of what it waits for. While a reply is
        owed its peer is watched only to notice it leaving; while bytes of a reply wait to go out,
        only for room to send them."""
        readers, writers = [], []
        peer = self._peer
        if isinstance(peer, socket.socket):
            if self._unsent:
                writers.append(peer)
            elif not self._held:
                readers.append(peer)
        readers.append(self._wake_up[0])
        if self._listener is not None:
            readers.append(self._listener)
        if self._dialing is not None:
            writers.append(self._dialing)
        self._readers, self._writers = readers, writers

    def _close_all(self) -> None:
        if self._listener is not None:
            self._listener.close()
        if self._dialing is not None:
            self._dialing.close()
            self._dialing = None
        if isinstance(self._peer, socket.socket):
            self._end_session("the emulator stopped serving")
        else:
            self._drop_peer()      # an in-process peer's link closes
        if self._wake_up is not None:
            for end in self._wake_up:
                end.close()

    # -- roles ----------------------------------------------------------------------------------

    def _accept(self) -> None:
        try:
            sock, address = self._listener.accept()
        except OSError:            # gone from the queue meanwhile, or the listener was closed
            return
        if not self.peers.allows(address[0]):
            log.warning("refused %s: not on the allow-list", address[0])
            sock.close()
            return
        # A peer that has closed its end is not being served any more: a workstation that
        # reconnects at once is served, not refused.
        if isinstance(self._peer, socket.socket) and _peer_gone(self._peer):
            self._end_session("peer closed the connection")
        if not self._claim(sock):
            log.warning("refused %s:%d: a peer is already being served", *address[:2])
            sock.close()
            return
        self._begin_session(sock, address)

    def _dial(self, wait: Optional[float]) -> Optional[float]:
        """Connect role: start a dial when one is due; returns ``wait`` shortened to the dial's next event."""
        if self.connect_to is None or self._peer is not None:
            return wait
        now = time.monotonic()
        if self._dialing is None and now >= self._redial_at:
            host, port = self.connect_to
            try:
                family, kind, proto, _, address = socket.getaddrinfo(host, port, type=socket.SOCK_STREAM)[0]
                sock = socket.socket(family, kind, proto)
            except OSError as error:
                log.debug("cannot dial %s:%d: %s", host, port, error)
                self._redial_at = now + self.retry_interval
            else:
                sock.setblocking(False)
                result = sock.connect_ex(address)
                if result in (0, errno.EINPROGRESS, errno.EWOULDBLOCK, errno.EALREADY):
                    self._dialing, self._dial_deadline = sock, now + DIAL_TIMEOUT
                    self._rewatch()
                else:
                    sock.close()
                    self._redial_at = now + self.retry_interval
        if self._dialing is not None and now >= self._dial_deadline:
            self._dialing.close()
            self._dialing, self._redial_at = None, now     # as a blocking dial's timeout: at once
            self._rewatch()
        due = self._dial_deadline if self._dialing is not None else self._redial_at
        left = max(0.0, due - now)
        return left if wait is None else min(wait, left)

    def _dialed(self) -> None:
        sock, self._dialing = self._dialing, None
        self._rewatch()
        error = sock.getsockopt(socket.SOL_SOCKET, socket.SO_ERROR)
        if error or not self._claim(sock):
            sock.close()
            self._redial_at = time.monotonic() + self.retry_interval
            return
        log.info("connected to the workstation at %s:%d", *self.connect_to)
        self._begin_session(sock, self.connect_to)

    # -- a peer in this process ----------------------------------------------------------------

    def inline_peer(self) -> CallLink:
        """A peer in this process, served in the caller's own thread (CallLink): a session like a
        TCP peer's (fresh settings; one peer at a time, so TCP peers are refused meanwhile; closing
        it stops the arm), without sockets or thread hand-offs. For a host on the manual clock."""
        peer = _InlinePeer()
        if not self._claim(peer):
            raise RuntimeError("another peer is being served: one peer at a time")
        self.sessions += 1
        self.cabinet.new_session()
        codec, cabinet = self.codec, self.cabinet

        def answer(frame: bytes) -> bytes:
            state = cabinet.handle(codec.decode_command(frame))
            self.frames += 1
            return codec.encode_state(state)

        def ended() -> None:
            cabinet.peer_lost()
            self._drop_peer(peer)
            log.info("in-process session ended")

        peer.link = CallLink(answer, codec, on_close=ended)
        return peer.link

    # -- one peer -------------------------------------------------------------------------------

    def _claim(self, peer) -> bool:
        """Make ``peer`` the served peer unless another one is being served."""
        with self._peer_lock:
            if self._peer is not None:
                return False
            self._peer = peer
            return True

    def _begin_session(self, sock: socket.socket, address) -> None:
        self.sessions += 1
        self.cabinet.new_session()
        self._address = address
        self._received, self._unsent, self._owed, self._held = b"", b"", False, False
        try:
            sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            sock.setblocking(False)
        except OSError as error:
            self._end_session(f"connection failed: {error}")
            return
        self._rewatch()
        log.info("serving %s:%d", *address[:2])

    def _read(self, sock: socket.socket) -> None:
        if self._owed:
            # A synchronous motion runs: read nothing (the cabinet does not), only notice a peer
            # that leaves; bytes that wait are read after the reply.
            if _peer_gone(sock):
                self._end_session("peer closed the connection")
            else:
                self._held = True
                self._rewatch()
            return
        size = self.codec.command_size
        try:
            chunk = sock.recv(READ_AHEAD * size)
        except (BlockingIOError, InterruptedError):
            return
        except OSError as error:
            self._end_session(f"connection failed: {error}")
            return
        if not chunk:
            where = f"mid-frame, after {len(self._received)} of {size} bytes" if self._received else "between frames"
            self._end_session(f"peer closed the connection {where}")
            return
        self._received = self._received + chunk if self._received else chunk
        self._serve_received()

    def _serve_received(self) -> None:
        """Answer the whole command frames read so far, in order, until one owes its reply to a
        synchronous motion or a reply cannot be sent whole (the rest waits for that)."""
        size = self.codec.command_size
        while len(self._received) >= size and not self._owed and not self._unsent \
                and isinstance(self._peer, socket.socket):
            frame = self._received
            if len(frame) == size:
                self._received = b""
            else:
                frame, self._received = frame[:size], frame[size:]
            state = self.cabinet.begin(self.codec.decode_command(frame))
            if state is None:
                self._owed = True        # the cabinet answers when the motion has ended
            else:
                self._answer(state)

    def _answer(self, state) -> None:
        reply = self.codec.encode_state(state)
        self.frames += 1
        if self.spin:
            self._spin_until = time.perf_counter() + self.spin
        try:
            sent = self._peer.send(reply)
        except (BlockingIOError, InterruptedError):
            sent = 0
        except OSError as error:
            self._end_session(f"connection failed: {error}")
            return
        if sent < len(reply):
            # A peer that does not read its replies gets no more (nor is any more of its
            # commands read) until it does, so no buffer grows.
            self._unsent = reply[sent:]
            self._rewatch()

    def _flush(self) -> None:
        """Send what is left of a reply."""
        try:
            sent = self._peer.send(self._unsent)
        except (BlockingIOError, InterruptedError):
            return
        except OSError as error:
            self._end_session(f"connection failed: {error}")
            return
        self._unsent = self._unsent[sent:]
        if not self._unsent:
            self._rewatch()
            self._serve_received()

    def _end_session(self, reason: str) -> None:
        sock, address = self._peer, self._address
        self._received, self._unsent, self._owed, self._held = b"", b"", False, False
        self.cabinet.peer_lost()
        self._drop_peer(sock)
        self._rewatch()
        if self.connect_to is not None:
            self._redial_at = time.monotonic()      # the workstation may be back at once
        if address is not None:
            log.info("session with %s:%d ended: %s", address[0], address[1], reason)

    def _drop_peer(self, sock=None) -> None:
        with self._peer_lock:
            peer = self._peer
            if peer is None or (sock is not None and peer is not sock):
                if sock is not None:
                    sock.close()
                return
            self._peer = None
        try:
            peer.shutdown(socket.SHUT_RDWR)
        except OSError:
            pass
        peer.close()
