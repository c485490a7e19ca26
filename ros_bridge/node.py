"""The ROS 2 node: thin rclpy glue over ``ros_bridge.core.Bridge``.

    ros2 launch libiiwa_ros iiwa.launch.py role:=connect libiiwa_ip:=127.0.0.1
    python3 -m ros_bridge.node --ros-args -r __ns:=/robot1 -p role:=connect -p libiiwa_ip:=127.0.0.1

Node ``iiwa``; every name is relative, so the namespace prefixes them all: topics ``joint_states``
(where robot_state_publisher and MoveIt look), ``iiwa/state/{joint_states,end_effector_pose,
end_effector_wrench}`` and ``iiwa/command/{stop,joint,cartesian}``, services ``iiwa/<name>``
(ros_bridge.services.SERVICES), action ``<controller_name>/<action_namespace>``
(``iiwa_controller/follow_joint_trajectory``).

All behaviour lives in the core; this module converts messages to and from plain dicts, declares
parameters and runs the executor. Callback groups: the state timer and the trajectory timer each
have a mutually exclusive group of their own (a late run is skipped, never queued), the command
topics and services share one, the action server is reentrant so that a cancel is answered while
a goal executes. The executor has a fixed number of threads (``EXECUTOR_THREADS``), enough for all
of them at once — an execute callback holds one for the goal's whole duration. rclpy is imported
here and nowhere else in the package.
"""

from __future__ import annotations

import dataclasses
import importlib
import sys
import traceback

_NO_RCLPY = ("ros_bridge.node needs rclpy from a ROS 2 installation (source /opt/ros/<distro>/setup.bash); "
             "the ROS-free core ros_bridge.core works without it")

try:
    import rclpy
    from rcl_interfaces.msg import ParameterDescriptor
    from rclpy.action import ActionServer, CancelResponse, GoalResponse
    from rclpy.callback_groups import MutuallyExclusiveCallbackGroup, ReentrantCallbackGroup
    from rclpy import executors
    from rclpy.executors import MultiThreadedExecutor
    from rclpy.node import Node
    from rclpy.qos import QoSProfile, qos_profile_sensor_data
except ImportError as error:
    raise ImportError(_NO_RCLPY) from error

try:
    from control_msgs.action import FollowJointTrajectory
    from geometry_msgs.msg import Pose, PoseStamped, WrenchStamped
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Empty
except ImportError as error:
    raise ImportError(f"ros_bridge.node needs the ROS 2 packages control_msgs, geometry_msgs, sensor_msgs and "
                      f"std_msgs ({error})") from error

# spin() raises it (Humble and newer) when a signal has shut the context down.
ExternalShutdownException = getattr(executors, "ExternalShutdownException", KeyboardInterrupt)

from libiiwa.errors import IiwaError

from .core import Bridge, BridgeConfig
from .services import SERVICES
from .trajectory import ErrorCode

__all__ = ["IiwaNode", "main", "to_dict", "fill", "EXECUTOR_THREADS"]

#: One execute callback (a goal holds it to the end) + the trajectory timer + the state timer +
#: topics and services + the action server's goal and cancel requests.
EXECUTOR_THREADS = 5

#: Parameters of the node that are not BridgeConfig fields: (name, default, description).
ACTION_PARAMETERS = (
    ("controller_name", "iiwa_controller", "first part of the FollowJointTrajectory action's name"),
    ("action_namespace", "follow_joint_trajectory", "second part of the FollowJointTrajectory action's name"),
)


class ParameterError(ValueError):
    """A parameter value that cannot be used; the node does not start."""


# -- messages ⇄ plain dicts ----------------------------------------------------------------------------

def to_dict(message):
    """A ROS message as nested dicts and lists (the core's plain data)."""
    if hasattr(message, "get_fields_and_field_types"):
        return {name: to_dict(getattr(message, name)) for name in message.get_fields_and_field_types()}
    if isinstance(message, (str, bytes, bool, int, float)):
        return message
    try:
        return [to_dict(item) for item in message]      # sequences: list, array.array, numpy arrays
    except TypeError:
        return message


def fill(message, data: dict):
    """Copy plain data into a ROS message (nested dicts into nested messages); returns the message."""
    for name, value in data.items():
        if isinstance(value, dict):
            fill(getattr(message, name), value)
        else:
            setattr(message, name, value)
    return message


def _service_type(name: str):
    package, kind, type_name = name.split("/")
    try:
        return getattr(importlib.import_module(f"{package}.{kind}"), type_name)
    except ImportError as error:
        raise ImportError(f"ros_bridge.node needs the interface package {package} (for libiiwa_msgs: build "
                          f"ros_bridge/libiiwa_msgs in your workspace and source install/setup.bash): {error}") from error


