"""The ROS-free bridge: one LibIiwa, one lock, plain-data messages in and out.

``Bridge`` is everything the ROS 2 node does except talking to ROS, so it can be tested against the
emulator without rclpy:

    bridge = Bridge(client, BridgeConfig())
    bridge.start()                                    # interface and joint limits, as the node does
    bridge.state_messages(stamp)   → {"joint_states": …, "end_effector_pose": …, "end_effector_wrench": …}
    bridge.on_joint(msg) / on_cartesian(msg) / on_stop()           → (success, message)
    bridge.call_service("set_cartesian_stiffness", request)         → ServiceReply(response, success, message)
    bridge.submit_goal(goal) → Decision;  bridge.step_trajectory(stamp) → Step;  bridge.cancel_goal() → bool

**One lock** (``Bridge.lock``) is held around every use of the client, including operations that
send several frames (a trajectory step and the commands it produces, a goal's interface switch), so
the polling timer and the ROS callbacks never interleave. The node's executor may run callbacks in
parallel; they simply queue on the lock.
"""

from __future__ import annotations

import dataclasses
import logging
import threading
from typing import Any, Dict, Mapping, Optional, Tuple

from libiiwa.client import LibIiwa
from libiiwa.errors import IiwaError, LinkError
from libiiwa.protocol import ControlInterface, ExecutionType

from . import messages
from .services import SERVICES
from .trajectory import STOP, Decision, ErrorCode, Outcome, Step, TrajectoryFollower

__all__ = ["BridgeConfig", "Bridge", "ServiceReply", "GOAL_ACTIVE"]

GOAL_ACTIVE = "a FollowJointTrajectory goal is active: cancel it first"


