"""Servo motions (SmartServo, SmartServoLIN): targets that may be replaced at any time."""

from __future__ import annotations

import math

import numpy as np
import ruckig

from .base import (
    CartesianLimits, CartesianReference, InvalidMotionParameter, JointLimits, JointReference,
    N_AXES, _rotation, _vector,
)
from .joint import (
    _SampledJointTrajectory, _calculate, _check_goal, _check_position_extrema, _check_start,
    _joint_input,
)
from ..jit import jit
from .rotation import _rotation_vector, exp_with_rate


class JointServo:
    """SmartServo: a joint target that may be replaced at any time without stopping in between.

    Each set_target re-plans from the current reference (position, velocity and acceleration), so
    the reference stays continuous; step(dt) advances it. The limits are fixed at creation, as the
    real SmartServo copies them once. Without a target the servo holds its start position. A
    target outside the joint limits (or one the current velocity would overshoot them to reach)
    raises UnreachableTarget and the servo keeps following its previous target.
    """

    def __init__(self, start: JointReference, limits: JointLimits, minimum_duration: float = 0.0):
        self.limits = limits
        self.minimum_duration = float(minimum_duration)
        if not (math.isfinite(self.minimum_duration) and self.minimum_duration >= 0):
            raise InvalidMotionParameter("minimum_duration must be ≥ 0 s")
        self.reference = _check_start(start)
        self.target = self.reference.q.copy()
        self._plan: _SampledJointTrajectory | None = None
        self._t = 0.0

    def set_target(self, q_goal) -> None:
        goal = _check_goal(q_goal, self.limits)
        inp = _joint_input(self.reference, self.limits)
        inp.target_position = goal.tolist()
        inp.minimum_duration = self.minimum_duration
        trajectory = _calculate(inp, N_AXES)
        _check_position_extrema(trajectory, self.limits, self.reference.q)
        self.target, self._plan, self._t = goal, _SampledJointTrajectory(trajectory, goal), 0.0

    def step(self, dt: float) -> JointReference:
        if self._plan is not None:
            self._t += dt
            self.reference = self._plan.sample(self._t)
        return self.reference

    @property
    def at_goal(self) -> bool:
        return self._plan is None or self._t >= self._plan.duration


