"""Move the arm through the emulator daemon (or a real cabinet) and print its state.

    iiwa-emulator &                 # the emulated cabinet on 127.0.0.1:12225
    python examples/demo.py         # or: python examples/demo.py --listen  (wait for a real cabinet)
"""

import argparse
import math

import numpy as np

import libiiwa
from libiiwa import LibIiwa


def show(label: str, state: libiiwa.RobotState) -> None:
    print(f"{label:<28} q = {np.round(np.degrees(state.joint_position), 1)} deg")
    print(f"{'':<28} TCP = {np.round(state.tcp_position_mm, 1)} mm, "
          f"A/B/C = {np.round(np.degrees(state.tcp_orientation), 1)} deg, "
          f"|F| = {np.linalg.norm(state.flange_force):.2f} N, moving = {state.has_active_motion}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--host", default="127.0.0.1")
    parser.add_argument("--port", type=int, default=12225)
    parser.add_argument("--listen", action="store_true", help="wait for a real cabinet instead of connecting")
    args = parser.parse_args()
    role = "listen" if args.listen else "connect"
    with LibIiwa(args.host if not args.listen else "0.0.0.0", args.port, role=role, timeout=60) as iiwa:
        show("connected", iiwa.state())
        iiwa.set_execution_type(libiiwa.ExecutionType.SYNCHRONOUS)   # each move replies when it has ended
        iiwa.set_desired_joint_velocity_rel(0.5)
        iiwa.command_joint_position([0.4, 0.5, 0.0, -1.4, 0.0, 1.0, 0.0])
        show("PTP to a joint target", iiwa.state())

        iiwa.set_motion_type(libiiwa.MotionType.LIN)
        iiwa.set_desired_cartesian_velocity(0.2)                    # m/s
        start = iiwa.state().tcp_position
        iiwa.command_cartesian_pose(start + [0.0, 0.15, -0.10])     # metres, orientation kept
        show("LIN 15 cm along Y, -10 cm Z", iiwa.state())

        iiwa.set_motion_type(libiiwa.MotionType.LIN_REL)
        iiwa.command_cartesian_pose([0.0, -0.15, 0.10], [0.0, 0.0, math.radians(10)])
        show("LIN_REL back, C +10 deg", iiwa.state())

        here = iiwa.state().tcp_position
        iiwa.command_circular_motion(here + [0.05, 0.05, 0.0], here + [0.1, 0.0, 0.0])
        show("CIRC through a 10 cm arc", iiwa.state())

        try:
            iiwa.command_cartesian_pose([2.0, 0.0, 0.5])             # out of reach
        except libiiwa.CommandRejected as refusal:
            print(f"refused as expected: {refusal}")
        print(f"last round trip {iiwa.last_round_trip * 1e6:.0f} µs")


if __name__ == "__main__":
    main()
