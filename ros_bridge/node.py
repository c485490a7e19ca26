"""The ROS 2 node: thin rclpy glue over ``ros_bridge.core.Bridge``.

    ros2 launch ros_bridge/launch/iiwa.launch.py role:=connect libiiwa_ip:=127.0.0.1
    python3 -m ros_bridge.node --ros-args -r __ns:=/robot1 -p role:=connect -p libiiwa_ip:=127.0.0.1

Node ``iiwa``; every name is relative, so the namespace prefixes them all:
topics ``iiwa/state/{joint_states,end_effector_pose,end_effector_wrench}`` and
``iiwa/command/{stop,joint,cartesian}``, services ``iiwa/<name>`` (ros_bridge.services.SERVICES),
action ``<controller_name>/<action_namespace>`` (``iiwa_controller/follow_joint_trajectory``).

All behaviour lives in the core; this module only converts messages to and from plain dicts,
declares parameters and runs two timers (state publishing, trajectory steps) on a multi-threaded
executor. rclpy is imported here and nowhere else in the package.
"""

from __future__ import annotations

import dataclasses
import importlib

_NO_RCLPY = ("ros_bridge.node needs rclpy from a ROS 2 installation (source /opt/ros/<distro>/setup.bash); "
             "the ROS-free core ros_bridge.core works without it")

try:
    import rclpy
    from rcl_interfaces.msg import ParameterDescriptor
    from rclpy.action import ActionServer, CancelResponse, GoalResponse
    from rclpy.callback_groups import ReentrantCallbackGroup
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

from libiiwa.errors import IiwaError

from .core import Bridge, BridgeConfig
from .services import SERVICES
from .trajectory import ErrorCode

__all__ = ["IiwaNode", "main", "to_dict", "fill"]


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
        self._goal_ids = {}
        self._accepted = None
        group = ReentrantCallbackGroup()
        reliable = QoSProfile(depth=10)

        self._state_publishers = {
            "joint_states": self.create_publisher(JointState, "iiwa/state/joint_states", reliable),
            "end_effector_pose": self.create_publisher(PoseStamped, "iiwa/state/end_effector_pose", reliable),
            "end_effector_wrench": self.create_publisher(WrenchStamped, "iiwa/state/end_effector_wrench", reliable),
        }
        self.create_subscription(Empty, "iiwa/command/stop", lambda m: self._command("stop", self.bridge.on_stop, m),
                                 reliable, callback_group=group)
        self.create_subscription(JointState, "iiwa/command/joint",
                                 lambda m: self._command("joint", self.bridge.on_joint, m),
                                 qos_profile_sensor_data, callback_group=group)
        self.create_subscription(Pose, "iiwa/command/cartesian",
                                 lambda m: self._command("cartesian", self.bridge.on_cartesian, m),
                                 qos_profile_sensor_data, callback_group=group)
        for name, service in SERVICES.items():
            self.create_service(_service_type(service.type), f"iiwa/{name}", self._service_callback(name),
                                callback_group=group)
        action = f"{self._text('controller_name')}/{self._text('action_namespace')}"
        self._action = ActionServer(self, FollowJointTrajectory, action, self._execute, callback_group=group,
                                    goal_callback=self._on_goal, cancel_callback=self._on_cancel)
        self.create_timer(1.0 / config.state_rate, self._publish_state, callback_group=group)
        self.create_timer(1.0 / config.trajectory_rate, self._step_trajectory, callback_group=group)
        log.info(f"ready: {len(SERVICES)} services, action {action}")

    # parameters: BridgeConfig's fields plus the action's name
    def _parameters(self) -> BridgeConfig:
        loose = ParameterDescriptor(dynamic_typing=True)   # launch arguments arrive YAML-typed
        self.declare_parameter("controller_name", "iiwa_controller", loose)
        self.declare_parameter("action_namespace", "follow_joint_trajectory", loose)
        values = {}
        for field in dataclasses.fields(BridgeConfig):
            default = field.default
            value = self.declare_parameter(field.name, default, loose).value
            if isinstance(default, bool) and isinstance(value, str):
                value = value.strip().lower() in ("1", "true", "yes", "on")
            values[field.name] = type(default)(value)
        return BridgeConfig(**values)

    def _text(self, name: str) -> str:
        return str(self.get_parameter(name).value)

    def _stamp(self):
        return self.get_clock().now().seconds_nanoseconds()

    # topics
    def _publish_state(self) -> None:
        try:
            messages = self.bridge.state_messages(self._stamp())
        except IiwaError as error:
            self.get_logger().error(f"state poll failed: {error}", throttle_duration_sec=5.0)
            return
        for name, data in messages.items():
            publisher = self._state_publishers[name]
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

    # FollowJointTrajectory
    def _on_goal(self, goal_request) -> GoalResponse:
        decision = self.bridge.submit_goal(to_dict(goal_request))
        if not decision.accepted:
            # A rejected ROS 2 goal carries no result: the code and reason go to the log.
            self.get_logger().warning(f"trajectory goal rejected: {ErrorCode(decision.error_code).name}: "
                                      f"{decision.error_string}")
            return GoalResponse.REJECT
        self._goal_ids[id(goal_request)] = decision.goal_id   # goal_handle.request is this object
        self._accepted = decision.goal_id                      # (one goal at a time: the fallback)
        return GoalResponse.ACCEPT

    def _on_cancel(self, goal_handle) -> CancelResponse:
        return CancelResponse.ACCEPT if self.bridge.follower.active else CancelResponse.REJECT

    def _execute(self, goal_handle):
        goal_id = self._goal_ids.pop(id(goal_handle.request), self._accepted)
        period = 1.0 / self.bridge.config.trajectory_rate
        outcome = None
        while goal_id is not None and outcome is None:
            if goal_handle.is_cancel_requested:
                self.bridge.cancel_goal()
            outcome = self.bridge.wait_outcome(goal_id, timeout=period)
            feedback = self.bridge.take_feedback(goal_id)
            if feedback is not None and outcome is None:
                goal_handle.publish_feedback(fill(FollowJointTrajectory.Feedback(), feedback))
        result = FollowJointTrajectory.Result()
        if outcome is None:
            goal_handle.abort()
            return fill(result, {"error_code": int(ErrorCode.INVALID_GOAL), "error_string": "unknown goal"})
        {"succeeded": goal_handle.succeed, "canceled": goal_handle.canceled,
         "aborted": goal_handle.abort}[outcome.status]()
        return fill(result, outcome.result)

    def _step_trajectory(self) -> None:
        try:
            self.bridge.step_trajectory(self._stamp())
        except IiwaError as error:
            self.get_logger().error(f"trajectory step failed: {error}", throttle_duration_sec=5.0)

    def shutdown(self) -> None:
        """Stop the robot and close the link."""
        try:
            self.bridge.stop()
        except IiwaError:
            pass
        self.bridge.client.shutdown()


def main(args=None) -> None:
    rclpy.init(args=args)
    node = IiwaNode()
    executor = MultiThreadedExecutor()
    executor.add_node(node)
    try:
        executor.spin()
    except KeyboardInterrupt:
        pass
    finally:
        node.shutdown()
        node.destroy_node()
        if rclpy.ok():
            rclpy.shutdown()


if __name__ == "__main__":
    main()
