"""Launch the libiiwa ROS 2 bridge: ``ros2 launch ros_bridge/launch/iiwa.launch.py [name:=value ...]``.

Every node parameter is a launch argument with the node's default. The node runs as
``python3 -m ros_bridge.node`` (the Python that has libiiwa installed, by default the one running
this launch file), so no ament_python package is needed; only libiiwa_msgs is built in a workspace.

    ros2 launch ros_bridge/launch/iiwa.launch.py                         # wait for a real cabinet on 0.0.0.0:12225
    ros2 launch ros_bridge/launch/iiwa.launch.py role:=connect libiiwa_ip:=127.0.0.1 servo_interface:=false
    ros2 launch ros_bridge/launch/iiwa.launch.py namespace:=/robot1      # /robot1/iiwa/...
"""

import sys

from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, ExecuteProcess
from launch.substitutions import LaunchConfiguration

# name, default, description (the node's parameters; see ros_bridge/README.md)
PARAMETERS = [
    ("libiiwa_ip", "0.0.0.0", "listen: address to bind for the cabinet; connect: the emulator's host"),
    ("libiiwa_port", "12225", "TCP port of the libiiwa link"),
    ("role", "listen", "listen (a real cabinet connects to us) or connect (to an emulator daemon)"),
    ("double_precision", "false", "float64 frames; must match the cabinet"),
    ("servo_interface", "true", "control interface set on start: servo (true) or standard (false)"),
    ("state_rate", "50.0", "Hz of the state topics"),
    ("trajectory_rate", "50.0", "Hz of the FollowJointTrajectory steps"),
    ("follow_all_trajectory", "true", "follow every trajectory point (true) or go to the last one only"),
    ("trajectory_update_threshold", "0.5", "rad, L1 distance at which the next point is commanded"),
    ("goal_tolerance", "0.01", "rad per joint when a goal gives no goal_tolerance"),
    ("joint_velocity_rel", "0.5", "relative joint velocity set on start, (0, 1]"),
    ("joint_acceleration_rel", "0.5", "relative joint acceleration set on start, (0, 1]"),
    ("joint_jerk_rel", "0.5", "relative joint jerk set on start, (0, 1]"),
    ("joint_prefix", "''", "prefix of the joint names iiwa_joint_1..7"),
    ("base_frame", "iiwa_link_0", "frame_id of the end-effector pose"),
    ("flange_frame", "iiwa_link_ee", "frame_id of the end-effector wrench"),
    ("controller_name", "iiwa_controller", "first part of the action name"),
    ("action_namespace", "follow_joint_trajectory", "second part of the action name"),
    ("verbose", "false", "also log accepted topic commands, trajectory points and goal outcomes"),
]


def generate_launch_description():
    arguments = [DeclareLaunchArgument(name, default_value=default, description=text)
                 for name, default, text in PARAMETERS]
    arguments.append(DeclareLaunchArgument("namespace", default_value="/", description="namespace of every name"))
    arguments.append(DeclareLaunchArgument("python", default_value=sys.executable,
                                           description="the Python interpreter that has libiiwa installed"))
    command = [LaunchConfiguration("python"), "-m", "ros_bridge.node", "--ros-args",
               "-r", ["__ns:=", LaunchConfiguration("namespace")]]
    for name, _, _ in PARAMETERS:
        command += ["-p", [f"{name}:=", LaunchConfiguration(name)]]
    return LaunchDescription(arguments + [ExecuteProcess(cmd=command, output="screen", name="iiwa")])
