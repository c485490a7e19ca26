"""LibIiwa over a real loopback socket: golden command frames, the state, errors, validation.

The fake cabinet (tests/wire_peer.py) records every frame exactly as it arrived on the wire.
"""

from __future__ import annotations

import dataclasses
import inspect
import math
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from libiiwa import (
    CartesianDOF, CartesianPlane, Command, CommandRejected, CommunicationMode, ControlInterface, ControlMode,
    Error, ExecutionType, InvalidArgument, LibIiwa, MotionType, RobotState,
)

pytestmark = pytest.mark.timeout(60)

N = math.nan
PI = math.pi
REPO = Path(__file__).resolve().parents[1]


def rad(*degrees):
    return [math.radians(d) for d in degrees]


def assert_frames(received, expected, double):
    """Received command frames equal the expected 8 values each, as the wire carries them."""
    got = np.array([np.asarray(f) for f in received]).reshape(-1, 8)
    want = np.array(expected, dtype=np.float64).reshape(-1, 8)
    assert got.shape == want.shape, f"{len(received)} frames received, {len(expected)} expected:\n{got}"
    if not double:
        want = want.astype(np.float32).astype(np.float64)   # the precision the wire can carry
        assert np.array_equal(got, want, equal_nan=True), f"\n got {got.tolist()}\nwant {want.tolist()}"
    else:
        assert np.allclose(got, want, rtol=1e-12, atol=0, equal_nan=True), f"\n got {got.tolist()}\nwant {want.tolist()}"


# -- golden frames -----------------------------------------------------------------------------------
# (method, args, kwargs, frames); every frame is the full 8 values the cabinet receives.

