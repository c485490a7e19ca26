"""A scripted fake cabinet on a real loopback TCP socket, for the protocol and client tests.

The peer speaks only the framing (8 values in, 38 values out, float32 or float64, big-endian) and
knows nothing of robots: it records every command frame it receives, decoded with the library's own
``Codec``, and answers each with a state frame built from a configurable, persistent state plus an
optional per-command ``respond`` hook. Faults can be scripted: 1-byte pieces, a delay, closing in the
middle of a reply, closing instead of replying, never replying.

Roles:
  * ``peer.connect_to(port)``: the original cabinet's role, dialling a listening ``LibIiwa``;
  * ``peer.listen()``: a listening daemon (port 0, so the OS picks a free one) for ``LibIiwa.connect``.

Everything runs in one daemon thread bounded by ``lifetime`` seconds; ``close()`` stops it.
Only 127.0.0.1 is used.
"""

from __future__ import annotations

import socket
import threading
import time
from typing import Callable, List, Mapping, Optional, Union

import numpy as np

from libiiwa.protocol import STATE_LENGTH, Codec, Error, StateIndex

HOST = "127.0.0.1"

#: State fields a ``respond`` hook (or the constructor) may set, and where they live in the frame.
FIELDS = {
    "status": StateIndex.STATUS,
    "joint_position": StateIndex.JOINT_POSITION,
    "joint_velocity": StateIndex.JOINT_VELOCITY,
    "joint_torque": StateIndex.JOINT_TORQUE,
    "cartesian_position": StateIndex.CARTESIAN_POSITION,      # mm, as on the wire
    "cartesian_orientation": StateIndex.CARTESIAN_ORIENTATION,
    "cartesian_force": StateIndex.CARTESIAN_FORCE,
    "cartesian_torque": StateIndex.CARTESIAN_TORQUE,
    "last_error": StateIndex.LAST_ERROR,
    "has_fired_condition": StateIndex.HAS_FIRED_CONDITION,
    "is_ready_to_move": StateIndex.IS_READY_TO_MOVE,
    "has_active_motion": StateIndex.HAS_ACTIVE_MOTION,
}

Reply = Union[None, Mapping[str, object], np.ndarray]


