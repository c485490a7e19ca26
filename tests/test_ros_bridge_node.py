"""ros_bridge.node driven through a stand-in for rclpy (tests/rclpy_standin.py), against an in-process
emulator with the manual clock.

rclpy cannot be installed here. The stand-in reproduces the rclpy behaviour the node depends on —
executor threads, callback groups, timers in simulated time, the action server's goal / accept /
execute / cancel order, shutdown by a signal — as read from rclpy's sources; these tests prove the
glue is right under that model, not that it runs on a real rclpy.
"""

from __future__ import annotations

import array
import dataclasses
import importlib
import importlib.util
import os
import subprocess
import sys
import types
from pathlib import Path

import numpy as np
import pytest

import rclpy_standin as ros
from cabinet_emulator import Emulator
from libiiwa import ControlMode
from ros_bridge.core import BridgeConfig
from ros_bridge.services import SERVICES
from rclpy_standin import WORLD, message_class

pytestmark = pytest.mark.timeout(120)

NAMES = [f"iiwa_joint_{i}" for i in range(1, 8)]


@pytest.fixture
def node_module(monkeypatch):
    for name, module in ros.fake_modules().items():
        monkeypatch.setitem(sys.modules, name, module)
    monkeypatch.delitem(sys.modules, "ros_bridge.node", raising=False)
    module = importlib.import_module("ros_bridge.node")
    yield module
    sys.modules.pop("ros_bridge.node", None)


@pytest.fixture
def emulator():
    with Emulator() as emulator:
        WORLD.tick = emulator.advance
        yield emulator


def connect_to(emulator, monkeypatch, **overrides):
    host, port = emulator.address
    monkeypatch.setattr(ros.Node, "overrides", {"role": "connect", "libiiwa_ip": host, "libiiwa_port": port,
                                                **overrides})


@pytest.fixture
def node(node_module, emulator, monkeypatch):
    connect_to(emulator, monkeypatch, servo_interface=False, state_rate=25, verbose="true",
               joint_velocity_rel=1.0, joint_acceleration_rel=1.0)
    WORLD.context_ok = True
    node = node_module.IiwaNode()
    yield node
    node.bridge.close()


def executor_for(node, node_module, threads=None):
    executor = ros.Executor(node_module.EXECUTOR_THREADS if threads is None else threads)
    executor.add_node(node)
    return executor


def trajectory_goal(start, travel, duration=2.0, names=NAMES, steps=20):
    """A MoveIt-like goal message: a cosine-blended joint-space line from rest to rest."""
    goal = message_class("control_msgs/msg/FollowJointTrajectoryGoal")()
    goal.trajectory.joint_names = list(names)
    for k in range(steps + 1):
        t = duration * k / steps
        s = 0.5 - 0.5 * np.cos(np.pi * t / duration)
        sd = 0.5 * np.pi / duration * np.sin(np.pi * t / duration)
        sdd = 0.5 * (np.pi / duration) ** 2 * np.cos(np.pi * t / duration)
        p = message_class("trajectory_msgs/msg/JointTrajectoryPoint")()
        p.positions = array.array("d", start + travel * s)
        p.velocities = array.array("d", travel * sd)
        p.accelerations = array.array("d", travel * sdd)
        p.time_from_start.sec, p.time_from_start.nanosec = int(t), int(round((t % 1) * 1e9))
        goal.trajectory.points.append(p)
    return goal


TRAVEL = np.array([0.4, 0.3, -0.3, 0.3, 0.4, -0.3, 0.5])


def arm(emulator):
    return emulator.arm.q.copy()


def no_tracebacks(node):
    assert WORLD.tracebacks == []
    assert not [text for level, text in node.logger.lines if "Traceback" in text]


# -- structure ---------------------------------------------------------------------------------------------