GOLDEN = [
    ("command_stop", (), {}, [[101, 0, 0, 0, 0, 0, 0, 0]]),
    ("command_joint_position", ([0.1, 0.2, -0.3, 0.4, N, 0.5, -0.6],), {},
     [[102, 0.1, 0.2, -0.3, 0.4, N, 0.5, -0.6]]),
    ("command_joint_position", ([10, 20, 30, -40, N, 60, 90],), {"degrees": True},
     [[102, *rad(10, 20, 30, -40), N, *rad(60, 90)]]),
    ("command_cartesian_pose", ([0.65, N, 0.2],), {}, [[103, 650, N, 200, N, N, N, 0]]),
    ("command_cartesian_pose", ([0.5, -0.1, 0.3], [0.1, N, -0.3]), {}, [[103, 500, -100, 300, 0.1, N, -0.3, 0]]),
    ("command_cartesian_pose", ([500, 0, 300], [90, 0, 180]), {"millimeters": True, "degrees": True},
     [[103, 500, 0, 300, PI / 2, 0, PI, 0]]),
    ("command_circular_motion", ([0.5, 0.1, 0.3], [0.5, -0.1, 0.3]), {}, [[104, 500, 100, 300, 500, -100, 300, 0]]),
    ("command_circular_motion", ([500, 100, 300], [500, -100, 300]), {"millimeters": True},
     [[104, 500, 100, 300, 500, -100, 300, 0]]),
    ("set_tool", (2,), {}, [[400, 2, 0, 0, 0, 0, 0, 0]]),
    ("set_tool", (-1,), {}, [[400, -1, 0, 0, 0, 0, 0, 0]]),
    ("set_desired_joint_velocity_rel", (0.5,), {}, [[201, 0.5, 0, 0, 0, 0, 0, 0]]),
    ("set_desired_joint_acceleration_rel", (0.25,), {}, [[202, 0.25, 0, 0, 0, 0, 0, 0]]),
    ("set_desired_joint_jerk_rel", (1.0,), {}, [[203, 1.0, 0, 0, 0, 0, 0, 0]]),
    ("set_desired_cartesian_velocity", (0.25,), {}, [[204, 250, 0, 0, 0, 0, 0, 0]]),
    ("set_desired_cartesian_acceleration", (1.5,), {}, [[205, 1500, 0, 0, 0, 0, 0, 0]]),
    ("set_desired_cartesian_jerk", (2.0,), {}, [[206, 2000, 0, 0, 0, 0, 0, 0]]),
    ("reset_conditions", (), {},
     [[211, N, N, N, 10, 10, 10, 0]] + [[212, j, N, N, 0, 0, 0, 0] for j in range(7)]),
    ("set_force_condition", ([5, N, 15],), {}, [[211, 5, N, 15, 10, 10, 10, 0]]),
    ("set_force_condition", ([5, 6, 7], [1, 2, 3]), {}, [[211, 5, 6, 7, 1, 2, 3, 0]]),
    ("set_joint_torque_condition", ([-1, -2, -3, -4, -5, -6, N], [1, 2, 3, 4, 5, 6, 7]), {},
     [[212, j, -(j + 1), j + 1, 0, 0, 0, 0] for j in range(6)] + [[212, 6, N, 7, 0, 0, 0, 0]]),
    ("set_cartesian_stiffness", (), {}, [[221, 2000, 2000, 2000, 200, 200, 200, 100]]),
    ("set_cartesian_stiffness", ([100, 0, 5000], [10, 0, 300], 50), {}, [[221, 100, 0, 5000, 10, 0, 300, 50]]),
    ("set_cartesian_damping", (), {}, [[222, 0.7, 0.7, 0.7, 0.7, 0.7, 0.7, 0.7]]),
    ("set_cartesian_damping", ([0.1, 0.5, 1.0], [0.2, 0.3, 0.4]), {"null_space": 0.3},
     [[222, 0.1, 0.5, 1.0, 0.2, 0.3, 0.4, 0.3]]),
    ("set_cartesian_additional_control_force", (), {}, [[223, 0, 0, 0, 0, 0, 0, 0]]),
    ("set_cartesian_additional_control_force", ([1, -2, 3], [-0.1, 0.2, -0.3]), {},
     [[223, 1, -2, 3, -0.1, 0.2, -0.3, 0]]),
    ("set_cartesian_max_control_force", (), {}, [[224, 1e6, 1e6, 1e6, 1e6, 1e6, 1e6, 0]]),
    ("set_cartesian_max_control_force", ([10, 20, 30], [1, 2, 3]), {"add_stop_condition": True},
     [[224, 10, 20, 30, 1, 2, 3, 1]]),
    ("set_cartesian_max_velocity", ([0.1, 0.2, 0.3], [1, 2, 3]), {}, [[225, 100, 200, 300, 1, 2, 3, 0]]),
    ("set_cartesian_max_velocity", (), {}, [[225, 1e9, 1e9, 1e9, 1e6, 1e6, 1e6, 0]]),
    ("set_cartesian_max_path_deviation", ([0.01, 0.02, 0.03], [0.1, 0.2, 0.3]), {},
     [[226, 10, 20, 30, 0.1, 0.2, 0.3, 0]]),
    ("set_cartesian_max_path_deviation", ([10, 20, 30], [90, 180, 45]), {"millimeters": True, "degrees": True},
     [[226, 10, 20, 30, PI / 2, PI, PI / 4, 0]]),
    ("set_joint_stiffness", ([100, 200, 300, 400, 500, 600, 700],), {}, [[227, 100, 200, 300, 400, 500, 600, 700]]),
    ("set_joint_damping", ([0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 1.0],), {}, [[228, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 1.0]]),
    ("set_cartesian_amplitude", ([5, 6, 7], [0.5, 0.6, 0.7]), {}, [[229, 5, 6, 7, 0.5, 0.6, 0.7, 0]]),
    ("set_cartesian_frequency", ([1, 2, 15], [0, 0.5, 3]), {}, [[230, 1, 2, 15, 0, 0.5, 3, 0]]),
    # the wire carries degrees for BOTH parts (the original converted only the rotational part)
    ("set_cartesian_phase", ([PI / 2, PI, 0], [PI / 4, 0, 2 * PI]), {}, [[231, 90, 180, 0, 45, 0, 360, 0]]),
    ("set_cartesian_phase", ([90, 180, 0], [45, 0, 360]), {"degrees": True}, [[231, 90, 180, 0, 45, 0, 360, 0]]),
    ("set_cartesian_bias", ([-1, 2, -3], [0.1, -0.2, 0.3]), {}, [[232, -1, 2, -3, 0.1, -0.2, 0.3, 0]]),
    ("set_cartesian_force_limit", ([10, 20, 30], [1, 2, 3]), {}, [[233, 10, 20, 30, 1, 2, 3, 0]]),
    ("set_cartesian_position_limit", ([0.01, 0.02, 0.03], [0.1, 0.2, 0.3]), {}, [[234, 10, 20, 30, 0.1, 0.2, 0.3, 0]]),
    ("set_cartesian_position_limit", ([10, 20, 30], [90, 180, 45]), {"millimeters": True, "degrees": True},
     [[234, 10, 20, 30, PI / 2, PI, PI / 4, 0]]),
    ("set_cartesian_total_time", (10.0,), {}, [[235, 10, 0, 0, 0, 0, 0, 0]]),
    ("set_cartesian_rise_time", (0.5,), {}, [[236, 0.5, 0, 0, 0, 0, 0, 0]]),
    ("set_cartesian_hold_time", (2.0,), {}, [[237, 2, 0, 0, 0, 0, 0, 0]]),
    ("set_cartesian_fall_time", (0.25,), {}, [[238, 0.25, 0, 0, 0, 0, 0, 0]]),
    ("set_cartesian_stay_active_until_pattern_finished", (True,), {}, [[239, 1, 0, 0, 0, 0, 0, 0]]),
    ("set_cartesian_stay_active_until_pattern_finished", (False,), {}, [[239, 0, 0, 0, 0, 0, 0, 0]]),
    ("overlay_desired_force", (CartesianDOF.Z, 15.0, 2500.0), {}, [[240, 2, 15, 2500, 0, 0, 0, 0]]),
    ("overlay_desired_force", (CartesianDOF.B, -2.0, 150.0), {}, [[240, 4, -2, 150, 0, 0, 0, 0]]),
    ("overlay_sine_pattern", (CartesianDOF.X, 2.0, 5.0, 1000.0), {}, [[241, 0, 2, 5, 1000, 0, 0, 0]]),
    ("overlay_sine_pattern", (CartesianDOF.C, 0.5, 1.0, 300.0), {}, [[241, 5, 0.5, 1, 300, 0, 0, 0]]),
    ("overlay_lissajous_pattern", (CartesianPlane.XZ, 1.5, 10.0, 500.0), {}, [[242, 1, 1.5, 10, 500, 0, 0, 0]]),
    ("overlay_spiral_pattern", (CartesianPlane.YZ, 3.0, 7.0, 800.0, 12.0), {}, [[243, 2, 3, 7, 800, 12, 0, 0]]),
    ("set_communication_mode", (CommunicationMode.ON_DEMAND,), {}, [[301, 11, 0, 0, 0, 0, 0, 0]]),
    ("set_control_interface", (ControlInterface.SERVO,), {}, [[302, 32, 0, 0, 0, 0, 0, 0]]),
    ("set_control_interface", (ControlInterface.CONTROL_INTERFACE_STANDARD,), {}, [[302, 31, 0, 0, 0, 0, 0, 0]]),
    ("set_motion_type", (MotionType.MOTION_TYPE_LIN,), {}, [[303, 22, 0, 0, 0, 0, 0, 0]]),
    ("set_control_mode", (ControlMode.CARTESIAN_SINE_IMPEDANCE,), {}, [[304, 44, 0, 0, 0, 0, 0, 0]]),
    ("set_execution_type", (ExecutionType.SYNCHRONOUS,), {}, [[305, 52, 0, 0, 0, 0, 0, 0]]),
    # reading the state
    ("state", (), {}, [[0] * 8]),
    ("get_state", (), {"refresh": True}, [[0] * 8]),
    ("get_state", (), {}, []),
    ("state", (), {"refresh": False}, []),
    ("get_last_error", (), {}, []),
    ("stop", (), {}, []),          # as in the original: does not command the robot
]

