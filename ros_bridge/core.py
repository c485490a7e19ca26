"""The ROS-free bridge: one LibIiwa, one lock, plain-data messages in and out.

``Bridge`` is everything the ROS 2 node does except talking to ROS, so it can be tested against the
emulator without rclpy. ``now`` arguments are the node's clock: a callable returning the time
(seconds, or (sec, nanosec)), read after the poll it stamps, or for tests the time itself.

    bridge = Bridge(client, BridgeConfig())
    bridge.start()                                    # interface and joint limits, as the node does
    bridge.state_messages(now)     → {"joint_states": …, "end_effector_pose": …, "end_effector_wrench": …}
    bridge.on_joint(msg) / on_cartesian(msg) / on_stop()           → (success, message)
    bridge.call_service("set_cartesian_stiffness", request)         → ServiceReply(response, success, message)
    bridge.check_goal(goal, now) → Decision           # the action's goal callback: checks, changes nothing
    bridge.start_goal(goal, now) → Decision(goal_id)  # its execute callback: prepares the cabinet, starts
    bridge.step_trajectory(now) → Step                # the trajectory timer
    bridge.wait_outcome(goal_id, timeout) / take_feedback(goal_id) / cancel_goal(goal_id) / close()

**One lock** (``Bridge.lock``) is held around every use of the client, including operations that
send several frames (a trajectory step, a goal's preparation), so the timers and the ROS callbacks
never interleave on the link; the node's executor may run them in parallel and they queue on it.
"""

from __future__ import annotations

import dataclasses
import logging
import threading
from typing import Any, Callable, Dict, Mapping, Optional, Tuple, Union

from libiiwa.client import LibIiwa
from libiiwa.errors import IiwaError, LinkError
from libiiwa.protocol import ControlInterface, ExecutionType

from . import messages
from .services import SERVICES
from .trajectory import (
    STOP, Decision, ErrorCode, GoalRejected, Limits, Outcome, Settings, Step, TrajectoryFollower,
)

__all__ = ["BridgeConfig", "Bridge", "ServiceReply", "GOAL_ACTIVE", "JOINT_LIMIT_KINDS"]

GOAL_ACTIVE = "a FollowJointTrajectory goal is active: cancel it first"

#: The relative joint limits, as in set_desired_joint_<kind>_rel.
JOINT_LIMIT_KINDS = ("velocity", "acceleration", "jerk")

Now = Union[Callable[[], messages.Stamp], messages.Stamp]


def _stamp(now: Now) -> messages.Stamp:
    return now() if callable(now) else now


def _read(now: Now) -> float:
    return messages.seconds(_stamp(now))


def _doc(default, text: str):
    return dataclasses.field(default=default, metadata={"doc": text})


