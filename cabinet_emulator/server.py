"""Transport of the emulated cabinet: exact framing, one peer at a time, listen or connect.

The server never knows what a command means: it reads exactly one command frame, hands the decoded
values to the cabinet, and sends back the state frame the cabinet returns. Like the real
application it waits as long as it takes for the next command (there is no watchdog), and when the
peer goes away it stops the arm and serves the next peer with fresh settings.
"""

from __future__ import annotations

import logging
import select
import socket
import threading
from typing import Iterable, Optional, Tuple

from libiiwa.errors import LinkError
from libiiwa.link import CallLink, PeerFilter, listening_socket, read_exactly
from libiiwa.protocol import Codec

__all__ = ["CabinetServer"]

log = logging.getLogger("cabinet_emulator.server")


def _peer_gone(sock: socket.socket) -> bool:
    """True once the peer has closed its end (checked without consuming any command bytes)."""
    try:
        readable, _, _ = select.select([sock], [], [], 0)
        if not readable:
            return False
        return sock.recv(1, socket.MSG_PEEK | socket.MSG_DONTWAIT) == b""
    except (BlockingIOError, InterruptedError):
        return False
    except (OSError, ValueError):   # ValueError: the socket was closed here (stop()), fd −1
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
    """

    def __init__(self, cabinet, codec: Codec, host: str = "127.0.0.1", port: int = 12225,
                 connect: Optional[Tuple[str, int]] = None, allowed_peers: Optional[Iterable[str]] = None,
                 retry_interval: float = 0.2) -> None:
        self.cabinet = cabinet
        self.codec = codec
        self.host, self.port = host, port
        self.connect_to = connect
        self.peers = PeerFilter(allowed_peers)
        self.retry_interval = retry_interval
        self._listener: Optional[socket.socket] = None
        self._peer: Optional[socket.socket] = None
        self._peer_lock = threading.Lock()
        self._peer_free = threading.Condition(self._peer_lock)   # notified when the peer is dropped
        self._running = threading.Event()
        self._stopping = threading.Event()   # wakes the connect role's retry wait on stop()
        self._thread: Optional[threading.Thread] = None
        self.sessions = 0          # peers served so far
        self.frames = 0            # command frames answered

    # -- life cycle -----------------------------------------------------------------------------

    def bind(self) -> Tuple[str, int]:
        """Listen role: bind now (so the port is known before serving); returns the address."""
        if self.connect_to is None and self._listener is None:
            listener = listening_socket(self.host, self.port, backlog=4)
            self._listener = listener
            self.port = listener.getsockname()[1]
            log.info("cabinet emulator listening on %s:%d", self.host, self.port)
        return self.host, self.port

    @property
    def address(self) -> Tuple[str, int]:
        return self.host, self.port

    def start(self) -> None:
        self.bind()
        self._running.set()
        target = self._connect_loop if self.connect_to else self._accept_loop
        self._thread = threading.Thread(target=target, name="cabinet-server", daemon=True)
        self._thread.start()

    def serve_forever(self) -> None:
        self.start()
        while self._running.is_set() and self._thread.is_alive():
            self._thread.join(0.2)

    def stop(self) -> None:
        self._running.clear()
        self._stopping.set()
        if self._listener is not None:
            try:
                self._listener.shutdown(socket.SHUT_RDWR)
            except OSError:
                pass
            self._listener.close()
        self._drop_peer()
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join(timeout=5.0)

    # -- roles ----------------------------------------------------------------------------------

    def _accept_loop(self) -> None:
        while self._running.is_set():
            try:
                sock, address = self._listener.accept()
            except OSError:
                break   # the listener was closed by stop()
            if not self.peers.allows(address[0]):
                log.warning("refused %s: not on the allow-list", address[0])
                sock.close()
                continue
            if not self._claim(sock):
                log.warning("refused %s:%d: a peer is already being served", *address[:2])
                sock.close()
                continue
            threading.Thread(target=self._serve, args=(sock, address), name="cabinet-peer", daemon=True).start()

    def _connect_loop(self) -> None:
        host, port = self.connect_to
        while self._running.is_set():
            try:
                sock = socket.create_connection((host, port), timeout=2.0)
            except OSError:
                self._stopping.wait(self.retry_interval)
                continue
            sock.settimeout(None)
            log.info("connected to the workstation at %s:%d", host, port)
            self._serve(sock, (host, port))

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

    def _claim(self, sock: socket.socket, wind_up: float = 2.0) -> bool:
        """Make ``sock`` the served peer unless another one is being served.

        A peer that has already closed its end is not being served any more, only wound up (the
        arm is being stopped): a workstation that reconnects at once waits for that instead of
        being refused.
        """
        with self._peer_free:
            if isinstance(self._peer, socket.socket) and _peer_gone(self._peer):
                self._peer_free.wait_for(lambda: self._peer is None, timeout=wind_up)
            if self._peer is not None:
                return False
            self._peer = sock
            return True

    def _serve(self, sock: socket.socket, address) -> None:
        # The accept loop claims its peer before starting this thread, so peers are served in
        # the order they connected; the connect role claims here.
        if self._peer is not sock and not self._claim(sock):
            sock.close()
            return
        self.sessions += 1
        self.cabinet.new_session()
        log.info("serving %s:%d", *address[:2])
        size = self.codec.command_size
        reason = "peer closed the connection"
        try:
            # Inside the try: stop() may close the socket before this thread first runs.
            sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            def gone():
                return _peer_gone(sock)
            while self._running.is_set():
                command = self.codec.decode_command(read_exactly(sock, size))
                state = self.cabinet.handle(command, abort=gone)
                sock.sendall(self.codec.encode_state(state))
                self.frames += 1
        except LinkError as error:
            reason = str(error)
        except OSError as error:
            reason = f"connection failed: {error}"
        finally:
            self.cabinet.peer_lost()
            self._drop_peer(sock)
            log.info("session with %s:%d ended: %s", address[0], address[1], reason)

    def _drop_peer(self, sock: Optional[socket.socket] = None) -> None:
        with self._peer_lock:
            peer = self._peer
            if peer is None or (sock is not None and peer is not sock):
                if sock is not None:
                    sock.close()
                return
            self._peer = None
            self._peer_free.notify_all()
        try:
            peer.shutdown(socket.SHUT_RDWR)
        except OSError:
            pass
        peer.close()
