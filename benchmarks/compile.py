"""What numba costs at start: the first run after an install (empty cache) and a warm start.

    python benchmarks/compile.py

Each figure is a fresh process that runs a little of every compiled path (a PTP in position
control, joint impedance, the Cartesian impedance servo in the slot with an overlay, a poll),
timed from its start to its end, beside a bare interpreter start: once with an empty numba cache
(everything compiles; the cache is a temporary folder, NUMBA_CACHE_DIR, so the real one is not
touched) and twice more with that cache filled (a warm start loads the machine code).
"""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

_WORK = r"""
import math, sys
sys.path.insert(0, sys.argv[1])
sys.path.insert(0, sys.argv[1] + "/benchmarks")
import numpy as np
from scenarios import ptp_cabinet, ptp_segment, slot_cabinet, slot_step
from libiiwa.protocol import Command, ControlMode, command_frame

cabinet = ptp_cabinet()
ptp_segment(cabinet, 0, duration=0.1)
cabinet.handle(command_frame(Command.SET_CONTROL_MODE, ControlMode.JOINT_IMPEDANCE))
cabinet.advance(0.01)
cabinet = slot_cabinet()
cabinet.handle(command_frame(Command.SET_CONTROL_MODE, ControlMode.CARTESIAN_SINE_IMPEDANCE))
rng = np.random.default_rng(0)
for _ in range(2):
    slot_step(cabinet, rng)
"""


def _timed(command, **environment) -> float:
    start = time.perf_counter()
    subprocess.run(command, check=True, cwd=ROOT, env={**os.environ, **environment}, stdout=subprocess.DEVNULL)
    return time.perf_counter() - start


def main() -> None:
    bare = _timed([sys.executable, "-c", "pass"])
    with tempfile.TemporaryDirectory() as cache:
        work = [sys.executable, "-c", _WORK, ROOT]
        cold = _timed(work, NUMBA_CACHE_DIR=cache)
        warm = [_timed(work, NUMBA_CACHE_DIR=cache) for _ in range(2)]
    print(f"first run, empty numba cache: {cold:.1f} s")
    print(f"warm start (cache filled):    {min(warm):.2f} s, {max(warm):.2f} s")
    print(f"bare interpreter start:       {bare:.2f} s")


if __name__ == "__main__":
    main()
