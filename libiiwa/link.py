"""Transport: one TCP connection carrying lockstep command → state exchanges.

Either side may listen. The original cabinet application *connects to* a listening workstation, so
the client listens by default; the emulator daemon listens instead, and the client connects to it.
"""

from __future__ import annotations

import ipaddress
import logging
import math
import os
import select
import socket
import threading
import time
from typing import Callable, Iterable, Optional, Sequence

import numpy as np

from .errors import LinkClosed, LinkError, LinkTimeout
from .protocol import Codec

__all__ = ["Link", "CallLink", "Looking", "read_exactly", "PeerFilter", "listening_socket", "spin_allowed"]

log = logging.getLogger("libiiwa.link")


class PeerFilter:
    """An allow-list of peer addresses (single hosts or networks, IPv4 or IPv6). Empty allows all."""

    def __init__(self, allowed: Optional[Iterable[str]] = None) -> None:
        self.networks = tuple(ipaddress.ip_network(str(a), strict=False) for a in (allowed or ()))

    def __bool__(self) -> bool:
        return bool(self.networks)

    def allows(self, address: str) -> bool:
        if not self.networks:
            return True
        ip = ipaddress.ip_address(address.split("%")[0])
        if isinstance(ip, ipaddress.IPv6Address) and ip.ipv4_mapped is not None:
            ip = ip.ipv4_mapped
        return any(ip.version == net.version and ip in net for net in self.networks)


def read_exactly(sock: socket.socket, size: int, deadline: Optional[float] = None) -> bytes:
    """Read exactly ``size`` bytes: TCP may deliver a frame in any number of pieces.

    Raises LinkClosed on end of stream and LinkTimeout when ``deadline`` (a time.monotonic()
    value) passes first.
    """
    # The first read takes what has arrived as it is: mostly the whole frame, with no buffer to
    # assemble it in (on both ends of every round trip).
    first = _read(sock, 0, size, deadline, sock.recv, size)
    if len(first) == size:
        return first
    buffer = bytearray(size)
    view = memoryview(buffer)
    received = len(first)
    view[:received] = first
    while received < size:
        received += _read(sock, received, size, deadline, sock.recv_into, view[received:], size - received)
    return bytes(buffer)


_TIMEOUT_RESOLUTION = 1e-3   # s, of a socket's wait

#: How long [s] an exchange looks for its reply before it sleeps on the socket (Link.reply_spin),
#: when it follows the last reply within as long. A cabinet answers a poll in tens of µs; a process
#: that sleeps that long on a machine whose idle CPUs sleep deeply (VMs that halt an idle vCPU)
#: then waits as long again to be woken. But the daemon, too, looks for the next command only
#: that long after a reply: after a longer pause it sleeps, and a client looking for the reply
#: would only hold the CPU the daemon wakes on (a 1 kHz poll: 130 → 320 µs). Read when a link opens.
REPLY_SPIN = 100e-6


def spin_allowed() -> bool:
    """Whether a process may spin while it waits for its peer at all: with one CPU in the machine
    the spin would take it from the peer that is to answer. (With more, ``Looking`` learns
    whether looking pays: it does not where the peer shares this process's one CPU.)"""
    return (os.cpu_count() or 1) > 1


class Looking:
    """Whether to look for the peer's next frame before sleeping, learnt from the looks so far.
    Looking pays when the frame comes while one looks (the peer runs on another CPU and answers
    quickly); when it keeps not coming (the peer needs this very CPU to answer, or pauses between
    frames) it only burns the CPU: after MISSES looks in a row that found nothing, it rests for a
    number of frames that doubles each time (up to MAX_REST), then tries again; one that found
    its frame starts afresh."""

    MISSES, FIRST_REST, MAX_REST = 4, 16, 4096

    def __init__(self) -> None:
        self._misses, self._rest, self._next_rest = 0, 0, self.FIRST_REST

    def wanted(self) -> bool:
        if self._rest:
            self._rest -= 1
            return False
        return True

    def found(self, hit: bool) -> None:
        if hit:
            self._misses, self._next_rest = 0, self.FIRST_REST
            return
        self._misses += 1
        if self._misses >= self.MISSES:
            self._misses, self._rest = 0, self._next_rest
            self._next_rest = min(2 * self._next_rest, self.MAX_REST)