@dataclasses.dataclass
class BridgeConfig:
    """The node's parameters (same names), with their defaults."""

    libiiwa_ip: str = "0.0.0.0"            # listen: the address to bind; connect: the emulator's host
    libiiwa_port: int = 12225
    role: str = "listen"                   # "listen" (a real cabinet dials in) or "connect" (an emulator daemon)
    double_precision: bool = False         # must match the cabinet's setting
    servo_interface: bool = True           # interface set on start: SERVO, else STANDARD
    state_rate: float = 50.0               # Hz, the state topics
    trajectory_rate: float = 50.0          # Hz, FollowJointTrajectory steps while a goal is active
    follow_all_trajectory: bool = True     # every point, or only the last one
    trajectory_update_threshold: float = 0.5   # rad, L1 over the goal's joints
    goal_tolerance: float = 0.01           # rad, per joint, when the goal gives none
    joint_velocity_rel: float = 0.5        # set on start, as the original node
    joint_acceleration_rel: float = 0.5
    joint_jerk_rel: float = 0.5
    joint_prefix: str = ""                 # joint names are joint_prefix + "iiwa_joint_1" …
    base_frame: str = "iiwa_link_0"        # frame_id of end_effector_pose
    flange_frame: str = "iiwa_link_ee"     # frame_id of end_effector_wrench
    verbose: bool = False

    def connect(self) -> LibIiwa:
        """The client these parameters describe (listen blocks until the cabinet connects)."""
        return LibIiwa(self.libiiwa_ip, int(self.libiiwa_port), double_precision=bool(self.double_precision),
                       role=self.role)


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
        self.joint_names = messages.joint_names(self.config.joint_prefix)
        self.lock = threading.RLock()
        self._changed = threading.Condition(self.lock)
        self.follower = TrajectoryFollower(self.joint_names, self.config.follow_all_trajectory,
                                           self.config.trajectory_update_threshold, self.config.goal_tolerance)
        # What this bridge last set (a fresh cabinet session starts with these).
        self.interface = ControlInterface.STANDARD
        self.execution_type = ExecutionType.ASYNCHRONOUS
        self._restore: Optional[Tuple[ControlInterface, ExecutionType]] = None
        self._goal_id = 0
        self._outcomes: Dict[int, Outcome] = {}
        self._feedback: Dict[int, dict] = {}

    # -- start-up ---------------------------------------------------------------------------------

    def start(self) -> list:
        """Set the interface (servo_interface) and the relative joint limits; the problems, as text."""
        c = self.config
        interface = ControlInterface.SERVO if c.servo_interface else ControlInterface.STANDARD
        steps = [(f"set_control_interface({interface.name})", lambda: self.set_control_interface(interface)),
                 ("set_desired_joint_velocity_rel", lambda: self.client.set_desired_joint_velocity_rel(c.joint_velocity_rel)),
                 ("set_desired_joint_acceleration_rel",
                  lambda: self.client.set_desired_joint_acceleration_rel(c.joint_acceleration_rel)),
                 ("set_desired_joint_jerk_rel", lambda: self.client.set_desired_joint_jerk_rel(c.joint_jerk_rel))]
        problems = []
        for what, call in steps:
            ok, message = self._attempt(call)
            if not ok:
                problems.append(f"{what}: {message}")
        return problems

    # -- state topics -----------------------------------------------------------------------------

    def state_messages(self, stamp) -> Dict[str, dict]:
        """Poll the cabinet once; the three state messages (raises LinkError if the link is gone)."""
        with self.lock:
            state = self.client.state()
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
            if service.stops_robot and self.follower.active:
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

    # settings the bridge keeps track of (the SetString services go through these)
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

    def set_motion_type(self, motion_type) -> bool:
        return self.client.set_motion_type(motion_type)

    def set_control_mode(self, control_mode) -> bool:
        return self.client.set_control_mode(control_mode)

    def set_communication_mode(self, communication_mode) -> bool:
        return self.client.set_communication_mode(communication_mode)

    def stop(self) -> bool:
        """command_stop; a running trajectory goal ends aborted."""
        with self.lock:
            ok = self.client.command_stop()
            if self.follower.active:
                step = self.follower.abort(ErrorCode.PATH_TOLERANCE_VIOLATED, "stopped by a stop command")
                self._conclude(step.outcome)
            return ok

    # -- FollowJointTrajectory ----------------------------------------------------------------------

    def submit_goal(self, goal: Mapping) -> Decision:
        """Accept or reject a goal; an accepted one runs in the standard interface, asynchronously.

        If the bridge had set another interface or execution type, it switches now (each switch
        stops the robot, which is about to follow the trajectory anyway) and restores them when
        the goal ends."""
        with self.lock:
            try:
                decision = self.follower.submit(goal)
            except (KeyError, TypeError, ValueError) as error:
                return Decision(False, ErrorCode.INVALID_GOAL, f"malformed goal: {describe(error)}")
            if not decision.accepted:
                return decision
            previous = (self.interface, self.execution_type)
            switches = []
            if self.interface != ControlInterface.STANDARD:
                switches.append(lambda: self.set_control_interface(ControlInterface.STANDARD))
            if self.execution_type != ExecutionType.ASYNCHRONOUS:
                switches.append(lambda: self.set_execution_type(ExecutionType.ASYNCHRONOUS))
            for switch in switches:
                ok, message = self._attempt(switch)
                if not ok:
                    self.follower.abort(ErrorCode.INVALID_GOAL, message)   # never started: nothing to stop
                    self._restore_settings(previous)
                    return Decision(False, ErrorCode.INVALID_GOAL,
                                    f"cannot switch to the standard interface, asynchronous: {message}")
            self._restore = previous if switches else None
            self._goal_id += 1
            return dataclasses.replace(decision, goal_id=self._goal_id)

    def cancel_goal(self) -> bool:
        """Stop the robot and end the active goal as canceled; False if there is none."""
        with self.lock:
            step = self.follower.cancel()
            if step is None:
                return False
            self._execute(step)
            return True

    def step_trajectory(self, stamp) -> Step:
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
            step = self.follower.step(state, stamp)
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
                if self.config.verbose:
                    self.log.info(f"trajectory: {command.method}{command.args}")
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
        if self._restore is not None:
            self._restore_settings(self._restore)
            self._restore = None
        self._changed.notify_all()
        if self.config.verbose or outcome.status != "succeeded":
            self.log.info(f"trajectory goal {self._goal_id} {outcome.status}: "
                          f"{outcome.error_code.name} {outcome.error_string}")

    def _restore_settings(self, settings) -> None:
        interface, execution_type = settings
        for current, wanted, setter in ((self.interface, interface, self.set_control_interface),
                                        (self.execution_type, execution_type, self.set_execution_type)):
            if current != wanted:
                ok, message = self._attempt(lambda: setter(wanted))
                if not ok:
                    self.log.error(f"could not restore {wanted.name} after the trajectory: {message}")

    def wait_outcome(self, goal_id: int, timeout: Optional[float] = None) -> Optional[Outcome]:
        """The goal's outcome once it has one (removed when returned); None after ``timeout`` s."""
        with self._changed:
            self._changed.wait_for(lambda: goal_id in self._outcomes or goal_id in self._feedback,
                                   None if timeout is None else max(0.0, timeout))
            return self._outcomes.pop(goal_id, None)

    def take_feedback(self, goal_id: int) -> Optional[dict]:
        """The newest feedback of a goal not yet taken (None if nothing new)."""
        with self.lock:
            return self._feedback.pop(goal_id, None)

