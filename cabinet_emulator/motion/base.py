"""The vocabulary of motion planning: errors, joint and Cartesian references, limits, checks."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple, Optional, Protocol

import numpy as np

from ..model import is_rotation

N_AXES = 7

# When the tool turns by 1 rad, a point this far from the TCP moves this many metres; the default
# orientation limits of LIN and CIRC are the translational ones divided by it (see CartesianLimits).
ORIENTATION_LEVER_ARM = 0.1  # m

# Path spacing of the IK check in plan_cartesian_motion: fine enough that a cubic Hermite spline
# through the IK solutions reproduces the path to ~1e-10 (error ∝ step⁴).
CHECK_STEP_LENGTH = 0.005  # m
CHECK_STEP_ANGLE = math.radians(1.0)  # rad

# Translation or rotation shorter than this is "none": it would only divide limits by ~0.
_NEGLIGIBLE = 1e-9

# The start pose of a Cartesian motion must be the pose of the start joint position within this.
_START_POSE_TOLERANCE = 1e-6  # m and rad

# No path the arm can follow is longer (a CIRC round its whole ~0.8 m reach is ~5 m); a longer one
# is refused before its IK knots are allocated (a target 10⁹ mm away would ask for terabytes).
_MAX_PATH_LENGTH = 20.0  # m


class MotionError(Exception):
    """Root of every error of motion planning; the cabinet maps it to a protocol error code."""


class InvalidMotionParameter(MotionError, ValueError):
    """A limit, factor, pose or time is malformed (NaN, zero, out of its range, wrong shape)."""


class UnreachableTarget(MotionError):
    """The goal or some point of the path is outside the joint limits or has no IK solution."""


class DegeneratePath(MotionError, ValueError):
    """The points do not define the path (coincident or collinear CIRC points)."""


# ------------------------------------------------------------------------------------ references

class JointReference(NamedTuple):
    """Joint position (rad), velocity (rad/s) and acceleration (rad/s²), arrays of shape (7,).

    ``cartesian`` optionally carries the TCP reference it was derived from, for controllers that
    follow the TCP directly (then q may lag it by a few ticks and only sets the elbow's posture).
    An immutable named tuple, not a frozen dataclass: one is made every control tick, and a
    frozen dataclass takes three times as long to build."""
    q: np.ndarray
    qd: np.ndarray
    qdd: np.ndarray
    cartesian: Optional["CartesianReference"] = None

    @classmethod
    def at_rest(cls, q) -> JointReference:
        """A standstill at q. Its arrays are read-only: motions hand out the same one repeatedly."""
        arrays = _vector(q, N_AXES, "q"), np.zeros(N_AXES), np.zeros(N_AXES)
        for array in arrays:
            array.setflags(write=False)
        return cls(*arrays)


class CartesianReference(NamedTuple):
    """TCP pose and twist in the base frame: position (3,) m, rotation (3, 3), linear velocity (3,)
    m/s of the TCP point, angular velocity (3,) rad/s — the LOCAL_WORLD_ALIGNED twist."""
    position: np.ndarray
    rotation: np.ndarray
    linear_velocity: np.ndarray
    angular_velocity: np.ndarray


class JointMotion(Protocol):
    """What the cabinet's position controller follows."""
    @property
    def duration(self) -> float: ...
    def sample(self, t: float) -> JointReference: ...


# ---------------------------------------------------------------------------------------- limits

@dataclass(frozen=True)
class JointLimits:
    """Per-axis limits, arrays of shape (7,): position range (rad) and maximum velocity (rad/s),
    acceleration (rad/s²) and jerk (rad/s³)."""
    q_min: np.ndarray
    q_max: np.ndarray
    v_max: np.ndarray
    a_max: np.ndarray
    j_max: np.ndarray

    def __post_init__(self):
        for name in ("q_min", "q_max", "v_max", "a_max", "j_max"):
            object.__setattr__(self, name, _vector(getattr(self, name), N_AXES, name))
        if not np.all(self.q_min < self.q_max):
            raise InvalidMotionParameter("q_min must be below q_max on every axis")
        for name in ("v_max", "a_max", "j_max"):
            if not np.all(getattr(self, name) > 0):
                raise InvalidMotionParameter(f"{name} must be positive on every axis")

    @classmethod
    def from_model(cls, model, velocity_rel=1.0, acceleration_rel=1.0, jerk_rel=1.0) -> JointLimits:
        """The model's limits with the velocity/acceleration/jerk maxima scaled by relative factors
        in (0, 1], scalars or per axis (as Sunrise's setJoint*Rel)."""
        return cls(model.q_min, model.q_max, model.v_max, model.a_max, model.j_max).scaled(
            velocity_rel, acceleration_rel, jerk_rel)

    def scaled(self, velocity_rel=1.0, acceleration_rel=1.0, jerk_rel=1.0) -> JointLimits:
        return JointLimits(self.q_min, self.q_max,
                           self.v_max * _relative_factor(velocity_rel, "velocity_rel"),
                           self.a_max * _relative_factor(acceleration_rel, "acceleration_rel"),
                           self.j_max * _relative_factor(jerk_rel, "jerk_rel"))

    def contains(self, q) -> bool:
        q = np.asarray(q, dtype=np.float64)
        return bool(np.all(q >= self.q_min) and np.all(q <= self.q_max))


@dataclass(frozen=True)
class CartesianLimits:
    """Limits of a Cartesian motion: translation velocity (m/s), acceleration (m/s²), jerk (m/s³)
    along the path, and orientation velocity (rad/s), acceleration, jerk of the tool's rotation.

    Left out, the orientation limits are derived from the translational ones so that a point
    `ORIENTATION_LEVER_ARM` (0.1 m) from the TCP obeys them (ω = v / 0.1 m …). Sunrise's LIN has no
    orientation speed of its own; this keeps a rotation-only LIN as brisk as the LIN speed asks, and
    plan_cartesian_motion slows anything the joints cannot follow.
    """
    velocity: float
    acceleration: float
    jerk: float
    orientation_velocity: float | None = None
    orientation_acceleration: float | None = None
    orientation_jerk: float | None = None

    def __post_init__(self):
        for name in ("velocity", "acceleration", "jerk"):
            value = getattr(self, name)
            _positive(value, name)
            derived = "orientation_" + name
            if getattr(self, derived) is None:
                object.__setattr__(self, derived, float(value) / ORIENTATION_LEVER_ARM)
            _positive(getattr(self, derived), derived)


def _positive(value, name: str) -> None:
    if not (isinstance(value, (int, float, np.floating)) and math.isfinite(value) and value > 0):
        raise InvalidMotionParameter(f"{name} must be a finite number > 0, got {value!r}")


def _relative_factor(value, name: str) -> np.ndarray:
    factor = np.broadcast_to(np.asarray(value, dtype=np.float64), (N_AXES,)).copy() \
        if np.ndim(value) == 0 else _vector(value, N_AXES, name)
    # NaN fails both comparisons, so it is refused here too.
    if not np.all((factor > 0) & (factor <= 1)):
        raise InvalidMotionParameter(f"{name} must be in (0, 1] on every axis, got {value!r}")
    return factor


def _vector(values, length: int, name: str) -> np.ndarray:
    array = np.array(values, dtype=np.float64).reshape(-1)
    if array.size != length:
        raise InvalidMotionParameter(f"{name} must have {length} values, got {array.size}")
    if not np.all(np.isfinite(array)):
        raise InvalidMotionParameter(f"{name} must be finite, got {array.tolist()}")
    return array


def _rotation(value, name: str) -> np.ndarray:
    r = np.array(value, dtype=np.float64)
    if r.shape != (3, 3) or not is_rotation(r.tolist()):
        raise InvalidMotionParameter(f"{name} must be a finite 3×3 rotation matrix")
    return r