class CartesianServo:
    """SmartServoLIN: a TCP pose target that may be replaced at any time.

    One 6-DoF Ruckig plan over the position and the rotation vector r of the orientation relative
    to the start (R = exp(r)·R_start), with per-axis limits (as Sunrise's setMaxTranslationVelocity
    / setMaxOrientationVelocity take one value per axis). Phase synchronisation makes a move that
    starts at rest a straight line in position and a constant-axis rotation. Each orientation
    target is reached the short way from the current orientation. The orientation limits bound the
    rates of the rotation vector, which equal the angular velocity only near the start
    orientation; re-create the servo rather than turn it by more than about π from its start.
    The servo does not check reachability: CartesianToJoint does, tick by tick.
    """

    def __init__(self, start_position, start_rotation, limits: CartesianLimits,
                 minimum_duration: float = 0.0):
        self.start_rotation = _rotation(start_rotation, "start rotation")
        self.minimum_duration = float(minimum_duration)
        self._limits = limits
        # Position and rotation vector, their rates and accelerations, as Ruckig's lists.
        self._state = (_vector(start_position, 3, "start position").tolist() + [0.0] * 3,
                       [0.0] * 6, [0.0] * 6)
        self.reference = self.reference_at(*self._state[:2])
        self._trajectory = None
        self._duration = 0.0
        self._t = 0.0

    def set_target(self, position, rotation) -> None:
        target = np.concatenate([_vector(position, 3, "position"),
                                 self._nearest_rotation_vector(_rotation(rotation, "rotation"))])
        limits = self._limits
        inp = ruckig.InputParameter(6)
        inp.current_position, inp.current_velocity, inp.current_acceleration = self._state
        inp.target_position = target.tolist()
        inp.max_velocity = [limits.velocity] * 3 + [limits.orientation_velocity] * 3
        inp.max_acceleration = [limits.acceleration] * 3 + [limits.orientation_acceleration] * 3
        inp.max_jerk = [limits.jerk] * 3 + [limits.orientation_jerk] * 3
        inp.synchronization = ruckig.Synchronization.Phase
        inp.minimum_duration = self.minimum_duration
        self._trajectory = _calculate(inp, 6)
        self._duration, self._t, self._target = float(self._trajectory.duration), 0.0, target

    def _nearest_rotation_vector(self, rotation: np.ndarray) -> np.ndarray:
        # Plain floats: norms of 3-vectors in numpy cost a microsecond each, and a servo is
        # re-targeted at every step of a learning environment (the same values: numpy's norm of
        # three numbers is this square root, bit for bit).
        r = _rotation_vector(rotation @ self.start_rotation.T)
        x, y, z = r.tolist()
        angle = math.sqrt(x * x + y * y + z * z)
        if angle > 1e-9:  # the other representation of the same rotation, r − 2π·r̂
            other = r * (1.0 - 2.0 * math.pi / angle)
            a, b, c = self._state[0][3:]
            u, v, w = other.tolist()
            if math.sqrt((u - a) ** 2 + (v - b) ** 2 + (w - c) ** 2) < math.sqrt((x - a) ** 2 + (y - b) ** 2 + (z - c) ** 2):
                return other
        return r

    def reference_at(self, x, xd) -> CartesianReference:
        """The TCP reference of a Ruckig state (``advance``'s x, ẋ)."""
        # One compiled call fills one array that the four fields view: this runs every tick, where
        # building arrays from Ruckig's lists one numpy call at a time cost more than the arithmetic.
        values = np.empty(18)
        _servo_reference(tuple(x), tuple(xd), self.start_rotation, values)
        return reference_of(values)

    @property
    def moving(self) -> bool:
        """A target is set and not reached yet: the reference changes with the next step."""
        return self._trajectory is not None and self._t < self._duration

    def advance(self, dt: float):
        """Move the plan on by dt: the new Ruckig state (position and rotation vector, their
        rates: two lists of 6), or None when resting at the target (the reference stays). The
        caller makes the reference of that state (``step`` does)."""
        was_at_goal = self._t >= self._duration
        self._t += dt
        if was_at_goal:
            return None
        if self._t >= self._duration:
            self._state = (self._target.tolist(), [0.0] * 6, [0.0] * 6)
        else:
            self._state = self._trajectory.at_time(self._t)
        return self._state[0], self._state[1]

    def checkpoint(self):
        """Where the plan is (for ``restore``): a caller may advance it ahead of its ticks."""
        return self._t, self._state

    def restore(self, checkpoint) -> None:
        self._t, self._state = checkpoint

    def step(self, dt: float) -> CartesianReference:
        if self._trajectory is not None:
            state = self.advance(dt)
            if state is not None:
                self.reference = self.reference_at(*state)
        return self.reference

    @property
    def at_goal(self) -> bool:
        return self._trajectory is None or self._t >= self._duration


def reference_of(values: np.ndarray) -> CartesianReference:
    """The CartesianReference whose fields view ``values`` as ``_servo_reference`` fills it."""
    return CartesianReference(values[:3], values[3:12].reshape(3, 3), values[12:15], values[15:])


@jit
def _servo_reference(x, xd, start_rotation, values):
    """The servo's TCP reference from Ruckig's state (position and rotation vector, their rates)
    into ``values``: position, rotation (row-major), linear and angular velocity."""
    rotation, angular_velocity = values[3:12].reshape((3, 3)), values[15:]
    exp_with_rate(x[3:], xd[3:], start_rotation, rotation, angular_velocity)
    for i in range(3):
        values[i] = x[i]
        values[12 + i] = xd[i]