# Public methods whose wire behaviour is tested elsewhere in this file or in test_transport.py.
TESTED_ELSEWHERE = {"wait_motion_done", "shutdown", "close", "connect", "listen", "over"}  # over: test_transport.py


def golden_id(case):
    method, args, kwargs, _ = case
    return method + ("-" + "-".join(sorted(kwargs)) if kwargs else "")


def test_golden_table_covers_every_public_method():
    public = {name for name, _ in inspect.getmembers(LibIiwa, callable) if not name.startswith("_")}
    covered = {case[0] for case in GOLDEN} | TESTED_ELSEWHERE
    assert public - covered == set(), "public methods without a golden frame"
    assert covered - public == set()
    assert len(public) >= 45


# The original API's public methods (reference section 7.4): all of them still exist.
ORIGINAL_METHODS = """
shutdown stop get_state get_last_error command_stop command_joint_position command_cartesian_pose
command_circular_motion set_tool set_desired_joint_velocity_rel set_desired_joint_acceleration_rel
set_desired_joint_jerk_rel set_desired_cartesian_velocity set_desired_cartesian_acceleration
set_desired_cartesian_jerk reset_conditions set_force_condition set_joint_torque_condition
set_cartesian_stiffness set_cartesian_damping set_cartesian_additional_control_force
set_cartesian_max_control_force set_cartesian_max_velocity set_cartesian_max_path_deviation
set_cartesian_amplitude set_cartesian_frequency set_cartesian_phase set_cartesian_bias
set_cartesian_force_limit set_cartesian_position_limit set_cartesian_total_time set_cartesian_rise_time
set_cartesian_hold_time set_cartesian_fall_time set_cartesian_stay_active_until_pattern_finished
overlay_desired_force overlay_sine_pattern overlay_lissajous_pattern overlay_spiral_pattern
set_joint_stiffness set_joint_damping set_control_interface set_motion_type set_control_mode
set_execution_type set_communication_mode
""".split()


def test_every_original_method_exists_with_its_parameters():
    assert len(ORIGINAL_METHODS) == 46
    for name in ORIGINAL_METHODS:
        assert callable(getattr(LibIiwa, name, None)), name
    signature = inspect.signature(LibIiwa.__init__).parameters
    assert list(signature)[1:5] == ["ip", "port", "double_precision", "run_without_communication"]
    assert signature["port"].default == 12225 and signature["double_precision"].default is False
    pose = inspect.signature(LibIiwa.command_cartesian_pose).parameters
    assert list(pose) == ["self", "position", "orientation", "millimeters", "degrees"]
    assert inspect.signature(LibIiwa.get_last_error).parameters["clear_after_read"].default is True
    assert inspect.signature(LibIiwa.get_state).parameters["refresh"].default is False


@pytest.mark.parametrize("double", [False, True], ids=["float32", "float64"])
@pytest.mark.parametrize("case", GOLDEN, ids=[golden_id(c) for c in GOLDEN])
def test_golden_frame(wire, case, double):
    method, args, kwargs, frames = case
    client, peer = wire(double_precision=double)
    result = getattr(client, method)(*args, **kwargs)
    if frames and method.startswith(("command_", "set_", "overlay_", "reset_")):
        assert result is True
    # make sure nothing else is on its way: one poll, whose frame must come last
    client.state()
    assert peer.wait_for_commands(len(frames) + 1)
    assert_frames(peer.commands[:-1], frames, double)
    assert peer.commands[-1].tolist() == [0] * 8
    assert set(peer.frame_sizes) == {64 if double else 32}


ENUM_SETTERS = [
    ("set_communication_mode", 301, [CommunicationMode.ON_DEMAND]),
    ("set_control_interface", 302, [ControlInterface.STANDARD, ControlInterface.SERVO]),
    ("set_motion_type", 303, list(MotionType)),
    ("set_control_mode", 304, list(ControlMode)),
    ("set_execution_type", 305, list(ExecutionType)),
]


@pytest.mark.parametrize("method, code, members", ENUM_SETTERS, ids=[s[0] for s in ENUM_SETTERS])
def test_every_enum_member_is_sent_as_its_code(wire, method, code, members):
    client, peer = wire()
    for member in members:
        assert getattr(client, method)(member) is True
        assert getattr(client, method)(int(member)) is True       # a plain code works too
    assert_frames(peer.commands, [[code, int(m), 0, 0, 0, 0, 0, 0] for m in members for _ in (0, 1)], False)


@pytest.mark.parametrize("dof", list(CartesianDOF))
def test_every_dof_is_sent_as_its_index(wire, dof):
    client, peer = wire()
    client.overlay_desired_force(dof, 1.0, 100.0)
    client.overlay_sine_pattern(int(dof), 1.0, 2.0, 100.0)
    assert_frames(peer.commands, [[240, int(dof), 1, 100, 0, 0, 0, 0], [241, int(dof), 1, 2, 100, 0, 0, 0]], False)


@pytest.mark.parametrize("plane", list(CartesianPlane))
def test_every_plane_is_sent_as_its_index(wire, plane):
    client, peer = wire()
    client.overlay_lissajous_pattern(plane, 1.0, 2.0, 100.0)
    client.overlay_spiral_pattern(int(plane), 1.0, 2.0, 100.0, 5.0)
    assert_frames(peer.commands, [[242, int(plane), 1, 2, 100, 0, 0, 0], [243, int(plane), 1, 2, 100, 5, 0, 0]],
                  False)


