"""The emulator daemon: ``iiwa-emulator`` or ``python -m cabinet_emulator``."""

from __future__ import annotations

import argparse
import math
import logging
import signal
import sys
from typing import List, Optional

import numpy as np

from libiiwa.link import PeerFilter, spin_allowed
from libiiwa.protocol import DEFAULT_PORT, Codec
from libiiwa.transforms import abc_to_matrix, matrix_to_abc

from .cabinet import Cabinet
from .server import CabinetServer
from .world import SCENES

log = logging.getLogger("cabinet_emulator")

#: The daemon's spin after each reply [µs] (CabinetServer.spin) on a machine with two CPUs or more
#: (libiiwa.link.spin_allowed): long enough for a client's next poll (a LibIiwa client
#: sends it ~20 µs after the reply); a 1 kHz servo stream pays 10 % of a core for it.
DEFAULT_SPIN_US = 100.0


def _port(text: str) -> int:
    if not text.isdigit() or not 0 <= int(text) <= 65535:
        raise argparse.ArgumentTypeError(f"expected a TCP port 0..65535, got {text!r}")
    return int(text)


def _address(text: str):
    host, _, port = text.rpartition(":")
    # Port 0 cannot be dialled; out-of-range ports would otherwise be wrapped or fail in the thread.
    if not host or not port.isdigit() or not 0 < int(port) <= 65535:
        raise argparse.ArgumentTypeError(f"expected HOST:PORT with a port 1..65535, got {text!r}")
    return host.strip("[]"), int(port)


def _network(text: str) -> str:
    try:
        PeerFilter([text])
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an IP address or network, got {text!r}") from None
    return text


def _tool(text: str):
    """NAME:x,y,z[,a,b,c] — a TCP offset from the flange in mm and degrees (A, B, C)."""
    name, _, values = text.partition(":")
    try:
        numbers = [float(v) for v in values.split(",")] if values else []
    except ValueError:
        numbers = []
    if not name or len(numbers) not in (3, 6):
        raise argparse.ArgumentTypeError(f"expected NAME:x,y,z[,a,b,c] (mm, degrees), got {text!r}")
    numbers += [0.0] * (6 - len(numbers))
    transform = np.eye(4)
    transform[:3, :3] = abc_to_matrix(np.radians(numbers[3:]))
    transform[:3, 3] = np.array(numbers[:3]) / 1000.0
    return name, transform


def scene_option(text: str):
    """KEY=VALUE, VALUE a number or comma-separated numbers (SI units, as the scene's options)."""
    key, sep, value = text.partition("=")
    try:
        numbers = [float(v) for v in value.split(",")]
    except ValueError:
        numbers = []
    if not key or not sep or not numbers or not all(math.isfinite(v) for v in numbers):
        raise argparse.ArgumentTypeError(f"expected KEY=NUMBER[,NUMBER...], got {text!r}")
    return key.strip(), numbers[0] if len(numbers) == 1 else tuple(numbers)


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="iiwa-emulator", description=(
        "An emulated KUKA Sunrise cabinet running the libiiwa application on a simulated LBR iiwa."))
    p.add_argument("--host", default="127.0.0.1",
                   help="address to listen on (default 127.0.0.1; anything else exposes a robot to the network)")
    p.add_argument("--port", type=_port, default=DEFAULT_PORT, help=f"TCP port (default {DEFAULT_PORT})")
    p.add_argument("--allow", action="append", type=_network, default=[], metavar="ADDRESS",
                   help="only serve peers from this address or network (repeatable)")
    p.add_argument("--connect", type=_address, metavar="HOST:PORT",
                   help="act like the real cabinet: dial a listening workstation and redial when it leaves")
    p.add_argument("--double", action="store_true", help="float64 frames (default float32)")
    p.add_argument("--clock", choices=("realtime", "fast"), default="realtime",
                   help="realtime: simulated time follows the wall clock; fast: as fast as the CPU allows")
    p.add_argument("--robot", choices=("iiwa14", "iiwa7"), default="iiwa14")
    p.add_argument("--scene", choices=sorted(SCENES), default="table")
    p.add_argument("--scene-option", action="append", type=scene_option, default=[], metavar="KEY=VALUE",
                   help="an option of the scene's builder in SI units, e.g. gap=0.0005 or seat=0.65,0,0.55 (repeatable)")
    p.add_argument("--tool", action="append", type=_tool, default=[], metavar="NAME:x,y,z[,a,b,c]",
                   help="a tool of the cabinet's tool list (400 selects by position), offset in mm and degrees")
    p.add_argument("--sensor-filter", type=float, default=0.0, metavar="SECONDS",
                   help="time constant of a first-order filter on the external torque estimate (default 0: raw)")
    p.add_argument("--timestep", type=float, default=1e-3, help="control and physics period in s (default 0.001)")
    p.add_argument("--spin-us", type=float, default=None, metavar="MICROSECONDS",
                   help="after each reply, look for the next command this long before sleeping: a client "
                        f"that exchanges back to back finds the daemon awake (default {DEFAULT_SPIN_US:g} on "
                        "a machine with two CPUs or more, else 0: sleep at once)")
    p.add_argument("--log-level", default="INFO", choices=("DEBUG", "INFO", "WARNING", "ERROR"))
    return p