@dataclasses.dataclass
class BridgeConfig:
    """The node's parameters (same names), with their defaults and descriptions."""

    libiiwa_ip: str = _doc("0.0.0.0", "listen: the address to bind for the cabinet; connect: the emulator's host")
    libiiwa_port: int = _doc(12225, "TCP port of the libiiwa link")
    role: str = _doc("listen", "listen (the real cabinet dials this workstation) or connect (to an emulator daemon)")
    double_precision: bool = _doc(False, "float64 frames; must match the cabinet")
    servo_interface: bool = _doc(True, "control interface set on start: servo (true) or standard (false)")
    state_rate: float = _doc(50.0, "Hz of the state topics")
    trajectory_rate: float = _doc(100.0, "Hz of the servo targets while a trajectory goal runs")
    robot: str = _doc("iiwa14", "iiwa14 or iiwa7: the published joint speeds a trajectory is checked against")
    path_tolerance: float = _doc(0.05, "rad per joint during a trajectory, where the goal gives none (< 0: none)")
    goal_tolerance: float = _doc(0.01, "rad per joint at a trajectory's end, where the goal gives none")
    stopped_velocity_tolerance: float = _doc(0.01, "rad/s: at rest, at a trajectory's start and end")
    goal_time_tolerance: float = _doc(0.5, "s after a trajectory's end to reach the goal tolerance, where the goal "
                                           "gives none (0: wait for ever)")
    servo_lookahead: float = _doc(0.08, "s: how far ahead of the trajectory the servo target starts (it then "
                                        "adapts to the lag it measures)")
    joint_velocity_rel: float = _doc(0.5, "relative joint velocity, (0, 1]: set on start, and a trajectory's "
                                          "velocity limit")
    joint_acceleration_rel: float = _doc(0.5, "relative joint acceleration, (0, 1]: set on start, and a "
                                              "trajectory's acceleration limit")
    joint_jerk_rel: float = _doc(0.5, "relative joint jerk, (0, 1], set on start")
    joint_prefix: str = _doc("", "prefix of every joint name")
    joint_names: str = _doc("", "the 7 joint names, comma-separated (empty: iiwa_joint_1,...,iiwa_joint_7)")
    base_frame: str = _doc("iiwa_link_0", "frame_id of the end-effector pose")
    flange_frame: str = _doc("iiwa_link_ee", "frame_id of the end-effector wrench")
    verbose: bool = _doc(False, "also log accepted topic commands and goal outcomes")

    def connect(self) -> LibIiwa:
        """The client these parameters describe (listen blocks until the cabinet connects)."""
        return LibIiwa(self.libiiwa_ip, int(self.libiiwa_port), double_precision=bool(self.double_precision),
                       role=self.role)

    def check(self) -> None:
        """Raise ValueError naming the first parameter that cannot work."""
        if self.role not in ("listen", "connect"):
            raise ValueError(f"role must be listen or connect, got {self.role!r}")
        messages.joint_names(self.joint_prefix, self.joint_names)
        Limits.of(self.robot, 1.0, 1.0)
        for name in ("state_rate", "trajectory_rate"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be > 0 Hz, got {getattr(self, name)}")
        for name in ("goal_tolerance", "stopped_velocity_tolerance", "servo_lookahead", "goal_time_tolerance"):
            if not getattr(self, name) >= 0:
                raise ValueError(f"{name} must be ≥ 0, got {getattr(self, name)}")

    def follower_settings(self) -> Settings:
        path = self.path_tolerance if self.path_tolerance >= 0 else float("inf")
        return Settings(path, self.goal_tolerance, self.stopped_velocity_tolerance, self.goal_time_tolerance,
                        self.servo_lookahead)


@dataclasses.dataclass(frozen=True)
class ServiceReply:
    response: Dict[str, Any]   # the .srv response fields
    success: bool
    message: str


def describe(error: BaseException) -> str:
    """A refusal or validation failure as one line (the exception's own text)."""
    text = str(error)
    return text if isinstance(error, (IiwaError, ValueError)) else f"{type(error).__name__}: {text}"


class Bridge:
    def __init__(self, client: LibIiwa, config: Optional[BridgeConfig] = None, log=None) -> None:
        self.client = client
        self.config = config or BridgeConfig()
        self.log = log or logging.getLogger("ros_bridge")
        self.config.check()
        self.joint_names = messages.joint_names(self.config.joint_prefix, self.config.joint_names)
        self.lock = threading.RLock()
        self._changed = threading.Condition(self.lock)
        self.follower = TrajectoryFollower(self.joint_names, self.config.follower_settings())
        # What this bridge last set (a fresh cabinet session starts with these).
        self.interface = ControlInterface.STANDARD
        self.execution_type = ExecutionType.ASYNCHRONOUS
        self.joint_limits_rel = {kind: 1.0 for kind in JOINT_LIMIT_KINDS}
        self._restore: Optional[dict] = None      # what a running goal changed, to put back at its end
        self._goal_id = 0
        self._outcomes: Dict[int, Outcome] = {}
        self._feedback: Dict[int, dict] = {}
        self.closed = False

    # -- start-up and shut-down ---------------------------------------------------------------------

    def start(self) -> list:
        """Set the interface (servo_interface) and the relative joint limits; the problems, as text."""
        c = self.config
        interface = ControlInterface.SERVO if c.servo_interface else ControlInterface.STANDARD
        steps = [(f"set_control_interface({interface.name})", lambda: self.set_control_interface(interface))]
        for kind in JOINT_LIMIT_KINDS:
            value = getattr(c, f"joint_{kind}_rel")
            steps.append((f"set_desired_joint_{kind}_rel", lambda kind=kind, value=value: self.set_joint_limit(kind, value)))
        problems = []
        for what, call in steps:
            ok, message = self._attempt(call)
            if not ok:
                problems.append(f"{what}: {message}")
        return problems

    def close(self) -> None:
        """End a running goal (the robot is stopped) and close the link; later calls find it closed."""
        with self.lock:
            if self.closed:
                return
            self._restore = None                  # the session ends with the link: nothing to put back
            self.abort_goal("the bridge is shutting down")
            self.closed = True
            self._changed.notify_all()
        self.client.shutdown()

    # -- state topics -----------------------------------------------------------------------------

    def state_messages(self, now: Now) -> Dict[str, dict]:
        """Poll the cabinet once; the three state messages, stamped right after the poll (raises
        LinkError if the link is gone). Under the lock, so stamps increase in publishing order."""
        with self.lock:
            state = self.client.state()
            stamp = _stamp(now)
        c = self.config
        return {
            "joint_states": messages.joint_state(state, stamp, self.joint_names),
            "end_effector_pose": messages.pose_stamped(state, stamp, c.base_frame),
            "end_effector_wrench": messages.wrench_stamped(state, stamp, c.flange_frame),
        }

    # -- command topics -----------------------------------------------------------------------------

    def on_stop(self, message: Optional[Mapping] = None) -> Tuple[bool, str]:
        """std_msgs/Empty: stop the robot (and abort a running trajectory goal)."""
        return self._attempt(self.stop)

    def on_joint(self, message: Mapping) -> Tuple[bool, str]:
        """sensor_msgs/JointState → command_joint_position (see messages.joint_command)."""
        return self._motion(lambda: self.client.command_joint_position(messages.joint_command(message, self.joint_names)))

    def on_cartesian(self, message: Mapping) -> Tuple[bool, str]:
        """geometry_msgs/Pose → command_cartesian_pose (see messages.cartesian_command)."""
        return self._motion(lambda: self.client.command_cartesian_pose(*messages.cartesian_command(message)))

    def _motion(self, call) -> Tuple[bool, str]:
        with self.lock:
            if self.follower.active:
                return False, GOAL_ACTIVE
            return self._attempt(call)

    def _attempt(self, call) -> Tuple[bool, str]:
        """Run a client call under the lock; (success, message) and never an exception."""
        with self.lock:
            try:
                ok = call()
            except Exception as error:   # a ROS callback must answer, whatever went wrong
                return False, describe(error)
            if ok is False:              # a non-strict client: the refusal without clearing last_error
                error = self.client.state(refresh=False).last_error
                return False, f"the cabinet refused the command (last error {getattr(error, 'name', error)})"
            return True, ""

    # -- services -----------------------------------------------------------------------------------

    def call_service(self, name: str, request: Mapping) -> ServiceReply:
        service = SERVICES[name]
        kind = service.response_kind
        with self.lock:
            if service.blocked_by_goal and self.follower.active:
                return self._reply(kind, False, GOAL_ACTIVE)
            try:
                value = service.handler(self, request)
            except Exception as error:
                return self._reply(kind, False, describe(error))
            if isinstance(value, dict):
                return ServiceReply(value, True, "")
            if value is False:   # a non-strict client's refusal
                error = self.client.state(refresh=False).last_error
                return self._reply(kind, False, f"the cabinet refused the command (last error "
                                                f"{getattr(error, 'name', error)})")
            return self._reply(kind, True, "")

    @staticmethod
    def _reply(kind: str, success: bool, message: str) -> ServiceReply:
        response = {"status": {"success": success, "message": message}, "data": {"data": False},
                    "error_code": {"error_code": 0}, "empty": {}}[kind]
        return ServiceReply(response, success, message)

    # settings the bridge keeps track of (a goal changes and restores them; services go through these)
    def set_control_interface(self, interface) -> bool:
        with self.lock:
            ok = self.client.set_control_interface(interface)
            if ok:
                self.interface = ControlInterface(interface)
            return ok

    def set_execution_type(self, execution_type) -> bool:
        with self.lock:
            ok = self.client.set_execution_type(execution_type)
            if ok:
                self.execution_type = ExecutionType(execution_type)
            return ok

    def set_joint_limit(self, kind: str, value: float) -> bool:
        """set_desired_joint_<kind>_rel; velocity and acceleration also cap trajectories."""
        with self.lock:
            ok = getattr(self.client, f"set_desired_joint_{kind}_rel")(value)
            if ok:
                self.joint_limits_rel[kind] = float(value)
            return ok

    def set_motion_type(self, motion_type) -> bool:
        return self.client.set_motion_type(motion_type)

    def set_control_mode(self, control_mode) -> bool:
        return self.client.set_control_mode(control_mode)

    def set_communication_mode(self, communication_mode) -> bool:
        return self.client.set_communication_mode(communication_mode)

    def stop(self) -> bool:
        """command_stop; a running trajectory goal ends aborted, even if the stop itself fails."""
        with self.lock:
            try:
                return self.client.command_stop()
            finally:
                if self.follower.active:
                    step = self.follower.abort(ErrorCode.PATH_TOLERANCE_VIOLATED, "stopped by a stop command")
                    self._conclude(step.outcome)

    # -- FollowJointTrajectory ----------------------------------------------------------------------

    def trajectory_limits(self) -> Limits:
        """What a trajectory may ask: the robot's maxima × the relative joint velocity and acceleration."""
        rel = self.joint_limits_rel
        return Limits.of(self.config.robot, rel["velocity"], rel["acceleration"])

    def check_goal(self, goal: Mapping, now: Now) -> Decision:
        """Accept or reject a goal (the action's goal callback). Nothing is sent, nothing changes."""
        with self.lock:
            if self.follower.active:
                return Decision(False, ErrorCode.INVALID_GOAL,
                                "a trajectory goal is already active (goals are not preempted): cancel it first")
            try:
                self.follower.plan(goal, self.trajectory_limits(), _read(now))
            except GoalRejected as rejection:
                return Decision(False, rejection.code, str(rejection))
            return Decision(True)

    def start_goal(self, goal: Mapping, now: Now) -> Decision:
        """Start an accepted goal (the execute callback): check it against the arm, switch the cabinet
        to the servo interface (asynchronous, full relative joint limits, a fresh servo motion), start
        the trajectory's clock. A refusal means nothing moved and every setting is as before."""
        with self.lock:
            if self.closed:
                return Decision(False, ErrorCode.INVALID_GOAL, "the bridge is shutting down")
            if self.follower.active:
                return Decision(False, ErrorCode.INVALID_GOAL, "another trajectory goal is active: cancel it first")
            limits = self.trajectory_limits()
            try:
                plan = self.follower.plan(goal, limits, _read(now))
                state = self.client.state()
            except GoalRejected as rejection:
                return Decision(False, rejection.code, str(rejection))
            except IiwaError as error:
                return Decision(False, ErrorCode.INVALID_GOAL, f"cannot read the robot's state: {error}")
            refusal = self.follower.begin(plan, state, _read(now), limits)
            if refusal is not None:
                return refusal
            problem = self._prepare_servo(state.has_active_motion)
            if problem:
                self.follower.abort(ErrorCode.INVALID_GOAL, problem)      # nothing moved: no stop needed
                self._put_back()
                return Decision(False, ErrorCode.INVALID_GOAL, f"cannot prepare the cabinet: {problem}")
            self.follower.rebase(_read(now))
            self._goal_id += 1
            return Decision(True, goal_id=self._goal_id)

    def _prepare_servo(self, motion_active: bool) -> str:
        """Servo interface, asynchronous, relative joint limits 1 (the trajectory is held to its own
        limits; the servo needs the headroom to follow it). The servo copies its limits when it is
        created, so an existing one is stopped. Records what to restore; a problem as text, or ""."""
        self._restore = {"interface": self.interface, "execution_type": self.execution_type,
                         "limits": dict(self.joint_limits_rel)}
        steps = []
        if self.execution_type != ExecutionType.ASYNCHRONOUS:
            steps.append(lambda: self.set_execution_type(ExecutionType.ASYNCHRONOUS))
        steps += [lambda kind=kind: self.set_joint_limit(kind, 1.0)
                  for kind in JOINT_LIMIT_KINDS if self.joint_limits_rel[kind] != 1.0]
        if self.interface != ControlInterface.SERVO:
            steps.append(lambda: self.set_control_interface(ControlInterface.SERVO))   # stops the arm
        elif motion_active:
            steps.append(self.client.command_stop)                                     # ends the old servo
        for step in steps:
            ok, message = self._attempt(step)
            if not ok:
                return message
        return ""

    def cancel_goal(self, goal_id: Optional[int] = None) -> bool:
        """Stop the robot and end the active goal (that one, if given) as canceled; False if none."""
        with self.lock:
            if goal_id is not None and (goal_id != self._goal_id or not self.follower.active):
                return False
            step = self.follower.cancel()
            if step is None:
                return False
            self._execute(step)
            return True

    def abort_goal(self, reason: str) -> bool:
        """Stop the robot and end the active goal as aborted (PATH_TOLERANCE_VIOLATED); False if none."""
        with self.lock:
            if not self.follower.active:
                return False
            self._execute(self.follower.abort(ErrorCode.PATH_TOLERANCE_VIOLATED, reason))
            return True

    def step_trajectory(self, now: Now) -> Step:
        """Poll and advance the active goal (a no-op without one); the step, after its commands ran.

        A failed link ends the goal (aborted) and then raises the LinkError."""
        with self.lock:
            if not self.follower.active:
                return Step()
            try:
                state = self.client.state()
            except LinkError as error:      # nothing can be sent any more: end the goal, then report
                step = self.follower.abort(ErrorCode.PATH_TOLERANCE_VIOLATED, f"the link to the cabinet failed: {error}")
                self._conclude(step.outcome)
                raise
            step = self.follower.step(state, _read(now))
            self._execute(step)
            if step.feedback is not None and step.outcome is None:
                self._feedback[self._goal_id] = step.feedback
                self._changed.notify_all()
            return step

    def _execute(self, step: Step) -> None:
        """Send a step's commands; a refused one aborts the goal. Records the outcome."""
        for command in step.commands:
            ok, message = self._attempt(lambda: getattr(self.client, command.method)(*command.args))
            if ok:
                continue
            if command == STOP:
                self.log.error(f"trajectory: command_stop failed: {message}")
                continue
            failure = self.follower.command_failed(message)
            self._execute(failure)
            step.commands, step.outcome = step.commands + failure.commands, failure.outcome
            return
        if step.outcome is not None:
            self._conclude(step.outcome)

    def _conclude(self, outcome: Outcome) -> None:
        self._outcomes[self._goal_id] = outcome
        self._feedback.pop(self._goal_id, None)
        if outcome.status == "succeeded":
            # The servo holds the last point; stopping it lets the next servo motion take the
            # restored limits (the arm is at rest, so nothing moves).
            ok, message = self._attempt(self.client.command_stop)
            if not ok:
                self.log.error(f"trajectory: command_stop after the goal failed: {message}")
        self._put_back()
        self._changed.notify_all()
        if self.config.verbose or outcome.status != "succeeded":
            self.log.info(f"trajectory goal {self._goal_id} {outcome.status}: "
                          f"{outcome.error_code.name} {outcome.error_string}")

    def _put_back(self) -> None:
        """Restore what the goal's preparation changed (interface last: switching it stops the arm)."""
        saved, self._restore = self._restore, None
        if saved is None:
            return
        steps = [(f"joint {kind} {value:g}", lambda kind=kind, value=value: self.set_joint_limit(kind, value))
                 for kind, value in saved["limits"].items() if self.joint_limits_rel[kind] != value]
        if self.execution_type != saved["execution_type"]:
            steps.append((saved["execution_type"].name, lambda: self.set_execution_type(saved["execution_type"])))
        if self.interface != saved["interface"]:
            steps.append((saved["interface"].name, lambda: self.set_control_interface(saved["interface"])))
        for what, step in steps:
            ok, message = self._attempt(step)
            if not ok:
                self.log.error(f"could not restore {what} after the trajectory: {message}")

    def wait_outcome(self, goal_id: int, timeout: Optional[float] = None) -> Optional[Outcome]:
        """The goal's outcome once it has one (removed when returned); None after ``timeout`` s or
        when new feedback arrives first."""
        with self._changed:
            self._changed.wait_for(lambda: goal_id in self._outcomes or goal_id in self._feedback,
                                   None if timeout is None else max(0.0, timeout))
            return self._outcomes.pop(goal_id, None)

    def take_feedback(self, goal_id: int) -> Optional[dict]:
        """The newest feedback of a goal not yet taken (None if nothing new)."""
        with self.lock:
            return self._feedback.pop(goal_id, None)
