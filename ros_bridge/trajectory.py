"""The control_msgs/FollowJointTrajectory state machine, without ROS and without I/O.

``TrajectoryFollower`` decides; the caller (``ros_bridge.core.Bridge``) polls the robot, calls
``step(state)`` at its trajectory rate and sends the commands each step returns. Goals, feedback
and results are plain dicts with the action's field names (``trajectory``, ``goal_tolerance``;
``header``, ``joint_names``, ``desired``, ``actual``, ``error``; ``error_code``, ``error_string``).

How a goal runs:
  * **Acceptance** (``submit``): the goal names some or all of the 7 joints, in any order
    (unnamed joints keep their position: they are sent as NaN). Refused with INVALID_JOINTS for
    empty, unknown or repeated-in-tolerance names; INVALID_GOAL for no points, repeated names,
    a point whose ``positions`` length differs from ``joint_names``, non-finite values, a target
    outside the joint limits, a multi-DOF trajectory, or **while another goal is active** (goals
    are not preempted: cancel the running one first — a robot arm should not be retargeted
    silently to a trajectory that may start elsewhere).
  * **Points**: ``follow_all`` (default) keeps every point, otherwise only the last one. Each step
    skips every point whose L1 distance to the arm (the sum over the goal's joints of
    |target − current|, rad) is ≤ ``update_threshold`` (default 0.5 rad, as the original ROS 1
    node), then commands the first point beyond it with ``command_joint_position`` — so the first
    step always commands something (the original aborted before its first point when no motion was
    active) and a dense trajectory (MoveIt) does not crawl one point per step. ``time_from_start``,
    velocities and accelerations are ignored, as in the original: the speed comes from the
    cabinet's joint limits. The caller runs the points in the standard interface, asynchronously,
    so that each new point replaces the running motion without stopping.
  * **Success**: the last point is commanded, every goal joint is within its goal tolerance
    (``goal_tolerance[].position`` if > 0, unlimited if < 0, else ``default_tolerance`` = 0.01 rad)
    and the arm is at rest (every |joint velocity| ≤ ``rest_velocity`` = 0.01 rad/s).
  * **Abort** (each with a standard error code and an ``error_string``):
      - the robot is not ready to move → INVALID_GOAL;
      - a command was refused (``command_failed``) → INVALID_GOAL;
      - a stop condition fired, the cabinet reported a new motion error (−13/−14), or the arm came to rest (no active
        motion) short of an intermediate point → PATH_TOLERANCE_VIOLATED;
      - the arm came to rest outside the goal tolerance of the last point → GOAL_TOLERANCE_VIOLATED.
    Every abort also stops the robot.
  * **Cancel**: stops the robot (``command_stop``) and ends the goal as canceled (SUCCESSFUL).
"""

from __future__ import annotations

import dataclasses
import enum
import math
from typing import List, Mapping, Optional, Sequence

import numpy as np

from libiiwa.arguments import JOINT_LIMITS
from libiiwa.protocol import Error, snap_to_limits
from libiiwa.state import RobotState

from .messages import header, time_msg, trajectory_point

__all__ = ["ErrorCode", "Command", "Outcome", "Decision", "Step", "TrajectoryFollower"]


class ErrorCode(enum.IntEnum):
    """control_msgs/action/FollowJointTrajectory Result.error_code."""

    SUCCESSFUL = 0
    INVALID_GOAL = -1
    INVALID_JOINTS = -2
    OLD_HEADER_TIMESTAMP = -3
    PATH_TOLERANCE_VIOLATED = -4
    GOAL_TOLERANCE_VIOLATED = -5


@dataclasses.dataclass(frozen=True)
class Command:
    """A LibIiwa method to call and its arguments."""

    method: str
    args: tuple = ()


STOP = Command("command_stop")

#: Codes the cabinet sets when a running motion fails (a limit aborted it).
MOTION_ERRORS = (Error.SYNCHRONOUS_MOTION_ERROR, Error.ASYNCHRONOUS_MOTION_ERROR)


@dataclasses.dataclass(frozen=True)
class Outcome:
    """How a goal ended: ``status`` is "succeeded", "aborted" or "canceled"."""

    status: str
    error_code: ErrorCode
    error_string: str = ""

    @property
    def result(self) -> dict:
        """The action's Result message."""
        return {"error_code": int(self.error_code), "error_string": self.error_string}


@dataclasses.dataclass(frozen=True)
class Decision:
    """Whether ``submit`` accepted a goal; a rejection carries the code and reason.

    ``goal_id`` is 0 from the follower; the bridge numbers accepted goals."""

    accepted: bool
    error_code: ErrorCode = ErrorCode.SUCCESSFUL
    error_string: str = ""
    goal_id: int = 0


