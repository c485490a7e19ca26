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


class StateLog:
    """MuJoCo states of a run, recorded as it goes, and the bare physics' cost from them. A state is
    MuJoCo's integration state (``mj_getState``: time, positions, velocities, controls, applied
    forces, the solver's warm start: what ``mj_step`` continues from, bit for bit) in a row of
    an array allocated beforehand. Copying a whole ``MjData`` instead (``mj_copyData``, as this
    benchmark once did) took ~250 µs for the slot scene's 13.6 MB arena, several µs per tick of
    the run it was meant to observe, and left the run's caches cold."""

    SPEC = mujoco.mjtState.mjSTATE_INTEGRATION

    def __init__(self, model: mujoco.MjModel, capacity: int) -> None:
        self.model, self.count = model, 0
        self.states = np.empty((capacity, mujoco.mj_stateSize(model, self.SPEC)))
        self.ticks = np.zeros(capacity, dtype=np.int64)
        self._data = mujoco.MjData(model)

    def record(self, data: mujoco.MjData, ticks: int, grow: bool = False) -> bool:
        """Keep the state of ``data``, from which ``ticks`` ticks follow; when full, False, or
        with ``grow`` twice the room (an allocation inside the run: reserve enough instead)."""
        if self.count == len(self.states):
            if not grow:
                return False
            self.states = np.concatenate([self.states, np.empty_like(self.states)])
            self.ticks = np.concatenate([self.ticks, np.zeros_like(self.ticks)])
        mujoco.mj_getState(self.model, data, self.states[self.count], self.SPEC)
        self.ticks[self.count] = ticks
        self.count += 1
        return True

    def clear(self) -> None:
        self.count = 0

    def bare_seconds(self) -> tuple[float, int]:
        """(wall-clock seconds, ticks) of bare ``mj_step`` from every recorded state for the ticks
        that followed it, under the controls and forces last applied; the state is set outside
        the timed calls."""
        elapsed, stepped, data = 0.0, 0, self._data
        for state, ticks in zip(self.states[:self.count], self.ticks[:self.count].tolist()):
            mujoco.mj_setState(self.model, data, state, self.SPEC)
            start = time.perf_counter()
            mujoco.mj_step(self.model, data, ticks)
            elapsed += time.perf_counter() - start
            stepped += ticks
        return elapsed, stepped


class PhysicsBaseline:
    """Records the plant's state every ``every`` ticks of a run (``advance`` replaces the cabinet's)
    and times bare ``mj_step`` from each recorded state for the ticks that followed it, under the
    torques last applied: what the physics alone costs for the same simulated time (``StateLog``)."""

    def __init__(self, cabinet: Cabinet, every: int = 50) -> None:
        self.cabinet, self.every = cabinet, every
        self.model = cabinet.world.mj_model
        self.log: StateLog | None = None

    def reserve(self, seconds: float) -> None:
        """Room for the states of a run of ``seconds`` simulated seconds (call before timing it),
        advanced in steps of at least ``every`` ticks (a step splits into two chunks at most)."""
        ticks = int(round(seconds / self.model.opt.timestep))
        self.log = StateLog(self.model, 2 * (ticks // self.every + 2))

    def advance(self, seconds: float) -> None:
        if self.log is None:
            self.reserve(seconds)
        dt = self.model.opt.timestep
        ticks = int(round(seconds / dt))
        while ticks > 0:
            chunk = min(self.every, ticks)
            self.log.record(self.cabinet.world.mj_data, chunk, grow=True)
            self.cabinet.advance(chunk * dt)
            ticks -= chunk

    def seconds_per_step(self) -> float:
        """Wall-clock seconds of one bare mj_step, over all recorded states (consumes them)."""
        elapsed, steps = self.log.bare_seconds() if self.log is not None else (0.0, 0)
        if self.log is not None:
            self.log.clear()
        return elapsed / max(steps, 1)