def test_wait_motion_done_polls_until_no_active_motion(wire):
    client, peer = wire(respond=lambda command, i: {"has_active_motion": i < 2})
    assert client.wait_motion_done(timeout=5.0, poll_interval=0.001) is True
    assert_frames(peer.commands, [[0] * 8] * 3, False)


def test_wait_motion_done_gives_up_after_its_timeout(wire):
    client, peer = wire(has_active_motion=True)
    assert client.wait_motion_done(timeout=0.05, poll_interval=0.01) is False
    assert len(peer.commands) >= 1 and set(peer.codes()) == {0}


# -- multi-frame methods that stop at the first refusal --------------------------------------------

def refuse_on(index):
    return lambda command, i: {"status": 0.0, "last_error": Error.VALUE_ERROR} if i == index else None


def test_set_joint_torque_condition_stops_at_the_first_refusal_non_strict(wire):
    client, peer = wire(client_options={"strict": False}, respond=refuse_on(2))
    assert client.set_joint_torque_condition([-1] * 7, [1] * 7) is False
    assert_frames(peer.commands, [[212, j, -1, 1, 0, 0, 0, 0] for j in range(3)], False)


def test_set_joint_torque_condition_stops_at_the_first_refusal_strict(wire):
    client, peer = wire(respond=refuse_on(4))
    with pytest.raises(CommandRejected) as caught:
        client.set_joint_torque_condition([-1] * 7, [1] * 7)
    assert caught.value.command is Command.SET_JOINT_TORQUE_CONDITION
    assert caught.value.error is Error.VALUE_ERROR and caught.value.is_new
    client.state()
    assert peer.codes() == [212] * 5 + [0]


def test_reset_conditions_stops_when_the_force_condition_is_refused(wire):
    client, peer = wire(client_options={"strict": False}, respond=refuse_on(0))
    assert client.reset_conditions() is False
    assert peer.codes() == [211]


def test_reset_conditions_stops_at_a_refused_joint(wire):
    client, peer = wire(client_options={"strict": False}, respond=refuse_on(3))
    assert client.reset_conditions() is False
    assert peer.codes() == [211, 212, 212, 212]
    assert [c[1] for c in peer.commands[1:]] == [0, 1, 2]


# -- the state ---------------------------------------------------------------------------------------

ORIGINAL_KEYS = {"joint_position", "joint_velocity", "joint_torque", "cartesian_position", "cartesian_orientation",
                 "cartesian_force", "cartesian_torque", "last_error", "has_fired_condition", "is_ready_to_move",
                 "has_active_motion"}


def numbered_state():
    """A state frame whose every slot is identifiable (exact in float32)."""
    frame = np.arange(38, dtype=np.float64) + 0.25
    frame[0] = 1.0
    frame[22:25] = [650.0, -125.5, 1200.0]
    frame[34] = Error.VALUE_ERROR
    frame[35:38] = [1.0, 0.0, 1.0]
    return frame


def test_get_state_has_the_original_keys_and_units(wire):
    frame = numbered_state()
    client, peer = wire(respond=lambda c, i: frame)
    state = client.get_state(refresh=True)
    assert set(state) == ORIGINAL_KEYS
    assert state["cartesian_position"] == pytest.approx([0.65, -0.1255, 1.2])   # mm on the wire, m here
    assert state["joint_position"].tolist() == (frame[1:8]).tolist()
    assert state["joint_velocity"].tolist() == frame[8:15].tolist()
    assert state["joint_torque"].tolist() == frame[15:22].tolist()
    assert state["cartesian_orientation"].tolist() == frame[25:28].tolist()
    assert state["cartesian_force"].tolist() == frame[28:31].tolist()
    assert state["cartesian_torque"].tolist() == frame[31:34].tolist()
    assert state["last_error"] is Error.VALUE_ERROR
    assert (state["has_fired_condition"], state["is_ready_to_move"], state["has_active_motion"]) == (True, False, True)
    for key in ("has_fired_condition", "is_ready_to_move", "has_active_motion"):
        assert type(state[key]) is bool
    # without refresh: the same values, nothing sent
    again = client.get_state()
    assert again["cartesian_position"] == pytest.approx([0.65, -0.1255, 1.2])
    assert len(peer.commands) == 1


def test_state_is_frozen_and_its_arrays_read_only(wire):
    client, _ = wire(respond=lambda c, i: numbered_state())
    state = client.state()
    assert isinstance(state, RobotState)
    with pytest.raises(dataclasses.FrozenInstanceError):
        state.joint_position = np.zeros(7)
    for name in ("joint_position", "joint_velocity", "external_torque", "tcp_position", "tcp_orientation",
                 "flange_force", "flange_torque"):
        array = getattr(state, name)
        assert not array.flags.writeable
        with pytest.raises(ValueError):
            array[0] = 42.0
    # the dictionary is a copy the caller may change without touching the state
    d = client.get_state()
    d["joint_position"][0] = 42.0
    assert client.state(refresh=False).joint_position[0] == 1.25
    assert state.tcp_position_mm == pytest.approx([650.0, -125.5, 1200.0])
    assert state.flange_wrench.tolist() == numbered_state()[28:34].tolist()


def test_a_poll_answered_with_status_0_never_raises(wire):
    client, peer = wire(status=0.0, last_error=Error.INVALID_CONFIGURATION_ERROR)
    for _ in range(3):
        assert client.state().command_status is False
    assert client.get_state(refresh=True)["last_error"] is Error.INVALID_CONFIGURATION_ERROR
    assert peer.codes() == [0] * 4


