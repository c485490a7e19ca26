"""The robot state as the cabinet reports it, as a typed immutable value."""

from __future__ import annotations

import dataclasses
import math
from typing import Any, Dict

import numpy as np

from .protocol import STATE_LENGTH, Error, StateIndex
from .transforms import abc_to_matrix, abc_to_quaternion

__all__ = ["RobotState"]


_ERRORS = {int(error): error for error in Error}


def _error(code: float) -> Error | int:
    if not math.isfinite(code):
        return 0
    code = int(round(code))
    return _ERRORS.get(code, code)   # not a documented code: keep what was sent


@dataclasses.dataclass(frozen=True, eq=False)
class RobotState:
    """One state frame, decoded. Arrays are read-only; SI units except where named.

    The values are those of the cabinet *after* it handled the command this frame answers.
    """

    command_status: bool
    """True when the cabinet accepted (or, synchronously, completed) the command."""
    joint_position: np.ndarray
    """Joint positions J1..J7 [rad]."""
    joint_velocity: np.ndarray
    """Joint velocities [rad/s] (the real cabinet differentiates positions every 10 ms)."""
    external_torque: np.ndarray
    """External joint torques [Nm]: what contact and pushes add to each joint, not the motor torque."""
    tcp_position: np.ndarray
    """TCP (tool frame, else flange) position in the base frame [m]."""
    tcp_orientation: np.ndarray
    """TCP orientation as KUKA A, B, C [rad], R = Rz(A) Ry(B) Rx(C)."""
    flange_force: np.ndarray
    """External force at the flange [N] (the flange even when a tool is attached)."""
    flange_torque: np.ndarray
    """External torque at the flange [Nm]."""
    last_error: Error | int
    """The cabinet's sticky last-error code."""
    has_fired_condition: bool
    """A stop condition broke the last standard motion (stays set until the next one starts)."""
    is_ready_to_move: bool
    has_active_motion: bool

    @classmethod
    def from_frame(cls, frame) -> "RobotState":
        values = np.array(frame, dtype=np.float64)   # a private copy: the state's arrays view it
        if values.shape != (STATE_LENGTH,):
            raise ValueError(f"a state frame has {STATE_LENGTH} values, got shape {values.shape}")
        return cls._owning(values)

    @classmethod
    def _owning(cls, values: np.ndarray) -> "RobotState":
        """The state of a float64 array of 38 values that nobody else holds; it becomes read-only.

        A poll decodes a state on every round trip, so this skips the dataclass's checked
        __init__ (twelve object.__setattr__ calls) and reads the scalars as Python floats."""
        i = StateIndex
        tcp_position = values[i.CARTESIAN_POSITION] / 1000.0
        values.setflags(write=False)
        tcp_position.setflags(write=False)
        status, last_error = values.item(i.STATUS), values.item(i.LAST_ERROR)
        state = object.__new__(cls)
        state.__dict__.update(
            command_status=math.isfinite(status) and round(status) > 0,
            joint_position=values[i.JOINT_POSITION],
            joint_velocity=values[i.JOINT_VELOCITY],
            external_torque=values[i.JOINT_TORQUE],
            tcp_position=tcp_position,
            tcp_orientation=values[i.CARTESIAN_ORIENTATION],
            flange_force=values[i.CARTESIAN_FORCE],
            flange_torque=values[i.CARTESIAN_TORQUE],
            last_error=_error(last_error),
            has_fired_condition=values.item(i.HAS_FIRED_CONDITION) > 0.5,
            is_ready_to_move=values.item(i.IS_READY_TO_MOVE) > 0.5,
            has_active_motion=values.item(i.HAS_ACTIVE_MOTION) > 0.5,
        )
        return state

    def to_frame(self) -> np.ndarray:
        """The 38 wire values (mm for the TCP position) that decode to this state."""
        frame = np.zeros(STATE_LENGTH)
        i = StateIndex
        frame[i.STATUS] = float(self.command_status)
        frame[i.JOINT_POSITION] = self.joint_position
        frame[i.JOINT_VELOCITY] = self.joint_velocity
        frame[i.JOINT_TORQUE] = self.external_torque
        frame[i.CARTESIAN_POSITION] = self.tcp_position * 1000.0
        frame[i.CARTESIAN_ORIENTATION] = self.tcp_orientation
        frame[i.CARTESIAN_FORCE] = self.flange_force
        frame[i.CARTESIAN_TORQUE] = self.flange_torque
        frame[i.LAST_ERROR] = int(self.last_error)
        frame[i.HAS_FIRED_CONDITION] = float(self.has_fired_condition)
        frame[i.IS_READY_TO_MOVE] = float(self.is_ready_to_move)
        frame[i.HAS_ACTIVE_MOTION] = float(self.has_active_motion)
        return frame

    @property
    def tcp_position_mm(self) -> np.ndarray:
        return self.tcp_position * 1000.0

    @property
    def tcp_rotation(self) -> np.ndarray:
        """TCP rotation matrix in the base frame."""
        return abc_to_matrix(self.tcp_orientation)

    def tcp_quaternion(self, format: str = "xyzw") -> np.ndarray:
        return abc_to_quaternion(self.tcp_orientation, format)

    @property
    def flange_wrench(self) -> np.ndarray:
        """Force and torque at the flange as one 6-vector [N, Nm]."""
        return np.concatenate([self.flange_force, self.flange_torque])

    def as_dict(self) -> Dict[str, Any]:
        """The original API's ``get_state()`` dictionary (same keys, position in metres)."""
        return {
            "joint_position": np.array(self.joint_position),
            "joint_velocity": np.array(self.joint_velocity),
            "joint_torque": np.array(self.external_torque),
            "cartesian_position": np.array(self.tcp_position),
            "cartesian_orientation": np.array(self.tcp_orientation),
            "cartesian_force": np.array(self.flange_force),
            "cartesian_torque": np.array(self.flange_torque),
            "last_error": self.last_error,
            "has_fired_condition": self.has_fired_condition,
            "is_ready_to_move": self.is_ready_to_move,
            "has_active_motion": self.has_active_motion,
        }

    @classmethod
    def initial(cls) -> "RobotState":
        """What the original API reports before any reply: zeros, error 0 (UNKNOW_ERROR)."""
        return cls.from_frame(np.zeros(STATE_LENGTH))
