"""ros_bridge.node driven through a small stand-in for rclpy, against an in-process emulator.

rclpy cannot be installed here, so these tests replace the few rclpy entry points the node uses
(Node, ActionServer, QoS, executor) with recording fakes, and build message classes from rosbags'
ROS 2 Humble definitions (plus our .srv files and the FollowJointTrajectory subset the node fills).
They prove the glue is consistent with the core and the message layouts — not that it runs on a
real rclpy.
"""

from __future__ import annotations

import array
import enum
import importlib
import sys
import threading
import types
from pathlib import Path

import pytest
from rosbags.interfaces import Nodetype
from rosbags.typesys import Stores, get_typestore, get_types_from_msg

from cabinet_emulator import Emulator
from libiiwa import ControlMode
from ros_bridge.services import SERVICES

pytestmark = pytest.mark.timeout(60)

SRV_DIR = Path(__file__).resolve().parents[1] / "ros_bridge" / "libiiwa_msgs" / "srv"
STORE = get_typestore(Stores.ROS2_HUMBLE)

# The parts of control_msgs (Humble) the node touches.
CONTROL_MSGS = {
    "control_msgs/msg/JointTolerance": "string name\nfloat64 position\nfloat64 velocity\nfloat64 acceleration\n",
    "control_msgs/msg/FollowJointTrajectoryGoal":
        "trajectory_msgs/JointTrajectory trajectory\ncontrol_msgs/JointTolerance[] path_tolerance\n"
        "control_msgs/JointTolerance[] goal_tolerance\nbuiltin_interfaces/Duration goal_time_tolerance\n",
    "control_msgs/msg/FollowJointTrajectoryResult": "int32 error_code\nstring error_string\n",
    "control_msgs/msg/FollowJointTrajectoryFeedback":
        "std_msgs/Header header\nstring[] joint_names\ntrajectory_msgs/JointTrajectoryPoint desired\n"
        "trajectory_msgs/JointTrajectoryPoint actual\ntrajectory_msgs/JointTrajectoryPoint error\n",
}
EXTRA = {}
for _name, _text in CONTROL_MSGS.items():
    EXTRA.update({_name: fields for fields in (v[1] for v in get_types_from_msg(_text, _name).values())})
for _path in SRV_DIR.glob("*.srv"):
    _request, _response = _path.read_text().split("---")
    for _part, _text in (("Request", _request), ("Response", _response)):
        _name = f"libiiwa_msgs/msg/{_path.stem}_{_part}"
        EXTRA.update({_name: v[1] for v in get_types_from_msg(_text, _name).values()})
EXTRA.update({"std_srvs/msg/Empty_Request": [], "std_srvs/msg/Empty_Response": [],
              "std_srvs/msg/Trigger_Request": [], "std_msgs/msg/Empty": [],
              "std_srvs/msg/SetBool_Request": [("data", (Nodetype.BASE, ("bool", 0)))]})
EXTRA["std_srvs/msg/SetBool_Response"] = EXTRA["std_srvs/msg/Trigger_Response"] = [
    ("success", (Nodetype.BASE, ("bool", 0))), ("message", (Nodetype.BASE, ("string", 0)))]


def fields_of(typename):
    if typename in EXTRA:
        return EXTRA[typename]
    return STORE.fielddefs[typename][1]


_CLASSES = {}


def message_class(typename):
    """A class shaped like rclpy's generated messages: defaults, get_fields_and_field_types()."""
    if typename in _CLASSES:
        return _CLASSES[typename]
    fields = fields_of(typename)

    def __init__(self):
        for name, (nodetype, detail) in fields:
            if nodetype == Nodetype.BASE:
                value = {"string": "", "bool": False, "float64": 0.0, "float32": 0.0}.get(detail[0], 0)
            elif nodetype == Nodetype.NAME:
                value = message_class(detail)()
            elif detail[0][0] == Nodetype.BASE and detail[0][1][0] == "float64":
                value = array.array("d")
            else:
                value = []
            setattr(self, name, value)

    cls = type(typename.rsplit("/", 1)[-1], (), {
        "__init__": __init__, "__repr__": lambda self: f"{typename}({vars(self)})",
        "get_fields_and_field_types": classmethod(lambda c: {name: "?" for name, _ in fields})})
    _CLASSES[typename] = cls
    return cls


def service_class(package, name):
    return type(name, (), {"Request": message_class(f"{package}/msg/{name}_Request"),
                           "Response": message_class(f"{package}/msg/{name}_Response")})


