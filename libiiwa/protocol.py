"""The libiiwa wire protocol: the single source of truth for codes and framing.

Both the client and the cabinet emulator import every code from here; nothing re-declares one.
The normative description is ``protocol.md`` at the repository root.

A command frame is 8 values, a state frame 38 values, each an IEEE-754 float in network (big-endian)
byte order, float32 by default or float64 when both sides are configured for double precision.
Nothing negotiates the precision, so a mismatch shows up as a frame of the wrong size.
"""

from __future__ import annotations

import enum
import struct
from typing import Iterable

import numpy as np

from .errors import FrameSizeError

__all__ = [
    "API_VERSION", "DEFAULT_PORT", "COMMAND_LENGTH", "STATE_LENGTH",
    "Command", "Error", "CommunicationMode", "MotionType", "ControlInterface", "ControlMode",
    "ExecutionType", "CartesianDOF", "CartesianPlane", "StateIndex", "Codec", "snap_to_limits",
]

#: The cabinet application's API version this implementation speaks (never sent on the wire).
API_VERSION = "0.3.1-beta"
DEFAULT_PORT = 12225
COMMAND_LENGTH = 8
STATE_LENGTH = 38


class Command(enum.IntEnum):
    """Command codes (slot 0 of a command frame)."""

    EMPTY = 0                                   # poll: the cabinet only answers with its state
    STOP = 101
    JOINT_POSITION = 102
    CARTESIAN_POSE = 103
    CIRCULAR_MOTION = 104
    SET_DESIRED_JOINT_VELOCITY_REL = 201
    SET_DESIRED_JOINT_ACCELERATION_REL = 202
    SET_DESIRED_JOINT_JERK_REL = 203
    SET_DESIRED_CARTESIAN_VELOCITY = 204
    SET_DESIRED_CARTESIAN_ACCELERATION = 205
    SET_DESIRED_CARTESIAN_JERK = 206
    SET_FORCE_CONDITION = 211
    SET_JOINT_TORQUE_CONDITION = 212
    SET_CARTESIAN_STIFFNESS = 221
    SET_CARTESIAN_DAMPING = 222
    SET_CARTESIAN_ADDITIONAL_CONTROL_FORCE = 223
    SET_CARTESIAN_MAX_CONTROL_FORCE = 224
    SET_CARTESIAN_MAX_CARTESIAN_VELOCITY = 225
    SET_CARTESIAN_MAX_PATH_DEVIATION = 226
    SET_JOINT_STIFFNESS = 227
    SET_JOINT_DAMPING = 228
    SET_CARTESIAN_AMPLITUDE = 229
    SET_CARTESIAN_FREQUENCY = 230
    SET_CARTESIAN_PHASE = 231
    SET_CARTESIAN_BIAS = 232
    SET_CARTESIAN_FORCE_LIMIT = 233
    SET_CARTESIAN_POSITION_LIMIT = 234
    SET_CARTESIAN_TOTAL_TIME = 235
    SET_CARTESIAN_RISE_TIME = 236
    SET_CARTESIAN_HOLD_TIME = 237
    SET_CARTESIAN_FALL_TIME = 238
    SET_CARTESIAN_STAY_ACTIVE_UNTIL_PATTERN_FINISHED = 239
    OVERLAY_DESIRED_FORCE = 240
    OVERLAY_SINE_PATTERN = 241
    OVERLAY_LISSAJOUS_PATTERN = 242
    OVERLAY_SPIRAL_PATTERN = 243
    SET_COMMUNICATION_MODE = 301
    SET_CONTROL_INTERFACE = 302
    SET_MOTION_TYPE = 303
    SET_CONTROL_MODE = 304
    SET_EXECUTION_TYPE = 305
    SET_TOOL = 400


class Error(enum.IntEnum):
    """The cabinet's last-error code (state slot 34). It is sticky: the cabinet never clears it."""

    UNKNOW_ERROR = 0          # the original API's spelling, kept so existing scripts still match it
    UNKNOWN_ERROR = 0
    NO_ERROR = -10            # the initial value, not a guarantee that nothing failed
    VALUE_ERROR = -11
    INVALID_JOINT_ERROR = -12
    SYNCHRONOUS_MOTION_ERROR = -13
    ASYNCHRONOUS_MOTION_ERROR = -14
    VALIDATION_FOR_IMPEDANCE_ERROR = -15
    INVALID_CONFIGURATION_ERROR = -16


