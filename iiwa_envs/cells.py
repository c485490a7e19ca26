"""Where an extraction environment's robot is: a simulated cell or a real (or daemon) one.

The environment moves the robot only through its LibIiwa client; a cell provides that client, puts
the cube in its seat at a reset, and paces the steps:

* ``SimulatedCell``: an in-process emulator with the manual clock. A reset places the base and
  stands the arm in its seat directly (no motion needs simulating), so episodes that start alike
  run alike, to the last digit. The client's frames are served in the calling thread by default
  (``transport="inline"``: the same bytes as over TCP, without the thread hand-offs that would
  cost more than the physics), or over loopback TCP (``"tcp"``).
* ``RobotCell``: a connected LibIiwa (the daemon or a real cabinet) and the seat's pose, the task
  frame, given by the user. A reset retreats along the slot and re-inserts the cube with slow,
  compliant, force-guarded standard motions; steps are paced by the wall clock.

Pacing: a step lasts 1/rate s and the state is read every 1/monitor_rate s within it (the force
stop watches those samples). Step k ends at k/rate s after the episode began, so the rate holds
on average without drift (on the manual clock: 1/15 s is 66.7 ticks, so 67, 67, 66, ...).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Callable, Optional

import numpy as np

from libiiwa import ControlInterface, ControlMode, ExecutionType, LibIiwa, MotionType, RobotState
from libiiwa.transforms import abc_to_matrix, matrix_to_abc

__all__ = ["TaskFrame", "SimulatedCell", "RobotCell", "ResetFailed", "WallClock", "ManualClock"]

# Wall-clock bound on one exchange with an in-process emulator: only there so that a bug fails
# instead of hanging (a synchronous motion on the manual clock simulates itself quickly).
EXCHANGE_TIMEOUT = 120.0


class ResetFailed(RuntimeError):
    """A real cell could not bring the cube back into its seat (the message says where it stopped)."""


@dataclass(frozen=True)
class TaskFrame:
    """The seated cube's TCP pose in the robot's base frame: position [m] and rotation, whose z axis
    points into the slot; ``travel`` [m] is how far the cube moves out until it is clear."""

    position: np.ndarray
    rotation: np.ndarray
    travel: float

    @classmethod
    def from_pose(cls, pose, travel: float, degrees: bool = False, millimeters: bool = False) -> "TaskFrame":
        """From (x, y, z, A, B, C): metres and radians unless told otherwise."""
        values = np.asarray(pose, dtype=np.float64).reshape(-1)
        if values.shape != (6,) or not np.isfinite(values).all():
            raise ValueError(f"a task frame is 6 finite values x, y, z, A, B, C, got {np.asarray(pose).tolist()}")
        if not (math.isfinite(travel) and travel > 0):
            raise ValueError(f"travel must be a length > 0 m, got {travel!r}")
        position = values[:3] / 1000.0 if millimeters else values[:3]
        angles = np.radians(values[3:]) if degrees else values[3:]
        return cls(position, abc_to_matrix(angles), float(travel))

    @property
    def opening_direction(self) -> np.ndarray:
        return -self.rotation[:, 2]

    @property
    def orientation(self) -> np.ndarray:
        """KUKA A, B, C [rad] of the seated TCP."""
        return matrix_to_abc(self.rotation)

    def locate(self, position):
        """(distance out of the seat along the slot, distance off the slot's axis) of a TCP position [m]."""
        offset = np.asarray(position, dtype=np.float64) - self.position
        along = float(offset.dot(self.opening_direction))
        return along, float(np.linalg.norm(offset - along * self.opening_direction))


Monitor = Callable[[RobotState], bool]


class _Clock:
    """Step pacing: ``wait_step(iiwa, monitor)`` returns the state at the end of the next step, or
    at the first sample for which ``monitor`` returned True."""

    def __init__(self, rate: float, monitor_rate: float) -> None:
        if not (math.isfinite(rate) and rate > 0):
            raise ValueError(f"rate must be > 0 Hz, got {rate!r}")
        if not (math.isfinite(monitor_rate) and monitor_rate >= rate):
            raise ValueError(f"monitor_rate must be at least the step rate {rate} Hz, got {monitor_rate!r}")
        self.rate, self.monitor_rate = float(rate), float(monitor_rate)
        self.steps = 0

    def begin(self) -> None:
        self.steps = 0


class ManualClock(_Clock):
    """Steps on an in-process emulator's manual clock, in whole control ticks."""

    def __init__(self, emulator, rate: float, monitor_rate: float) -> None:
        super().__init__(rate, monitor_rate)
        self.emulator = emulator
        self.dt = float(emulator.arm.dt)
        self.sample_ticks = max(1, int(round(1.0 / monitor_rate / self.dt)))

    def _tick_at(self, step: int) -> int:
        return int(round(step / self.rate / self.dt))

    def wait_step(self, iiwa: LibIiwa, monitor: Monitor) -> RobotState:
        ticks = self._tick_at(self.steps + 1) - self._tick_at(self.steps)
        self.steps += 1
        state = None
        while ticks > 0:
            chunk = min(self.sample_ticks, ticks)
            self.emulator.advance(chunk * self.dt)
            ticks -= chunk
            state = iiwa.state()
            if monitor(state):
                break
        return state if state is not None else iiwa.state()


class WallClock(_Clock):
    """Steps in real time, polling the cabinet between samples. A step that starts late (a slow
    link, a busy host) is shortened to keep the schedule; one that starts more than a whole
    period late moves the schedule on, and counts in ``late_steps``."""

    def __init__(self, rate: float, monitor_rate: float) -> None:
        super().__init__(rate, monitor_rate)
        self.late_steps = 0
        self._origin = time.monotonic()

    def begin(self) -> None:
        super().begin()
        self.late_steps = 0
        self._origin = time.monotonic()

    def wait_step(self, iiwa: LibIiwa, monitor: Monitor) -> RobotState:
        period, sample = 1.0 / self.rate, 1.0 / self.monitor_rate
        self.steps += 1
        deadline = self._origin + self.steps * period
        if time.monotonic() > deadline:
            self.late_steps += 1
            self._origin = time.monotonic() - (self.steps - 1) * period
            deadline = self._origin + self.steps * period
        while True:
            state = iiwa.state()
            now = time.monotonic()
            if monitor(state) or now >= deadline:
                return state
            time.sleep(min(sample, deadline - now))


class SimulatedCell:
    """The extraction set-up on an in-process emulator (manual clock), randomised at every reset."""

    simulated = True

    def __init__(self, scene: Optional[dict] = None, robot: str = "iiwa14", sensor_filter: float = 0.01,
                 rate: float = 15.0, monitor_rate: float = 100.0, transport: str = "inline") -> None:
        from cabinet_emulator import Emulator
        from cabinet_emulator.model import RobotModel
        from cabinet_emulator.slotted_base import SlottedBase, cube_tool, extraction_geometry

        self.scene = dict(scene or {})
        extraction_geometry(**self.scene)            # bad options fail here, before anything starts
        if transport not in ("inline", "tcp"):
            raise ValueError(f"transport must be 'inline' (frames served in this thread) or 'tcp', got {transport!r}")
        tool = cube_tool(**self.scene)
        self.emulator = Emulator(robot=robot, scene="extraction", clock="manual", tools=[("cube", tool)],
                                 scene_options=self.scene, sensor_filter=sensor_filter)
        self.emulator.start()
        try:
            self.iiwa = self.emulator.client(inline=transport == "inline", timeout=EXCHANGE_TIMEOUT)
            self.base = SlottedBase(self.emulator.world)
            model = RobotModel(robot)
            model.set_tool(tool)
            from cabinet_emulator.seating import Seating

            self.seating = Seating(model, self.base)
            self.clock = ManualClock(self.emulator, rate, monitor_rate)
        except BaseException:
            self.emulator.close()
            raise
        self.tool = 0
        self._renderer = None
        self.seat = None

    def prepare(self, scenario) -> TaskFrame:
        """Place the base for ``scenario`` and stand the arm in its seat (raises Unreachable)."""
        with self.emulator.cabinet.lock:
            self.seat = self.seating.solve(scenario.polar, scenario.azimuth, scenario.roll,
                                           scenario.gap, scenario.friction)
            self.emulator.place_arm(self.seat.q)
        return TaskFrame(self.base.seat_position.copy(), self.seat.rotation.copy(), self.base.travel)

    def render(self, width: int = 640, height: int = 480) -> np.ndarray:
        from .rendering import render_world

        with self.emulator.cabinet.lock:
            direction = self.base.opening_direction
            self._renderer, image = render_world(self.emulator.world, self._renderer, width, height,
                                                 look_at=self.base.seat_position + 0.1 * direction, across=direction)
        return image

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
        self.emulator.close()


class RobotCell:
    """A real cell: the user's connected LibIiwa and the task frame (the seated cube's TCP pose).

    ``prepare`` returns the cube to its seat with standard, synchronous, force-guarded motions in
    Cartesian impedance: straight out along the slot if the cube is in or at it, else a PTP to a
    point ``clearance`` beyond the slot's mouth (start the robot where that way is free), then a
    slow LIN into the seat. A motion stopped by the force condition, or an arm short of the seat by
    more than ``tolerance``, raises ResetFailed: nothing is forced.
    """

    simulated = False

    def __init__(self, iiwa: LibIiwa, frame: TaskFrame, tool: Optional[int] = 0, rate: float = 15.0,
                 monitor_rate: float = 100.0, speed: float = 0.05, clearance: float = 0.03,
                 force_limit: float = 60.0, tolerance: float = 0.003, stiffness: float = 5000.0,
                 clock=None) -> None:
        if not isinstance(iiwa, LibIiwa):
            raise TypeError(f"iiwa must be a connected libiiwa.LibIiwa, got {type(iiwa).__name__}")
        for name, value in (("speed", speed), ("clearance", clearance), ("force_limit", force_limit),
                            ("tolerance", tolerance), ("stiffness", stiffness)):
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be > 0, got {value!r}")
        self.iiwa, self.frame, self.tool = iiwa, frame, tool
        self.speed, self.clearance, self.force_limit = float(speed), float(clearance), float(force_limit)
        self.tolerance, self.stiffness = float(tolerance), float(stiffness)
        self.clock = clock if clock is not None else WallClock(rate, monitor_rate)
        self.emulator = None

    def prepare(self, scenario=None) -> TaskFrame:
        iiwa, frame = self.iiwa, self.frame
        orientation = frame.orientation
        entry = frame.position + (frame.travel + self.clearance) * frame.opening_direction
        iiwa.command_stop()
        if self.tool is not None:
            iiwa.set_tool(self.tool)
        iiwa.set_control_interface(ControlInterface.STANDARD)
        iiwa.set_execution_type(ExecutionType.SYNCHRONOUS)
        iiwa.set_desired_cartesian_velocity(self.speed)
        iiwa.set_desired_joint_velocity_rel(0.2)
        iiwa.set_cartesian_stiffness((self.stiffness,) * 3, (300.0,) * 3)
        iiwa.set_cartesian_damping((0.7,) * 3, (0.7,) * 3)
        iiwa.set_control_mode(ControlMode.CARTESIAN_IMPEDANCE)
        iiwa.set_force_condition((self.force_limit,) * 3)
        along, off_axis = frame.locate(iiwa.state().tcp_position)
        # In the slot or in front of its mouth: straight out along it; anywhere else a PTP.
        in_line = off_axis <= self.clearance and -self.tolerance <= along <= frame.travel + self.clearance
        iiwa.set_motion_type(MotionType.LIN if in_line else MotionType.PTP)
        self._move(entry, orientation, "out of the slot" if in_line else "to the slot's mouth")
        iiwa.set_motion_type(MotionType.LIN)
        self._move(frame.position, orientation, "into the seat")
        state = iiwa.state()
        error = float(np.linalg.norm(np.asarray(state.tcp_position) - frame.position))
        if error > self.tolerance:
            raise ResetFailed(f"the cube stopped {1000 * error:.1f} mm from its seat "
                              f"(tolerance {1000 * self.tolerance:.1f} mm)")
        iiwa.reset_conditions()
        return frame

    def _move(self, position, orientation, what: str) -> None:
        self.iiwa.command_cartesian_pose(position, orientation)
        state = self.iiwa.state()
        if state.has_fired_condition:
            force = np.round(np.asarray(state.flange_force), 1).tolist()
            along, off_axis = self.frame.locate(state.tcp_position)
            raise ResetFailed(f"the force condition ({self.force_limit:g} N) stopped the move {what} "
                              f"at flange force {force} N, {1000 * along:.1f} mm out of the seat and "
                              f"{1000 * off_axis:.1f} mm off the slot's axis")

    def render(self, width: int = 640, height: int = 480) -> np.ndarray:
        raise NotImplementedError("rendering needs the simulated cell")

    def close(self) -> None:
        pass
