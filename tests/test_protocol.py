"""The wire protocol: codes, frame layout and the Codec, byte for byte."""

from __future__ import annotations

import math
import struct

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import libiiwa
from libiiwa import errors
from libiiwa.protocol import (
    API_VERSION, COMMAND_LENGTH, DEFAULT_PORT, STATE_LENGTH, CartesianDOF, CartesianPlane, Codec, Command,
    CommunicationMode, ControlInterface, ControlMode, Error, ExecutionType, MotionType, StateIndex,
    command_frame,
)

# -- codes -------------------------------------------------------------------------------------------

COMMAND_CODES = {
    "EMPTY": 0, "STOP": 101, "JOINT_POSITION": 102, "CARTESIAN_POSE": 103, "CIRCULAR_MOTION": 104,
    "SET_DESIRED_JOINT_VELOCITY_REL": 201, "SET_DESIRED_JOINT_ACCELERATION_REL": 202,
    "SET_DESIRED_JOINT_JERK_REL": 203, "SET_DESIRED_CARTESIAN_VELOCITY": 204,
    "SET_DESIRED_CARTESIAN_ACCELERATION": 205, "SET_DESIRED_CARTESIAN_JERK": 206,
    "SET_FORCE_CONDITION": 211, "SET_JOINT_TORQUE_CONDITION": 212,
    "SET_CARTESIAN_STIFFNESS": 221, "SET_CARTESIAN_DAMPING": 222, "SET_CARTESIAN_ADDITIONAL_CONTROL_FORCE": 223,
    "SET_CARTESIAN_MAX_CONTROL_FORCE": 224, "SET_CARTESIAN_MAX_CARTESIAN_VELOCITY": 225,
    "SET_CARTESIAN_MAX_PATH_DEVIATION": 226, "SET_JOINT_STIFFNESS": 227, "SET_JOINT_DAMPING": 228,
    "SET_CARTESIAN_AMPLITUDE": 229, "SET_CARTESIAN_FREQUENCY": 230, "SET_CARTESIAN_PHASE": 231,
    "SET_CARTESIAN_BIAS": 232, "SET_CARTESIAN_FORCE_LIMIT": 233, "SET_CARTESIAN_POSITION_LIMIT": 234,
    "SET_CARTESIAN_TOTAL_TIME": 235, "SET_CARTESIAN_RISE_TIME": 236, "SET_CARTESIAN_HOLD_TIME": 237,
    "SET_CARTESIAN_FALL_TIME": 238, "SET_CARTESIAN_STAY_ACTIVE_UNTIL_PATTERN_FINISHED": 239,
    "OVERLAY_DESIRED_FORCE": 240, "OVERLAY_SINE_PATTERN": 241, "OVERLAY_LISSAJOUS_PATTERN": 242,
    "OVERLAY_SPIRAL_PATTERN": 243, "SET_COMMUNICATION_MODE": 301, "SET_CONTROL_INTERFACE": 302,
    "SET_MOTION_TYPE": 303, "SET_CONTROL_MODE": 304, "SET_EXECUTION_TYPE": 305, "SET_TOOL": 400,
}


def test_command_codes_are_exactly_the_reference_table():
    expected = {0, 101, 102, 103, 104, *range(201, 207), 211, 212, *range(221, 244), *range(301, 306), 400}
    assert {int(c) for c in Command} == expected
    assert {c.name: int(c) for c in Command} == COMMAND_CODES