def test_before_any_reply_the_state_is_zeros_with_unknow_error(wire):
    client, peer = wire()
    state = client.get_state()
    assert state["last_error"] is Error.UNKNOW_ERROR and int(state["last_error"]) == 0
    assert set(state) == ORIGINAL_KEYS
    assert not state["joint_position"].any() and not state["cartesian_position"].any()
    # the local last-error copy starts at NO_ERROR (-10), as the original's does
    assert client.get_last_error() is Error.NO_ERROR
    assert peer.commands == []


def test_get_last_error_clears_only_the_local_copy(wire):
    client, peer = wire(last_error=Error.VALUE_ERROR)
    client.state()
    assert client.get_last_error(clear_after_read=False) is Error.VALUE_ERROR
    assert client.get_last_error() is Error.VALUE_ERROR            # clears the local copy
    assert client.get_last_error() is Error.NO_ERROR
    assert client.get_last_error() is Error.NO_ERROR
    client.state()                                                 # the cabinet's code is sticky
    assert client.get_last_error() is Error.VALUE_ERROR


def test_unknown_error_code_is_kept_as_an_int():
    frame = np.zeros(38)
    frame[34] = -99
    assert RobotState.from_frame(frame).last_error == -99
    frame[34] = math.nan
    assert RobotState.from_frame(frame).last_error == 0


STATE_VALUES = st.floats(-1e4, 1e4, allow_nan=False, width=32)


@settings(max_examples=100, deadline=None)
@given(st.lists(STATE_VALUES, min_size=38, max_size=38), st.sampled_from([int(e) for e in Error]),
       st.lists(st.booleans(), min_size=4, max_size=4))
def test_robot_state_frame_round_trip(values, error, flags):
    frame = np.array(values)
    frame[0], frame[34], frame[35:38] = float(flags[0]), error, [float(f) for f in flags[1:]]
    state = RobotState.from_frame(frame)
    assert np.allclose(state.to_frame(), frame, rtol=1e-12, atol=1e-9)
    assert state.command_status is flags[0] and state.last_error == error


def test_a_decoded_state_is_a_complete_frozen_value_that_shares_nothing_with_its_frame():
    frame = np.arange(38.0)
    state = RobotState.from_frame(frame)
    assert set(vars(state)) == {field.name for field in dataclasses.fields(RobotState)}
    assert dataclasses.replace(state, last_error=Error.VALUE_ERROR).joint_position.tolist() == list(range(1, 8))
    with pytest.raises(dataclasses.FrozenInstanceError):
        state.last_error = Error.NO_ERROR
    with pytest.raises(ValueError, match="read-only"):
        state.joint_position[0] = 5.0
    frame[1] = 99.0                       # the caller's frame may be reused: the state kept its copy
    assert state.joint_position[0] == 1.0 and state.tcp_position.tolist() == [0.022, 0.023, 0.024]


def test_robot_state_refuses_a_wrong_size_frame():
    with pytest.raises(ValueError, match="38"):
        RobotState.from_frame(np.zeros(37))


# -- refused commands --------------------------------------------------------------------------------

def scripted(*replies):
    """respond hook: reply i gets fields replies[i] (the last one repeats)."""
    return lambda command, i: replies[min(i, len(replies) - 1)]


def test_status_0_with_a_new_error_code_raises_command_rejected(wire):
    client, peer = wire(respond=scripted({}, {"status": 0, "last_error": Error.VALUE_ERROR}))
    client.state()                                             # last error -10
    with pytest.raises(CommandRejected) as caught:
        client.set_motion_type(MotionType.LIN)
    rejected = caught.value
    assert rejected.error is Error.VALUE_ERROR and rejected.is_new is True
    assert rejected.command is Command.SET_MOTION_TYPE
    assert "SET_MOTION_TYPE" in str(rejected) and "VALUE_ERROR" in str(rejected)
    assert not isinstance(rejected, ValueError)
    assert client.get_last_error() is Error.VALUE_ERROR


def test_status_0_with_an_unchanged_error_code_is_not_new(wire):
    client, peer = wire(respond=scripted({}, {"status": 0, "last_error": Error.VALUE_ERROR}))
    client.state()
    with pytest.raises(CommandRejected) as first:
        client.command_stop()
    with pytest.raises(CommandRejected) as second:
        client.command_joint_position([0] * 7)
    assert first.value.is_new is True
    assert second.value.is_new is False and second.value.error is Error.VALUE_ERROR
    assert second.value.command is Command.JOINT_POSITION
    assert "unchanged" in str(second.value) and "older" in str(second.value)


def test_status_0_without_any_error_code_is_not_new(wire):
    client, peer = wire(respond=scripted({}, {"status": 0}))
    client.state()
    with pytest.raises(CommandRejected) as caught:
        client.command_joint_position([0] * 7)
    assert caught.value.error is Error.NO_ERROR and caught.value.is_new is False


def test_non_strict_returns_false_instead(wire):
    client, peer = wire(client_options={"strict": False},
                        respond=scripted({}, {"status": 0, "last_error": Error.INVALID_CONFIGURATION_ERROR}, {}))
    assert client.command_stop() is True
    assert client.command_joint_position([0] * 7) is False
    assert client.get_last_error() is Error.INVALID_CONFIGURATION_ERROR
    assert client.command_stop() is True          # status 1 again (the code stays sticky)
    assert client.state(refresh=False).last_error is Error.INVALID_CONFIGURATION_ERROR


def test_status_values_are_rounded_like_the_original(wire):
    client, _ = wire(client_options={"strict": False}, respond=scripted({"status": 0.4}, {"status": 0.6}))
    assert client.command_stop() is False
    assert client.command_stop() is True


# -- validation: InvalidArgument naming the argument, and nothing on the wire ------------------------