# -- the rclpy stand-in ---------------------------------------------------------------------------------

class Logger:
    def __init__(self):
        self.lines = []

    def _log(self, level):
        return lambda text, **options: self.lines.append((level, text))

    def __getattr__(self, level):
        if level in ("info", "warning", "error", "debug"):
            return self._log(level)
        raise AttributeError(level)


class Publisher:
    def __init__(self, msg_type, topic):
        self.msg_type, self.topic, self.messages = msg_type, topic, []

    def publish(self, message):
        self.messages.append(message)


class Parameter:
    def __init__(self, value):
        self.value = value


class Node:
    overrides = {}

    def __init__(self, name):
        self.name = name
        self.logger = Logger()
        self.parameters, self.publishers, self.subscriptions, self.services, self.timers = {}, {}, {}, {}, []
        self.action_servers = []
        self.destroyed = False

    def declare_parameter(self, name, value, descriptor=None):
        assert descriptor is not None and descriptor.dynamic_typing
        self.parameters[name] = Parameter(self.overrides.get(name, value))
        return self.parameters[name]

    def get_parameter(self, name):
        return self.parameters[name]

    def get_logger(self):
        return self.logger

    def get_clock(self):
        return types.SimpleNamespace(now=lambda: types.SimpleNamespace(seconds_nanoseconds=lambda: (1, 2)))

    def create_publisher(self, msg_type, topic, qos):
        self.publishers[topic] = Publisher(msg_type, topic)
        return self.publishers[topic]

    def create_subscription(self, msg_type, topic, callback, qos, callback_group=None):
        self.subscriptions[topic] = (msg_type, callback)

    def create_service(self, srv_type, name, callback, callback_group=None):
        self.services[name] = (srv_type, callback)

    def create_timer(self, period, callback, callback_group=None):
        self.timers.append((period, callback))

    def destroy_node(self):
        self.destroyed = True


class Response(enum.Enum):
    REJECT = 0
    ACCEPT = 1


class ActionServer:
    def __init__(self, node, action_type, name, execute_callback, callback_group=None, goal_callback=None,
                 cancel_callback=None):
        node.action_servers.append(self)
        self.action_type, self.name, self.execute = action_type, name, execute_callback
        self.goal_callback, self.cancel_callback = goal_callback, cancel_callback


class GoalHandle:
    def __init__(self, request):
        self.request, self.is_cancel_requested = request, False
        self.feedback, self.status = [], None

    def publish_feedback(self, feedback):
        self.feedback.append(feedback)

    def succeed(self):
        self.status = "succeeded"

    def abort(self):
        self.status = "aborted"

    def canceled(self):
        assert self.is_cancel_requested, "canceled() is only valid once a cancel was requested"
        self.status = "canceled"


class Executor:
    def __init__(self):
        self.nodes = []

    def add_node(self, node):
        self.nodes.append(node)

    def spin(self):
        raise KeyboardInterrupt   # as if Ctrl-C arrived at once


def fake_modules():
    state = {"ok": True}
    rclpy = types.ModuleType("rclpy")
    rclpy.init = lambda args=None: state.update(ok=True)
    rclpy.ok = lambda: state["ok"]
    rclpy.shutdown = lambda: state.update(ok=False)
    modules = {
        "rclpy": rclpy,
        "rclpy.node": types.SimpleNamespace(Node=Node),
        "rclpy.action": types.SimpleNamespace(ActionServer=ActionServer, GoalResponse=Response, CancelResponse=Response),
        "rclpy.callback_groups": types.SimpleNamespace(ReentrantCallbackGroup=object),
        "rclpy.executors": types.SimpleNamespace(MultiThreadedExecutor=Executor),
        "rclpy.qos": types.SimpleNamespace(QoSProfile=lambda depth: ("reliable", depth),
                                           qos_profile_sensor_data=("best_effort", 5)),
        "rcl_interfaces": types.ModuleType("rcl_interfaces"),
        "rcl_interfaces.msg": types.SimpleNamespace(
            ParameterDescriptor=lambda dynamic_typing=False: types.SimpleNamespace(dynamic_typing=dynamic_typing)),
        "control_msgs": types.ModuleType("control_msgs"),
        "control_msgs.action": types.SimpleNamespace(FollowJointTrajectory=type("FollowJointTrajectory", (), {
            "Goal": message_class("control_msgs/msg/FollowJointTrajectoryGoal"),
            "Result": message_class("control_msgs/msg/FollowJointTrajectoryResult"),
            "Feedback": message_class("control_msgs/msg/FollowJointTrajectoryFeedback")})),
        "geometry_msgs": types.ModuleType("geometry_msgs"),
        "geometry_msgs.msg": types.SimpleNamespace(**{n: message_class(f"geometry_msgs/msg/{n}")
                                                      for n in ("Pose", "PoseStamped", "WrenchStamped", "Point")}),
        "sensor_msgs": types.ModuleType("sensor_msgs"),
        "sensor_msgs.msg": types.SimpleNamespace(JointState=message_class("sensor_msgs/msg/JointState")),
        "std_msgs": types.ModuleType("std_msgs"),
        "std_msgs.msg": types.SimpleNamespace(Empty=message_class("std_msgs/msg/Empty")),
        "std_srvs": types.ModuleType("std_srvs"),
        "std_srvs.srv": types.SimpleNamespace(**{n: service_class("std_srvs", n) for n in ("Empty", "SetBool", "Trigger")}),
        "libiiwa_msgs": types.ModuleType("libiiwa_msgs"),
        "libiiwa_msgs.srv": types.SimpleNamespace(**{p.stem: service_class("libiiwa_msgs", p.stem)
                                                     for p in SRV_DIR.glob("*.srv")}),
    }
    return modules, state


