"""Cartesian impedance: a force F on a spring of stiffness K deflects the TCP by F / K.

    iiwa-emulator &
    python examples/impedance.py        # or --listen to wait for a real cabinet

A client cannot push the emulated arm, so the force comes from the controller itself: a
desired-force overlay on the TCP's Z axis in CARTESIAN_SINE_IMPEDANCE, with stiffness K on that
axis. The arm settles where the spring balances the force; on a real robot, push the flange by
hand in CARTESIAN_IMPEDANCE and watch flange_force against the deflection instead.
"""

import argparse
import time

import numpy as np

import libiiwa
from libiiwa import CartesianDOF, ControlMode, LibIiwa

HOME = np.radians([0, 30, 0, -90, 0, 60, 0])

parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
parser.add_argument("--host", default="127.0.0.1")
parser.add_argument("--port", type=int, default=12225)
parser.add_argument("--listen", action="store_true", help="wait for a real cabinet to connect")
parser.add_argument("--stiffness", type=float, default=1000.0, help="Z stiffness K [N/m]")
args = parser.parse_args()

iiwa = LibIiwa.listen("0.0.0.0", args.port) if args.listen else LibIiwa.connect(args.host, args.port)
with iiwa:
    iiwa.set_execution_type(libiiwa.ExecutionType.SYNCHRONOUS)
    iiwa.set_desired_joint_velocity_rel(0.3)
    iiwa.command_joint_position(HOME)
    print(f"K = {args.stiffness:.0f} N/m on the TCP's Z axis (it points down at HOME)")
    for force in (5.0, 10.0, -10.0):
        iiwa.set_control_mode(ControlMode.POSITION)
        iiwa.command_joint_position(HOME)
        rest = iiwa.state()                   # selecting a mode holds the arm where it is now
        iiwa.overlay_desired_force(CartesianDOF.Z, force, args.stiffness)   # a fresh overlay set
        iiwa.set_control_mode(ControlMode.CARTESIAN_SINE_IMPEDANCE)         # starts the overlay
        time.sleep(1.0)                                                     # let the spring settle
        s = iiwa.state()
        deflection = rest.tcp_rotation.T @ (s.tcp_position - rest.tcp_position)   # in the TCP frame
        print(f"F = {force:+5.1f} N: deflection along TCP Z {deflection[2] * 1e3:+6.2f} mm, "
              f"F/K = {force / args.stiffness * 1e3:+6.2f} mm, "
              f"external force {s.flange_force[2]:+5.2f} N (the controller pushes, not the world)")
    iiwa.set_control_mode(ControlMode.POSITION)   # stops the overlay; the arm holds where it is
    iiwa.command_joint_position(HOME)
