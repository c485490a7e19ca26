"""The bridge's plain-data messages and services against the real ROS 2 definitions, and the
TrajectoryFollower's decisions on synthetic states.

Message definitions come from rosbags' ROS 2 Humble typestore (``rosbags.typesys.get_typestore``);
the .srv files of ros_bridge/libiiwa_msgs are parsed with ``rosbags.typesys.get_types_from_msg``.
Neither needs ROS. A dict "matches" a definition when its keys are exactly the fields and every
value has the field's kind (float for float64, int for integers, str, bool, list for sequences,
a dict for a nested message), recursively.
"""

from __future__ import annotations

import ast
import dataclasses
import math
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from rosbags.interfaces import Nodetype
from rosbags.typesys import Stores, get_typestore, get_types_from_msg

from cabinet_emulator import Emulator
from libiiwa import Error, RobotState
from ros_bridge import messages
from ros_bridge.services import PACKAGE, SERVICES, SRV_TYPES
from ros_bridge.trajectory import ErrorCode, Limits, Settings, TrajectoryFollower
from test_ros_bridge import TOOL, VALID, make_bridge

pytestmark = pytest.mark.timeout(60)

REPO = Path(__file__).resolve().parents[1]
BRIDGE = REPO / "ros_bridge"
LAUNCH = BRIDGE / "libiiwa_ros" / "launch" / "iiwa.launch.py"
STORE = get_typestore(Stores.ROS2_HUMBLE)
NAMES = messages.joint_names()
N = math.nan

INTEGERS = {"int8", "uint8", "int16", "uint16", "int32", "uint32", "int64", "uint64", "byte", "char"}


def fields_of(typename: str):
    return STORE.fielddefs[typename][1]


def assert_matches(value, fields, path="msg", resolve=fields_of):
    assert isinstance(value, dict), f"{path} is {type(value).__name__}, not a message dict"
    names = [name for name, _ in fields]
    assert set(value) == set(names), f"{path}: keys {sorted(value)} != fields {sorted(names)}"
    for name, (nodetype, detail) in fields:
        assert_kind(value[name], nodetype, detail, f"{path}.{name}", resolve)


def assert_kind(value, nodetype, detail, path, resolve):
    if nodetype == Nodetype.BASE:
        kind = detail[0]
        if kind in ("float32", "float64"):
            assert isinstance(value, float), f"{path} = {value!r} is not a float"
        elif kind in INTEGERS:
            assert isinstance(value, int) and not isinstance(value, bool), f"{path} = {value!r} is not an int"
        elif kind == "bool":
            assert isinstance(value, bool), f"{path} = {value!r} is not a bool"
        elif kind == "string":
            assert isinstance(value, str), f"{path} = {value!r} is not a str"
        else:
            raise AssertionError(f"{path}: unexpected base type {kind}")
    elif nodetype == Nodetype.NAME:
        assert_matches(value, resolve(detail), path, resolve)
    else:   # ARRAY or SEQUENCE: detail = ((element nodetype, element detail), length)
        assert isinstance(value, list), f"{path} = {value!r} is not a list"
        (element_type, element_detail), length = detail
        if nodetype == Nodetype.ARRAY:
            assert len(value) == length
        for i, item in enumerate(value):
            assert_kind(item, element_type, element_detail, f"{path}[{i}]", resolve)


def default(typename: str, resolve=fields_of) -> dict:
    """A message of that type with zero / empty values, exactly its fields."""
    zero = {"float32": 0.0, "float64": 0.0, "bool": False, "string": ""}
    out = {}
    for name, (nodetype, detail) in resolve(typename):
        if nodetype == Nodetype.BASE:
            out[name] = zero.get(detail[0], 0)
        elif nodetype == Nodetype.NAME:
            out[name] = default(detail, resolve)
        else:
            out[name] = []
    return out


@pytest.fixture
def emulator():
    with Emulator(tools=[("probe", TOOL)]) as emulator:
        yield emulator


@pytest.fixture
def bridge(emulator):
    return make_bridge(emulator)


# -- published messages ---------------------------------------------------------------------------------