def test_the_node_creates_every_topic_service_timer_and_the_action_in_their_groups(node):
    assert node.name == "iiwa"
    assert set(node.publishers) == {"joint_states"} | {
        f"iiwa/state/{n}" for n in ("joint_states", "end_effector_pose", "end_effector_wrench")}
    assert set(node.subscriptions) == {f"iiwa/command/{n}" for n in ("stop", "joint", "cartesian")}
    assert set(node.services) == {f"iiwa/{n}" for n in SERVICES}
    (server,) = node.action_servers
    assert server.name == "iiwa_controller/follow_joint_trajectory"
    assert isinstance(server.group, ros.ReentrantCallbackGroup)
    timers = sorted(node.timers, key=lambda t: t.period_ns)
    assert [t.period_ns for t in timers] == [10_000_000, 40_000_000]      # trajectory 100 Hz, state 25 Hz
    groups = [t.group for t in timers]
    commands = {g for *_, g in node.services.values()} | {g for *_, g in node.subscriptions.values()}
    assert all(isinstance(g, ros.MutuallyExclusiveCallbackGroup) for g in groups) and groups[0] is not groups[1]
    assert len(commands) == 1 and not commands & set(groups) and node.default_callback_group not in groups
    assert node.bridge.config.verbose is True and node.bridge.config.state_rate == 25.0   # "true", 25 → typed
    assert not [line for line in node.logger.lines if line[0] != "info"]


def test_every_parameter_has_a_descriptor_of_its_own(node):
    fields = {f.name: f for f in dataclasses.fields(BridgeConfig)}
    descriptors = [node.describe_parameter(name) for name in fields]
    assert len({id(d) for d in descriptors}) == len(descriptors)
    for name, descriptor in zip(fields, descriptors):
        assert descriptor.name == name and descriptor.read_only
        assert descriptor.description == fields[name].metadata["doc"]
    assert node.describe_parameter("libiiwa_port").type == ros.ParameterType.PARAMETER_INTEGER
    assert node.describe_parameter("role").type == ros.ParameterType.PARAMETER_STRING
    assert node.describe_parameter("goal_tolerance").type == ros.ParameterType.PARAMETER_DOUBLE
    assert node.describe_parameter("controller_name").description.startswith("first part")


def test_a_bad_parameter_stops_the_node_with_a_message_before_waiting_for_a_cabinet(node_module, monkeypatch, capsys):
    monkeypatch.setattr(ros.Node, "overrides", {"libiiwa_port": "twelve"})     # role listen: would block
    with pytest.raises(SystemExit) as exit_:
        node_module.main([])
    assert exit_.value.code == 1
    assert "parameter libiiwa_port must be a int, got 'twelve'" in capsys.readouterr().err
    monkeypatch.setattr(ros.Node, "overrides", {"joint_names": "A1,A2"})
    with pytest.raises(SystemExit):
        node_module.main([])
    assert "joint_names must be 7 distinct names" in capsys.readouterr().err


# -- state topics ---------------------------------------------------------------------------------------------

def test_joint_states_go_where_robot_state_publisher_looks_stamped_after_each_poll(node, node_module):
    executor = executor_for(node, node_module)
    executor.spin_until(lambda: False, 0.2)
    for topic in ("joint_states", "iiwa/state/joint_states"):
        messages = node.publishers[topic].messages
        assert len(messages) == 5                                   # 25 Hz for 0.2 s
        stamps = [m.header.stamp.sec + m.header.stamp.nanosec * 1e-9 for m in messages]
        assert np.all(np.diff(stamps) == pytest.approx(0.04))
        assert messages[0].name == NAMES and len(messages[0].position) == 7
    pose = node.publishers["iiwa/state/end_effector_pose"].messages[-1]
    assert pose.header.frame_id == "iiwa_link_0" and 0.3 < pose.pose.position.x < 0.8
    assert node.publishers["iiwa/state/end_effector_wrench"].messages[-1].header.frame_id == "iiwa_link_ee"
    executor.shutdown()


def test_joint_names_match_the_robot_description(node_module, emulator, monkeypatch):
    connect_to(emulator, monkeypatch, joint_prefix="lbr_", joint_names="A1, A2, A3, A4, A5, A6, A7",
               joint_velocity_rel=1.0, joint_acceleration_rel=1.0)
    WORLD.context_ok = True
    node = node_module.IiwaNode()
    executor = executor_for(node, node_module)
    names = [f"lbr_A{i}" for i in range(1, 8)]
    client = node.action_servers[0].send_goal(trajectory_goal(arm(emulator), TRAVEL, names=names))
    assert executor.spin_until(client.done.is_set, 4.0) and client.status == "SUCCEEDED"
    assert node.publishers["joint_states"].messages[-1].name == names
    node.bridge.close()
    executor.shutdown()


# -- commands and services ---------------------------------------------------------------------------------------