def free_port() -> int:
    """A port the OS reports free right now (bind port 0), for a LibIiwa that listens."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as probe:
        probe.bind((HOST, 0))
        return probe.getsockname()[1]


def apply_fields(frame: np.ndarray, fields: Mapping[str, object]) -> None:
    for name, value in fields.items():
        if name not in FIELDS:
            raise KeyError(f"unknown state field {name!r}; known: {sorted(FIELDS)}")
        frame[FIELDS[name]] = np.asarray(value, dtype=np.float64) if not isinstance(value, bool) else float(value)


class WirePeer:
    """A fake cabinet. Construct, then ``listen()`` or ``connect_to(port)``; always ``close()``.

    ``status`` is the default command status of each reply (code-0 polls included: the peer does
    not imitate the cabinet's logic, tests script what they need). ``respond(command, index)`` may
    return a mapping of fields (``status`` applies to that reply only, every other field persists,
    as the cabinet's sticky last error does) or a whole 38-value frame (that reply only).
    """

    def __init__(self, *, double_precision: bool = False, status: float = 1.0,
                 last_error: int = Error.NO_ERROR, respond: Optional[Callable[[np.ndarray, int], Reply]] = None,
                 piecewise: bool = False, delay: float = 0.0, silent: bool = False,
                 close_mid_frame_on: Optional[int] = None, close_before_reply_on: Optional[int] = None,
                 lifetime: float = 15.0, **fields) -> None:
        self.double_precision = bool(double_precision)
        self.codec = Codec(self.double_precision)
        self.status = float(status)
        self.state = np.zeros(STATE_LENGTH)
        self.state[StateIndex.LAST_ERROR] = int(last_error)
        apply_fields(self.state, fields)
        self.respond = respond
        self.piecewise = piecewise
        self.delay = delay
        self.silent = silent
        self.close_mid_frame_on = close_mid_frame_on
        self.close_before_reply_on = close_before_reply_on
        self.lifetime = lifetime

        self.port: Optional[int] = None
        self.commands: List[np.ndarray] = []      # decoded command frames, in arrival order
        self.frame_sizes: List[int] = []          # bytes of each received command frame
        self.replies = 0                          # complete replies sent
        self.errors: List[BaseException] = []     # anything unexpected inside the peer thread
        self.connected = threading.Event()
        self.eof = threading.Event()              # the client closed the connection
        self.finished = threading.Event()         # the peer thread has ended

        self._changed = threading.Condition()
        self._stop = threading.Event()
        self._deadline = time.monotonic() + lifetime
        self._server: Optional[socket.socket] = None
        self._conn: Optional[socket.socket] = None
        self._thread: Optional[threading.Thread] = None

    # -- roles ------------------------------------------------------------------------------------

    def listen(self) -> "WirePeer":
        """Listen on 127.0.0.1 at an OS-assigned port (``self.port``) and serve the first client."""
        server = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        server.bind((HOST, 0))
        server.listen(1)
        server.settimeout(0.05)
        self._server = server
        self.port = server.getsockname()[1]
        self._start(self._accept_and_serve)
        return self

    def connect_to(self, port: int) -> "WirePeer":
        """Dial 127.0.0.1:port like the cabinet does, retrying until the client listens."""
        self.port = port
        self._start(lambda: self._dial_and_serve(port))
        return self

    def _start(self, target) -> None:
        self._thread = threading.Thread(target=self._run, args=(target,), name="wire-peer", daemon=True)
        self._thread.start()

    def _run(self, target) -> None:
        try:
            target()
        except BaseException as error:  # noqa: BLE001 - reported through self.errors
            if not self._stop.is_set():
                self.errors.append(error)
        finally:
            self._drop_connection()
            self.finished.set()
            with self._changed:
                self._changed.notify_all()

    def _alive(self) -> bool:
        return not self._stop.is_set() and time.monotonic() < self._deadline

    def _accept_and_serve(self) -> None:
        while self._alive():
            try:
                conn, _ = self._server.accept()
            except socket.timeout:
                continue
            self._server.close()
            self._serve(conn)
            return

    def _dial_and_serve(self, port: int) -> None:
        while self._alive():
            try:
                conn = socket.create_connection((HOST, port), timeout=0.5)
            except OSError:
                time.sleep(0.01)
                continue
            self._serve(conn)
            return

    # -- serving ----------------------------------------------------------------------------------

    def _serve(self, conn: socket.socket) -> None:
        self._conn = conn
        conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        conn.settimeout(0.05)
        self.connected.set()
        index = 0
        while self._alive():
            frame = self._read(conn, self.codec.command_size)
            if frame is None:
                return
            command = self.codec.decode_command(frame)
            reply = self._reply_for(command, index)
            with self._changed:
                self.commands.append(command)
                self.frame_sizes.append(len(frame))
                self._changed.notify_all()
            if self.silent:
                index += 1
                continue
            if self.delay and self._stop.wait(self.delay):
                return
            data = self.codec.encode_state(reply)
            if index == self.close_before_reply_on:
                return
            if index == self.close_mid_frame_on:
                conn.sendall(data[: len(data) // 2])
                return
            if self.piecewise:
                for i in range(len(data)):
                    conn.sendall(data[i:i + 1])
            else:
                conn.sendall(data)
            with self._changed:
                self.replies += 1
                self._changed.notify_all()
            index += 1

    def _read(self, conn: socket.socket, size: int) -> Optional[bytes]:
        """Exactly ``size`` bytes, or None on end of stream / stop / end of lifetime."""
        data = bytearray()
        while len(data) < size:
            if not self._alive():
                return None
            try:
                chunk = conn.recv(size - len(data))
            except socket.timeout:
                continue
            except OSError:
                self.eof.set()
                return None
            if not chunk:
                self.eof.set()
                return None
            data += chunk
        return bytes(data)

    def _reply_for(self, command: np.ndarray, index: int) -> np.ndarray:
        answer = self.respond(command, index) if self.respond else None
        if isinstance(answer, np.ndarray) or (answer is not None and not isinstance(answer, Mapping)):
            return np.asarray(answer, dtype=np.float64)
        reply_status = self.status
        if answer:
            fields = dict(answer)
            if "status" in fields:
                reply_status = float(fields.pop("status"))
            apply_fields(self.state, fields)
        frame = self.state.copy()
        frame[StateIndex.STATUS] = reply_status
        return frame

    # -- observing and ending ---------------------------------------------------------------------

    def _wait_until(self, reached: Callable[[], bool], timeout: float) -> bool:
        with self._changed:
            return self._changed.wait_for(lambda: reached() or self.finished.is_set(), timeout) and reached()

    def wait_for_commands(self, count: int, timeout: float = 5.0) -> bool:
        """Block until ``count`` command frames have arrived (False if the peer ended or timed out)."""
        return self._wait_until(lambda: len(self.commands) >= count, timeout)

    def wait_for_replies(self, count: int, timeout: float = 5.0) -> bool:
        """Block until ``count`` replies are sent. The client can hold a reply's last byte before
        the peer thread has counted it, so a count read right after a request may be one short."""
        return self._wait_until(lambda: self.replies >= count, timeout)

    def codes(self) -> List[int]:
        return [int(c[0]) for c in self.commands]

    def _drop_connection(self) -> None:
        for sock in (self._conn, self._server):
            if sock is None:
                continue
            try:
                sock.shutdown(socket.SHUT_RDWR)
            except OSError:
                pass
            sock.close()

    def close(self, timeout: float = 2.0) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout)
        self._drop_connection()

    def __enter__(self) -> "WirePeer":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
