"""What refusals look like: bad arguments, refused commands, the sticky last error, strict=False.

    iiwa-emulator &
    python examples/error_handling.py      # or --listen to wait for a real cabinet

* InvalidArgument (a ValueError): the client checked the argument; nothing was sent.
* CommandRejected: the cabinet answered status 0; .error is its last-error code and .is_new says
  whether this command set it (the code is sticky, so an old one may still be there).
* strict=False: the original API's behaviour, methods return False and get_last_error() explains.
"""

import argparse
import math

import numpy as np

from libiiwa import CommandRejected, ExecutionType, InvalidArgument, LibIiwa, MotionType

HOME = np.radians([0, 30, 0, -90, 0, 60, 0])

parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
parser.add_argument("--host", default="127.0.0.1")
parser.add_argument("--port", type=int, default=12225)
parser.add_argument("--listen", action="store_true", help="wait for a real cabinet to connect")
args = parser.parse_args()

iiwa = LibIiwa.listen("0.0.0.0", args.port) if args.listen else LibIiwa.connect(args.host, args.port)
with iiwa:
    for bad in (lambda: iiwa.set_desired_joint_velocity_rel(1.5),
                lambda: iiwa.command_joint_position([0, math.radians(130), 0, 0, 0, 0, 0])):
        try:
            bad()
        except InvalidArgument as error:
            print(f"InvalidArgument, nothing sent: {error}")

    for attempt in ("first", "second"):
        try:
            iiwa.command_cartesian_pose([2.0, 0.0, 0.5])          # 2 m away: out of reach
        except CommandRejected as refusal:
            print(f"CommandRejected ({attempt}): {refusal.command.name} -> {refusal.error.name}, "
                  f"is_new={refusal.is_new}")

    iiwa.set_execution_type(ExecutionType.SYNCHRONOUS)
    iiwa.set_motion_type(MotionType.PTP)
    iiwa.command_joint_position(HOME)                             # accepted and completed
    print(f"after a successful move the cabinet still reports {iiwa.state().last_error.name} (sticky)")
    print(f"get_last_error() -> {iiwa.get_last_error().name}; clears only the client's copy: "
          f"{iiwa.get_last_error().name}, until the next reply: {iiwa.state().last_error.name}")

    iiwa.strict = False                                           # as LibIiwa(..., strict=False)
    iiwa.set_motion_type(MotionType.CIRC)
    ok = iiwa.command_cartesian_pose([0.5, 0.0, 0.5])             # CIRC goes through 104, not 103
    print(f"strict=False: command_cartesian_pose returned {ok}, get_last_error() -> {iiwa.get_last_error().name}")
    print(f"              a valid command returns {iiwa.set_motion_type(MotionType.PTP)}")