class CommunicationMode(enum.IntEnum):
    COMMUNICATION_MODE_ON_DEMAND = 11
    COMMUNICATION_MODE_PERIODICAL = 12     # documented, never implemented by the cabinet
    ON_DEMAND = 11
    PERIODICAL = 12


class MotionType(enum.IntEnum):
    MOTION_TYPE_PTP = 21
    MOTION_TYPE_LIN = 22
    MOTION_TYPE_LIN_REL = 23
    MOTION_TYPE_CIRC = 24
    PTP = 21
    LIN = 22
    LIN_REL = 23
    CIRC = 24


class ControlInterface(enum.IntEnum):
    CONTROL_INTERFACE_STANDARD = 31
    CONTROL_INTERFACE_SERVO = 32
    CONTROL_INTERFACE_FRI = 33             # reserved: the cabinet refuses it
    STANDARD = 31
    SERVO = 32
    FRI = 33


class ControlMode(enum.IntEnum):
    CONTROL_MODE_POSITION = 41
    CONTROL_MODE_JOINT_IMPEDANCE = 42
    CONTROL_MODE_CARTESIAN_IMPEDANCE = 43
    CONTROL_MODE_CARTESIAN_SINE_IMPEDANCE = 44
    POSITION = 41
    JOINT_IMPEDANCE = 42
    CARTESIAN_IMPEDANCE = 43
    CARTESIAN_SINE_IMPEDANCE = 44


class ExecutionType(enum.IntEnum):
    EXECUTION_TYPE_ASYNCHRONOUS = 51
    EXECUTION_TYPE_SYNCHRONOUS = 52
    ASYNCHRONOUS = 51
    SYNCHRONOUS = 52


class CartesianDOF(enum.IntEnum):
    """Cartesian degree of freedom of an overlay (240, 241). A, B, C rotate about Z, Y, X."""

    X = 0
    Y = 1
    Z = 2
    A = 3
    B = 4
    C = 5


class CartesianPlane(enum.IntEnum):
    """Plane of a two-axis overlay (242, 243): the first letter is the first axis."""

    XY = 0
    XZ = 1
    YZ = 2


class StateIndex:
    """Where each field lives in the 38-value state frame (ints are scalars, slices are vectors).

    Units on the wire: rad, rad/s, Nm, mm, rad (A/B/C), N, Nm; flags are 0.0 or 1.0.
    """

    STATUS = 0
    JOINT_POSITION = slice(1, 8)
    JOINT_VELOCITY = slice(8, 15)
    JOINT_TORQUE = slice(15, 22)           # external torque estimate, not the measured torque
    CARTESIAN_POSITION = slice(22, 25)     # TCP position in the base frame, mm
    CARTESIAN_ORIENTATION = slice(25, 28)  # TCP A, B, C in rad, R = Rz(A) Ry(B) Rx(C)
    CARTESIAN_FORCE = slice(28, 31)        # external force at the flange, N
    CARTESIAN_TORQUE = slice(31, 34)       # external torque at the flange, Nm
    LAST_ERROR = 34
    HAS_FIRED_CONDITION = 35
    IS_READY_TO_MOVE = 36
    HAS_ACTIVE_MOTION = 37