def _convert(name: str, value, default):
    """A parameter value as its default's type (launch arguments and -p values arrive YAML-typed)."""
    kind = type(default)
    try:
        if kind is bool:
            if isinstance(value, str):
                text = value.strip().lower()
                if text not in ("true", "false", "1", "0", "yes", "no", "on", "off"):
                    raise ValueError(value)
                return text in ("true", "1", "yes", "on")
            return bool(value)
        if kind is int and isinstance(value, float) and not value.is_integer():
            raise ValueError(value)
        if kind is str:
            return "" if value is None else str(value)
        return kind(value)
    except (TypeError, ValueError):
        raise ParameterError(f"parameter {name} must be a {kind.__name__}, got {value!r}") from None


class _Log:
    """The node's logger with the methods the core calls."""

    def __init__(self, logger) -> None:
        self._logger = logger

    def info(self, text: str) -> None:
        self._logger.info(text)

    def warning(self, text: str) -> None:
        self._logger.warning(text)

    def error(self, text: str) -> None:
        self._logger.error(text)


# -- the node ----------------------------------------------------------------------------------------

class IiwaNode(Node):
    def __init__(self) -> None:
        super().__init__("iiwa")
        config = self._parameters()
        log = self.get_logger()
        log.info(f"libiiwa: {config.role} {config.libiiwa_ip}:{config.libiiwa_port} "
                 f"({'double' if config.double_precision else 'single'} precision)")
        self.bridge = Bridge(config.connect(), config, _Log(log))
        for problem in self.bridge.start():
            log.warning(f"start-up: {problem}")
        reliable = QoSProfile(depth=10)
        commands = MutuallyExclusiveCallbackGroup()

        joint_states = self.create_publisher(JointState, "joint_states", reliable)
        self._state_publishers = {
            "joint_states": [joint_states,
                             self.create_publisher(JointState, "iiwa/state/joint_states", reliable)],
            "end_effector_pose": [self.create_publisher(PoseStamped, "iiwa/state/end_effector_pose", reliable)],
            "end_effector_wrench": [self.create_publisher(WrenchStamped, "iiwa/state/end_effector_wrench", reliable)],
        }
        self.create_subscription(Empty, "iiwa/command/stop", lambda m: self._command("stop", self.bridge.on_stop, m),
                                 reliable, callback_group=commands)
        self.create_subscription(JointState, "iiwa/command/joint",
                                 lambda m: self._command("joint", self.bridge.on_joint, m),
                                 qos_profile_sensor_data, callback_group=commands)
        self.create_subscription(Pose, "iiwa/command/cartesian",
                                 lambda m: self._command("cartesian", self.bridge.on_cartesian, m),
                                 qos_profile_sensor_data, callback_group=commands)
        for name, service in SERVICES.items():
            self.create_service(_service_type(service.type), f"iiwa/{name}", self._service_callback(name),
                                callback_group=commands)
        action = f"{self._text('controller_name')}/{self._text('action_namespace')}"
        self._action = ActionServer(self, FollowJointTrajectory, action, self._execute,
                                    callback_group=ReentrantCallbackGroup(),
                                    goal_callback=self._on_goal, cancel_callback=self._on_cancel)
        self.create_timer(1.0 / config.state_rate, self._publish_state,
                          callback_group=MutuallyExclusiveCallbackGroup())
        self.create_timer(1.0 / config.trajectory_rate, self._step_trajectory,
                          callback_group=MutuallyExclusiveCallbackGroup())
        log.info(f"ready: {len(SERVICES)} services, action {action}, joints {self.bridge.joint_names}")

    # parameters: BridgeConfig's fields plus the action's name, each with a descriptor of its own
    def _parameters(self) -> BridgeConfig:
        for name, default, text in ACTION_PARAMETERS:
            self._declare(name, default, text)
        values = {}
        for field in dataclasses.fields(BridgeConfig):
            value = self._declare(field.name, field.default, field.metadata.get("doc", ""))
            values[field.name] = _convert(field.name, value, field.default)
        config = BridgeConfig(**values)
        try:
            config.check()               # before listening for a cabinet that may take minutes
        except ValueError as error:
            raise ParameterError(str(error)) from None
        return config

    def _declare(self, name: str, default, description: str):
        # rclpy writes the name and (with dynamic typing) the type into the descriptor it is given,
        # so every parameter needs its own. Dynamic typing: launch arguments arrive YAML-typed
        # (state_rate:=100 is an integer); read-only: the values are read once, at start-up.
        descriptor = ParameterDescriptor(description=description, read_only=True, dynamic_typing=True)
        return self.declare_parameter(name, default, descriptor).value

    def _text(self, name: str) -> str:
        return str(self.get_parameter(name).value)

    def _now(self):
        return self.get_clock().now().seconds_nanoseconds()

    # topics
    def _publish_state(self) -> None:
        if self.bridge.closed:
            return
        try:
            messages = self.bridge.state_messages(self._now)
        except IiwaError as error:
            if not self.bridge.closed:
                self.get_logger().error(f"state poll failed: {error}", throttle_duration_sec=5.0)
            return
        for name, data in messages.items():
            for publisher in self._state_publishers[name]:
                publisher.publish(fill(publisher.msg_type(), data))

    def _command(self, topic: str, handler, message) -> None:
        ok, text = handler(to_dict(message))
        if not ok:
            self.get_logger().warning(f"iiwa/command/{topic}: {text}")
        elif self.bridge.config.verbose:
            self.get_logger().info(f"iiwa/command/{topic}: sent")

    # services
    def _service_callback(self, name: str):
        def callback(request, response):
            reply = self.bridge.call_service(name, to_dict(request))
            if not reply.success:
                self.get_logger().warning(f"iiwa/{name}: {reply.message}")
            return fill(response, reply.response)
        return callback

    # FollowJointTrajectory: the goal callback only checks; motion starts in the execute callback,
    # which rclpy calls only for a goal it has accepted.
    def _on_goal(self, goal_request) -> GoalResponse:
        decision = self.bridge.check_goal(to_dict(goal_request), self._now)
        if not decision.accepted:
            # A rejected ROS 2 goal carries no result: the code and reason go to the log.
            self.get_logger().warning(f"trajectory goal rejected: {ErrorCode(decision.error_code).name}: "
                                      f"{decision.error_string}")
            return GoalResponse.REJECT
        return GoalResponse.ACCEPT

    def _on_cancel(self, goal_handle) -> CancelResponse:
        # rclpy asks only about goals that have not ended; the execute loop stops the robot.
        return CancelResponse.ACCEPT

    def _execute(self, goal_handle):
        result = FollowJointTrajectory.Result()
        try:
            status, data = self._run_goal(goal_handle)
        except Exception as error:       # rclpy would print a traceback and abort without a reason
            self.get_logger().error(f"trajectory goal failed: {error}\n{traceback.format_exc()}")
            reason = f"the bridge failed: {error}"
            self.bridge.abort_goal(reason)
            status, data = "aborted", {"error_code": int(ErrorCode.PATH_TOLERANCE_VIOLATED), "error_string": reason}
        try:
            {"succeeded": goal_handle.succeed, "canceled": goal_handle.canceled, "aborted": goal_handle.abort}[status]()
        except Exception as error:       # the context is gone (shutdown) or the goal already ended
            self.get_logger().debug(f"cannot set the goal's final state: {error}")
        return fill(result, data)

    def _run_goal(self, goal_handle):
        """Run one goal to its end; (final state, result fields)."""
        if goal_handle.is_cancel_requested:
            return "canceled", {"error_code": 0, "error_string": "canceled before it started"}
        decision = self.bridge.start_goal(to_dict(goal_handle.request), self._now)
        if not decision.accepted:
            self.get_logger().warning(f"trajectory goal not started: {ErrorCode(decision.error_code).name}: "
                                      f"{decision.error_string}")
            return "aborted", decision.result
        goal_id, period = decision.goal_id, 1.0 / self.bridge.config.trajectory_rate
        while True:
            if goal_handle.is_cancel_requested:
                self.bridge.cancel_goal(goal_id)
            outcome = self.bridge.wait_outcome(goal_id, timeout=period)
            if outcome is not None:
                return outcome.status, outcome.result
            feedback = self.bridge.take_feedback(goal_id)
            if feedback is not None:
                try:
                    goal_handle.publish_feedback(fill(FollowJointTrajectory.Feedback(), feedback))
                except Exception as error:   # shutting down: the outcome follows
                    self.get_logger().debug(f"feedback not published: {error}")

    def _step_trajectory(self) -> None:
        if self.bridge.closed:
            return
        try:
            self.bridge.step_trajectory(self._now)
        except IiwaError as error:
            self.get_logger().error(f"trajectory step failed: {error}", throttle_duration_sec=5.0)

    def shutdown(self) -> None:
        """Stop the robot (ending a running goal, whose execute callback then returns) and close the link."""
        self.bridge.close()


def main(args=None) -> None:
    rclpy.init(args=args)
    node = executor = None
    try:
        node = IiwaNode()
        executor = MultiThreadedExecutor(num_threads=EXECUTOR_THREADS)
        executor.add_node(node)
        executor.spin()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except (ParameterError, IiwaError) as error:
        print(f"iiwa: {error}", file=sys.stderr)
        sys.exit(1)
    finally:
        if node is not None:
            node.shutdown()              # first: it ends a goal, so the executor's threads can finish
        if executor is not None:
            executor.shutdown(timeout_sec=2.0)
        if node is not None:
            node.destroy_node()
        try:
            if rclpy.ok():
                rclpy.shutdown()
        except Exception:                # already shut down by the signal handler
            pass


if __name__ == "__main__":
    main()