# The original API's member names (reference 7.1) with their values, canonical names first.
ORIGINAL_ENUMS = {
    Error: {"UNKNOW_ERROR": 0, "INVALID_CONFIGURATION_ERROR": -16, "VALIDATION_FOR_IMPEDANCE_ERROR": -15,
            "ASYNCHRONOUS_MOTION_ERROR": -14, "SYNCHRONOUS_MOTION_ERROR": -13, "INVALID_JOINT_ERROR": -12,
            "VALUE_ERROR": -11, "NO_ERROR": -10},
    CommunicationMode: {"COMMUNICATION_MODE_ON_DEMAND": 11, "COMMUNICATION_MODE_PERIODICAL": 12},
    MotionType: {"MOTION_TYPE_PTP": 21, "MOTION_TYPE_LIN": 22, "MOTION_TYPE_LIN_REL": 23, "MOTION_TYPE_CIRC": 24},
    ControlInterface: {"CONTROL_INTERFACE_STANDARD": 31, "CONTROL_INTERFACE_SERVO": 32,
                       "CONTROL_INTERFACE_FRI": 33},
    ControlMode: {"CONTROL_MODE_POSITION": 41, "CONTROL_MODE_JOINT_IMPEDANCE": 42,
                  "CONTROL_MODE_CARTESIAN_IMPEDANCE": 43, "CONTROL_MODE_CARTESIAN_SINE_IMPEDANCE": 44},
    ExecutionType: {"EXECUTION_TYPE_ASYNCHRONOUS": 51, "EXECUTION_TYPE_SYNCHRONOUS": 52},
    CartesianDOF: {"X": 0, "Y": 1, "Z": 2, "A": 3, "B": 4, "C": 5},
    CartesianPlane: {"XY": 0, "XZ": 1, "YZ": 2},
}


@pytest.mark.parametrize("enumeration", list(ORIGINAL_ENUMS), ids=lambda e: e.__name__)
def test_enum_values_and_original_member_names(enumeration):
    expected = ORIGINAL_ENUMS[enumeration]
    # exactly these values, no more
    assert {int(m) for m in enumeration} == set(expected.values())
    for name, value in expected.items():
        member = getattr(enumeration, name)
        assert int(member) == value
        # the original name is the canonical one: it is what repr/name show for the value
        assert enumeration(value).name == name


def test_short_aliases_are_the_same_members():
    assert MotionType.PTP is MotionType.MOTION_TYPE_PTP
    assert ControlInterface.FRI is ControlInterface.CONTROL_INTERFACE_FRI
    assert ControlMode.CARTESIAN_SINE_IMPEDANCE is ControlMode.CONTROL_MODE_CARTESIAN_SINE_IMPEDANCE
    assert ExecutionType.SYNCHRONOUS is ExecutionType.EXECUTION_TYPE_SYNCHRONOUS
    assert CommunicationMode.PERIODICAL is CommunicationMode.COMMUNICATION_MODE_PERIODICAL
    assert Error.UNKNOWN_ERROR is Error.UNKNOW_ERROR
    assert Error(0) is Error.UNKNOW_ERROR


def test_module_level_names_of_the_original_api():
    for name in ("LibIiwa", "MotionType", "ControlMode", "ExecutionType", "ControlInterface", "Error", "utils",
                 "API_VERSION", "CommunicationMode", "CartesianDOF", "CartesianPlane"):
        assert hasattr(libiiwa, name), name
    assert API_VERSION == libiiwa.API_VERSION == "0.3.1-beta"
    assert DEFAULT_PORT == 12225


def test_state_layout_covers_every_slot_once():
    slots = []
    for name, where in vars(StateIndex).items():
        if name.startswith("_"):
            continue
        slots.extend(range(STATE_LENGTH)[where] if isinstance(where, slice) else [where])
    assert sorted(slots) == list(range(STATE_LENGTH))
    assert (StateIndex.STATUS, StateIndex.LAST_ERROR, StateIndex.HAS_FIRED_CONDITION,
            StateIndex.IS_READY_TO_MOVE, StateIndex.HAS_ACTIVE_MOTION) == (0, 34, 35, 36, 37)
    assert StateIndex.JOINT_POSITION == slice(1, 8)
    assert StateIndex.JOINT_VELOCITY == slice(8, 15)
    assert StateIndex.JOINT_TORQUE == slice(15, 22)
    assert StateIndex.CARTESIAN_POSITION == slice(22, 25)
    assert StateIndex.CARTESIAN_ORIENTATION == slice(25, 28)
    assert StateIndex.CARTESIAN_FORCE == slice(28, 31)
    assert StateIndex.CARTESIAN_TORQUE == slice(31, 34)


