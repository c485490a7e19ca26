"""Move until contact: a slow LIN down onto the table that a force condition breaks, then retract.

    iiwa-emulator &                          # default scene "table": its top is the plane z = 0
    python examples/move_until_contact.py    # or --listen (real cabinet: check --approach first!)

A force condition on the flange Z axis breaks the LIN when the table pushes back. In position
control the arm is stiff, so the force at standstill exceeds the threshold by what builds up while
braking; it grows quickly with the speed (try --speed 0.02).
"""

import argparse
import math

import numpy as np

import libiiwa
from libiiwa import LibIiwa

np.set_printoptions(suppress=True)
HOME = np.radians([0, 30, 0, -90, 0, 60, 0])   # TCP 0.4 m above the table, flange pointing down

parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
parser.add_argument("--host", default="127.0.0.1")
parser.add_argument("--port", type=int, default=12225)
parser.add_argument("--listen", action="store_true", help="wait for a real cabinet to connect")
parser.add_argument("--approach", type=float, default=0.01, help="start the slow LIN this high [m]")
parser.add_argument("--speed", type=float, default=0.005, help="approach speed [m/s]")
parser.add_argument("--threshold", type=float, default=15.0, help="force condition [N]")
args = parser.parse_args()

iiwa = LibIiwa.listen("0.0.0.0", args.port) if args.listen else LibIiwa.connect(args.host, args.port)
with iiwa:
    iiwa.set_execution_type(libiiwa.ExecutionType.SYNCHRONOUS)   # each move replies when it has ended
    iiwa.set_desired_joint_velocity_rel(0.3)
    iiwa.command_joint_position(HOME)
    x, y, _ = iiwa.state().tcp_position
    iiwa.set_motion_type(libiiwa.MotionType.LIN)
    iiwa.set_desired_cartesian_velocity(0.2)
    iiwa.command_cartesian_pose([x, y, args.approach])            # quickly to just above the table

    iiwa.set_force_condition([math.nan, math.nan, args.threshold])  # flange Z only
    iiwa.set_desired_cartesian_velocity(args.speed)
    iiwa.command_cartesian_pose([x, y, -0.02])                     # aim 2 cm into the table
    s = iiwa.state()
    print(f"has_fired_condition = {s.has_fired_condition}, TCP z = {s.tcp_position_mm[2]:.2f} mm, "
          f"flange force {np.round(s.flange_force, 1)} N (threshold {args.threshold} N on Z)")

    # The condition stays armed and the arm still presses on the table: a retract would break at
    # once. Disarm it first (this also stops the robot), then move up.
    iiwa.reset_conditions()
    iiwa.set_motion_type(libiiwa.MotionType.LIN_REL)
    iiwa.set_desired_cartesian_velocity(0.1)
    iiwa.command_cartesian_pose([0.0, 0.0, 0.05])
    s = iiwa.state()
    print(f"retracted: TCP z = {s.tcp_position_mm[2]:.1f} mm, |F| = {np.linalg.norm(s.flange_force):.1f} N")
