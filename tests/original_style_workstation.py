"""A behavioural stand-in for the ORIGINAL libiiwa Python API's transport, for wire-compatibility tests.

This is not the original code and reuses none of it. It was written for these tests from the
behaviour described in ``reference/original-libiiwa-behaviour.md`` (sections 1.1-1.4 and 7.3), and
it reproduces only what matters on the wire, including the original's fragile habits:

* the workstation is the TCP *server*: it binds, ``listen(1)``s and blocks in ``accept()`` until the
  cabinet dials in, accepts exactly one cabinet and never accepts again (the listening socket stays
  open until ``close()``);
* each command is 8 values packed big-endian (``!8f``, or ``!8d`` in double precision) and sent
  with ONE ``socket.send()`` whose return value is ignored (no ``sendall``);
* each reply is read with ONE ``recv(304)`` (304 bytes whatever the precision) and unpacked as exactly
  38 values (``!38f`` / ``!38d``): a short read or a closed peer raises ``struct.error``, with no
  retry, and no lock around the exchange;
* the command status is ``round(state[0]) > 0`` and the last error is ``round(state[34])``; Cartesian
  positions are converted mm → m in the state dictionary.

One thing differs on purpose, so that a failing test cannot hang the suite: ``accept`` and each
exchange are bounded by ``timeout`` (the original blocks for ever).
"""

from __future__ import annotations

import socket
import struct
from typing import List, Optional, Sequence

COMMAND_VALUES = 8
STATE_VALUES = 38
RECV_BYTES = 38 * 8     # the original's receive buffer: 304 bytes, whatever the precision

# State slots (see protocol.md §5).
STATUS, JOINTS, LAST_ERROR, HAS_ACTIVE_MOTION = 0, slice(1, 8), 34, 37


class OriginalStyleWorkstation:
    """Listen for one cabinet, then talk to it the way the original Python API does."""

    def __init__(self, ip: str = "127.0.0.1", port: int = 0, double_precision: bool = False,
                 timeout: float = 10.0) -> None:
        kind = "d" if double_precision else "f"
        self._command_format = f"!{COMMAND_VALUES}{kind}"
        self._state_format = f"!{STATE_VALUES}{kind}"
        self.timeout = timeout
        self._server = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        self._server.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        self._server.bind((ip, port))
        self._server.listen(1)
        self.port = self._server.getsockname()[1]
        self._connection: Optional[socket.socket] = None
        self.last_state: List[float] = [0.0] * STATE_VALUES
        self.last_error = 0     # the original's UNKNOW_ERROR before any reply

    def accept(self) -> "OriginalStyleWorkstation":
        """Block until the cabinet connects (bounded by ``timeout``; the original waits for ever)."""
        self._server.settimeout(self.timeout)
        connection, _ = self._server.accept()
        connection.settimeout(self.timeout)
        self._connection = connection
        return self

    def set_command(self, command: Sequence[float] = (0.0,) * COMMAND_VALUES) -> bool:
        """Send one 8-value command (one send) and read the state (one recv); True if accepted."""
        assert len(command) == COMMAND_VALUES
        self._connection.send(struct.pack(self._command_format, *command))
        state = struct.unpack(self._state_format, self._connection.recv(RECV_BYTES))
        self.last_state = list(state)
        self.last_error = round(state[LAST_ERROR])
        return round(state[STATUS]) > 0

    def poll(self) -> List[float]:
        """The original's ``get_state(refresh=True)``: an all-zero command, then the raw 38 values."""
        self.set_command()
        return self.last_state

    def command(self, code: int, *args: float) -> bool:
        values = [float(code), *map(float, args)]
        return self.set_command(values + [0.0] * (COMMAND_VALUES - len(values)))

    def joint_position(self) -> List[float]:
        return self.last_state[JOINTS]

    def has_active_motion(self) -> bool:
        return self.last_state[HAS_ACTIVE_MOTION] > 0.5

    def cartesian_position_m(self) -> List[float]:
        return [v / 1000.0 for v in self.last_state[22:25]]

    def close(self) -> None:
        for sock in (self._connection, self._server):
            if sock is not None:
                sock.close()
        self._connection = None

    def __enter__(self) -> "OriginalStyleWorkstation":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

