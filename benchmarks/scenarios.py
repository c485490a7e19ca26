"""The simulated workloads the benchmarks time (run.py) and count (instructions.py), defined once,
and the baseline they are measured against: bare MuJoCo steps of the same model from the same states."""

from __future__ import annotations

import math
import os
import sys

import time

import mujoco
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


def ptp_segment(cabinet: Cabinet, index: int, duration: float | None = None, advance=None) -> float:
    """Command the PTP to the target or home (alternately) and simulate ``duration`` seconds (None:
    just the motion, so that the next one follows back to back); returns the simulated seconds.
    ``advance(seconds)`` simulates (default: the cabinet's own)."""
    target = PTP_TARGET if index % 2 == 0 else cabinet.home
    cabinet.handle(command_frame(Command.JOINT_POSITION, *target))
    segment = cabinet.arm.motion_duration if duration is None else duration
    (advance or cabinet.advance)(segment)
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


def slot_step(cabinet: Cabinet, rng: np.random.Generator, advance=None) -> float:
    """One servo step of the study's extraction: 1 cm along Y plus U(−1, 1) cm on X and Z from
    the measured TCP, then 1/15 s of simulation; returns the simulated seconds."""
    tcp = cabinet.handle(command_frame(Command.EMPTY))[22:25]
    step = [rng.uniform(-10, 10), 10.0, rng.uniform(-10, 10)]
    cabinet.handle(command_frame(Command.CARTESIAN_POSE, *(tcp + step), math.nan, math.nan, math.nan))
    (advance or cabinet.advance)(1 / SERVO_RATE)
    return 1 / SERVO_RATE


class PhysicsBaseline:
    """Records the plant's state every ``every`` ticks of a run (``advance`` replaces the cabinet's)
    and times bare ``mj_step`` from each recorded state for the ticks that followed it, under the
    torques last applied: what the physics alone costs for the same simulated time. The copies'
    MjData are allocated before the run (``reserve``): one costs ~0.4 ms, a third of 50 ticks;
    copying a state into one costs the run well under 1 %."""

    def __init__(self, cabinet: Cabinet, every: int = 50) -> None:
        self.cabinet, self.every = cabinet, every
        self.model = cabinet.world.mj_model
        self.states: list[tuple[mujoco.MjData, int]] = []
        self._spare: list[mujoco.MjData] = []

    def reserve(self, seconds: float) -> None:
        """Allocate the copies a run of ``seconds`` simulated seconds will record (call before timing it)."""
        ticks = int(round(seconds / self.model.opt.timestep))
        self._spare.extend(mujoco.MjData(self.model) for _ in range(ticks // self.every + 2))

    def advance(self, seconds: float) -> None:
        dt = self.cabinet.world.mj_model.opt.timestep
        ticks = int(round(seconds / dt))
        while ticks > 0:
            chunk = min(self.every, ticks)
            state = self._spare.pop() if self._spare else mujoco.MjData(self.model)
            mujoco.mj_copyData(state, self.model, self.cabinet.world.mj_data)
            self.states.append((state, chunk))
            self.cabinet.advance(chunk * dt)
            ticks -= chunk

    def seconds_per_step(self) -> float:
        """Wall-clock seconds of one bare mj_step, over all recorded states (consumes them)."""
        start, steps = time.perf_counter(), 0
        for state, ticks in self.states:
            mujoco.mj_step(self.model, state, ticks)
            steps += ticks
        elapsed = time.perf_counter() - start
        self.states.clear()
        return elapsed / max(steps, 1)
