"""ROS 2 bridge for libiiwa.

* ``ros_bridge.core`` (with ``messages``, ``services``, ``trajectory``, ``interpolation``): everything the node does,
  without ROS — plain-data messages shaped like the ROS definitions, one lock around the client.
  Importable anywhere; this is what the tests exercise.
* ``ros_bridge.node``: the thin rclpy glue. It needs rclpy from a ROS 2 installation and the
  ``libiiwa_msgs`` interface package (``ros_bridge/libiiwa_msgs``) built in a workspace; the ROS
  package ``ros_bridge/libiiwa_ros`` installs its executable and launch file.

Importing this package never imports rclpy.
"""

from .core import Bridge, BridgeConfig, ServiceReply
from .messages import MessageError, joint_names
from .services import SERVICES
from .interpolation import JointSpline
from .trajectory import Decision, ErrorCode, Limits, Outcome, Step, TrajectoryFollower

__all__ = [
    "Bridge", "BridgeConfig", "ServiceReply", "MessageError", "joint_names", "SERVICES",
    "Decision", "ErrorCode", "Limits", "Outcome", "Step", "TrajectoryFollower", "JointSpline",
]