def test_state_messages_match_the_humble_definitions(emulator, bridge):
    emulator.push("iiwa_link_7", [0, 0, -10, 0, 0, 0])
    emulator.advance(0.05)
    out = bridge.state_messages((3, 4))
    assert_matches(out["joint_states"], fields_of("sensor_msgs/msg/JointState"), "joint_states")
    assert_matches(out["end_effector_pose"], fields_of("geometry_msgs/msg/PoseStamped"), "end_effector_pose")
    assert_matches(out["end_effector_wrench"], fields_of("geometry_msgs/msg/WrenchStamped"), "end_effector_wrench")
    assert_matches(messages.header(1.5, "x"), fields_of("std_msgs/msg/Header"))
    assert_matches(messages.time_msg(-0.25), fields_of("builtin_interfaces/msg/Time"))
    assert messages.time_msg(-0.25) == {"sec": -1, "nanosec": 750_000_000}


#: control_msgs/action/FollowJointTrajectory (Humble): the feedback and result fields the core fills.
FEEDBACK_FIELDS = {"header": "std_msgs/msg/Header", "joint_names": None, "desired": "trajectory_msgs/msg/JointTrajectoryPoint",
                   "actual": "trajectory_msgs/msg/JointTrajectoryPoint", "error": "trajectory_msgs/msg/JointTrajectoryPoint"}


def test_trajectory_feedback_and_result_match_the_action_definition(emulator, bridge):
    trajectory = default("trajectory_msgs/msg/JointTrajectory")
    point = default("trajectory_msgs/msg/JointTrajectoryPoint")
    trajectory["joint_names"] = ["iiwa_joint_1"]
    trajectory["points"] = [dict(point, positions=[0.3], time_from_start={"sec": 2, "nanosec": 0})]
    goal = {"trajectory": trajectory, "goal_tolerance": []}
    assert bridge.check_goal(goal, 0.0).accepted and bridge.start_goal(goal, 0.0).accepted
    emulator.advance(0.01)
    step = bridge.step_trajectory(0.01)
    feedback = step.feedback
    assert set(feedback) == set(FEEDBACK_FIELDS)
    for name, typename in FEEDBACK_FIELDS.items():
        if typename:
            assert_matches(feedback[name], fields_of(typename), f"feedback.{name}")
    assert feedback["joint_names"] == ["iiwa_joint_1"]
    for k in range(2, 400):
        emulator.advance(0.01)
        step = bridge.step_trajectory(k * 0.01)
        if step.outcome:
            break
    result = step.outcome.result
    assert set(result) == {"error_code", "error_string"}
    assert isinstance(result["error_code"], int) and isinstance(result["error_string"], str)


def test_error_codes_are_those_of_control_msgs():
    assert {c.name: c.value for c in ErrorCode} == {
        "SUCCESSFUL": 0, "INVALID_GOAL": -1, "INVALID_JOINTS": -2, "OLD_HEADER_TIMESTAMP": -3,
        "PATH_TOLERANCE_VIOLATED": -4, "GOAL_TOLERANCE_VIOLATED": -5}


# -- consumed messages -----------------------------------------------------------------------------------

def test_command_topics_read_only_fields_of_the_real_definitions(emulator, bridge):
    joint = default("sensor_msgs/msg/JointState")
    joint.update(name=["iiwa_joint_1"], position=[0.2])
    assert bridge.on_joint(joint) == (True, "")
    pose = default("geometry_msgs/msg/Pose")          # zero quaternion: keep the orientation
    pose["position"].update(x=N, y=N, z=0.35)
    assert bridge.on_cartesian(pose) == (True, "")
    assert bridge.on_stop(default("std_msgs/msg/Empty")) == (True, "")
    assert bridge.on_stop({}) == (True, "")           # rclpy's Empty has no fields at all


def test_a_goal_built_from_the_real_definitions_is_accepted(emulator, bridge):
    trajectory = default("trajectory_msgs/msg/JointTrajectory")
    trajectory["joint_names"] = list(NAMES)
    trajectory["points"] = [dict(default("trajectory_msgs/msg/JointTrajectoryPoint"), positions=[0.1] * 7)]
    tolerance = {"name": "iiwa_joint_1", "position": 0.0, "velocity": 0.0, "acceleration": 0.0}   # JointTolerance
    goal = {"trajectory": trajectory, "multi_dof_trajectory": default("trajectory_msgs/msg/MultiDOFJointTrajectory"),
            "path_tolerance": [], "component_path_tolerance": [], "goal_tolerance": [tolerance],
            "component_goal_tolerance": [], "goal_time_tolerance": {"sec": 0, "nanosec": 0}}
    assert bridge.check_goal(goal, 0.0).accepted


# -- services ----------------------------------------------------------------------------------------------