class Codec:
    """Encodes and decodes both frame kinds for one precision, in both directions.

    The client encodes commands and decodes states; the emulator does the reverse with the same
    object, so the two sides cannot disagree on layout or byte order.
    """

    __slots__ = ("double_precision", "_dtype", "command_size", "state_size", "_structs", "_poll")

    def __init__(self, double_precision: bool = False) -> None:
        self.double_precision = bool(double_precision)
        self._dtype = np.dtype(">f8" if self.double_precision else ">f4")
        self.command_size = COMMAND_LENGTH * self._dtype.itemsize
        self.state_size = STATE_LENGTH * self._dtype.itemsize
        # struct, not numpy, on the per-frame path: a frame is a few dozen values, and struct
        # needs no floating-point error state (numpy's errstate costs more than the conversion).
        letter = "d" if self.double_precision else "f"
        self._structs = {length: struct.Struct(f">{length}{letter}") for length in (COMMAND_LENGTH, STATE_LENGTH)}
        self._poll = self._encode(np.zeros(COMMAND_LENGTH), COMMAND_LENGTH, "command")   # POLL's bytes

    def __repr__(self) -> str:
        return f"Codec(double_precision={self.double_precision})"

    @property
    def value_size(self) -> int:
        return self._dtype.itemsize

    def _encode(self, values: Iterable[float], length: int, kind: str) -> bytes:
        array = np.asarray(values, dtype=np.float64).reshape(-1)
        if array.size != length:
            raise ValueError(f"a {kind} frame has {length} values, got {array.size}")
        try:
            return self._structs[length].pack(*array.tolist())
        except OverflowError:
            # float32 frames: out-of-range magnitudes become ±inf, as a float cast does in Java
            with np.errstate(over="ignore"):
                return array.astype(self._dtype).tobytes()

    def _decode(self, frame: bytes, length: int, kind: str) -> np.ndarray:
        expected = length * self._dtype.itemsize
        if len(frame) != expected:
            precision = "float64" if self.double_precision else "float32"
            raise FrameSizeError(
                f"a {precision} {kind} frame is {expected} bytes, got {len(frame)}"
                " (are both sides set to the same precision?)")
        return np.array(self._structs[length].unpack(frame))   # signalling NaNs arrive as NaN

    def encode_command(self, values: Iterable[float]) -> bytes:
        if values is POLL:
            return self._poll
        return self._encode(values, COMMAND_LENGTH, "command")

    def decode_command(self, frame: bytes) -> np.ndarray:
        return self._decode(frame, COMMAND_LENGTH, "command")

    def encode_state(self, values: Iterable[float]) -> bytes:
        return self._encode(values, STATE_LENGTH, "state")

    def decode_state(self, frame: bytes) -> np.ndarray:
        return self._decode(frame, STATE_LENGTH, "state")


def command_frame(code: int, *arguments: float) -> np.ndarray:
    """An 8-value command with unused trailing slots set to 0, as the original API sends them."""
    if len(arguments) > COMMAND_LENGTH - 1:
        raise ValueError(f"a command carries at most {COMMAND_LENGTH - 1} arguments, got {len(arguments)}")
    frame = np.zeros(COMMAND_LENGTH)
    frame[0] = int(code)
    frame[1:1 + len(arguments)] = arguments
    return frame


def snap_to_limits(values, lower, upper):
    """(values, outside): values beyond a limit by no more than float32 rounding set to that limit,
    and which values lie outside [lower, upper] even so (NaN never does).

    A value at a limit that went through a float32 frame (or through the original client, which
    builds float32 arrays in either precision) may lie half a float32 step beyond it: float32 of
    radians(175) is 1.05e-7 rad above radians(175). It means the limit, and is taken as it."""
    values = np.array(values, dtype=np.float64)
    lower, upper = np.asarray(lower, dtype=np.float64), np.asarray(upper, dtype=np.float64)
    below, above = values < lower, values > upper
    if below.any() or above.any():
        # Half the float32 spacing at the limit: the most rounding to float32 moves a value there.
        slack_low = np.spacing(np.abs(lower).astype(np.float32)).astype(np.float64) / 2.0
        slack_high = np.spacing(np.abs(upper).astype(np.float32)).astype(np.float64) / 2.0
        snap_low, snap_high = below & (values >= lower - slack_low), above & (values <= upper + slack_high)
        values = np.where(snap_low, lower, np.where(snap_high, upper, values))
        return values, (below & ~snap_low) | (above & ~snap_high)
    return values, below


#: The poll (command 0: "send me the state"), the most frequent frame: built once, and encoded once
#: per codec. Read-only, so that the bytes a codec keeps for it stay right.
POLL = command_frame(Command.EMPTY)
POLL.setflags(write=False)