@pytest.fixture
def ros(monkeypatch):
    modules, state = fake_modules()
    for name, module in modules.items():
        monkeypatch.setitem(sys.modules, name, module)
    monkeypatch.delitem(sys.modules, "ros_bridge.node", raising=False)
    node_module = importlib.import_module("ros_bridge.node")
    yield node_module, state
    sys.modules.pop("ros_bridge.node", None)


@pytest.fixture
def emulator():
    with Emulator() as emulator:
        yield emulator


@pytest.fixture
def node(ros, emulator, monkeypatch):
    host, port = emulator.address
    monkeypatch.setattr(Node, "overrides", {"role": "connect", "libiiwa_ip": host, "libiiwa_port": port,
                                            "servo_interface": False, "state_rate": 25, "verbose": "true"})
    node = ros[0].IiwaNode()
    yield node
    node.bridge.client.shutdown()


def point(positions):
    p = message_class("trajectory_msgs/msg/JointTrajectoryPoint")()
    p.positions = array.array("d", positions)
    return p


def trajectory_goal(names, *points):
    goal = message_class("control_msgs/msg/FollowJointTrajectoryGoal")()
    goal.trajectory.joint_names = list(names)
    goal.trajectory.points = [point(p) for p in points]
    return goal


# -- tests -----------------------------------------------------------------------------------------------

def test_the_node_creates_every_topic_service_timer_and_the_action(node):
    assert node.name == "iiwa"
    assert set(node.publishers) == {f"iiwa/state/{n}" for n in ("joint_states", "end_effector_pose", "end_effector_wrench")}
    assert set(node.subscriptions) == {f"iiwa/command/{n}" for n in ("stop", "joint", "cartesian")}
    assert set(node.services) == {f"iiwa/{n}" for n in SERVICES}
    assert [a.name for a in node.action_servers] == ["iiwa_controller/follow_joint_trajectory"]
    assert sorted(p for p, _ in node.timers) == [0.02, 0.04]         # trajectory 50 Hz, state 25 Hz (a parameter)
    assert node.bridge.config.verbose is True                        # "true" from a launch argument
    assert not [line for line in node.logger.lines if line[0] != "info"]


def test_the_state_timer_publishes_filled_messages(node):
    state_timer = next(callback for period, callback in node.timers if period == 0.04)
    state_timer()
    joints = node.publishers["iiwa/state/joint_states"].messages[-1]
    assert joints.header.stamp.sec == 1 and joints.header.stamp.nanosec == 2
    assert joints.name == [f"iiwa_joint_{i}" for i in range(1, 8)] and len(joints.position) == 7
    pose = node.publishers["iiwa/state/end_effector_pose"].messages[-1]
    assert pose.header.frame_id == "iiwa_link_0" and 0.3 < pose.pose.position.x < 0.8
    assert abs(pose.pose.orientation.x ** 2 + pose.pose.orientation.y ** 2 + pose.pose.orientation.z ** 2
               + pose.pose.orientation.w ** 2 - 1) < 1e-9
    assert node.publishers["iiwa/state/end_effector_wrench"].messages[-1].header.frame_id == "iiwa_link_ee"