STD_SRVS = {   # std_srvs (not in the typestore): request fields, response fields
    "Empty": ([], []),
    "SetBool": ([("data", (Nodetype.BASE, ("bool", 0)))],
                [("success", (Nodetype.BASE, ("bool", 0))), ("message", (Nodetype.BASE, ("string", 0)))]),
    "Trigger": ([], [("success", (Nodetype.BASE, ("bool", 0))), ("message", (Nodetype.BASE, ("string", 0)))]),
}


def srv_parts(type_name: str):
    """(constants, request fields, response constants, response fields) of one of our .srv files."""
    text = (BRIDGE / "libiiwa_msgs" / "srv" / f"{type_name}.srv").read_text()
    request, response = text.split("\n---\n") if "\n---\n" in text else text.split("---\n")
    (req_consts, req_fields), = get_types_from_msg(request, f"{PACKAGE}/msg/{type_name}_Request").values()
    (resp_consts, resp_fields), = get_types_from_msg(response, f"{PACKAGE}/msg/{type_name}_Response").values()
    return req_consts, req_fields, resp_consts, resp_fields


def service_fields(service):
    package, _, type_name = service.type.split("/")
    if package == "std_srvs":
        return STD_SRVS[type_name]
    _, request, _, response = srv_parts(type_name)
    return request, response


def test_every_srv_file_parses_and_cmake_lists_exactly_them():
    files = sorted(p.stem for p in (BRIDGE / "libiiwa_msgs" / "srv").glob("*.srv"))
    assert files == SRV_TYPES
    cmake = (BRIDGE / "libiiwa_msgs" / "CMakeLists.txt").read_text()
    assert sorted(re.findall(r'"srv/(\w+)\.srv"', cmake)) == files
    for name in files:
        srv_parts(name)
    assert "<member_of_group>rosidl_interface_packages</member_of_group>" in \
        (BRIDGE / "libiiwa_msgs" / "package.xml").read_text()


@pytest.mark.parametrize("name, request_, check", VALID, ids=[f"{v[0]}-{i}" for i, v in enumerate(VALID)])
def test_service_requests_and_responses_match_the_srv_definitions(emulator, bridge, name, request_, check):
    request_fields, response_fields = service_fields(SERVICES[name])
    ros_request = _floats(request_, request_fields)
    assert_matches(ros_request, request_fields, f"{name} request")
    reply = bridge.call_service(name, ros_request)
    assert reply.success, reply.message
    assert_matches(reply.response, response_fields, f"{name} response")


def _floats(request, fields):
    """The VALID table writes 5 for 5.0; what ROS would deliver is a float for float64 fields."""
    out = {}
    for key, (nodetype, detail) in fields:
        value = request[key]
        if nodetype == Nodetype.BASE and detail[0] == "float64":
            value = float(value)
        elif nodetype == Nodetype.SEQUENCE and detail[0][1][0] == "float64":
            value = [float(v) for v in value]
        elif nodetype == Nodetype.NAME:
            value = {k: float(v) if isinstance(v, (int, float)) else v for k, v in value.items()} \
                if detail == "geometry_msgs/msg/Point" else _floats(value, fields_of(detail))
        out[key] = value
    return out


def test_refusals_fill_the_response_fields_of_every_service_kind(bridge):
    for name, service in SERVICES.items():
        request_fields, response_fields = service_fields(service)
        reply = bridge.call_service(name, {"not_a_field": 1}) if request_fields else None
        if reply is None:
            continue
        assert not reply.success and "KeyError" in reply.message
        assert_matches(reply.response, response_fields, f"{name} refusal")


def test_get_error_constants_are_the_cabinet_error_codes():
    _, _, constants, fields = srv_parts("GetError")
    assert {n: v for n, _, v in constants} == {e.name: e.value for e in Error if e.value != 0}
    assert [f for f, _ in fields] == ["error_code"]


def test_overlay_dof_and_plane_constants_are_the_protocol_codes():
    from libiiwa import CartesianDOF, CartesianPlane
    for name in ("OverlayDesiredForce", "OverlaySinePattern"):
        assert {n: v for n, _, v in srv_parts(name)[0]} == {d.name: d.value for d in CartesianDOF}
    for name in ("OverlayLissajousPattern", "OverlaySpiralPattern"):
        assert {n: v for n, _, v in srv_parts(name)[0]} == {p.name: p.value for p in CartesianPlane}


def test_the_readme_documents_every_service_and_parameter():
    from ros_bridge.core import BridgeConfig
    readme = (BRIDGE / "README.md").read_text()
    for name in SERVICES:
        assert f"`{name}`" in readme, name
    for field in dataclasses.fields(BridgeConfig):
        assert f"`{field.name}`" in readme, field.name


