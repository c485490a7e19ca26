"""A Lissajous force overlay while the arm holds position; the TCP traces the figure.

    iiwa-emulator &
    python examples/force_overlay.py      # or --listen to wait for a real cabinet

overlay_lissajous_pattern pushes the TCP in a plane of the TCP frame: the first axis at the
frequency, the second at 0.4 × the frequency, 90° ahead. On a spring of stiffness K an amplitude A
moves the TCP by up to ±A/K per axis (more near the spring-mass resonance, less above it).
"""

import argparse
import time

import numpy as np

from libiiwa import CartesianPlane, ControlMode, ExecutionType, LibIiwa

HOME = np.radians([0, 30, 0, -90, 0, 60, 0])

parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
parser.add_argument("--host", default="127.0.0.1")
parser.add_argument("--port", type=int, default=12225)
parser.add_argument("--listen", action="store_true", help="wait for a real cabinet to connect")
parser.add_argument("--frequency", type=float, default=1.0, help="first axis [Hz]")
parser.add_argument("--amplitude", type=float, default=10.0, help="[N]")
parser.add_argument("--stiffness", type=float, default=1000.0, help="[N/m]")
parser.add_argument("--seconds", type=float, default=3.0)
args = parser.parse_args()

iiwa = LibIiwa.listen("0.0.0.0", args.port) if args.listen else LibIiwa.connect(args.host, args.port)
with iiwa:
    iiwa.set_execution_type(ExecutionType.SYNCHRONOUS)
    iiwa.set_desired_joint_velocity_rel(0.3)
    iiwa.command_joint_position(HOME)
    iiwa.overlay_lissajous_pattern(CartesianPlane.XY, args.frequency, args.amplitude, args.stiffness)
    iiwa.set_control_mode(ControlMode.CARTESIAN_SINE_IMPEDANCE)   # the pattern starts now

    samples, period = [], 0.01                                     # ~100 Hz
    start = next_tick = time.monotonic()
    while time.monotonic() - start < args.seconds:
        samples.append(iiwa.state().tcp_position)
        next_tick += period
        time.sleep(max(0.0, next_tick - time.monotonic()))
    elapsed = time.monotonic() - start
    iiwa.set_control_mode(ControlMode.POSITION)                    # ends the overlay

    p2p = np.ptp(np.array(samples), axis=0) * 1e3
    print(f"{len(samples)} samples in {elapsed:.2f} s ({len(samples) / elapsed:.0f} Hz)")
    print(f"peak-to-peak TCP motion (base frame): X {p2p[0]:.2f} mm, Y {p2p[1]:.2f} mm, Z {p2p[2]:.2f} mm")
    print(f"static estimate per driven axis: 2A/K = {2 * args.amplitude / args.stiffness * 1e3:.2f} mm")
