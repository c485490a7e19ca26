"""Asynchronous motion: start a PTP, watch its progress, replace it mid-way, stop another one.

    iiwa-emulator &
    python examples/asynchronous_motion.py      # or --listen to wait for a real cabinet

In the default ASYNCHRONOUS execution type a motion command replies at once; the arm moves while
the client polls, and a new motion command replaces the running one without stopping first.
"""

import argparse
import time

import numpy as np

import libiiwa
from libiiwa import LibIiwa

HOME = np.radians([0, 30, 0, -90, 0, 60, 0])
A = np.radians([40, 40, 0, -80, 0, 60, 0])
B = np.radians([-40, 20, 0, -100, 0, 60, 30])

parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
parser.add_argument("--host", default="127.0.0.1")
parser.add_argument("--port", type=int, default=12225)
parser.add_argument("--listen", action="store_true", help="wait for a real cabinet to connect")
args = parser.parse_args()

iiwa = LibIiwa.listen("0.0.0.0", args.port) if args.listen else LibIiwa.connect(args.host, args.port)
with iiwa:
    iiwa.set_execution_type(libiiwa.ExecutionType.ASYNCHRONOUS)   # the default, said explicitly
    iiwa.set_desired_joint_velocity_rel(0.3)
    iiwa.command_joint_position(HOME)
    print("to HOME: done =", iiwa.wait_motion_done(timeout=15))

    start = time.monotonic()
    iiwa.command_joint_position(A)                    # returns as soon as the motion is accepted
    while not iiwa.wait_motion_done(timeout=0.25):    # False: still moving after 0.25 s
        q = iiwa.state(refresh=False).joint_position   # the state wait_motion_done last polled
        progress = 1 - np.linalg.norm(A - q) / np.linalg.norm(A - HOME)
        print(f"  t = {time.monotonic() - start:4.2f} s  progress to A {progress:6.1%}")
        if progress > 0.5:
            print("half way: replacing the motion to A by one to B")
            iiwa.command_joint_position(B)            # takes over from the moving reference
            break
    print("to B: done =", iiwa.wait_motion_done(timeout=15), f"after {time.monotonic() - start:.2f} s, "
          f"error {np.degrees(np.abs(B - iiwa.state().joint_position)).max():.3f} deg")

    iiwa.command_joint_position(HOME)
    time.sleep(0.5)
    iiwa.command_stop()                               # brakes to standstill
    iiwa.wait_motion_done(timeout=5)
    left = np.degrees(np.abs(HOME - iiwa.state().joint_position)).max()
    print(f"stopped on the way to HOME, {left:.1f} deg short of it")