def _await_readable(sock: socket.socket, spin: float) -> bool:
    """Look (select without a timeout) for bytes on ``sock`` for up to ``spin`` seconds: whether
    they came. A socket select cannot watch (a descriptor beyond FD_SETSIZE, or closed meanwhile)
    is left to the read, which says what is wrong."""
    end = time.perf_counter() + spin
    try:
        while not select.select((sock,), (), (), 0)[0]:
            if time.perf_counter() >= end:
                return False
        return True
    except (OSError, ValueError):
        return False


def _read(sock: socket.socket, received: int, size: int, deadline: Optional[float], read, *arguments):
    """One ``read(*arguments)`` of a frame's bytes within the deadline; nothing read raises LinkClosed."""
    if deadline is not None:
        remaining = deadline - time.monotonic()
        if remaining <= 0:
            raise LinkTimeout(f"timed out after {received} of {size} bytes of a frame")
        # CPython waits on a socket in whole milliseconds, rounded up: a timeout that ends less
        # than one after the deadline keeps it as well as an exact one, and setting one is a
        # system call (so a bounded exchange that reads its reply whole makes none).
        current = sock.gettimeout()
        if current is None or not remaining <= current < remaining + _TIMEOUT_RESOLUTION:
            sock.settimeout(remaining)
    try:
        result = read(*arguments)
    except socket.timeout:
        raise LinkTimeout(f"timed out after {received} of {size} bytes of a frame") from None
    except OSError as error:
        raise LinkClosed(f"connection failed after {received} of {size} bytes: {error}") from error
    if not result:
        where = "between frames" if received == 0 else f"mid-frame, after {received} of {size} bytes"
        raise LinkClosed(f"peer closed the connection {where}")
    return result


def listening_socket(ip: str, port: int, backlog: int = 1) -> socket.socket:
    """A TCP socket bound to ip:port (IPv6 when the address has a colon) and listening."""
    sock = socket.socket(socket.AF_INET6 if ":" in ip else socket.AF_INET, socket.SOCK_STREAM)
    try:
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        sock.bind((ip, port))
        sock.listen(backlog)
    except OSError:
        sock.close()
        raise
    return sock


#: How long the exchange after an interrupted one waits for the reply still owed, when no timeout
#: bounds the link [s]: a synchronous motion's reply comes only when the motion has ended.
PENDING_REPLY_TIMEOUT = 60.0


def _tune(sock: socket.socket) -> None:
    # Frames are tiny and strictly request/response: Nagle plus delayed ACK would add ~40 ms.
    sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)