def test_command_topics_and_services_reach_the_cabinet(node, emulator):
    msg_type, callback, _ = node.subscriptions["iiwa/command/joint"]
    msg = msg_type()
    msg.name, msg.position = ["iiwa_joint_1"], array.array("d", [0.4])
    callback(msg)
    emulator.advance(3.0)
    assert abs(emulator.cabinet.arm.q[0] - 0.4) < 1e-3
    msg.name = ["nope"]
    callback(msg)
    assert any(level == "warning" and "unknown joint names" in text for level, text in node.logger.lines)
    srv_type, callback, _ = node.services["iiwa/set_control_mode"]
    request = srv_type.Request()
    request.data = "joint_impedance"
    response = callback(request, srv_type.Response())
    assert response.success and response.message == ""
    assert emulator.cabinet.settings.control_mode == ControlMode.JOINT_IMPEDANCE
    request.data = "floppy"
    response = callback(request, srv_type.Response())
    assert not response.success and "Unknown control mode" in response.message
    srv_type, callback, _ = node.services["iiwa/is_ready_to_move"]
    assert callback(srv_type.Request(), srv_type.Response()).data is True


# -- FollowJointTrajectory through the executor ---------------------------------------------------------------------

def test_a_goal_runs_to_success_on_a_one_cpu_machine(node, node_module, emulator):
    WORLD.cpus = 1
    executor = executor_for(node, node_module)
    start = arm(emulator)
    client = node.action_servers[0].send_goal(trajectory_goal(start, TRAVEL))
    assert executor.spin_until(client.done.is_set, 4.0)
    assert client.accepted and client.status == "SUCCEEDED"
    assert client.result.error_code == 0 and client.result.error_string == ""
    assert len(client.handle.feedback) > 20 and client.handle.feedback[-1].joint_names == NAMES
    assert arm(emulator) == pytest.approx(start + TRAVEL, abs=1e-3)
    no_tracebacks(node)
    assert executor.shutdown()


def test_the_default_executor_on_one_cpu_would_starve_the_goal_and_shutdown_still_ends_it(node, node_module, emulator):
    """What the issue saw: MultiThreadedExecutor() on one CPU has one thread, the execute callback
    holds it, the trajectory timer never runs. (The node passes EXECUTOR_THREADS instead.)"""
    WORLD.cpus = 1
    executor = ros.Executor()
    executor.add_node(node)
    client = node.action_servers[0].send_goal(trajectory_goal(arm(emulator), TRAVEL))
    assert not executor.spin_until(client.done.is_set, 4.0)
    trajectory_timer = min(node.timers, key=lambda t: t.period_ns)
    assert trajectory_timer.calls == 0
    node.shutdown()                                                  # ends the goal: the execute callback returns
    assert executor.shutdown(timeout_sec=5.0) and client.done.wait(5.0)
    assert client.status == "ABORTED" and "shutting down" in client.result.error_string
    no_tracebacks(node)


def test_a_cancel_during_a_goal_stops_the_arm(node, node_module, emulator):
    executor = executor_for(node, node_module)
    start = arm(emulator)
    server = node.action_servers[0]
    client = server.send_goal(trajectory_goal(start, TRAVEL))
    executor.spin_until(lambda: False, 0.8)
    server.cancel(client)
    assert executor.spin_until(client.done.is_set, 2.0)
    assert client.cancel_response == ros.CancelResponse.ACCEPT
    assert client.status == "CANCELED" and client.result.error_string.startswith("canceled")
    emulator.advance(1.0)
    assert not emulator.arm.motion_active
    assert np.abs(arm(emulator) - (start + TRAVEL)).max() > 0.1      # stopped on the way
    no_tracebacks(node)
    executor.shutdown()


def test_a_goal_rclpy_fails_to_accept_leaves_nothing_behind(node, node_module, emulator):
    executor = executor_for(node, node_module)
    start = arm(emulator)
    WORLD.fail_next_accept = True
    failed = node.action_servers[0].send_goal(trajectory_goal(start, TRAVEL))
    executor.spin_until(failed.done.is_set, 1.0)
    WORLD.tracebacks.clear()                                         # rclpy's own "Failed to accept new goal"
    assert failed.accepted is False and not node.bridge.follower.active
    assert arm(emulator) == pytest.approx(start, abs=1e-6)           # nothing moved
    client = node.action_servers[0].send_goal(trajectory_goal(start, TRAVEL))
    assert executor.spin_until(client.done.is_set, 4.0) and client.status == "SUCCEEDED"
    executor.shutdown()


