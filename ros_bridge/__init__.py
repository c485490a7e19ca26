"""ROS 2 bridge for libiiwa.

* ``ros_bridge.core`` (with ``messages``, ``services``, ``trajectory``): everything the node does,
  without ROS — plain-data messages shaped like the ROS definitions, one lock around the client.
  Importable anywhere; this is what the tests exercise.
* ``ros_bridge.node``: the thin rclpy glue. It needs rclpy from a ROS 2 installation and the
  ``libiiwa_msgs`` interface package (``ros_bridge/libiiwa_msgs``) built in a workspace.

Importing this package never imports rclpy.
"""

from .core import Bridge, BridgeConfig, ServiceReply
from .messages import MessageError, joint_names
from .services import SERVICES
from .trajectory import Decision, ErrorCode, Outcome, Step, TrajectoryFollower

__all__ = [
    "Bridge", "BridgeConfig", "ServiceReply", "MessageError", "joint_names", "SERVICES",
    "Decision", "ErrorCode", "Outcome", "Step", "TrajectoryFollower",
]