# -- command_frame -----------------------------------------------------------------------------------

def test_command_frame_pads_with_zeros():
    frame = command_frame(Command.SET_TOOL, 3)
    assert frame.shape == (COMMAND_LENGTH,)
    assert frame.tolist() == [400, 3, 0, 0, 0, 0, 0, 0]
    assert command_frame(Command.EMPTY).tolist() == [0] * 8
    full = command_frame(221, 1, 2, 3, 4, 5, 6, 7)
    assert full.tolist() == [221, 1, 2, 3, 4, 5, 6, 7]


def test_command_frame_refuses_more_than_seven_arguments():
    with pytest.raises(ValueError, match="at most 7"):
        command_frame(221, *range(8))


# -- the Codec ---------------------------------------------------------------------------------------

@pytest.mark.parametrize("double, command_size, state_size", [(False, 32, 152), (True, 64, 304)])
def test_frame_sizes(double, command_size, state_size):
    codec = Codec(double)
    assert (codec.command_size, codec.state_size, codec.value_size) == (command_size, state_size, command_size // 8)
    assert codec.double_precision is double
    assert repr(codec) == f"Codec(double_precision={double})"


# float32 frames carry float32 values: draw them as float32 (NaN and ±inf included) so they
# are exactly representable; float64 frames carry any double.
FLOAT32 = st.floats(width=32, allow_nan=True, allow_infinity=True)
FLOAT64 = st.floats(allow_nan=True, allow_infinity=True)


def frames(length: int, double: bool):
    return st.lists(FLOAT64 if double else FLOAT32, min_size=length, max_size=length)


def same_values(decoded: np.ndarray, values) -> bool:
    """Equal value for value, NaN matching NaN (and the sign of zero preserved)."""
    expected = np.asarray(values, dtype=np.float64)
    if decoded.shape != expected.shape:
        return False
    nan = np.isnan(expected)
    return bool(np.array_equal(np.isnan(decoded), nan) and np.array_equal(decoded[~nan], expected[~nan])
                and np.array_equal(np.signbit(decoded[~nan]), np.signbit(expected[~nan])))


def check_kind(double: bool, values, encode, decode, fmt: str) -> None:
    data = encode(values)
    assert data == struct.pack(fmt, *values)        # byte-exact, network order
    decoded = decode(data)
    assert decoded.dtype == np.float64
    assert same_values(decoded, values)
    assert encode(decoded) == data                  # and back again


@pytest.mark.parametrize("double", [False, True], ids=["float32", "float64"])
@settings(max_examples=150, deadline=None)
@given(data=st.data())
def test_command_frames_round_trip_byte_exact(double, data):
    values = data.draw(frames(COMMAND_LENGTH, double))
    codec = Codec(double)
    check_kind(double, values, codec.encode_command, codec.decode_command, "!8d" if double else "!8f")


@pytest.mark.parametrize("double", [False, True], ids=["float32", "float64"])
@settings(max_examples=150, deadline=None)
@given(data=st.data())
def test_state_frames_round_trip_byte_exact(double, data):
    values = data.draw(frames(STATE_LENGTH, double))
    codec = Codec(double)
    check_kind(double, values, codec.encode_state, codec.decode_state, "!38d" if double else "!38f")


@pytest.mark.parametrize("double", [False, True], ids=["float32", "float64"])
def test_special_values_explicitly(double):
    codec = Codec(double)
    values = [0.0, -0.0, math.nan, math.inf, -math.inf, 1.5, -2.25, 650.0]
    fmt = "!8d" if double else "!8f"
    assert codec.encode_command(values) == struct.pack(fmt, *values)
    decoded = codec.decode_command(codec.encode_command(values))
    assert same_values(decoded, values)
    # big-endian: 1.0 is 3f800000 / 3ff0000000000000 with the sign/exponent byte first
    one = codec.encode_command([1.0] + [0.0] * 7)
    assert one[:codec.value_size] == (bytes.fromhex("3ff0000000000000") if double else bytes.fromhex("3f800000"))


def test_float32_encoding_rounds_like_a_float_cast():
    codec = Codec(False)
    # 0.1 is not a float32: it is sent as the nearest float32, exactly as struct does
    assert codec.encode_command([0.1] * 8) == struct.pack("!8f", *[0.1] * 8)
    # beyond float32 range it becomes ±inf (what a Java float cast does) rather than raising
    decoded = codec.decode_command(codec.encode_command([1e39, -1e39] + [0.0] * 6))
    assert decoded[0] == math.inf and decoded[1] == -math.inf


def test_double_precision_keeps_every_bit():
    codec = Codec(True)
    values = [0.1, 1 / 3, math.pi, 1e-300, 5e-324, 1e300, -0.0, 0.123456789012345678]
    assert codec.decode_command(codec.encode_command(values)).tolist() == values


@pytest.mark.parametrize("double", [False, True], ids=["float32", "float64"])
@pytest.mark.parametrize("kind, length", [("command", COMMAND_LENGTH), ("state", STATE_LENGTH)])
def test_decoding_a_frame_of_the_wrong_size(double, kind, length):
    codec = Codec(double)
    decode = getattr(codec, f"decode_{kind}")
    size = length * (8 if double else 4)
    for wrong in (0, 1, size - 1, size + 1, size * 2):
        with pytest.raises(errors.FrameSizeError) as caught:
            decode(bytes(wrong))
        message = str(caught.value)
        assert f"{size} bytes" in message and f"got {wrong}" in message and kind in message
        assert ("float64" if double else "float32") in message
        assert isinstance(caught.value, ValueError) and isinstance(caught.value, errors.ProtocolError)


def test_a_precision_mismatch_is_a_frame_size_error():
    # a float64 command read by a float32 decoder (and vice versa) is the wrong size, not garbage
    with pytest.raises(errors.FrameSizeError, match="same precision"):
        Codec(False).decode_command(Codec(True).encode_command([0.0] * 8))
    with pytest.raises(errors.FrameSizeError):
        Codec(True).decode_state(Codec(False).encode_state([0.0] * 38))


@pytest.mark.parametrize("double", [False, True], ids=["float32", "float64"])
@pytest.mark.parametrize("kind, length", [("command", COMMAND_LENGTH), ("state", STATE_LENGTH)])
def test_encoding_the_wrong_number_of_values(double, kind, length):
    encode = getattr(Codec(double), f"encode_{kind}")
    for wrong in (0, 1, length - 1, length + 1):
        with pytest.raises(ValueError, match=f"{kind} frame has {length} values, got {wrong}"):
            encode([0.0] * wrong)


def test_encoding_accepts_any_shape_of_the_right_size():
    codec = Codec(False)
    assert codec.encode_command(np.zeros((2, 4))) == bytes(32)
    assert codec.encode_command(range(8)) == struct.pack("!8f", *range(8))


def test_error_hierarchy():
    assert issubclass(errors.InvalidArgument, ValueError)
    assert issubclass(errors.InvalidArgument, AssertionError)   # what the original API raised
    assert issubclass(errors.LinkError, ConnectionError)
    assert issubclass(errors.LinkTimeout, TimeoutError) and issubclass(errors.LinkTimeout, errors.LinkError)
    assert issubclass(errors.LinkClosed, errors.LinkError) and issubclass(errors.PeerRefused, errors.LinkError)
    assert issubclass(errors.FrameSizeError, errors.ProtocolError)
    for name in errors.__all__:
        assert issubclass(getattr(errors, name), errors.IiwaError)
        assert getattr(libiiwa, name) is getattr(errors, name)


def test_command_rejected_carries_enums_and_raw_codes():
    rejected = errors.CommandRejected(Command.SET_MOTION_TYPE, -11, True)
    assert rejected.command is Command.SET_MOTION_TYPE and rejected.error is Error.VALUE_ERROR
    assert rejected.is_new is True
    assert "SET_MOTION_TYPE" in str(rejected) and "VALUE_ERROR" in str(rejected)
    odd = errors.CommandRejected(999, -99, False)
    assert odd.command == 999 and odd.error == -99 and odd.is_new is False
