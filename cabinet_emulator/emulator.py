"""An emulated cabinet in the calling process: the real server and cabinet, with full control of time.

    with Emulator() as emulator:                 # manual clock, an OS-chosen loopback port
        iiwa = emulator.client()                 # a LibIiwa connected over TCP
        iiwa.command_joint_position([0, 0.6, 0, -1.2, 0, 0.9, 0])
        emulator.advance(2.0)                    # two simulated seconds
        print(iiwa.state().joint_position)
"""

from __future__ import annotations

from typing import Iterable, Optional, Sequence, Tuple

from libiiwa.client import LibIiwa
from libiiwa.protocol import Codec

from .cabinet import Cabinet
from .server import CabinetServer

__all__ = ["Emulator"]


class Emulator:
    """Cabinet + server, started by ``start()`` or ``with``; ``port=0`` picks a free port."""

    def __init__(self, robot: str = "iiwa14", scene: str = "table", clock: str = "manual",
                 host: str = "127.0.0.1", port: int = 0, double_precision: bool = False,
                 connect: Optional[Tuple[str, int]] = None, allowed_peers: Optional[Iterable[str]] = None,
                 timestep: float = 1e-3, tools: Sequence = (), home: Optional[Sequence[float]] = None,
                 scene_options: Optional[dict] = None, sensor_filter: float = 0.0) -> None:
        self.cabinet = Cabinet(robot=robot, scene=scene, clock=clock, timestep=timestep, tools=tools,
                               home=home, scene_options=scene_options, sensor_filter=sensor_filter)
        self.double_precision = double_precision
        self.server = CabinetServer(self.cabinet, Codec(double_precision), host=host, port=port,
                                    connect=connect, allowed_peers=allowed_peers)
        self._clients = []

    # what a test or study reaches for most
    @property
    def arm(self):
        return self.cabinet.arm

    @property
    def world(self):
        return self.cabinet.world

    @property
    def model(self):
        return self.cabinet.model

    @property
    def address(self) -> Tuple[str, int]:
        return self.server.address

    def start(self) -> "Emulator":
        self.cabinet.start()
        self.server.start()      # its thread serves the socket and keeps the clock's time
        return self

    def close(self) -> None:
        for client in self._clients:
            client.shutdown()
        self.server.stop()
        self.cabinet.close()

    def __enter__(self) -> "Emulator":
        return self.start()

    def __exit__(self, *exc) -> None:
        self.close()

    def advance(self, seconds: float) -> int:
        """Manual clock: simulate ``seconds`` more; returns the control ticks run."""
        return self.cabinet.advance(seconds)

    def client(self, inline: bool = False, **options) -> LibIiwa:
        """A LibIiwa connected to this emulator (closed with it): over loopback TCP, or with
        ``inline`` served in the calling thread (the same frames, without sockets and thread
        hand-offs: what a learning environment on the manual clock wants)."""
        if inline:
            options.pop("timeout", None)      # an in-process peer answers in this thread
            client = LibIiwa.over(self.server.inline_peer(), **options)
            self._clients.append(client)
            return client
        host, port = self.address
        options.setdefault("double_precision", self.double_precision)
        client = LibIiwa.connect(host, port, **options)
        # The server is a thread of this process: a client looking for its reply would hold the
        # GIL it needs to answer (a poll 90-100 µs instead of 65-85).
        client.reply_spin = 0.0
        self._clients.append(client)
        return client

    def place_arm(self, q) -> None:
        """Stand the arm still at q (rad) with time back at 0 and a fresh session (see Cabinet.place_arm)."""
        self.cabinet.place_arm(q)

    def push(self, body: str, wrench, point=None) -> None:
        """Apply a persistent external wrench [N, Nm, world frame] to a link until clear_pushes()."""
        with self.cabinet.lock:
            self.world.push(body, wrench, point)

    def clear_pushes(self) -> None:
        with self.cabinet.lock:
            self.world.clear_pushes()
