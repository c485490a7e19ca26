"""Servo streaming: joint targets on a sine, sent at a fixed rate through the servo interface.

    iiwa-emulator &
    python examples/servo_streaming.py      # or --listen to wait for a real cabinet

In the SERVO interface every joint target re-targets one running servo motion at once, so a
client loop can stream a trajectory. The script prints the rate it achieved and how far the
measured joints were from the target just sent (which includes the lag of one cycle).
"""

import argparse
import math
import time

import numpy as np

from libiiwa import ControlInterface, ExecutionType, LibIiwa

HOME = np.radians([0, 30, 0, -90, 0, 60, 0])

parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
parser.add_argument("--host", default="127.0.0.1")
parser.add_argument("--port", type=int, default=12225)
parser.add_argument("--listen", action="store_true", help="wait for a real cabinet to connect")
parser.add_argument("--rate", type=float, default=100.0, help="targets per second [Hz]")
parser.add_argument("--seconds", type=float, default=3.0)
args = parser.parse_args()

amplitude = np.radians([15, 0, 0, 10, 0, 0, 20])    # J1, J4 and J7 swing
frequency = 0.5                                     # Hz
iiwa = LibIiwa.listen("0.0.0.0", args.port) if args.listen else LibIiwa.connect(args.host, args.port)
with iiwa:
    iiwa.set_execution_type(ExecutionType.SYNCHRONOUS)
    iiwa.set_desired_joint_velocity_rel(0.3)
    iiwa.command_joint_position(HOME)                 # a standard PTP to the start of the sine
    iiwa.set_execution_type(ExecutionType.ASYNCHRONOUS)   # the servo needs it
    iiwa.set_control_interface(ControlInterface.SERVO)
    iiwa.set_desired_joint_velocity_rel(1.0)

    targets, measured, period = [], [], 1.0 / args.rate
    start = next_tick = time.monotonic()
    while (t := time.monotonic() - start) < args.seconds:
        targets.append(HOME + amplitude * math.sin(2 * math.pi * frequency * t))
        iiwa.command_joint_position(targets[-1])      # the reply carries the measured state
        measured.append(iiwa.state(refresh=False).joint_position)
        next_tick += period
        time.sleep(max(0.0, next_tick - time.monotonic()))
    elapsed = time.monotonic() - start
    iiwa.command_stop()
    iiwa.set_control_interface(ControlInterface.STANDARD)

    targets, measured = np.array(targets), np.array(measured)
    errors = np.degrees(np.abs(targets - measured).max(axis=1))
    n = len(targets)
    # The lag: the shift (in cycles) that best lines the measured joints up with earlier targets.
    lag = min(range(n // 3), key=lambda k: np.square(targets[:n - k] - measured[k:]).mean())
    print(f"{n} targets in {elapsed:.2f} s: {n / elapsed:.1f} Hz (asked {args.rate:.0f} Hz)")
    print(f"tracking error (max over joints): mean {errors.mean():.3f} deg, max {errors.max():.3f} deg")
    print(f"the arm follows the targets about {lag * period * 1e3:.0f} ms late (each target is reached at rest)")
    print(f"last round trip {iiwa.last_round_trip * 1e3:.2f} ms")
