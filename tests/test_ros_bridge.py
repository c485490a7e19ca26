"""The ROS-free core of the ROS 2 bridge (ros_bridge.core) against an in-process emulator.

Every test drives a real `Emulator` over loopback TCP with the manual clock: simulated time moves
only when the test calls ``advance``, so the outcomes do not depend on the machine's speed.
Frames the bridge sends are recorded by wrapping the client's exchange, so "nothing was sent" is
checked on the wire, not assumed.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from cabinet_emulator import Emulator
from libiiwa import Command, CommunicationMode, ControlInterface, ControlMode, Error, ExecutionType, MotionType
from libiiwa.transforms import abc_to_matrix, abc_to_quaternion, quaternion_to_matrix
from ros_bridge import Bridge, BridgeConfig

pytestmark = pytest.mark.timeout(60)

N = math.nan
NAMES = [f"iiwa_joint_{i}" for i in range(1, 8)]
TOOL = np.eye(4)
TOOL[2, 3] = 0.1          # a 100 mm probe along the flange z


# -- fixtures -----------------------------------------------------------------------------------------

class Frames:
    """The command codes (and arguments) the client put on the wire since the last clear()."""

    def __init__(self, client) -> None:
        self.frames = []
        exchange = client._exchange

        def recording(frame):
            self.frames.append(np.array(frame, dtype=np.float64))
            return exchange(frame)

        client._exchange = recording

    @property
    def codes(self) -> list:
        return [int(f[0]) for f in self.frames if int(f[0]) != Command.EMPTY]

    def clear(self) -> None:
        self.frames.clear()


@pytest.fixture
def emulator():
    with Emulator(tools=[("probe", TOOL)]) as emulator:
        yield emulator


def make_bridge(emulator, strict: bool = True, **config) -> Bridge:
    config.setdefault("servo_interface", False)
    client = emulator.client(timeout=20.0, strict=strict)
    client.state()     # the session is established before a test may close it unused
    bridge = Bridge(client, BridgeConfig(**config))
    bridge.frames = Frames(client)
    return bridge


@pytest.fixture
def bridge(emulator) -> Bridge:
    return make_bridge(emulator)


def settle(emulator, bridge, seconds: float = 4.0):
    emulator.advance(seconds)
    return bridge.client.state()


# -- state → messages ---------------------------------------------------------------------------------

def test_joint_states_carry_names_stamp_positions_velocities_and_external_torque(emulator, bridge):
    bridge.client.command_joint_position([0.3, 0.6, 0.0, -1.2, 0.0, 0.9, 0.0])
    emulator.advance(0.2)                       # moving: non-zero velocities
    emulator.push("iiwa_link_7", [0, 0, -15, 0, 0, 0])
    emulator.advance(0.01)
    msg = bridge.state_messages(12.25)["joint_states"]
    state = bridge.client.state(refresh=False)
    assert msg["header"] == {"stamp": {"sec": 12, "nanosec": 250_000_000}, "frame_id": ""}
    assert msg["name"] == NAMES
    assert msg["position"] == pytest.approx(state.joint_position.tolist(), abs=0)
    assert msg["velocity"] == pytest.approx(state.joint_velocity.tolist(), abs=0)
    assert msg["effort"] == pytest.approx(state.external_torque.tolist(), abs=0)
    assert np.abs(msg["velocity"]).max() > 0.05 and np.abs(msg["effort"]).max() > 0.5


def test_joint_names_take_the_prefix_and_the_robot_descriptions_names(emulator):
    bridge = make_bridge(emulator, joint_prefix="left_")
    assert bridge.state_messages(0)["joint_states"]["name"] == [f"left_{n}" for n in NAMES]
    other = Bridge(bridge.client, BridgeConfig(joint_prefix="lbr_", joint_names="A1,A2,A3,A4,A5,A6,A7"))
    assert other.state_messages(0)["joint_states"]["name"] == [f"lbr_A{i}" for i in range(1, 8)]
    for names in ("A1,A2", "A1,A1,A2,A3,A4,A5,A6"):
        with pytest.raises(ValueError, match="7 distinct names"):
            Bridge(bridge.client, BridgeConfig(joint_names=names))


def test_state_is_stamped_after_its_poll(emulator, bridge):
    frames_at_stamp = []

    def now():
        frames_at_stamp.append(len(bridge.frames.frames))
        return (5, 6)

    bridge.frames.clear()
    msgs = bridge.state_messages(now)
    assert frames_at_stamp == [1]                                    # the poll first, then the clock
    assert {m["header"]["stamp"]["sec"] for m in msgs.values()} == {5}


def test_end_effector_pose_is_the_tcp_in_metres_with_a_unit_quaternion(emulator, bridge):
    msgs = bridge.state_messages((7, 5))
    state = bridge.client.state(refresh=False)
    pose = msgs["end_effector_pose"]
    assert pose["header"] == {"stamp": {"sec": 7, "nanosec": 5}, "frame_id": "iiwa_link_0"}
    p, o = pose["pose"]["position"], pose["pose"]["orientation"]
    assert [p["x"], p["y"], p["z"]] == pytest.approx(state.tcp_position.tolist(), abs=1e-12)
    assert 0.3 < p["x"] < 0.8                   # metres, not millimetres
    q = [o["x"], o["y"], o["z"], o["w"]]
    assert np.linalg.norm(q) == pytest.approx(1.0, abs=1e-12)
    assert q == pytest.approx(abc_to_quaternion(state.tcp_orientation).tolist(), abs=1e-12)
    assert np.allclose(quaternion_to_matrix(q), abc_to_matrix(state.tcp_orientation), atol=1e-9)
    # the TCP follows the tool
    bridge.client.set_tool(0)
    moved = bridge.state_messages(0)["end_effector_pose"]["pose"]["position"]
    assert math.dist([moved["x"], moved["y"], moved["z"]], [p["x"], p["y"], p["z"]]) == pytest.approx(0.1, abs=1e-4)


def test_end_effector_wrench_is_the_flange_wrench_in_the_flange_frame(emulator, bridge):
    emulator.push("iiwa_link_7", [0, 0, -20, 0, 0, 0])
    emulator.advance(0.05)
    wrench = bridge.state_messages(0)["end_effector_wrench"]
    state = bridge.client.state(refresh=False)
    assert wrench["header"]["frame_id"] == "iiwa_link_ee"
    force, torque = wrench["wrench"]["force"], wrench["wrench"]["torque"]
    assert [force["x"], force["y"], force["z"]] == pytest.approx(state.flange_force.tolist(), abs=0)
    assert [torque["x"], torque["y"], torque["z"]] == pytest.approx(state.flange_torque.tolist(), abs=0)
    assert np.linalg.norm(state.flange_force) > 5.0


# -- command topics -----------------------------------------------------------------------------------

def test_stop_topic_stops_a_running_motion(emulator, bridge):
    bridge.client.command_joint_position([1.0, 0.8, 0.5, -0.8, 0.5, 0.5, 0.5])
    emulator.advance(0.3)
    bridge.frames.clear()
    assert bridge.on_stop({"structure_needs_at_least_one_member": 0}) == (True, "")
    assert bridge.frames.codes == [Command.STOP]
    state = settle(emulator, bridge, 1.0)
    assert not state.has_active_motion and np.abs(state.joint_velocity).max() < 1e-3
    assert abs(state.joint_position[0] - 1.0) > 0.2          # stopped short of the target


def test_joint_topic_without_names_takes_seven_positions_in_order(emulator, bridge):
    target = [0.4, 0.5, 0.1, -1.4, 0.2, 1.0, -0.3]
    assert bridge.on_joint({"header": {}, "name": [], "position": target, "velocity": [], "effort": []}) == (True, "")
    assert bridge.frames.codes == [Command.JOINT_POSITION]
    assert settle(emulator, bridge).joint_position == pytest.approx(target, abs=1e-3)


def test_joint_topic_reorders_named_joints_and_keeps_the_unnamed_ones(emulator, bridge):
    before = bridge.client.state().joint_position
    ok, message = bridge.on_joint({"name": ["iiwa_joint_7", "iiwa_joint_2", "iiwa_joint_4"],
                                   "position": [0.5, 0.3, N], "velocity": [9.0], "effort": []})
    assert ok, message
    frame = bridge.frames.frames[-1]
    assert frame[0] == Command.JOINT_POSITION
    sent = frame[1:8]
    assert sent[6] == pytest.approx(0.5) and sent[1] == pytest.approx(0.3)
    assert np.isnan(sent[[0, 2, 3, 4, 5]]).all()              # unnamed and NaN joints: kept
    q = settle(emulator, bridge).joint_position
    assert q[6] == pytest.approx(0.5, abs=1e-3) and q[1] == pytest.approx(0.3, abs=1e-3)
    assert q[[0, 2, 3, 4, 5]] == pytest.approx(before[[0, 2, 3, 4, 5]], abs=1e-3)


@pytest.mark.parametrize("message, reason", [
    ({"name": [], "position": [0.1] * 6}, "7 joints in order"),
    ({"name": [], "position": [0.1] * 8}, "7 joints in order"),
    ({"name": ["iiwa_joint_1", "iiwa_joint_2"], "position": [0.1]}, "name has 2 entries but position has 1"),
    ({"name": ["iiwa_joint_1", "joint_8"], "position": [0.1, 0.2]}, "unknown joint names ['joint_8']"),
    ({"name": ["iiwa_joint_1", "iiwa_joint_1"], "position": [0.1, 0.2]}, "repeated"),
    ({"name": [], "position": [0.1, 0.2, 0.3, 9.0, 0, 0, 0]}, "outside the joint limits"),
    ({"name": ["iiwa_joint_3"], "position": [math.inf]}, "finite or NaN"),
])
def test_invalid_joint_commands_are_refused_and_nothing_is_sent(bridge, message, reason):
    bridge.frames.clear()
    ok, text = bridge.on_joint({"velocity": [], "effort": [], **message})
    assert not ok and reason in text
    assert bridge.frames.codes == []


def cartesian(x=N, y=N, z=N, q=(N, N, N, N)):
    return {"position": {"x": x, "y": y, "z": z}, "orientation": dict(zip("xyzw", q))}


@pytest.mark.parametrize("keep", [(N, N, N, N), (0.0, 0.0, 0.0, 0.0)], ids=["all-nan", "all-zero"])
def test_cartesian_topic_moves_the_tcp_and_a_nan_or_zero_quaternion_keeps_the_orientation(emulator, bridge, keep):
    start = bridge.client.state()
    goal_x = start.tcp_position[0] + 0.05
    assert bridge.on_cartesian(cartesian(x=goal_x, z=N, q=keep)) == (True, "")
    frame = bridge.frames.frames[-1]
    assert frame[0] == Command.CARTESIAN_POSE and np.isnan(frame[4:7]).all() and np.isnan(frame[2:4]).all()
    state = settle(emulator, bridge)
    assert state.tcp_position == pytest.approx([goal_x, *start.tcp_position[1:]], abs=5e-4)
    assert np.allclose(state.tcp_rotation, start.tcp_rotation, atol=2e-3)


def test_cartesian_topic_commands_a_given_quaternion_and_identity_is_a_real_orientation(emulator, bridge):
    start = bridge.client.state()
    # The current orientation turned 10° about the base z axis.
    turned = abc_to_quaternion(start.tcp_orientation + np.array([math.radians(10), 0, 0]))
    assert bridge.on_cartesian(cartesian(*start.tcp_position, q=turned)) == (True, "")
    state = settle(emulator, bridge)
    assert np.allclose(state.tcp_rotation, abc_to_matrix(start.tcp_orientation + [math.radians(10), 0, 0]), atol=2e-3)
    # The identity of a default-constructed ROS 2 Pose is sent as A = B = C = 0, not "keep".
    bridge.frames.clear()
    bridge.on_cartesian(cartesian(q=(0.0, 0.0, 0.0, 1.0)))
    assert bridge.frames.frames[-1][0] == Command.CARTESIAN_POSE
    assert bridge.frames.frames[-1][4:7] == pytest.approx([0, 0, 0], abs=1e-12)


@pytest.mark.parametrize("message, reason", [
    (cartesian(x=0.5, q=(N, 0.0, 0.0, 1.0)), "partly NaN"),
    (cartesian(x=0.5, q=(0.0, math.inf, 0.0, 1.0)), "finite"),
    (cartesian(x=math.inf), "finite or NaN"),
])
def test_invalid_cartesian_commands_are_refused_and_nothing_is_sent(bridge, message, reason):
    bridge.frames.clear()
    ok, text = bridge.on_cartesian(message)
    assert not ok and reason in text
    assert bridge.frames.codes == []


def test_a_cartesian_target_the_cabinet_refuses_reports_the_refusal(bridge):
    ok, text = bridge.on_cartesian(cartesian(x=3.0, y=0.0, z=0.5))    # out of reach
    assert not ok and "VALUE_ERROR" in text


# -- services -----------------------------------------------------------------------------------------

def six(x, y, z, a, b, c, **extra):
    return {"x": x, "y": y, "z": z, "a": a, "b": b, "c": c, **extra}


def dof(**values):
    return values


S = lambda emulator: emulator.cabinet.settings          # noqa: E731
C = lambda emulator: emulator.cabinet.conditions        # noqa: E731

#: (service, request, check of the emulator afterwards, or for a query the reply it must give).
#: Every service appears here at least once.
VALID = [
    ("set_desired_joint_velocity_rel", {"data": 0.25}, lambda e: S(e).joint_velocity_rel == 0.25),
    ("set_desired_joint_acceleration_rel", {"data": 0.5}, lambda e: S(e).joint_acceleration_rel == 0.5),
    ("set_desired_joint_jerk_rel", {"data": 0.75}, lambda e: S(e).joint_jerk_rel == 0.75),
    ("set_desired_cartesian_velocity", {"data": 0.25}, lambda e: S(e).cartesian_velocity == pytest.approx(250)),
    ("set_desired_cartesian_acceleration", {"data": 1.5}, lambda e: S(e).cartesian_acceleration == pytest.approx(1500)),
    ("set_desired_cartesian_jerk", {"data": 2.0}, lambda e: S(e).cartesian_jerk == pytest.approx(2000)),
    ("set_cartesian_stiffness", six(1000, 1100, 1200, 100, 110, 120, boolean_param=False, float_param=50),
     lambda e: S(e).cartesian_impedance.stiffness.tolist() == [1000, 1100, 1200, 100, 110, 120]
     and S(e).overlay.null_space_stiffness == 50),
    ("set_cartesian_damping", six(0.5, 0.5, 0.5, 0.25, 0.25, 0.25, boolean_param=False, float_param=0.75),
     lambda e: S(e).cartesian_impedance.damping.tolist() == [0.5] * 3 + [0.25] * 3
     and S(e).cartesian_impedance.null_space_damping == 0.75),
    ("set_cartesian_max_control_force", six(100, 100, 200, 10, 10, 20, boolean_param=True, float_param=0),
     lambda e: S(e).cartesian_impedance.max_control_force.tolist() == [100, 100, 200, 10, 10, 20]
     and S(e).cartesian_impedance.stop_on_max_control_force),
    ("set_cartesian_additional_control_force", six(1, 2, -3, 0.5, 0, -0.5),
     lambda e: S(e).cartesian_impedance.additional_control_force.tolist() == [1, 2, -3, 0.5, 0, -0.5]),
    ("set_cartesian_max_velocity", six(0.5, 0.5, 0.25, 1, 1, 2),
     lambda e: S(e).cartesian_impedance.max_cartesian_velocity.tolist() == [500, 500, 250, 1, 1, 2]),
    ("set_cartesian_max_path_deviation", six(0.01, 0.02, 0.04, 0.5, 0.5, 0.25),
     lambda e: S(e).cartesian_impedance.max_path_deviation == pytest.approx([10, 20, 40, 0.5, 0.5, 0.25])),
    ("set_cartesian_amplitude", six(5, 0, 2, 0, 0, 1), lambda e: S(e).overlay.amplitude.tolist() == [5, 0, 2, 0, 0, 1]),
    ("set_cartesian_frequency", six(2, 0, 1, 0, 0, 15), lambda e: S(e).overlay.frequency.tolist() == [2, 0, 1, 0, 0, 15]),
    ("set_cartesian_phase", six(math.pi / 2, 0, math.pi, 0, 0, 0),     # rad at the service, degrees on the wire
     lambda e: S(e).overlay.phase == pytest.approx([90, 0, 180, 0, 0, 0], abs=1e-4)),
    ("set_cartesian_bias", six(-2, 0, 3, 0, 0, 0), lambda e: S(e).overlay.bias.tolist() == [-2, 0, 3, 0, 0, 0]),
    ("set_cartesian_force_limit", six(10, 10, 10, 1, 1, 1), lambda e: S(e).overlay.force_limit.tolist() == [10] * 3 + [1] * 3),
    ("set_cartesian_position_limit", six(0.01, 0.01, 0.02, 0.1, 0.1, 0.1),
     lambda e: S(e).overlay.position_limit == pytest.approx([10, 10, 20, 0.1, 0.1, 0.1])),
    ("set_cartesian_total_time", {"data": 8.0}, lambda e: S(e).overlay.total_time == 8.0),
    ("set_cartesian_rise_time", {"data": 1.0}, lambda e: S(e).overlay.rise_time == 1.0),
    ("set_cartesian_hold_time", {"data": 5.0}, lambda e: S(e).overlay.hold_time == 5.0),
    ("set_cartesian_fall_time", {"data": 2.0}, lambda e: S(e).overlay.fall_time == 2.0),
    ("set_cartesian_stay_active_until_pattern_finished", {"data": True},
     lambda e: S(e).overlay.stay_active_until_pattern_finished),
    ("overlay_desired_force", {"dof": 2, "force": -5.0, "stiffness": 500.0},
     lambda e: S(e).overlay.pattern == "force" and S(e).overlay.bias[2] == -5 and S(e).overlay.stiffness[2] == 500),
    ("overlay_sine_pattern", {"dof": 0, "frequency": 2.0, "amplitude": 3.0, "stiffness": 400.0},
     lambda e: S(e).overlay.pattern == "sine" and S(e).overlay.frequency[0] == 2 and S(e).overlay.amplitude[0] == 3),
    ("overlay_lissajous_pattern", {"plane": 0, "frequency": 1.0, "amplitude": 2.0, "stiffness": 300.0},
     lambda e: S(e).overlay.pattern == "lissajous" and S(e).overlay.frequency[1] == pytest.approx(0.4)),
    ("overlay_spiral_pattern", {"plane": 1, "frequency": 1.0, "amplitude": 2.0, "stiffness": 300.0, "total_time": 4.0},
     lambda e: S(e).overlay.pattern == "spiral" and S(e).overlay.total_time == 4.0),
    ("set_joint_stiffness", {"data": [100, 200, 300, 400, 500, 600, 700]},
     lambda e: S(e).joint_stiffness.tolist() == [100, 200, 300, 400, 500, 600, 700]),
    ("set_joint_damping", {"data": [0.5] * 7}, lambda e: S(e).joint_damping.tolist() == [0.5] * 7),
    ("set_force_condition", {"data": [5, N, 15]},
     lambda e: C(e).force_enabled.tolist() == [True, False, True] and C(e).force_threshold[2] == 15),
    ("set_force_condition", {"data": [5, 6, 7, 1, 2, 3]},
     lambda e: C(e).force_enabled.all() and C(e).force_tolerance.tolist() == [1, 2, 3]),
    ("set_joint_torque_condition", {"data": [-1, -2, -3, -4, -5, -6, N] + [1, 2, 3, 4, 5, 6, 7]},
     lambda e: C(e).torque_enabled.tolist() == [True] * 6 + [False] and C(e).torque_upper[5] == 6),
    ("reset_conditions", {},
     lambda e: not C(e).force_enabled.any() and not C(e).torque_enabled.any()),
    ("set_control_interface", {"data": "SERVO"}, lambda e: S(e).control_interface == ControlInterface.SERVO),
    ("set_motion_type", {"data": "lin_rel"}, lambda e: S(e).motion_type == MotionType.LIN_REL),
    ("set_control_mode", {"data": "Joint_Impedance"}, lambda e: S(e).control_mode == ControlMode.JOINT_IMPEDANCE),
    ("set_execution_type", {"data": "synchronous"}, lambda e: S(e).execution_type == ExecutionType.SYNCHRONOUS),
    ("set_communication_mode", {"data": "on-demand"}, lambda e: S(e).communication_mode == CommunicationMode.ON_DEMAND),
    ("set_tool", {"index": 0}, lambda e: S(e).tool == 0),
    ("command_joint_position", {"name": ["iiwa_joint_1"], "position": [0.3]},
     lambda e: e.cabinet.arm.q[0] == pytest.approx(0.3, abs=1e-3)),
    ("command_cartesian_pose", {"pose": cartesian(z=0.35)},
     lambda e: e.cabinet.arm.tcp_pose()[0][2] == pytest.approx(0.35, abs=5e-4)),
    ("command_circular_motion", {"auxiliary_position": {"x": 0.5, "y": 0.05, "z": 0.397},
                                 "end_position": {"x": 0.45, "y": 0.0, "z": 0.397}},
     lambda e: e.cabinet.arm.tcp_pose()[0] == pytest.approx([0.45, 0.0, 0.397], abs=5e-4)),
    ("command_stop", {}, lambda e: not e.cabinet.arm.motion_active),
    # Queries change nothing: what they answer (on a fresh session) is the check.
    ("last_error", {}, {"error_code": Error.NO_ERROR}),
    ("has_fired_condition", {}, {"data": False}),
    ("is_ready_to_move", {}, {"data": True}),
    ("has_active_motion", {}, {"data": False}),
]


@pytest.mark.parametrize("name, request_, check", VALID, ids=[f"{v[0]}-{i}" for i, v in enumerate(VALID)])
def test_every_service_with_a_valid_request_changes_the_emulator(emulator, bridge, name, request_, check):
    reply = bridge.call_service(name, request_)
    assert reply.success, reply.message
    assert reply.message == ""
    if not callable(check):
        assert reply.response == check
        return
    emulator.advance(3.0)
    with emulator.cabinet.lock:
        assert check(emulator)


def test_every_service_of_the_table_is_exercised():
    from ros_bridge.services import SERVICES
    assert {v[0] for v in VALID} == set(SERVICES)


def test_state_query_services_poll_fresh_flags_and_last_error_clears_nothing(emulator, bridge):
    assert bridge.call_service("is_ready_to_move", {}).response == {"data": True}
    assert bridge.call_service("has_active_motion", {}).response == {"data": False}
    bridge.client.command_joint_position([0.5, N, N, N, N, N, N])
    assert bridge.call_service("has_active_motion", {}).response == {"data": True}
    assert bridge.call_service("has_fired_condition", {}).response == {"data": False}
    assert bridge.call_service("last_error", {}).response == {"error_code": Error.NO_ERROR}
    tool = Emulator()      # no tools configured: tool 0 → INVALID_CONFIGURATION_ERROR
    with tool:
        other = make_bridge(tool)
        reply = other.call_service("set_tool", {"index": 0})
        assert not reply.success and "INVALID_CONFIGURATION_ERROR" in reply.message
        for _ in range(2):   # sticky, and reading it clears nothing
            assert other.call_service("last_error", {}).response == {"error_code": Error.INVALID_CONFIGURATION_ERROR}
        assert other.client.get_last_error(clear_after_read=False) == Error.INVALID_CONFIGURATION_ERROR


#: (service, request, text the refusal must contain, whether the client refuses before sending)
INVALID = [
    ("set_desired_joint_velocity_rel", {"data": 0.0}, "(0, 1]", True),
    ("set_desired_joint_jerk_rel", {"data": 1.5}, "(0, 1]", True),
    ("set_desired_cartesian_velocity", {"data": -1.0}, "m/s", True),
    ("set_desired_cartesian_jerk", {"data": N}, "finite", True),
    ("set_cartesian_stiffness", six(6000, 0, 0, 0, 0, 0, boolean_param=False, float_param=1), "translational", True),
    ("set_cartesian_damping", six(0.05, 0.5, 0.5, 0.5, 0.5, 0.5, boolean_param=False, float_param=0.5), "[0.1, 1]", True),
    ("set_cartesian_max_control_force", six(-1, 0, 0, 0, 0, 0, boolean_param=False, float_param=0), "translational", True),
    ("set_cartesian_max_velocity", six(0, 0, 0, -1, 0, 0, ), "rotational", True),
    ("set_cartesian_frequency", six(20, 0, 0, 0, 0, 0), "[0, 15]", True),
    ("set_cartesian_amplitude", six(-1, 0, 0, 0, 0, 0), "translational", True),
    ("set_cartesian_total_time", {"data": -1.0}, "[0, inf)", True),
    ("overlay_desired_force", {"dof": 7, "force": 1.0, "stiffness": 100.0}, "dof must be one of", True),
    ("overlay_sine_pattern", {"dof": 3, "frequency": 1.0, "amplitude": 1.0, "stiffness": 400.0}, "Nm/rad", True),
    ("overlay_lissajous_pattern", {"plane": 3, "frequency": 1.0, "amplitude": 1.0, "stiffness": 100.0}, "plane", True),
    ("overlay_spiral_pattern", {"plane": 0, "frequency": 1.0, "amplitude": 1.0, "stiffness": 100.0, "total_time": 0.0},
     "total_time", True),
    ("set_joint_stiffness", {"data": [100.0] * 6}, "must have 7 values", True),
    ("set_joint_damping", {"data": [1.5] * 7}, "[0, 1]", True),
    ("set_force_condition", {"data": [1.0, 2.0, 3.0, 4.0]}, "3 thresholds", True),
    ("set_force_condition", {"data": [-1.0, 2.0, 3.0]}, "threshold", True),
    ("set_joint_torque_condition", {"data": [0.0] * 13}, "14 values", True),
    ("set_joint_torque_condition", {"data": [1.0] * 7 + [0.0] * 7}, "below", True),
    ("set_control_interface", {"data": "fri"}, "does not implement FRI", True),
    ("set_control_interface", {"data": "banana"}, "Unknown control interface 'banana'", True),
    ("set_motion_type", {"data": "spline"}, "Unknown motion type", True),
    ("set_control_mode", {"data": ""}, "Unknown control mode", True),
    ("set_execution_type", {"data": "sometimes"}, "Unknown execution type", True),
    ("set_communication_mode", {"data": "periodical"}, "hangs the link", True),
    ("set_tool", {"index": 3}, "VALUE_ERROR", False),            # one tool configured: the cabinet refuses
    ("set_tool", {"index": 0.5}, "integer", True),
    ("command_joint_position", {"name": ["elbow"], "position": [0.1]}, "unknown joint names", True),
    ("command_cartesian_pose", {"pose": cartesian(x=0.5, q=(N, N, 0.0, 1.0))}, "partly NaN", True),
    ("command_circular_motion", {"auxiliary_position": {"x": N, "y": 0.0, "z": 0.4},
                                 "end_position": {"x": 0.5, "y": 0.0, "z": 0.4}}, "finite", True),
    ("command_circular_motion", {"auxiliary_position": {"x": 0.5, "y": 0.0, "z": 0.4},
                                 "end_position": {"x": 0.6, "y": 0.0, "z": 0.4}}, "VALUE_ERROR", False),   # collinear
    ("set_desired_joint_velocity_rel", {}, "KeyError", True),   # malformed: still an answer, not an exception
]


@pytest.mark.parametrize("name, request_, reason, before_sending", INVALID,
                         ids=[f"{v[0]}-{i}" for i, v in enumerate(INVALID)])
def test_invalid_service_requests_answer_success_false_with_the_reason(emulator, bridge, name, request_, reason,
                                                                      before_sending):
    before = repr(emulator.cabinet.settings)
    bridge.frames.clear()
    reply = bridge.call_service(name, request_)
    assert not reply.success and reason in reply.message, reply.message
    assert reply.response == {"success": False, "message": reply.message}
    if before_sending:
        assert bridge.frames.codes == []
        assert repr(emulator.cabinet.settings) == before


def test_a_non_strict_client_refusal_gives_the_error_without_clearing_it(emulator):
    bridge = make_bridge(emulator, strict=False)
    reply = bridge.call_service("set_tool", {"index": 3})
    assert not reply.success and "VALUE_ERROR" in reply.message
    assert bridge.client.get_last_error(clear_after_read=False) == Error.VALUE_ERROR


def test_interface_and_execution_type_services_are_tracked(emulator, bridge):
    assert bridge.call_service("set_control_interface", {"data": "servo"}).success
    assert bridge.call_service("set_execution_type", {"data": "synchronous"}).success
    assert (bridge.interface, bridge.execution_type) == (ControlInterface.SERVO, ExecutionType.SYNCHRONOUS)
    assert not bridge.call_service("set_control_interface", {"data": "fri"}).success
    assert bridge.interface == ControlInterface.SERVO


def test_start_sets_the_interface_and_the_relative_joint_limits(emulator):
    bridge = make_bridge(emulator, servo_interface=True)
    assert bridge.start() == []
    s = emulator.cabinet.settings
    assert s.control_interface == ControlInterface.SERVO and bridge.interface == ControlInterface.SERVO
    assert (s.joint_velocity_rel, s.joint_acceleration_rel, s.joint_jerk_rel) == (0.5, 0.5, 0.5)
    with Emulator() as other:
        problems = make_bridge(other, joint_velocity_rel=2.0).start()
    assert len(problems) == 1 and "set_desired_joint_velocity_rel" in problems[0] and "(0, 1]" in problems[0]