class Link:
    """A connected socket with exact framing, a lock per exchange, and timeouts.

    After any transport failure the link is closed for good: a late or partial reply could
    otherwise be mistaken for the answer to the next request. An exchange interrupted after its
    command went out (a KeyboardInterrupt from Ctrl-C during a synchronous motion) leaves its
    reply owed: the next exchange reads and drops it before sending, waiting at most its timeout
    (PENDING_REPLY_TIMEOUT without one), and closes the link if it does not come whole in time.
    """

    def __init__(self, sock: socket.socket, codec: Codec, timeout: Optional[float] = None,
                 peer: Optional[Sequence] = None) -> None:
        _tune(sock)
        self._sock: Optional[socket.socket] = sock
        self.codec = codec
        self.timeout = timeout
        self.peer = tuple(peer) if peer else None
        self._lock = threading.Lock()
        self._closed_reason: Optional[str] = None
        self._close_requested: Optional[str] = None   # set by close() before it wakes a waiting exchange
        self._reply_owed = False     # an interrupted exchange's reply may still be on its way
        #: How long [s] an exchange looks for its reply before sleeping, when it follows the last
        #: reply within as long (REPLY_SPIN; 0 where spinning is not allowed); a plain attribute,
        #: 0 turns it off.
        self.reply_spin = REPLY_SPIN if spin_allowed() else 0.0
        self._replied = -math.inf       # when the last reply came (time.perf_counter())
        self._looking = Looking()

    # -- opening ------------------------------------------------------------------------------

    @classmethod
    def listen(cls, ip: str, port: int, codec: Codec, *, allowed_peers: Optional[Iterable[str]] = None,
               accept_timeout: Optional[float] = None, timeout: Optional[float] = None) -> "Link":
        """Bind, wait for one peer (skipping any not on the allow-list), and stop listening."""
        peers = PeerFilter(allowed_peers)
        server = listening_socket(ip, port)
        try:
            deadline = None if accept_timeout is None else time.monotonic() + accept_timeout
            log.info("waiting for the cabinet on %s:%d", ip, port)
            while True:
                if deadline is not None:
                    remaining = deadline - time.monotonic()
                    if remaining <= 0:
                        raise LinkTimeout(f"no cabinet connected to {ip}:{port} within {accept_timeout} s")
                    server.settimeout(remaining)
                try:
                    sock, address = server.accept()
                except socket.timeout:
                    continue
                if peers.allows(address[0]):
                    log.info("cabinet connected from %s:%d", address[0], address[1])
                    return cls(sock, codec, timeout, address)
                log.warning("refused a connection from %s: not on the allow-list", address[0])
                sock.close()
        finally:
            server.close()

    @classmethod
    def connect(cls, host: str, port: int, codec: Codec, *, connect_timeout: Optional[float] = 10.0,
                timeout: Optional[float] = None, retry_interval: float = 0.1) -> "Link":
        """Dial a listening peer, retrying until ``connect_timeout`` (None: forever)."""
        deadline = None if connect_timeout is None else time.monotonic() + connect_timeout
        while True:
            remaining = None if deadline is None else max(0.05, deadline - time.monotonic())
            try:
                sock = socket.create_connection((host, port), timeout=remaining)
                sock.settimeout(None)
                return cls(sock, codec, timeout, sock.getpeername())
            except OSError as error:
                if deadline is not None and time.monotonic() >= deadline:
                    raise LinkTimeout(f"could not connect to {host}:{port} within {connect_timeout} s: "
                                      f"{error}") from error
                time.sleep(retry_interval)

    # -- exchanging ---------------------------------------------------------------------------

    @property
    def closed(self) -> bool:
        return self._sock is None

    def exchange(self, command: np.ndarray, timeout: Optional[float] = ...) -> np.ndarray:
        """Send one command frame and return the decoded state frame that answers it."""
        frame = self.codec.encode_command(command)
        limit = self.timeout if timeout is ... else timeout
        with self._lock:
            sock = self._sock
            if sock is None:
                raise LinkClosed(f"the link is closed ({self._closed_reason})")
            sent = False
            try:
                if self._reply_owed:
                    self._drop_owed_reply(sock, limit)
                if sock.gettimeout() != limit:   # mostly it still is: the reads keep it (see _read)
                    sock.settimeout(limit)
                sent = True                      # from here on a reply may be owed
                try:
                    sock.sendall(frame)
                except socket.timeout:
                    raise LinkTimeout("timed out sending a command frame") from None
                except OSError as error:
                    raise LinkClosed(f"sending failed: {error}") from error
                deadline = None if limit is None else time.monotonic() + limit
                spin = self.reply_spin
                if spin and time.perf_counter() - self._replied < spin and self._looking.wanted():
                    self._looking.found(_await_readable(sock, spin))   # the peer is awake: look
                reply = read_exactly(sock, self.codec.state_size, deadline)
                self._replied = time.perf_counter()
            except LinkError as error:
                requested = self._close_requested
                if requested is not None:  # woken by close(): say so, not "the peer closed"
                    self._close_locked(requested)
                    raise LinkClosed(f"the link was closed while waiting for a reply ({requested})") from error
                self._close_locked(str(error))
                raise
            except BaseException:
                # Interrupted (a signal's KeyboardInterrupt, mostly): the cabinet may still answer
                # this command, and that answer must not be taken for the next command's.
                if sent:
                    self._reply_owed = True
                raise
        return self.codec.decode_state(reply)

    def _drop_owed_reply(self, sock: socket.socket, limit: Optional[float]) -> None:
        """Read and discard the reply an interrupted exchange still owes. Until it is here the
        cabinet reads nothing (a synchronous motion answers when it has ended), so nothing else
        can arrive first. Whatever else happens (a timeout, an interruption that loses part of it)
        the reply cannot be told from the next one any more: LinkTimeout, and the link closes."""
        wait = PENDING_REPLY_TIMEOUT if limit is None else limit
        try:
            read_exactly(sock, self.codec.state_size, time.monotonic() + wait)
        except LinkTimeout:
            raise LinkTimeout(f"the reply to an interrupted exchange did not come within {wait:g} s (a "
                              f"synchronous motion may still be running): the link is closed, since "
                              f"that reply could be taken for the next command's") from None
        self._reply_owed = False

    def close(self, reason: str = "closed by the user") -> None:
        sock = self._sock
        if sock is None:
            return
        # Shut down before taking the lock: it wakes a thread blocked on a long synchronous reply.
        self._close_requested = reason
        try:
            sock.shutdown(socket.SHUT_RDWR)
        except OSError:
            pass
        with self._lock:
            self._close_locked(reason)

    def _close_locked(self, reason: str) -> None:
        if self._sock is not None:
            try:
                self._sock.shutdown(socket.SHUT_RDWR)
            except OSError:
                pass
            self._sock.close()
            self._sock = None
            self._closed_reason = reason


