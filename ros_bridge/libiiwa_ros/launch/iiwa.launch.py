"""Launch the libiiwa ROS 2 bridge: ``ros2 launch libiiwa_ros iiwa.launch.py [name:=value ...]``.

The node is a launch_ros ``Node`` of the package libiiwa_ros (build it with libiiwa_msgs and source
``install/setup.bash``), so a parent launch file's ``PushRosNamespace``, ``SetRemap`` and
``SetParameter`` (``use_sim_time``) reach it, as do ``remappings`` of an ``IncludeLaunchDescription``.
Every node parameter is a launch argument with the node's default; the parameters go to the node
in a parameters file, so empty values (``joint_prefix``) are fine.

    ros2 launch libiiwa_ros iiwa.launch.py                         # wait for a real cabinet on 0.0.0.0:12225
    ros2 launch libiiwa_ros iiwa.launch.py role:=connect libiiwa_ip:=127.0.0.1 servo_interface:=false
    ros2 launch libiiwa_ros iiwa.launch.py namespace:=robot1       # /robot1/iiwa/..., /robot1/joint_states
    ros2 launch libiiwa_ros iiwa.launch.py python:=$HOME/iiwa_venv/bin/python   # a venv not activated here

This file runs in ``ros2 launch``'s own Python, which need not see libiiwa: it imports only launch.
"""

from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, OpaqueFunction
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node
from launch_ros.parameter_descriptions import ParameterValue

# name, default, type, description: the node's parameters (ros_bridge.core.BridgeConfig and the
# action's name; a test checks that they agree). Strings are passed as strings; numbers and booleans
# are typed from what is given (YAML), which the node accepts either way (100 or 100.0).
PARAMETERS = [
    ("libiiwa_ip", "0.0.0.0", str, "listen: the address to bind for the cabinet; connect: the emulator's host"),
    ("libiiwa_port", "12225", int, "TCP port of the libiiwa link"),
    ("role", "listen", str, "listen (the real cabinet dials this workstation) or connect (to an emulator daemon)"),
    ("double_precision", "false", bool, "float64 frames; must match the cabinet"),
    ("servo_interface", "true", bool, "control interface set on start: servo (true) or standard (false)"),
    ("state_rate", "50.0", float, "Hz of the state topics"),
    ("trajectory_rate", "100.0", float, "Hz of the servo targets while a trajectory goal runs"),
    ("robot", "iiwa14", str, "iiwa14 or iiwa7: the published joint speeds a trajectory is checked against"),
    ("path_tolerance", "0.05", float, "rad per joint during a trajectory, where the goal gives none (< 0: none)"),
    ("goal_tolerance", "0.01", float, "rad per joint at a trajectory's end, where the goal gives none"),
    ("stopped_velocity_tolerance", "0.01", float, "rad/s: at rest, at a trajectory's start and end"),
    ("goal_time_tolerance", "0.5", float,
     "s after a trajectory's end to reach the goal tolerance, where the goal gives none (0: wait for ever)"),
    ("servo_lookahead", "0.08", float,
     "s: how far ahead of the trajectory the servo target starts (it then adapts to the lag it measures)"),
    ("joint_velocity_rel", "0.5", float,
     "relative joint velocity, (0, 1]: set on start, and a trajectory's velocity limit"),
    ("joint_acceleration_rel", "0.5", float,
     "relative joint acceleration, (0, 1]: set on start, and a trajectory's acceleration limit"),
    ("joint_jerk_rel", "0.5", float, "relative joint jerk, (0, 1], set on start"),
    ("joint_prefix", "", str, "prefix of every joint name"),
    ("joint_names", "", str, "the 7 joint names, comma-separated (empty: iiwa_joint_1,...,iiwa_joint_7)"),
    ("base_frame", "iiwa_link_0", str, "frame_id of the end-effector pose"),
    ("flange_frame", "iiwa_link_ee", str, "frame_id of the end-effector wrench"),
    ("controller_name", "iiwa_controller", str, "first part of the FollowJointTrajectory action's name"),
    ("action_namespace", "follow_joint_trajectory", str, "second part of the FollowJointTrajectory action's name"),
    ("verbose", "false", bool, "also log accepted topic commands and goal outcomes"),
]


def _value(name: str, kind):
    if kind is str:     # else YAML would turn "" into null, and e.g. "1e3" into a number
        return ParameterValue(LaunchConfiguration(name), value_type=str)
    return LaunchConfiguration(name)


def _node(context):
    options = {}
    # Relative (robot1) or absolute (/robot1); empty: none of our own, a parent's PushRosNamespace applies.
    namespace = LaunchConfiguration("namespace").perform(context).strip().rstrip("/")
    if namespace:
        options["namespace"] = namespace
    python = LaunchConfiguration("python").perform(context).strip()
    if python:
        options["prefix"] = python
    parameters = {name: _value(name, kind) for name, _, kind, _ in PARAMETERS}
    return [Node(package="libiiwa_ros", executable="iiwa_bridge", name="iiwa", output="screen",
                 parameters=[parameters], **options)]


def generate_launch_description():
    arguments = [DeclareLaunchArgument(name, default_value=default, description=text)
                 for name, default, _, text in PARAMETERS]
    arguments.append(DeclareLaunchArgument("namespace", default_value="",
                                           description="namespace of every name, with or without a leading /"))
    arguments.append(DeclareLaunchArgument("python", default_value="",
                                           description="the Python that has libiiwa installed (empty: python3 on PATH)"))
    return LaunchDescription(arguments + [OpaqueFunction(function=_node)])