def _seat_the_cube(cabinet: Cabinet) -> None:
    """The extraction scene starts with the cube in its seat (the arm's home pose would put it
    anywhere, walls included); the log gives the seat's TCP pose, a learning environment's task frame."""
    from .model import RobotModel
    from .seating import Seating, Unreachable
    from .slotted_base import SlottedBase, cube_tool

    base = SlottedBase(cabinet.world)
    g = base.geometry
    model = RobotModel(cabinet.model.name)
    model.set_tool(cube_tool(**cabinet.world.scene_options))
    try:
        seat = Seating(model, base).solve(g["polar"], g["azimuth"], g["roll"], g["gap"], g["friction"])
    except Unreachable as reason:
        parser().error(f"extraction scene: the arm cannot seat the cube there: {reason}")
    cabinet.place_arm(seat.q)
    frame = ",".join(f"{v:.3f}" for v in [*(base.seat_position * 1000.0), *np.degrees(matrix_to_abc(seat.rotation))])
    log.info("extraction scene: the cube is seated; task frame %s (mm, degrees), travel %.1f mm, "
             "the cube's tool 0,0,%.1f mm", frame, 1000.0 * base.travel, 1000.0 * g["holder_length"])


def main(argv: Optional[List[str]] = None) -> int:
    args = parser().parse_args(argv)
    logging.basicConfig(level=args.log_level, format="%(asctime)s %(name)s %(levelname)s: %(message)s")
    if not 0 < args.timestep <= 0.01:
        parser().error("--timestep must be in (0, 0.01] s")
    if args.spin_us is None:       # not given: with one CPU a spin would take it from the client
        args.spin_us = DEFAULT_SPIN_US if spin_allowed() else 0.0
    if not (math.isfinite(args.spin_us) and 0 <= args.spin_us <= 1000):
        parser().error("--spin-us must be in [0, 1000] µs")
    if not (math.isfinite(args.sensor_filter) and args.sensor_filter >= 0):
        parser().error("--sensor-filter must be a finite time ≥ 0 s")
    tools = args.tool
    try:
        if args.scene == "extraction" and not tools:     # the cube is tool 0 unless told otherwise
            from .slotted_base import cube_tool

            tools = [("cube", cube_tool(**dict(args.scene_option)))]
        cabinet = Cabinet(robot=args.robot, scene=args.scene, clock=args.clock, timestep=args.timestep,
                          tools=tools, sensor_filter=args.sensor_filter, scene_options=dict(args.scene_option))
    except (TypeError, ValueError) as error:     # a scene option the builder does not take
        parser().error(f"scene {args.scene!r}: {error}")
    if args.scene == "extraction":
        _seat_the_cube(cabinet)
    cabinet.warm_up()      # the compiled code of every motion loaded now, not in a client's first cycles
    server = CabinetServer(cabinet, Codec(args.double), host=args.host, port=args.port,
                           connect=args.connect, allowed_peers=args.allow,
                           spin=args.spin_us * 1e-6)
    if args.connect is None and args.host not in ("127.0.0.1", "::1", "localhost"):
        log.warning("listening on %s: any peer that reaches this port can move the robot%s", args.host,
                    "" if args.allow else " (no --allow list given)")
    try:
        server.bind()
    except OSError as error:
        log.error("cannot listen on %s:%d: %s", args.host, args.port, error)
        return 2
    # One thread serves the socket and keeps the simulation's time (server.py); a signal ends it.
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: server.stop())
    cabinet.start()
    role = f"connecting to {args.connect[0]}:{args.connect[1]}" if args.connect else \
        f"listening on {server.address[0]}:{server.address[1]}"
    log.info("ready: %s, %s, %s clock, %s frames", args.robot, role, args.clock,
             "float64" if args.double else "float32")
    print(f"iiwa-emulator ready ({role})", flush=True)
    server.serve_forever()
    log.info("shutting down")
    cabinet.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
