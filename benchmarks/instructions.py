"""Instructions per control tick, counted by callgrind: a figure the VM's timing noise does not move.

    python benchmarks/instructions.py            # the three ticks (~4 min; needs valgrind)
    python benchmarks/instructions.py ptp        # one of: ptp, slot, study

Wall-clock figures on a shared machine drift by tens of percent within minutes (benchmarks/README.md),
which hides a 10 % change of the tick. Valgrind's callgrind counts the instructions a program
executes, which repeats to within ≈ 10 % for the same code and inputs (the rest: memory
layout and the garbage collector's timing). Each scenario runs twice under it, for
one and for two simulated seconds after the same set-up; the difference over 1000 ticks is the cost
of a tick, set-up and imports cancelled out. The counts include MuJoCo, Pinocchio and Ruckig.
"""

from __future__ import annotations

import argparse
import math
import os
import re
import shutil
import subprocess
import sys
import tempfile

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
TICKS_PER_SECOND = 1000


def scenario(name: str, seconds: int) -> float:
    """Run scenario ``name`` for ``seconds`` simulated seconds after its set-up (in this process);
    returns the simulated time it reached."""
    sys.path.insert(0, ROOT)
    import numpy as np
    from cabinet_emulator.cabinet import Cabinet
    from cabinet_emulator.scenes import peg_tool
    from libiiwa.protocol import Command, ControlInterface, ControlMode, MotionType, command_frame

    if name == "ptp":       # PTPs in position control, each followed by holding still
        cabinet = Cabinet(clock="manual")
        targets = [np.radians([40, 50, -20, -60, 30, 70, 20]), cabinet.home]
        for i in range(seconds):
            cabinet.handle(command_frame(Command.JOINT_POSITION, *targets[i % 2]))
            cabinet.advance(1.0)
        return cabinet.world.time
    elif name == "slot":    # Cartesian impedance servo pulling the peg along the slot at 15 Hz
        cabinet = Cabinet(clock="manual", scene="slot", tools=[("peg", peg_tool())])
        for frame in (command_frame(Command.SET_TOOL, 0),
                      command_frame(Command.SET_CARTESIAN_STIFFNESS, 3500, 3500, 3500, 200, 200, 200, 100),
                      command_frame(Command.SET_CONTROL_MODE, ControlMode.CARTESIAN_IMPEDANCE),
                      command_frame(Command.SET_CONTROL_INTERFACE, ControlInterface.SERVO),
                      command_frame(Command.SET_MOTION_TYPE, MotionType.LIN)):
            cabinet.handle(frame)
        rng = np.random.default_rng(0)
        for _ in range(seconds * 15):
            tcp = cabinet.handle(command_frame(Command.EMPTY))[22:25]
            step = [rng.uniform(-10, 10), 10.0, rng.uniform(-10, 10)]
            cabinet.handle(command_frame(Command.CARTESIAN_POSE, *(tcp + step), math.nan, math.nan, math.nan))
            cabinet.advance(1 / 15)
        return cabinet.world.time
    elif name == "study":   # one overlay-study run: rigid contact, Lissajous XZ, 10 ms force filter
        from examples.overlay_study.parameters import RunSpec
        from examples.overlay_study.run import Setup, run_one
        record = run_one(RunSpec("lissajous", "XZ", 7.5, 3.0, 1),
                         Setup(contact="rigid", sensor_filter=0.01, max_time=seconds))
        return record["metrics"]["sim_s"]
    raise ValueError(f"unknown scenario {name!r}")


SCENARIOS = ("ptp", "slot", "study")


def _count(name: str, seconds: int, folder: str) -> int:
    out = os.path.join(folder, f"callgrind.{name}.{seconds}")
    result = subprocess.run(
        ["valgrind", "--tool=callgrind", f"--callgrind-out-file={out}", sys.executable, __file__,
         "--run", name, str(seconds)], capture_output=True, text=True, cwd=ROOT,
        env={**os.environ, "PYTHONHASHSEED": "0"})   # string hashing changes dict work per run
    match = re.search(r"Collected : (\d+)", result.stderr)
    if result.returncode != 0 or not match:
        raise RuntimeError(f"callgrind failed for {name}: {result.stderr[-2000:]}")
    return int(match.group(1))


def instructions_per_tick(name: str) -> int:
    with tempfile.TemporaryDirectory() as folder:
        return (_count(name, 2, folder) - _count(name, 1, folder)) // TICKS_PER_SECOND


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("scenarios", nargs="*", metavar="SCENARIO", help=f"any of {', '.join(SCENARIOS)} (default: all)")
    parser.add_argument("--run", nargs=2, metavar=("SCENARIO", "SECONDS"), help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.run:
        scenario(args.run[0], int(args.run[1]))
        return
    unknown = [name for name in args.scenarios if name not in SCENARIOS]
    if unknown:
        parser.error(f"unknown scenario {unknown[0]!r}; known: {', '.join(SCENARIOS)}")
    if shutil.which("valgrind") is None:
        sys.exit("valgrind is not installed (apt-get install valgrind)")
    for name in args.scenarios or SCENARIOS:
        print(f"{name:6s} {instructions_per_tick(name) / 1000:8.1f} k instructions per tick", flush=True)


if __name__ == "__main__":
    main()