def test_a_rejected_goal_is_logged_with_its_code(node, node_module):
    executor = executor_for(node, node_module)
    goal = trajectory_goal(np.zeros(7), TRAVEL, names=["elbow"] + NAMES[1:])
    client = node.action_servers[0].send_goal(goal)
    executor.spin_until(client.done.is_set, 1.0)
    assert client.accepted is False
    assert any(level == "warning" and "INVALID_JOINTS" in text for level, text in node.logger.lines)
    executor.shutdown()


def test_a_failure_in_the_execute_callback_aborts_the_goal_with_a_reason(node, node_module, emulator, monkeypatch):
    executor = executor_for(node, node_module)

    def broken(goal, now):
        raise RuntimeError("something unforeseen")

    monkeypatch.setattr(node.bridge, "start_goal", broken)
    client = node.action_servers[0].send_goal(trajectory_goal(arm(emulator), TRAVEL))
    assert executor.spin_until(client.done.is_set, 1.0)
    assert client.status == "ABORTED" and "something unforeseen" in client.result.error_string
    assert WORLD.tracebacks == []                                    # handled, logged by the node
    assert any(level == "error" and "something unforeseen" in text for level, text in node.logger.lines)
    executor.shutdown()


# -- main and Ctrl-C ---------------------------------------------------------------------------------------------

def test_ctrl_c_during_a_goal_stops_the_arm_and_ends_promptly_without_a_traceback(node_module, emulator, monkeypatch):
    connect_to(emulator, monkeypatch, joint_velocity_rel=1.0, joint_acceleration_rel=1.0)
    created, executors, clients = [], [], []

    class RecordingExecutor(ros.Executor):
        def __init__(self, num_threads=None):
            super().__init__(num_threads)
            executors.append(self)

        def shutdown(self, timeout_sec=None):
            self.shut_down_cleanly = super().shutdown(timeout_sec)
            return self.shut_down_cleanly

    def make_node(original=node_module.IiwaNode):
        created.append(original())
        WORLD.scheduled.append((WORLD.now + 0.05, lambda: clients.append(
            created[0].action_servers[0].send_goal(trajectory_goal(arm(emulator), TRAVEL)))))
        return created[-1]

    monkeypatch.setattr(node_module, "IiwaNode", make_node)
    monkeypatch.setattr(node_module, "MultiThreadedExecutor", RecordingExecutor)
    WORLD.interrupt_at = WORLD.now + 0.8                              # mid-trajectory
    start = arm(emulator)
    node_module.main([])                                              # returns: no hang, no exception
    node, executor, client = created[0], executors[0], clients[0]
    assert executor.num_threads == node_module.EXECUTOR_THREADS and executor.shut_down_cleanly
    assert node.destroyed and not WORLD.context_ok and node.bridge.client._link is None
    assert client.done.is_set() and client.status == "ABORTED"        # set before the status publish failed
    emulator.advance(1.0)
    assert not emulator.arm.motion_active and np.abs(emulator.arm.qd).max() < 1e-3
    assert np.abs(arm(emulator) - start).max() > 0.05                 # it had moved: stopped on the way
    no_tracebacks(node)


def test_main_on_an_immediate_interrupt_closes_the_link(node_module, emulator, monkeypatch):
    connect_to(emulator, monkeypatch)
    created = []
    monkeypatch.setattr(node_module, "IiwaNode",
                        lambda original=node_module.IiwaNode: created.append(original()) or created[-1])
    WORLD.interrupt_at = WORLD.now
    node_module.main([])
    node = created[0]
    assert node.destroyed and not WORLD.context_ok and node.bridge.client._link is None
    assert emulator.cabinet.settings.control_interface.name.endswith("SERVO")   # servo_interface default on start


# -- the ROS package and its launch file ----------------------------------------------------------------------------

PACKAGE = Path(__file__).resolve().parents[1] / "ros_bridge" / "libiiwa_ros"


class _Recorded:
    """A launch action or substitution: what it was made with."""

    def __init__(self, *args, **kwargs):
        self.args, self.kwargs = args, kwargs


class _LaunchConfiguration(_Recorded):
    def perform(self, context):
        return context[self.args[0]]