Q0 = [0.0] * 7
INVALID = [
    # (method, args, kwargs, name that must appear in the message)
    ("command_joint_position", ([0.0] * 6,), {}, "position"),
    ("command_joint_position", ([0.0] * 8,), {}, "position"),
    ("command_joint_position", ([0, 2.2, 0, 0, 0, 0, 0],), {}, "position"),          # A2 limit ±120°
    ("command_joint_position", ([0, 0, 0, 0, 0, 0, -3.1],), {}, "position"),         # A7 limit ±175°
    ("command_joint_position", ([171, 0, 0, 0, 0, 0, 0],), {"degrees": True}, "position"),
    ("command_joint_position", ([math.inf, 0, 0, 0, 0, 0, 0],), {}, "position"),
    ("command_joint_position", (["a"] * 7,), {}, "position"),
    ("command_cartesian_pose", ([0.5, 0.0],), {}, "position"),
    ("command_cartesian_pose", ([0.5, 0.0, math.inf],), {}, "position"),
    ("command_cartesian_pose", ([0.5, 0.0, 0.3], [0, 0, 0, 0]), {}, "orientation"),
    ("command_cartesian_pose", ([0.5, 0.0, 0.3], [0, -math.inf, 0]), {}, "orientation"),
    ("command_circular_motion", ([0.5, N, 0.3], [0.5, 0.1, 0.3]), {}, "auxiliary_position"),
    ("command_circular_motion", ([0.5, 0.1, 0.3], [0.5, 0.1]), {}, "end_position"),
    ("command_circular_motion", ([0.5, 0.1, 0.3], [0.5, 0.1, math.inf]), {}, "end_position"),
    ("set_tool", (1.5,), {}, "index"),
    ("set_tool", (-2,), {}, "index"),
    ("set_tool", (N,), {}, "index"),
    ("set_tool", ("x",), {}, "index"),
    *[(m, (v,), {}, "value") for m in ("set_desired_joint_velocity_rel", "set_desired_joint_acceleration_rel",
                                       "set_desired_joint_jerk_rel") for v in (0.0, -0.1, 1.01, N, math.inf)],
    *[(m, (v,), {}, "value") for m in ("set_desired_cartesian_velocity", "set_desired_cartesian_acceleration",
                                       "set_desired_cartesian_jerk") for v in (0.0, -1.0, N, math.inf)],
    ("set_force_condition", ([-1, 0, 0],), {}, "threshold"),
    ("set_force_condition", ([1, 1],), {}, "threshold"),
    ("set_force_condition", ([math.inf, 1, 1],), {}, "threshold"),
    ("set_force_condition", ([1, 1, 1], [0, 1, 1]), {}, "tolerance"),
    ("set_force_condition", ([1, 1, 1], [-1, 1, 1]), {}, "tolerance"),
    ("set_force_condition", ([1, 1, 1], [1, 1, 1, 1]), {}, "tolerance"),
    ("set_joint_torque_condition", ([1] * 7, [1] * 7), {}, "lower_limits"),           # lower < upper
    ("set_joint_torque_condition", ([0, 0, 5, 0, 0, 0, 0], [1] * 7), {}, "lower_limits"),
    ("set_joint_torque_condition", ([0] * 6, [1] * 7), {}, "lower_limits"),
    ("set_joint_torque_condition", ([0] * 7, [1] * 6), {}, "upper_limits"),
    ("set_joint_torque_condition", ([0] * 7, [1] * 6 + [math.inf]), {}, "upper_limits"),
    ("set_cartesian_stiffness", ([5001, 0, 0],), {}, "translational"),
    ("set_cartesian_stiffness", ([-1, 0, 0],), {}, "translational"),
    ("set_cartesian_stiffness", ([0, N, 0],), {}, "translational"),
    ("set_cartesian_stiffness", ([0, 0, 0], [0, 301, 0]), {}, "rotational"),
    ("set_cartesian_stiffness", ([0, 0, 0], [0, -1, 0]), {}, "rotational"),
    ("set_cartesian_stiffness", (), {"null_space": -1}, "null_space"),
    ("set_cartesian_stiffness", (), {"null_space": N}, "null_space"),
    ("set_cartesian_damping", ([0.05, 0.5, 0.5],), {}, "translational"),
    ("set_cartesian_damping", ([0.5, 1.1, 0.5],), {}, "translational"),
    ("set_cartesian_damping", ([0.5] * 3, [0.5, 0.5, 0.09]), {}, "rotational"),
    ("set_cartesian_damping", (), {"null_space": 0.29}, "null_space"),
    ("set_cartesian_damping", (), {"null_space": 1.01}, "null_space"),
    ("set_cartesian_additional_control_force", ([0, N, 0],), {}, "translational"),
    ("set_cartesian_additional_control_force", ([0, 0, 0], [0, 0]), {}, "rotational"),
    ("set_cartesian_max_control_force", ([-1, 0, 0],), {}, "translational"),
    ("set_cartesian_max_control_force", ([0, 0, 0], [0, 0, -1]), {}, "rotational"),
    ("set_cartesian_max_velocity", ([-0.1, 0, 0],), {}, "translational"),
    ("set_cartesian_max_velocity", ([0, 0, 0], [N, 0, 0]), {}, "rotational"),
    ("set_cartesian_max_path_deviation", ([-0.1, 0, 0],), {}, "translational"),
    ("set_cartesian_max_path_deviation", ([0, 0, 0], [0, -1, 0]), {"degrees": True}, "rotational"),
    ("set_cartesian_amplitude", ([-1, 0, 0],), {}, "translational"),
    ("set_cartesian_amplitude", ([0, 0, 0], [0, 0, -1]), {}, "rotational"),
    ("set_cartesian_frequency", ([15.1, 0, 0],), {}, "translational"),
    ("set_cartesian_frequency", ([0, 0, 0], [-0.1, 0, 0]), {}, "rotational"),
    ("set_cartesian_phase", ([-1, 0, 0],), {}, "translational"),
    ("set_cartesian_phase", ([0, 0, 0], [0, N, 0]), {"degrees": True}, "rotational"),
    ("set_cartesian_bias", ([0, math.inf, 0],), {}, "translational"),
    ("set_cartesian_bias", ([0, 0, 0], [0, 0, 0, 0]), {}, "rotational"),
    ("set_cartesian_force_limit", ([-1, 0, 0],), {}, "translational"),
    ("set_cartesian_force_limit", ([0, 0, 0], [-1, 0, 0]), {}, "rotational"),
    ("set_cartesian_position_limit", ([-1, 0, 0],), {}, "translational"),
    ("set_cartesian_position_limit", ([0, 0, 0], [-1, 0, 0]), {}, "rotational"),
    *[(m, (v,), {}, "value") for m in ("set_cartesian_total_time", "set_cartesian_rise_time",
                                       "set_cartesian_hold_time", "set_cartesian_fall_time") for v in (-1.0, N)],
    ("overlay_desired_force", (6, 1.0, 100.0), {}, "dof"),
    ("overlay_desired_force", (-1, 1.0, 100.0), {}, "dof"),
    ("overlay_desired_force", ("X", 1.0, 100.0), {}, "dof"),
    ("overlay_desired_force", (CartesianDOF.X, N, 100.0), {}, "force"),
    ("overlay_desired_force", (CartesianDOF.X, 1.0, 5001.0), {}, "stiffness"),
    ("overlay_desired_force", (CartesianDOF.A, 1.0, 301.0), {}, "stiffness"),
    ("overlay_desired_force", (CartesianDOF.Z, 1.0, -1.0), {}, "stiffness"),
    ("overlay_sine_pattern", (CartesianDOF.Y, 15.5, 1.0, 100.0), {}, "frequency"),
    ("overlay_sine_pattern", (CartesianDOF.Y, -1.0, 1.0, 100.0), {}, "frequency"),
    ("overlay_sine_pattern", (CartesianDOF.Y, 1.0, -1.0, 100.0), {}, "amplitude"),
    ("overlay_sine_pattern", (CartesianDOF.C, 1.0, 1.0, 300.5), {}, "stiffness"),
    ("overlay_sine_pattern", (9, 1.0, 1.0, 100.0), {}, "dof"),
    ("overlay_lissajous_pattern", (3, 1.0, 1.0, 100.0), {}, "plane"),
    ("overlay_lissajous_pattern", (CartesianPlane.XY, 16.0, 1.0, 100.0), {}, "frequency"),
    ("overlay_lissajous_pattern", (CartesianPlane.XY, 1.0, N, 100.0), {}, "amplitude"),
    ("overlay_lissajous_pattern", (CartesianPlane.XY, 1.0, 1.0, 5001.0), {}, "stiffness"),
    ("overlay_spiral_pattern", (-1, 1.0, 1.0, 100.0, 5.0), {}, "plane"),
    ("overlay_spiral_pattern", (CartesianPlane.YZ, 1.0, 1.0, 100.0, 0.0), {}, "total_time"),
    ("overlay_spiral_pattern", (CartesianPlane.YZ, 1.0, 1.0, 100.0, -1.0), {}, "total_time"),
    ("overlay_spiral_pattern", (CartesianPlane.YZ, 1.0, -1.0, 100.0, 5.0), {}, "amplitude"),
    ("overlay_spiral_pattern", (CartesianPlane.YZ, 20.0, 1.0, 100.0, 5.0), {}, "frequency"),
    ("overlay_spiral_pattern", (CartesianPlane.YZ, 1.0, 1.0, -5.0, 5.0), {}, "stiffness"),
    ("set_joint_stiffness", ([100] * 6 + [-1],), {}, "stiffness"),
    ("set_joint_stiffness", ([100] * 6,), {}, "stiffness"),
    ("set_joint_stiffness", ([100] * 6 + [N],), {}, "stiffness"),
    ("set_joint_damping", ([0.5] * 6 + [1.1],), {}, "damping"),
    ("set_joint_damping", ([-0.1] + [0.5] * 6,), {}, "damping"),
    ("set_joint_damping", ([0.5] * 8,), {}, "damping"),
    ("set_control_interface", (ControlInterface.FRI,), {}, "control_interface"),
    ("set_control_interface", (33,), {}, "control_interface"),
    ("set_control_interface", (34,), {}, "control_interface"),
    ("set_control_interface", (MotionType.PTP,), {}, "control_interface"),
    ("set_motion_type", (25,), {}, "motion_type"),
    ("set_motion_type", ("PTP",), {}, "motion_type"),
    ("set_motion_type", (ControlMode.POSITION,), {}, "motion_type"),
    ("set_control_mode", (45,), {}, "control_mode"),
    ("set_control_mode", (None,), {}, "control_mode"),
    ("set_execution_type", (50,), {}, "execution_type"),
    ("set_execution_type", (ControlInterface.SERVO,), {}, "execution_type"),
    ("set_communication_mode", (CommunicationMode.PERIODICAL,), {}, "communication_mode"),
    ("set_communication_mode", (12,), {}, "communication_mode"),
    ("set_communication_mode", (13,), {}, "communication_mode"),
    # codes are not truncated, and a member of another enumeration is not taken by its value
    ("set_motion_type", (21.7,), {}, "motion_type"),
    ("set_control_mode", ("41",), {}, "control_mode"),
    ("set_execution_type", (N,), {}, "execution_type"),
    ("overlay_desired_force", (2.5, 1.0, 100.0), {}, "dof"),
    ("overlay_desired_force", (CartesianPlane.XZ, 1.0, 100.0), {}, "dof"),
    ("overlay_lissajous_pattern", (CartesianDOF.Y, 1.0, 1.0, 100.0), {}, "plane"),
]