@dataclasses.dataclass
class Step:
    """What one step asks for: commands to send (in order), feedback to publish, the end of the goal."""

    commands: List[Command] = dataclasses.field(default_factory=list)
    feedback: Optional[dict] = None
    outcome: Optional[Outcome] = None


class GoalRejected(Exception):
    def __init__(self, code: ErrorCode, reason: str) -> None:
        super().__init__(reason)
        self.code = code


@dataclasses.dataclass
class _Goal:
    names: List[str]                 # as the goal gives them
    joints: np.ndarray               # their indices into J1..J7
    targets: List[np.ndarray]        # 7-vectors, NaN for joints the goal does not name
    times: List[dict]                # time_from_start of each kept point
    tolerance: np.ndarray            # per goal joint [rad]
    index: int = 0                   # the point being approached
    commanded: bool = False          # a point has been sent (the state now reflects a motion of ours)
    error_at_start: object = None    # the cabinet's sticky last error when the goal started

    @property
    def last(self) -> bool:
        return self.index == len(self.targets) - 1


class TrajectoryFollower:
    def __init__(self, joint_names: Sequence[str], follow_all: bool = True, update_threshold: float = 0.5,
                 default_tolerance: float = 0.01, rest_velocity: float = 0.01) -> None:
        if len(joint_names) != 7:
            raise ValueError(f"the iiwa has 7 joints, got names {list(joint_names)}")
        self.joint_names = list(joint_names)
        self.follow_all = bool(follow_all)
        self.update_threshold = float(update_threshold)
        self.default_tolerance = float(default_tolerance)
        self.rest_velocity = float(rest_velocity)
        self._goal: Optional[_Goal] = None

    @property
    def active(self) -> bool:
        return self._goal is not None

    # -- acceptance ---------------------------------------------------------------------------------

    def submit(self, goal: Mapping) -> Decision:
        """Accept (and make active) or reject a FollowJointTrajectory goal."""
        if self._goal is not None:
            return Decision(False, ErrorCode.INVALID_GOAL,
                            "a trajectory goal is already active (goals are not preempted): cancel it first")
        try:
            self._goal = self._parse(goal)
        except GoalRejected as rejection:
            return Decision(False, rejection.code, str(rejection))
        return Decision(True)

    def _parse(self, goal: Mapping) -> _Goal:
        trajectory = goal["trajectory"]
        names = [str(n) for n in trajectory["joint_names"]]
        points = list(trajectory["points"])
        multi_dof = goal.get("multi_dof_trajectory")
        if multi_dof and (multi_dof.get("points") or multi_dof.get("joint_names")):
            raise GoalRejected(ErrorCode.INVALID_GOAL, "multi-DOF trajectories are not supported")
        if not names:
            raise GoalRejected(ErrorCode.INVALID_JOINTS, "trajectory.joint_names is empty")
        known = {n: i for i, n in enumerate(self.joint_names)}
        unknown = [n for n in names if n not in known]
        if unknown:
            raise GoalRejected(ErrorCode.INVALID_JOINTS,
                               f"unknown joint names {unknown}; this robot's joints are {self.joint_names}")
        repeated = sorted({n for n in names if names.count(n) > 1})
        if repeated:
            raise GoalRejected(ErrorCode.INVALID_GOAL, f"joint names repeated: {repeated}")
        if not points:
            raise GoalRejected(ErrorCode.INVALID_GOAL, "the trajectory has no points")
        joints = np.array([known[n] for n in names])
        targets, times = [], []
        for number, point in enumerate(points):
            positions = np.array([float(v) for v in point["positions"]])
            if positions.size != len(names):
                raise GoalRejected(ErrorCode.INVALID_GOAL, f"point {number} has {positions.size} positions "
                                                           f"for {len(names)} joint names")
            if not np.isfinite(positions).all():
                raise GoalRejected(ErrorCode.INVALID_GOAL, f"point {number} has non-finite positions "
                                                           f"{positions.tolist()}")
            positions, outside = snap_to_limits(positions, -JOINT_LIMITS[joints], JOINT_LIMITS[joints])
            if outside.any():
                which = [names[i] for i in np.flatnonzero(outside)]
                raise GoalRejected(ErrorCode.INVALID_GOAL, f"point {number} is outside the joint limits on {which}")
            target = np.full(7, math.nan)
            target[joints] = positions
            targets.append(target)
            times.append(time_msg(point.get("time_from_start", 0.0)))
        if not self.follow_all:
            targets, times = targets[-1:], times[-1:]
        return _Goal(names, joints, targets, times, self._tolerances(goal.get("goal_tolerance", ()), names))

    def _tolerances(self, entries, names: List[str]) -> np.ndarray:
        tolerance = np.full(len(names), self.default_tolerance)
        for entry in entries:
            name = str(entry["name"])
            if name not in names:
                raise GoalRejected(ErrorCode.INVALID_JOINTS, f"goal_tolerance names {name!r}, "
                                                             f"which is not in trajectory.joint_names")
            value = float(entry["position"])
            if value > 0:
                tolerance[names.index(name)] = value
            elif value < 0:        # −1: "erased", no restriction
                tolerance[names.index(name)] = math.inf
        return tolerance

    # -- execution ----------------------------------------------------------------------------------

    def step(self, state: RobotState, stamp=0.0) -> Step:
        """One control step on a fresh state: the commands to send, feedback, maybe the outcome."""
        goal = self._goal
        if goal is None:
            return Step()
        if not state.is_ready_to_move:
            return self.abort(ErrorCode.INVALID_GOAL, "the robot is not ready to move")
        if goal.commanded:
            if state.has_fired_condition:
                return self.abort(ErrorCode.PATH_TOLERANCE_VIOLATED,
                                  f"a stop condition fired and broke the motion towards point {goal.index}")
            if state.last_error != goal.error_at_start and state.last_error in MOTION_ERRORS:
                name = getattr(state.last_error, "name", str(state.last_error))
                return self.abort(ErrorCode.PATH_TOLERANCE_VIOLATED,
                                  f"the cabinet reported {name} during the trajectory")
        else:
            goal.error_at_start = state.last_error

        q, qd = state.joint_position, state.joint_velocity
        j = goal.joints
        commands: List[Command] = []
        start = goal.index
        while not goal.last and self._distance(goal, q) <= self.update_threshold:
            goal.index += 1
        if goal.index != start or not goal.commanded:
            commands.append(Command("command_joint_position", (goal.targets[goal.index].tolist(),)))
            goal.commanded = True
            return Step(commands, self._feedback(goal, state, stamp))

        at_rest = bool(np.all(np.abs(qd) <= self.rest_velocity))
        stopped = at_rest and not state.has_active_motion
        error = np.abs(goal.targets[goal.index][j] - q[j])
        if goal.last:
            if at_rest and np.all(error <= goal.tolerance):
                self._goal = None
                return Step([], self._feedback(goal, state, stamp), Outcome("succeeded", ErrorCode.SUCCESSFUL))
            if stopped:
                worst = int(np.argmax(error - goal.tolerance))
                return self.abort(ErrorCode.GOAL_TOLERANCE_VIOLATED,
                                  f"the arm came to rest {error[worst]:.4f} rad from the last point on "
                                  f"{goal.names[worst]} (tolerance {goal.tolerance[worst]:g} rad)")
        elif stopped:
            return self.abort(ErrorCode.PATH_TOLERANCE_VIOLATED,
                              f"the arm came to rest {self._distance(goal, q):.4f} rad (L1) from point "
                              f"{goal.index}, beyond the update threshold {self.update_threshold:g} rad")
        return Step([], self._feedback(goal, state, stamp))

    @staticmethod
    def _distance(goal: _Goal, q) -> float:
        j = goal.joints
        return float(np.abs(goal.targets[goal.index][j] - np.asarray(q)[j]).sum())

    def _feedback(self, goal: _Goal, state: RobotState, stamp) -> dict:
        j = goal.joints
        desired = goal.targets[goal.index][j]
        actual = state.joint_position[j]
        return {
            "header": header(stamp),
            "joint_names": list(goal.names),
            "desired": trajectory_point(desired, (), goal.times[goal.index]),
            "actual": trajectory_point(actual, state.joint_velocity[j]),
            "error": trajectory_point(desired - actual),
        }

    # -- ending a goal from outside -------------------------------------------------------------------

    def cancel(self) -> Optional[Step]:
        """Stop the robot and end the goal as canceled; None when no goal is active (cancel refused)."""
        if self._goal is None:
            return None
        self._goal = None
        return Step([STOP], None, Outcome("canceled", ErrorCode.SUCCESSFUL, "canceled: the robot was stopped"))

    def abort(self, code: ErrorCode, reason: str) -> Step:
        """End the active goal as aborted, stopping the robot."""
        self._goal = None
        return Step([STOP], None, Outcome("aborted", ErrorCode(code), reason))

    def command_failed(self, reason: str) -> Step:
        """A command of this goal was refused (by the client's checks or the cabinet)."""
        return self.abort(ErrorCode.INVALID_GOAL, f"a trajectory point was refused: {reason}")