def load_launch_file(monkeypatch):
    modules = {
        "launch": types.SimpleNamespace(LaunchDescription=_Recorded),
        "launch.actions": types.SimpleNamespace(DeclareLaunchArgument=_Recorded, OpaqueFunction=_Recorded),
        "launch.substitutions": types.SimpleNamespace(LaunchConfiguration=_LaunchConfiguration),
        "launch_ros": types.ModuleType("launch_ros"),
        "launch_ros.actions": types.SimpleNamespace(Node=_Recorded),
        "launch_ros.parameter_descriptions": types.SimpleNamespace(ParameterValue=_Recorded),
    }
    for name, module in modules.items():
        monkeypatch.setitem(sys.modules, name, module)
    spec = importlib.util.spec_from_file_location("iiwa_launch", PACKAGE / "launch" / "iiwa.launch.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def launched_node(module, **arguments):
    """The Node action the launch file makes for these launch arguments (the rest at their defaults)."""
    description = module.generate_launch_description()
    *declared, opaque = description.args[0]
    context = {a.args[0]: a.kwargs["default_value"] for a in declared}
    context.update(arguments)
    (node,) = opaque.kwargs["function"](context)
    return declared, node


def test_the_launch_file_declares_every_parameter_with_the_nodes_default_and_description(node_module, monkeypatch):
    module = load_launch_file(monkeypatch)
    declared, node = launched_node(module)
    expected = {f.name: (f.default, f.metadata["doc"]) for f in dataclasses.fields(BridgeConfig)}
    expected.update({name: (default, text) for name, default, text in node_module.ACTION_PARAMETERS})
    arguments = {a.args[0]: a.kwargs for a in declared}
    assert set(arguments) == set(expected) | {"namespace", "python"}
    for name, (default, text) in expected.items():
        shown = str(default).lower() if isinstance(default, bool) else str(default)
        assert arguments[name]["default_value"] == shown and arguments[name]["description"] == text, name
    (parameters,) = node.kwargs["parameters"]
    assert set(parameters) == set(expected)
    for name, (default, _) in expected.items():                 # strings stay strings ("" included)
        value = parameters[name]
        if isinstance(default, str):
            assert value.kwargs == {"value_type": str} and value.args[0].args == (name,), name
        else:
            assert isinstance(value, _LaunchConfiguration) and value.args == (name,), name


def test_the_launch_file_runs_a_launch_ros_node_of_the_package(monkeypatch):
    module = load_launch_file(monkeypatch)
    _, node = launched_node(module)
    assert node.kwargs["package"] == "libiiwa_ros" and node.kwargs["executable"] == "iiwa_bridge"
    assert node.kwargs["name"] == "iiwa"
    assert "namespace" not in node.kwargs and "prefix" not in node.kwargs   # a parent's PushRosNamespace applies
    _, node = launched_node(module, namespace="robot1")
    assert node.kwargs["namespace"] == "robot1"                   # launch_ros makes it absolute
    _, node = launched_node(module, namespace=" /robot1/ ", python="/home/me/iiwa_venv/bin/python")
    assert node.kwargs["namespace"] == "/robot1" and node.kwargs["prefix"] == "/home/me/iiwa_venv/bin/python"
    xml = (PACKAGE / "package.xml").read_text()
    assert "<name>libiiwa_ros</name>" in xml
    for dependency in ("rclpy", "control_msgs", "sensor_msgs", "geometry_msgs", "std_srvs", "libiiwa_msgs", "launch_ros"):
        assert f"<exec_depend>{dependency}</exec_depend>" in xml
    cmake = (PACKAGE / "CMakeLists.txt").read_text()
    assert "project(libiiwa_ros)" in cmake and "install(PROGRAMS scripts/iiwa_bridge DESTINATION lib/${PROJECT_NAME})" in cmake
    assert "install(DIRECTORY launch DESTINATION share/${PROJECT_NAME})" in cmake
    script = PACKAGE / "scripts" / "iiwa_bridge"
    assert script.stat().st_mode & 0o111 and script.read_text().startswith("#!/usr/bin/env python3\n")


def test_the_packaged_executable_runs_the_node_or_says_what_is_missing():
    script = PACKAGE / "scripts" / "iiwa_bridge"
    result = subprocess.run([sys.executable, str(script)], capture_output=True, text=True, timeout=60,
                            env={**os.environ, "PYTHONPATH": str(PACKAGE.parents[1])})
    assert result.returncode == 1
    assert "ros_bridge.node needs rclpy" in result.stderr and "python:=/path/to/venv/bin/python" in result.stderr