def invalid_id(case):
    method, args, kwargs, name = case
    return f"{method}-{name}-{args!r}{kwargs or ''}"


@pytest.fixture(scope="module")
def shared_wire():
    """One connection for all validation cases: each case checks the peer received nothing new."""
    from wire_peer import HOST, WirePeer
    peer = WirePeer(lifetime=60.0).listen()
    client = LibIiwa.connect(HOST, peer.port, timeout=5.0, connect_timeout=5.0)
    yield client, peer
    client.shutdown()
    peer.close()


@pytest.mark.parametrize("case", INVALID, ids=[invalid_id(c) for c in INVALID])
def test_invalid_argument_names_it_and_sends_nothing(shared_wire, case):
    method, args, kwargs, name = case
    client, peer = shared_wire
    before = len(peer.commands)
    with pytest.raises(InvalidArgument) as caught:
        getattr(client, method)(*args, **kwargs)
    assert name in str(caught.value)
    assert isinstance(caught.value, ValueError)
    client.state()                                   # a poll: it must be the only new frame
    assert peer.wait_for_commands(before + 1)
    assert peer.codes()[before:] == [0]


def test_boundaries_are_accepted(wire):
    client, peer = wire()
    limits = np.radians([170, 120, 170, 120, 170, 120, 175])
    assert client.command_joint_position(limits)
    assert client.command_joint_position(-limits)
    assert client.set_desired_joint_velocity_rel(1.0)
    assert client.set_cartesian_stiffness([0, 5000, 0], [0, 300, 0], 0)
    assert client.set_cartesian_damping([0.1, 1, 0.1], [1, 0.1, 1], 1.0)
    assert client.set_cartesian_frequency([0, 15, 0], [15, 0, 0])
    assert client.set_joint_damping([0, 1, 0, 1, 0, 1, 0])
    assert client.set_cartesian_total_time(0.0)
    assert client.set_force_condition([0, N, 0], [N, 1e-9, 1])
    assert client.set_joint_torque_condition([N, 0, 0, 0, 0, 0, 0], [-5, 1, 1, 1, 1, 1, 1])
    assert client.overlay_desired_force(CartesianDOF.Z, -10.0, 5000.0)
    assert client.overlay_desired_force(CartesianDOF.C, 10.0, 300.0)
    assert client.set_tool(0)
    assert len(peer.commands) == 12 + 7   # the torque condition sends 7 frames


