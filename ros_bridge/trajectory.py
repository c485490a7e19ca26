"""The control_msgs/FollowJointTrajectory state machine, without ROS and without I/O.

``TrajectoryFollower`` decides; the caller (``ros_bridge.core.Bridge``) polls the robot, calls
``step(state, now)`` at its trajectory rate and sends the commands each step returns, through the
cabinet's **servo interface**. Goals, feedback and results are plain dicts with the action's field
names. Times are seconds on the caller's clock (the node's ROS clock), the clock of
``trajectory.header.stamp``.

How a goal runs — the trajectory is followed **in time**, as joint_trajectory_controller does:
  * **Check** (``plan``, at goal time, no I/O): joint names (all or some of the 7, any order; unnamed
    joints hold where they are), one ``positions`` entry per name at every point, velocities and
    accelerations all given or all absent, ``time_from_start`` strictly increasing, finite values,
    tolerances that name goal joints. The trajectory is interpolated as JTC does (linear with
    positions only, cubic with velocities, quintic with accelerations; ``interpolation.JointSpline``)
    and the interpolation must stay inside the joint limits, below the velocity limits and (cubic,
    quintic) below the acceleration limits the caller gives (``Limits``): a faster plan is rejected
    with the joint, the time and both figures, never executed differently from its plan.
  * **Start** (``begin``, when execution starts): the robot must be ready and at rest. Without a
    header stamp the trajectory starts now; with one, at the stamp. A first point later than the
    start is reached from where the arm is (that first segment is checked like the rest); a
    trajectory already under way must be where the arm is, within ``START_TOLERANCE``, and at rest.
  * **Each step**: the spline's position at ``now + lookahead`` (per joint) is the servo target.
    The servo plans every target to be reached at rest, so it trails a moving target; the lookahead
    compensates, and adapts per joint to the lag it measures (``_LOOKAHEAD_GAIN``).
  * **Path**: until the last point's time, every goal joint must stay within its path tolerance of
    the interpolated position (and velocity, if given) → else PATH_TOLERANCE_VIOLATED. So do a robot
    that stops being ready, a servo motion that ends by itself, and a new motion error (−13/−14).
  * **Goal**: from the last point's time on, success once every goal joint is within its goal
    tolerance of the last point and slower than its velocity tolerance; after ``goal_time_tolerance``
    more → GOAL_TOLERANCE_VIOLATED.
  * **Tolerances** (``control_msgs/JointTolerance``): > 0 is the tolerance, 0 the default (the
    caller's ``Settings``), < 0 none. Acceleration tolerances other than 0 are refused: the cabinet
    reports no joint acceleration to check them against.
  * Every abort, and a cancel, stops the robot (``command_stop``).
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

from .interpolation import JointSpline
from .messages import header, seconds, trajectory_point

__all__ = ["ErrorCode", "Command", "Outcome", "Decision", "Step", "Limits", "Settings", "Plan",
           "GoalRejected", "TrajectoryFollower", "MAX_JOINT_VELOCITY", "MAX_JOINT_ACCELERATION", "START_TOLERANCE"]


class ErrorCode(enum.IntEnum):
    """control_msgs/action/FollowJointTrajectory Result.error_code."""

    SUCCESSFUL = 0
    INVALID_GOAL = -1
    INVALID_JOINTS = -2
    OLD_HEADER_TIMESTAMP = -3
    PATH_TOLERANCE_VIOLATED = -4
    GOAL_TOLERANCE_VIOLATED = -5


#: Published maximum joint speeds [rad/s] (KUKA's data sheets, as in the emulator's URDF).
MAX_JOINT_VELOCITY = {
    "iiwa14": np.radians([85.0, 85.0, 100.0, 75.0, 130.0, 135.0, 135.0]),
    "iiwa7": np.radians([98.0, 98.0, 100.0, 130.0, 140.0, 180.0, 180.0]),
}
#: Joint accelerations [rad/s²]: KUKA publishes none; these are drake's measured iiwa 14 values,
#: which the emulator also uses for both models.
MAX_JOINT_ACCELERATION = np.array([8.57, 8.57, 8.74, 11.36, 12.23, 15.72, 15.72])

#: How far [rad] a trajectory that is already under way when it starts may be from the arm (MoveIt's
#: default allowed_start_tolerance): the first servo target closes that gap at the servo's own pace.
START_TOLERANCE = 0.01

# Per step, the lookahead of a joint moves by this fraction of the lag measured on it (its position
# error over its planned velocity). The servo answers a new lookahead ~0.1 s (≈ 10 steps at 100 Hz)
# later, so a larger gain overshoots and rings; 0.1 settled best on the emulator.
_LOOKAHEAD_GAIN = 0.1
_LOOKAHEAD_RANGE = (0.0, 0.3)    # s
_LAG_STEP = 0.05                 # s, the largest correction one step takes
_LAG_MIN_SPEED = 0.05            # rad/s: slower joints say too little about the lag

#: Codes the cabinet sets when a running motion fails (a limit aborted it).
MOTION_ERRORS = (Error.SYNCHRONOUS_MOTION_ERROR, Error.ASYNCHRONOUS_MOTION_ERROR)


@dataclasses.dataclass(frozen=True)
class Command:
    """A LibIiwa method to call and its arguments."""

    method: str
    args: tuple = ()


STOP = Command("command_stop")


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
    """Whether a goal was accepted (or started); a refusal carries the code and reason.

    ``goal_id`` is 0 from the follower; the bridge numbers the goals it starts."""

    accepted: bool
    error_code: ErrorCode = ErrorCode.SUCCESSFUL
    error_string: str = ""
    goal_id: int = 0

    @property
    def result(self) -> dict:
        return {"error_code": int(self.error_code), "error_string": self.error_string}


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


@dataclasses.dataclass(frozen=True)
class Limits:
    """What a trajectory may ask of each joint: |q| ≤ position, |qd| ≤ velocity, |qdd| ≤ acceleration."""

    velocity: np.ndarray
    acceleration: np.ndarray
    why: str = ""                      # how the figures were made, for rejection messages
    position: np.ndarray = dataclasses.field(default_factory=lambda: JOINT_LIMITS.copy())

    @classmethod
    def of(cls, robot: str, velocity_rel: float, acceleration_rel: float) -> "Limits":
        """The published maxima of ``robot`` scaled by the relative joint limits."""
        if robot not in MAX_JOINT_VELOCITY:
            raise ValueError(f"unknown robot {robot!r}: use one of {sorted(MAX_JOINT_VELOCITY)}")
        return cls(MAX_JOINT_VELOCITY[robot] * velocity_rel, MAX_JOINT_ACCELERATION * acceleration_rel,
                   f"{robot} maxima × joint_velocity_rel {velocity_rel:g} / joint_acceleration_rel {acceleration_rel:g}")


@dataclasses.dataclass(frozen=True)
class Settings:
    """Defaults for what a goal leaves at 0, and the servo lookahead (the node's parameters)."""

    path_tolerance: float = 0.05           # rad, per joint, during the trajectory
    goal_tolerance: float = 0.01           # rad, per joint, at the end
    stopped_velocity_tolerance: float = 0.01   # rad/s: "at rest", at the start and at the end
    goal_time_tolerance: float = 0.5       # s after the last point's time
    lookahead: float = 0.08                # s, the servo target's initial lead


@dataclasses.dataclass(frozen=True)
class Plan:
    """A checked goal, not yet anchored to the arm: its points for the goal's joints."""

    names: List[str]
    joints: np.ndarray                     # indices of the goal's joints into J1..J7
    times: np.ndarray                      # time_from_start [s]
    positions: np.ndarray                  # (points, goal joints)
    velocities: Optional[np.ndarray]
    accelerations: Optional[np.ndarray]
    stamp: Optional[float]                 # header.stamp [s]; None: start when execution starts
    path_position: np.ndarray              # per goal joint [rad], inf = not checked
    path_velocity: np.ndarray
    goal_position: np.ndarray
    goal_velocity: np.ndarray
    goal_time: float                       # s


@dataclasses.dataclass
class _Goal:
    plan: Plan
    spline: JointSpline                    # all 7 joints, in seconds since ``origin``
    origin: float                          # the caller's time of time_from_start = 0
    error_at_start: object
    lookahead: np.ndarray                  # per joint [s]
    targets: int = 0                       # servo targets sent (or being sent)

    @property
    def end(self) -> float:
        return self.origin + float(self.plan.times[-1])


class TrajectoryFollower:
    def __init__(self, joint_names: Sequence[str], settings: Settings = Settings()) -> None:
        if len(joint_names) != 7:
            raise ValueError(f"the iiwa has 7 joints, got names {list(joint_names)}")
        self.joint_names = list(joint_names)
        self.settings = settings
        self._goal: Optional[_Goal] = None

    @property
    def active(self) -> bool:
        return self._goal is not None

    # -- checking a goal --------------------------------------------------------------------------

    def plan(self, goal: Mapping, limits: Limits, now: float) -> Plan:
        """The checked goal; raises GoalRejected with the action's error code and the reason."""
        try:
            plan = self._parse(goal)
        except GoalRejected:
            raise
        except (KeyError, TypeError, ValueError) as error:
            raise GoalRejected(ErrorCode.INVALID_GOAL, f"malformed goal: {type(error).__name__}: {error}") from None
        if plan.stamp is not None and plan.stamp + plan.times[-1] < now:
            raise GoalRejected(ErrorCode.OLD_HEADER_TIMESTAMP,
                               f"the trajectory (header.stamp {plan.stamp:.3f} s) ended {now - plan.stamp - plan.times[-1]:.3f} s ago")
        spline = JointSpline(plan.times, plan.positions, plan.velocities, plan.accelerations)
        self._check_limits(plan, spline, limits, np.arange(len(plan.names)))
        return plan

    def _parse(self, goal: Mapping) -> Plan:
        trajectory = goal["trajectory"]
        names = [str(n) for n in trajectory["joint_names"]]
        points = list(trajectory["points"])
        multi_dof = goal.get("multi_dof_trajectory")
        if (multi_dof and (multi_dof.get("points") or multi_dof.get("joint_names"))) or \
                goal.get("component_path_tolerance") or goal.get("component_goal_tolerance"):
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
        positions = self._field(points, "positions", len(names), required=True)
        velocities = self._field(points, "velocities", len(names))
        accelerations = self._field(points, "accelerations", len(names))
        if accelerations is not None and velocities is None:
            raise GoalRejected(ErrorCode.INVALID_GOAL, "the points give accelerations but no velocities")
        times = np.array([seconds(p.get("time_from_start", 0.0)) for p in points])
        if times[0] < 0 or np.any(np.diff(times) <= 0):
            raise GoalRejected(ErrorCode.INVALID_GOAL, f"time_from_start must be ≥ 0 and strictly increasing, "
                                                       f"got {np.round(times, 6).tolist()} s")
        joints = np.array([known[n] for n in names])
        # A point at a limit that went through float32 may lie a rounding step beyond it: the limit.
        positions = snap_to_limits(positions, -JOINT_LIMITS[joints], JOINT_LIMITS[joints])[0]
        stamp = seconds(trajectory.get("header", {}).get("stamp", 0.0))
        s = self.settings
        path_p, path_v, _ = self._tolerances(goal.get("path_tolerance", ()), names, "path_tolerance",
                                             s.path_tolerance, math.inf)
        goal_p, goal_v, _ = self._tolerances(goal.get("goal_tolerance", ()), names, "goal_tolerance",
                                             s.goal_tolerance, s.stopped_velocity_tolerance)
        goal_time = seconds(goal.get("goal_time_tolerance", 0.0))
        if goal_time <= 0:            # 0: the default, and a default of 0 waits for ever (as JTC)
            goal_time = s.goal_time_tolerance if s.goal_time_tolerance > 0 else math.inf
        return Plan(names, joints, times, positions, velocities, accelerations, stamp or None,
                    path_p, path_v, goal_p, goal_v, goal_time)

    @staticmethod
    def _field(points, field: str, count: int, required: bool = False) -> Optional[np.ndarray]:
        """(points, joints) of one JointTrajectoryPoint field, None when no point gives it."""
        given = [len(p.get(field, ())) > 0 for p in points]
        if not any(given) and not required:
            return None
        values = []
        for number, point in enumerate(points):
            row = np.array([float(v) for v in point.get(field, ())])
            if row.size != count:
                some = "" if required else " (give it at every point or at none)"
                raise GoalRejected(ErrorCode.INVALID_GOAL, f"point {number} has {row.size} {field} for {count} "
                                                           f"joint names{some}")
            if not np.isfinite(row).all():
                raise GoalRejected(ErrorCode.INVALID_GOAL, f"point {number} has non-finite {field} {row.tolist()}")
            values.append(row)
        return np.array(values)

    @staticmethod
    def _tolerances(entries, names: List[str], what: str, position: float, velocity: float):
        """Per goal joint (position, velocity, acceleration) tolerances; inf = not checked."""
        tolerance = np.array([[position, velocity, math.inf]] * len(names), dtype=float)
        for entry in entries:
            name = str(entry["name"])
            if name not in names:
                raise GoalRejected(ErrorCode.INVALID_JOINTS, f"{what} names {name!r}, which is not in "
                                                             f"trajectory.joint_names")
            row = tolerance[names.index(name)]
            for k, key in enumerate(("position", "velocity", "acceleration")):
                value = float(entry.get(key, 0.0))
                if value != value:
                    raise GoalRejected(ErrorCode.INVALID_GOAL, f"{what} of {name} has a NaN {key}")
                if key == "acceleration" and value != 0:
                    if value > 0:
                        raise GoalRejected(ErrorCode.INVALID_GOAL, f"{what} of {name} limits the acceleration, "
                                                                   f"which the cabinet does not report")
                elif value > 0:
                    row[k] = value
                elif value < 0:              # −1: "erased", no restriction
                    row[k] = math.inf
        return tolerance[:, 0], tolerance[:, 1], tolerance[:, 2]

    @staticmethod
    def _check_limits(plan: Plan, spline: JointSpline, limits: Limits, columns: np.ndarray) -> None:
        """The spline's columns ``columns`` are the goal's joints (in its order)."""
        j = plan.joints
        low, high = (extreme[columns] for extreme in spline.position_range())
        outside = (low < -limits.position[j]) | (high > limits.position[j])
        if outside.any():
            which = [plan.names[i] for i in np.flatnonzero(outside)]
            raise GoalRejected(ErrorCode.INVALID_GOAL, f"the trajectory leaves the joint limits on {which}")
        peak_v, peak_a, when = spline.extremes()
        checks = [("velocity", peak_v, limits.velocity, when[0], "rad/s")]
        if spline.degree > 1:           # a linear spline's velocity steps at its points (as in JTC)
            checks.append(("acceleration", peak_a, limits.acceleration, when[1], "rad/s²"))
        for what, peak, limit, at, unit in checks:
            peak, at, limit = peak[columns], at[columns], limit[j]
            over = peak / limit
            worst = int(np.argmax(over))
            if over[worst] > 1.0 + 1e-9:
                raise GoalRejected(ErrorCode.INVALID_GOAL,
                                   f"the trajectory is faster than this robot allows: {plan.names[worst]} reaches "
                                   f"{peak[worst]:.3f} {unit} at {at[worst]:.3f} s from its start, the "
                                   f"{what} limit is {limit[worst]:.3f} {unit} ({limits.why}); slow the plan down "
                                   f"(velocity/acceleration scaling) or raise the limits")

    # -- execution ----------------------------------------------------------------------------------

    def begin(self, plan: Plan, state: RobotState, now: float, limits: Limits) -> Optional[Decision]:
        """Anchor the plan to the arm and make it the active goal; a refusal (nothing moved) or None."""
        if self._goal is not None:
            return Decision(False, ErrorCode.INVALID_GOAL, "a trajectory goal is already active: cancel it first")
        s = self.settings
        if not state.is_ready_to_move:
            return Decision(False, ErrorCode.INVALID_GOAL, "the robot is not ready to move")
        q_arm = np.array(state.joint_position)
        fastest = float(np.abs(state.joint_velocity).max())
        if fastest > s.stopped_velocity_tolerance:
            return Decision(False, ErrorCode.INVALID_GOAL, f"the arm is moving ({fastest:.3f} rad/s): a trajectory "
                                                           f"starts at rest")
        origin = now if plan.stamp is None else plan.stamp
        j, n = plan.joints, plan.times.size
        times = plan.times.copy()
        q = np.tile(q_arm, (n, 1))
        q[:, j] = plan.positions
        v = a = None
        if plan.velocities is not None:
            v = np.zeros((n, 7))
            v[:, j] = plan.velocities
        if plan.accelerations is not None:
            a = np.zeros((n, 7))
            a[:, j] = plan.accelerations
        start = now - origin
        if times[0] > start:                # reach the first point from here, at rest
            times = np.concatenate([[start], times])
            q = np.vstack([q_arm, q])
            v = None if v is None else np.vstack([np.zeros(7), v])
            a = None if a is None else np.vstack([np.zeros(7), a])
        spline = JointSpline(times, q, v, a)
        if times[0] <= start:               # under way: the arm must be on it, and it at rest
            q_now, v_now, _ = spline.sample(start)
            gap = np.abs(q_now[j] - q_arm[j])
            worst = int(np.argmax(gap))
            under_way = start > times[0] + 1e-9
            when = f"is {start - times[0]:.3f} s under way and" if under_way else "starts"
            if gap[worst] > START_TOLERANCE:
                return Decision(False, ErrorCode.INVALID_GOAL,
                                f"the trajectory {when} {gap[worst]:.4f} rad from the arm on {plan.names[worst]} "
                                f"(at most {START_TOLERANCE} rad): plan from the current state")
            if under_way and np.abs(v_now[j]).max() > s.stopped_velocity_tolerance:
                return Decision(False, ErrorCode.INVALID_GOAL, f"the trajectory {when} moving: it cannot be joined "
                                                               f"from rest")
        try:
            self._check_limits(plan, spline, limits, j)
        except GoalRejected as rejection:
            return Decision(False, rejection.code, str(rejection))
        self._goal = _Goal(plan, spline, origin, state.last_error, np.full(7, s.lookahead))
        return None

    def rebase(self, now: float) -> None:
        """Start an unstamped goal's clock now (the caller prepared the cabinet since ``begin``)."""
        goal = self._goal
        if goal is not None and goal.plan.stamp is None and not goal.targets:
            goal.origin = now

    def step(self, state: RobotState, now: float) -> Step:
        """One control step on a fresh state: the servo target, feedback, maybe the outcome."""
        goal = self._goal
        if goal is None:
            return Step()
        plan, j = goal.plan, goal.plan.joints
        if not state.is_ready_to_move:
            return self.abort(ErrorCode.PATH_TOLERANCE_VIOLATED, "the robot stopped being ready to move")
        if goal.targets and not state.has_active_motion:
            return self.abort(ErrorCode.PATH_TOLERANCE_VIOLATED, "the servo motion ended (the cabinet stopped it)")
        if state.last_error != goal.error_at_start and state.last_error in MOTION_ERRORS:
            name = getattr(state.last_error, "name", str(state.last_error))
            return self.abort(ErrorCode.PATH_TOLERANCE_VIOLATED, f"the cabinet reported {name} during the trajectory")

        t = now - goal.origin
        q_des, v_des, a_des = goal.spline.sample(t)
        q, qd = state.joint_position, state.joint_velocity
        error, velocity_error = q_des - q, v_des - qd
        feedback = self._feedback(goal, state, now, t, q_des, v_des, a_des)
        if now < goal.end:
            for what, value, tolerance, unit in (("position", error, plan.path_position, "rad"),
                                                 ("velocity", velocity_error, plan.path_velocity, "rad/s")):
                over = np.abs(value[j]) - tolerance
                worst = int(np.argmax(over))
                if over[worst] > 0:
                    return self.abort(ErrorCode.PATH_TOLERANCE_VIOLATED,
                                      f"{plan.names[worst]} is {abs(value[j][worst]):.4f} {unit} off the planned "
                                      f"{what} at {t:.3f} s (path tolerance {tolerance[worst]:g} {unit})")
            self._adapt_lookahead(goal, error, v_des)
        else:
            off = np.abs(error[j]) - plan.goal_position
            moving = np.abs(qd[j]) - plan.goal_velocity
            if np.all(off <= 0) and np.all(moving <= 0):
                self._goal = None
                return Step([], feedback, Outcome("succeeded", ErrorCode.SUCCESSFUL))
            if now > goal.end + plan.goal_time:
                if np.any(off > 0):
                    worst = int(np.argmax(off))
                    why = (f"{plan.names[worst]} is {abs(error[j][worst]):.4f} rad from the last point "
                           f"(goal tolerance {plan.goal_position[worst]:g} rad)")
                else:
                    worst = int(np.argmax(moving))
                    why = (f"{plan.names[worst]} still moves at {abs(qd[j][worst]):.4f} rad/s "
                           f"(goal velocity tolerance {plan.goal_velocity[worst]:g} rad/s)")
                return self.abort(ErrorCode.GOAL_TOLERANCE_VIOLATED,
                                  f"{why}, {plan.goal_time:g} s after the trajectory's end")
        ahead = goal.spline.sample(t + goal.lookahead)[0]         # one row per joint's lookahead
        target = ahead[np.arange(7), np.arange(7)]
        goal.targets += 1
        return Step([Command("command_joint_position", (target.tolist(),))], feedback)

    @staticmethod
    def _adapt_lookahead(goal: _Goal, error: np.ndarray, v_des: np.ndarray) -> None:
        # A joint trailing its plan by e at speed v lags by e / v seconds: lead it by that much more.
        moving = np.abs(v_des) > _LAG_MIN_SPEED
        lag = np.divide(error, v_des, out=np.zeros(7), where=moving)
        goal.lookahead = np.clip(goal.lookahead + _LOOKAHEAD_GAIN * np.clip(lag, -_LAG_STEP, _LAG_STEP),
                                 *_LOOKAHEAD_RANGE)

    @staticmethod
    def _feedback(goal: _Goal, state: RobotState, now: float, t: float, q_des, v_des, a_des) -> dict:
        j = goal.plan.joints
        actual_q, actual_v = state.joint_position[j], state.joint_velocity[j]
        return {
            "header": header(now),
            "joint_names": list(goal.plan.names),
            "desired": trajectory_point(q_des[j], v_des[j], t, a_des[j]),
            "actual": trajectory_point(actual_q, actual_v, t),
            "error": trajectory_point(q_des[j] - actual_q, v_des[j] - actual_v, t),
        }

    # -- ending a goal from outside -------------------------------------------------------------------

    def cancel(self) -> Optional[Step]:
        """Stop the robot and end the goal as canceled; None when no goal is active."""
        if self._goal is None:
            return None
        self._goal = None
        return Step([STOP], None, Outcome("canceled", ErrorCode.SUCCESSFUL, "canceled: the robot was stopped"))

    def abort(self, code: ErrorCode, reason: str) -> Step:
        """End the active goal as aborted, stopping the robot."""
        self._goal = None
        return Step([STOP], None, Outcome("aborted", ErrorCode(code), reason))

    def command_failed(self, reason: str) -> Step:
        """A servo target of this goal was refused (by the client's checks or the cabinet)."""
        started = self._goal is not None and self._goal.targets > 1
        code = ErrorCode.PATH_TOLERANCE_VIOLATED if started else ErrorCode.INVALID_GOAL
        return self.abort(code, f"a trajectory target was refused: {reason}")