def test_command_topics_and_services_reach_the_cabinet(node, emulator):
    msg_type, callback = node.subscriptions["iiwa/command/joint"]
    msg = msg_type()
    msg.name, msg.position = ["iiwa_joint_1"], array.array("d", [0.4])
    callback(msg)
    emulator.advance(3.0)
    assert abs(emulator.cabinet.arm.q[0] - 0.4) < 1e-3
    msg.name = ["nope"]
    callback(msg)
    assert any(level == "warning" and "unknown joint names" in text for level, text in node.logger.lines)

    srv_type, callback = node.services["iiwa/set_control_mode"]
    request = srv_type.Request()
    request.data = "joint_impedance"
    response = callback(request, srv_type.Response())
    assert response.success and response.message == ""
    assert emulator.cabinet.settings.control_mode == ControlMode.JOINT_IMPEDANCE
    request.data = "floppy"
    response = callback(request, srv_type.Response())
    assert not response.success and "Unknown control mode" in response.message

    srv_type, callback = node.services["iiwa/is_ready_to_move"]
    assert callback(srv_type.Request(), srv_type.Response()).data is True
    srv_type, callback = node.services["iiwa/reset_conditions"]
    callback(srv_type.Request(), srv_type.Response())


def run_execute(node, emulator, handle, until=lambda: False, limit=2000):
    trajectory_timer = next(callback for period, callback in node.timers if period == 0.02)
    result = {}
    thread = threading.Thread(target=lambda: result.update(value=node._action.execute(handle)))
    thread.start()
    for _ in range(limit):
        if not thread.is_alive():
            break
        if until():
            handle.is_cancel_requested = True
        trajectory_timer()
        emulator.advance(0.02)
    thread.join(10.0)
    assert not thread.is_alive()
    return result["value"]


def test_a_goal_runs_to_success_with_feedback(node, emulator):
    action = node._action
    goal = trajectory_goal(["iiwa_joint_2", "iiwa_joint_1"], [0.6, 0.2], [0.7, 0.5])
    assert action.goal_callback(goal) == Response.ACCEPT
    handle = GoalHandle(goal)
    result = run_execute(node, emulator, handle)
    assert handle.status == "succeeded" and result.error_code == 0 and result.error_string == ""
    assert handle.feedback and handle.feedback[0].joint_names == ["iiwa_joint_2", "iiwa_joint_1"]
    assert list(handle.feedback[-1].desired.positions) == [0.7, 0.5]
    assert abs(emulator.cabinet.arm.q[0] - 0.5) < 0.01 and abs(emulator.cabinet.arm.q[1] - 0.7) < 0.01


def test_cancel_and_rejection_through_the_action_callbacks(node, emulator):
    action = node._action
    assert action.cancel_callback(None) == Response.REJECT           # nothing to cancel
    assert action.goal_callback(trajectory_goal(["elbow"], [0.1])) == Response.REJECT
    assert any("INVALID_JOINTS" in text for _, text in node.logger.lines)
    goal = trajectory_goal([f"iiwa_joint_{i}" for i in range(1, 8)], [1.2, 0.9, 0.6, -0.6, 0.6, 0.4, 0.8])
    assert action.goal_callback(goal) == Response.ACCEPT
    assert action.goal_callback(trajectory_goal(["iiwa_joint_1"], [0.1])) == Response.REJECT   # one at a time
    assert action.cancel_callback(None) == Response.ACCEPT
    handle = GoalHandle(goal)
    steps = iter(range(10 ** 6))
    result = run_execute(node, emulator, handle, until=lambda: next(steps) > 10)
    assert handle.status == "canceled" and result.error_code == 0 and "canceled" in result.error_string
    emulator.advance(1.0)
    assert not emulator.cabinet.arm.motion_active


def test_main_spins_and_on_interrupt_stops_the_robot_and_closes_the_link(ros, emulator, monkeypatch):
    node_module, state = ros
    host, port = emulator.address
    monkeypatch.setattr(Node, "overrides", {"role": "connect", "libiiwa_ip": host, "libiiwa_port": port})
    created = []
    monkeypatch.setattr(node_module, "IiwaNode", lambda original=node_module.IiwaNode: created.append(original()) or created[-1])
    node_module.main([])
    node = created[0]
    assert node.destroyed and state["ok"] is False
    assert node.bridge.client._link is None                          # closed
    assert emulator.cabinet.settings.control_interface.name.endswith("SERVO")   # servo_interface default on start
