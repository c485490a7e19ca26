"""Read the robot's typed state: joints, TCP pose, flange wrench, flags and the round-trip time.

    iiwa-emulator &                      # the emulated cabinet on 127.0.0.1:12225
    python examples/read_state.py        # or --listen to wait for a real cabinet

Every call of ``state()`` polls the cabinet once and returns a frozen RobotState (SI units).
"""

import argparse
import time

import numpy as np

from libiiwa import LibIiwa

np.set_printoptions(suppress=True)

parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
parser.add_argument("--host", default="127.0.0.1")
parser.add_argument("--port", type=int, default=12225)
parser.add_argument("--listen", action="store_true", help="wait for a real cabinet to connect")
parser.add_argument("--polls", type=int, default=3)
args = parser.parse_args()

iiwa = LibIiwa.listen("0.0.0.0", args.port) if args.listen else LibIiwa.connect(args.host, args.port)
with iiwa:
    for n in range(args.polls):
        s = iiwa.state()                                   # one poll, one round trip
        print(f"--- poll {n + 1}")
        print(f"joints      {np.round(np.degrees(s.joint_position), 2)} deg")
        print(f"TCP         {np.round(s.tcp_position_mm, 2)} mm, "
              f"A/B/C {np.round(np.degrees(s.tcp_orientation), 2)} deg")
        print(f"quaternion  {np.round(s.tcp_quaternion('xyzw'), 4)} (x, y, z, w)")
        print(f"wrench      F {np.round(s.flange_force, 2)} N, M {np.round(s.flange_torque, 3)} Nm (flange frame)")
        print(f"ext. torque {np.round(s.external_torque, 3)} Nm")
        print(f"flags       ready={s.is_ready_to_move} moving={s.has_active_motion} "
              f"fired={s.has_fired_condition} last_error={getattr(s.last_error, 'name', s.last_error)}")
        print(f"round trip  {iiwa.last_round_trip * 1e3:.2f} ms")
        time.sleep(0.1)