@pytest.mark.parametrize("double", [False, True], ids=["float32", "float64"])
def test_joint_targets_within_float32_rounding_of_a_limit_are_sent_as_the_limit(wire, double):
    """float32 of radians(175) lies 1.05e-7 rad above the float64 limit (radians(120): 5.8e-8):
    a script with float32 arrays (as the original client builds them) means the limit."""
    client, peer = wire(double_precision=double)
    limits = np.radians([170, 120, 170, 120, 170, 120, 175])
    rounded = limits.astype(np.float32)
    beyond = rounded.astype(np.float64) > limits
    assert beyond[[1, 3, 5, 6]].all() and not beyond[[0, 2, 4]].any()   # 170° rounds inwards
    expected = np.where(beyond, limits, rounded.astype(np.float64))     # beyond: exactly the limit
    for sign in (1.0, -1.0):
        assert client.command_joint_position(sign * rounded)
        sent = peer.commands[-1][1:8]
        if double:
            np.testing.assert_array_equal(sent, sign * expected)
        else:                                                           # the frame rounds it again
            np.testing.assert_array_equal(sent, (sign * expected).astype(np.float32))
    excess = limits.copy()
    excess[6] += 1e-6                                               # ~10 float32 steps: a real excess
    with pytest.raises(InvalidArgument, match="A7"):
        client.command_joint_position(excess)


def test_an_original_style_script_catching_assertion_error_still_catches_bad_arguments(wire):
    client, peer = wire()
    try:                                        # the original asserted its arguments
        client.set_desired_joint_velocity_rel(2.0)
    except AssertionError as error:
        assert "(0, 1]" in str(error)
    else:
        pytest.fail("no AssertionError for a joint velocity of 2")
    assert peer.commands == []


def test_run_without_communication_sends_nothing_but_validates():
    client = LibIiwa(run_without_communication=True)
    assert client.command_stop() is True
    assert client.get_last_error() is Error.NO_ERROR
    assert client.state().last_error is Error.NO_ERROR      # not in joint 1, as the original had it
    assert client.state().joint_position.tolist() == [0.0] * 7
    with pytest.raises(InvalidArgument):
        client.set_desired_joint_velocity_rel(2.0)


def test_validation_holds_under_python_O():
    script = textwrap.dedent("""
        import sys
        assert False, "asserts are active"   # removed under -O; proves the flag took effect
        from libiiwa import InvalidArgument, LibIiwa
        client = LibIiwa(run_without_communication=True)
        for call in (lambda: client.set_desired_joint_velocity_rel(2.0),
                     lambda: client.command_joint_position([0.0] * 6),
                     lambda: client.set_cartesian_frequency([16, 0, 0])):
            try:
                call()
            except InvalidArgument as error:
                print("raised:", error)
            else:
                sys.exit("no InvalidArgument under -O")
        print("optimize", sys.flags.optimize)
    """)
    env = dict(os.environ, PYTHONPATH=str(REPO) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    result = subprocess.run([sys.executable, "-O", "-c", script], cwd=REPO, env=env, capture_output=True,
                            text=True, timeout=30)
    assert result.returncode == 0, result.stdout + result.stderr
    assert result.stdout.count("raised:") == 3 and "optimize 1" in result.stdout