# -- rclpy only in the node ------------------------------------------------------------------------------------

def run_python(code: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-c", code], cwd=REPO, capture_output=True, text=True, timeout=60)


def test_the_node_without_rclpy_fails_with_a_clear_message():
    result = run_python("import sys; sys.modules['rclpy'] = None\n"
                        "try:\n    import ros_bridge.node\nexcept ImportError as e:\n    print('ERROR', e)\n")
    assert "ERROR ros_bridge.node needs rclpy from a ROS 2 installation" in result.stdout, result.stderr
    assert "source /opt/ros/<distro>/setup.bash" in result.stdout
    assert "ros_bridge.core works without it" in result.stdout


def test_the_core_never_imports_rclpy():
    result = run_python("import sys; sys.modules['rclpy'] = None\n"
                        "import ros_bridge, ros_bridge.core, ros_bridge.messages, ros_bridge.services, ros_bridge.trajectory\n"
                        "print('ok', [m for m in sys.modules if m.startswith(('rclpy', 'launch')) and sys.modules[m]])")
    assert result.stdout.strip() == "ok []", result.stderr


def test_the_node_and_launch_file_are_valid_python():
    for path in (BRIDGE / "node.py", LAUNCH, BRIDGE / "libiiwa_ros" / "scripts" / "iiwa_bridge"):
        ast.parse(path.read_text(), str(path))
    for path in BRIDGE.glob("*.py"):
        if path.name != "node.py":
            assert "import rclpy" not in path.read_text(), path


# -- the follower on synthetic states -----------------------------------------------------------------------------

def state(q, qd=(0.0,) * 7, **flags):
    base = RobotState.initial()
    flags = {"is_ready_to_move": True, "has_active_motion": True, "last_error": Error.NO_ERROR, **flags}
    return dataclasses.replace(base, joint_position=np.array(q, dtype=float), joint_velocity=np.array(qd, dtype=float),
                               **flags)


Q0 = np.zeros(7)
LIMITS = Limits.of("iiwa14", 1.0, 1.0)


def follower(points, names=("iiwa_joint_1",), tolerance=(), now=0.0, **settings):
    """A follower with an active goal begun at ``now`` from Q0; points are (time, positions[, velocities])."""
    f = TrajectoryFollower(NAMES, Settings(**settings))
    goal = {"trajectory": {"joint_names": list(names), "points": [
        {"positions": list(p[1]), "velocities": list(p[2]) if len(p) > 2 else [],
         "time_from_start": p[0]} for p in points]}, "goal_tolerance": list(tolerance)}
    assert f.begin(f.plan(goal, LIMITS, now), state(Q0, has_active_motion=False), now, LIMITS) is None
    return f


def joint1(value, velocity=0.0):
    return [value] + [0.0] * 6, [velocity] + [0.0] * 6


def test_the_servo_target_leads_the_plan_by_the_lookahead():
    f = follower([(0, [0.0]), (2.0, [1.0])], lookahead=0.1)        # linear: 0.5 rad/s
    step = f.step(state(*joint1(0.5, 0.5)), 1.0)                     # on the plan
    target = step.commands[0].args[0]
    assert target[0] == pytest.approx(0.55) and target[1:] == [0.0] * 6   # held joints at Q0
    assert step.feedback["desired"]["positions"] == [pytest.approx(0.5)]


def test_the_lookahead_grows_on_a_joint_that_lags_and_shrinks_on_one_that_leads():
    lags = follower([(0, [0.0]), (5.0, [2.5])], lookahead=0.1)       # 0.5 rad/s
    leads = follower([(0, [0.0]), (5.0, [2.5])], lookahead=0.1)
    for k in range(1, 301):
        t = k * 0.01
        lags.step(state(*joint1(0.5 * (t - 0.03), 0.5)), t)          # 30 ms behind, on and on
        leads.step(state(*joint1(0.5 * (t + 0.03), 0.5)), t)
        if k == 10:                                                  # 10 steps × gain 0.1 × 30 ms
            assert lags._goal.lookahead[0] == pytest.approx(0.13) and leads._goal.lookahead[0] == pytest.approx(0.07)
    assert lags._goal.lookahead[0] == 0.3 and leads._goal.lookahead[0] == 0.0     # bounded
    assert lags._goal.lookahead[1:] == pytest.approx([0.1] * 6)      # joints that do not move learn nothing


def test_not_ready_or_a_servo_that_ended_or_a_new_motion_error_abort_and_stop():
    for flags, text in (({"is_ready_to_move": False}, "stopped being ready"),
                        ({"has_active_motion": False}, "servo motion ended"),
                        ({"last_error": Error.ASYNCHRONOUS_MOTION_ERROR}, "ASYNCHRONOUS_MOTION_ERROR")):
        f = follower([(0, [0.0]), (2.0, [1.0])])
        f.step(state(*joint1(0.0)), 0.0)
        step = f.step(state(*joint1(0.05, 0.5), **flags), 0.1)
        assert step.outcome.error_code == ErrorCode.PATH_TOLERANCE_VIOLATED and text in step.outcome.error_string
        assert [c.method for c in step.commands] == ["command_stop"] and not f.active
    f = TrajectoryFollower(NAMES)
    plan = f.plan({"trajectory": {"joint_names": ["iiwa_joint_1"], "points": [{"positions": [0.5], "time_from_start": 1.0}]}},
                  LIMITS, 0.0)
    refusal = f.begin(plan, state(Q0, is_ready_to_move=False), 0.0, LIMITS)
    assert refusal.error_code == ErrorCode.INVALID_GOAL and "not ready" in refusal.error_string and not f.active


def test_an_old_or_unrelated_error_code_does_not_abort():
    f = TrajectoryFollower(NAMES)
    plan = f.plan({"trajectory": {"joint_names": ["iiwa_joint_1"], "points": [{"positions": [0.5], "time_from_start": 1.0}]}},
                  LIMITS, 0.0)
    assert f.begin(plan, state(Q0, last_error=Error.SYNCHRONOUS_MOTION_ERROR), 0.0, LIMITS) is None
    assert f.step(state(*joint1(0.0), last_error=Error.SYNCHRONOUS_MOTION_ERROR), 0.01).outcome is None
    assert f.step(state(*joint1(0.0), last_error=Error.VALUE_ERROR), 0.02).outcome is None


def test_success_comes_at_the_end_time_within_tolerance_and_at_rest():
    f = follower([(0, [0.0]), (1.0, [1.0])])
    assert f.step(state(*joint1(1.0)), 0.99).outcome is None         # there, but before the end time
    assert f.step(state(*joint1(0.995, 0.02)), 1.0).outcome is None  # in tolerance, still moving
    assert f.step(state(*joint1(0.98)), 1.01).outcome is None        # at rest, outside the tolerance
    assert f.step(state(*joint1(0.995)), 1.02).outcome.status == "succeeded"
    erased = follower([(0, [0.0]), (1.0, [1.0])],
                      tolerance=[{"name": "iiwa_joint_1", "position": -1.0, "velocity": -1.0}])
    assert erased.step(state(*joint1(0.5, 0.3)), 1.0).outcome.status == "succeeded"


def test_the_goal_time_tolerance_ends_a_goal_that_does_not_settle():
    f = follower([(0, [0.0]), (1.0, [1.0])], goal_time_tolerance=0.2)
    assert f.step(state(*joint1(0.95)), 1.2).outcome is None
    step = f.step(state(*joint1(0.95)), 1.21)
    assert step.outcome.error_code == ErrorCode.GOAL_TOLERANCE_VIOLATED and "0.0500 rad from the last point" in \
        step.outcome.error_string
    moving = follower([(0, [0.0]), (1.0, [1.0])], goal_time_tolerance=0.2)
    step = moving.step(state(*joint1(1.0, 0.05)), 1.21)
    assert step.outcome.error_code == ErrorCode.GOAL_TOLERANCE_VIOLATED and "still moves at 0.0500 rad/s" in \
        step.outcome.error_string
    forever = follower([(0, [0.0]), (1.0, [1.0])], goal_time_tolerance=0.0)   # 0: wait for ever, as JTC
    assert forever.step(state(*joint1(0.95)), 1000.0).outcome is None


def test_an_unstamped_goal_starts_its_clock_when_rebased():
    f = follower([(0, [0.0]), (2.0, [1.0])], now=5.0, lookahead=0.0)
    f.rebase(5.5)                                                    # the cabinet took 0.5 s to prepare
    step = f.step(state(*joint1(0.5, 0.5)), 6.5)
    assert step.feedback["desired"]["positions"] == [pytest.approx(0.5)]
    assert step.feedback["desired"]["time_from_start"] == {"sec": 1, "nanosec": 0}
