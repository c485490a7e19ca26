"""The poll benchmark's floor: a bare loopback echo of the protocol's frame sizes.

    python benchmarks/echo.py [command_size] [state_size]   # prints "listening on HOST:PORT"

It reads exactly one request and answers one reply of zeros, with the daemon's socket options and
framing and nothing else, so a client pays only what any loopback round trip between two Python
processes costs. Run as a process of its own, as the daemon is: on a VM, waking another process
on the other vCPU costs tens of µs that two threads of one process mostly do not pay.
"""

from __future__ import annotations

import os
import socket
import sys

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from libiiwa.link import read_exactly  # noqa: E402


def echo(conn: socket.socket, command_size: int, state_size: int) -> None:
    conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
    reply = bytes(state_size)
    try:
        while True:
            read_exactly(conn, command_size)
            conn.sendall(reply)
    except Exception:
        conn.close()


def main() -> None:
    command_size, state_size = (int(value) for value in (sys.argv[1:3] or (32, 152)))
    server = socket.socket()
    server.bind(("127.0.0.1", 0))
    server.listen(1)
    print("listening on %s:%d" % server.getsockname(), flush=True)
    conn, _ = server.accept()
    server.close()
    echo(conn, command_size, state_size)


if __name__ == "__main__":
    main()