class CallLink:
    """A link to a peer in this very process: every command frame, encoded as on the wire, is handed
    to ``answer(frame) -> reply frame`` in the calling thread. No socket and no thread hand-off,
    so an exchange costs what encoding, the peer's work and decoding cost (an in-process emulator
    on its manual clock: a learning environment's thousands of exchanges a second). The frames are
    the wire's bytes, checked for their size, so the codec is exercised as over TCP; ``timeout``
    is kept for the interface only (the peer answers in this thread or not at all).
    """

    def __init__(self, answer: Callable[[bytes], bytes], codec: Codec,
                 on_close: Optional[Callable[[], None]] = None, peer: Sequence = ("in-process", 0)) -> None:
        self._answer: Optional[Callable[[bytes], bytes]] = answer
        self._on_close = on_close
        self.codec = codec
        self.timeout = None
        self.peer = tuple(peer)
        self._lock = threading.Lock()
        self._closed_reason: Optional[str] = None

    @property
    def closed(self) -> bool:
        return self._answer is None

    def exchange(self, command: np.ndarray, timeout: Optional[float] = ...) -> np.ndarray:
        frame = self.codec.encode_command(command)
        with self._lock:
            answer = self._answer
            if answer is None:
                raise LinkClosed(f"the link is closed ({self._closed_reason})")
            reply = answer(frame)
        if len(reply) != self.codec.state_size:
            self.close(f"the peer answered {len(reply)} bytes")
            raise LinkClosed(f"the in-process peer answered {len(reply)} bytes, not a {self.codec.state_size}-byte state frame")
        return self.codec.decode_state(reply)

    def close(self, reason: str = "closed by the user") -> None:
        with self._lock:
            if self._answer is None:
                return
            self._answer, self._closed_reason = None, reason
            on_close, self._on_close = self._on_close, None
        if on_close is not None:
            on_close()
