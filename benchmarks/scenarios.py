"""The simulated workloads the benchmarks time (run.py) and count (instructions.py), defined once."""

from __future__ import annotations

import math
import os
import sys

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
if ROOT not in sys.path:
    sys.path.insert(0, ROOT)

from cabinet_emulator.cabinet import Cabinet  # noqa: E402
from cabinet_emulator.scenes import peg_tool  # noqa: E402
from libiiwa.protocol import Command, ControlInterface, ControlMode, MotionType, command_frame  # noqa: E402

PTP_TARGET = np.radians([40, 50, -20, -60, 30, 70, 20])   # from home: 0.74 s at full speed
SERVO_RATE = 15.0   # Hz, the overlay study's command rate


def ptp_cabinet() -> Cabinet:
    return Cabinet(clock="manual")


def ptp_segment(cabinet: Cabinet, index: int, duration: float | None = None) -> float:
    """Command the PTP to the target or home (alternately) and simulate ``duration`` seconds (None:
    just the motion, so that the next one follows back to back); returns the simulated seconds."""
    target = PTP_TARGET if index % 2 == 0 else cabinet.home
    cabinet.handle(command_frame(Command.JOINT_POSITION, *target))
    segment = cabinet.arm.motion_duration if duration is None else duration
    cabinet.advance(segment)
    return segment


def slot_cabinet() -> Cabinet:
    """The peg in the slot under Cartesian impedance (3500 N/m), servo interface, LIN."""
    cabinet = Cabinet(clock="manual", scene="slot", tools=[("peg", peg_tool())])
    for frame in (command_frame(Command.SET_TOOL, 0),
                  command_frame(Command.SET_CARTESIAN_STIFFNESS, 3500, 3500, 3500, 200, 200, 200, 100),
                  command_frame(Command.SET_CONTROL_MODE, ControlMode.CARTESIAN_IMPEDANCE),
                  command_frame(Command.SET_CONTROL_INTERFACE, ControlInterface.SERVO),
                  command_frame(Command.SET_MOTION_TYPE, MotionType.LIN)):
        cabinet.handle(frame)
    return cabinet


def slot_step(cabinet: Cabinet, rng: np.random.Generator) -> float:
    """One servo step of the study's extraction: 1 cm along Y plus U(−1, 1) cm on X and Z from
    the measured TCP, then 1/15 s of simulation; returns the simulated seconds."""
    tcp = cabinet.handle(command_frame(Command.EMPTY))[22:25]
    step = [rng.uniform(-10, 10), 10.0, rng.uniform(-10, 10)]
    cabinet.handle(command_frame(Command.CARTESIAN_POSE, *(tcp + step), math.nan, math.nan, math.nan))
    cabinet.advance(1 / SERVO_RATE)
    return 1 / SERVO_RATE
