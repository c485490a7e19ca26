"""Cartesian paths of the TCP: LIN, LIN_REL goals and CIRC, driven by one jerk-limited profile."""

from __future__ import annotations

import math

import numpy as np
import ruckig

from libiiwa.transforms import abc_to_matrix

from .base import (
    CartesianLimits, CartesianReference, DegeneratePath, InvalidMotionParameter, _NEGLIGIBLE,
    _rotation, _vector,
)
from .joint import _calculate
from .rotation import _rotation_vector, _skew


def _standstill(position, rotation) -> CartesianReference:
    arrays = np.array(position), np.array(rotation), np.zeros(3), np.zeros(3)
    for array in arrays:  # handed out repeatedly once the motion is over
        array.setflags(write=False)
    return CartesianReference(*arrays)


class _PathMotion:
    """A geometric TCP path driven by one jerk-limited profile of its parameter u ∈ [0, 1].

    Subclasses set the path's translation length (m) and rotation angle (rad) and implement
    `_pose_at(u, du)`. The limits of u are the tightest of translation and orientation limits, so
    the profile is the phase-synchronised time-optimal one.
    """

    def _plan(self, length: float, angle: float, limits: CartesianLimits, max_velocity=math.inf):
        self.length, self.angle = length, angle
        self.time_scale = 1.0
        bounds = []
        if length > _NEGLIGIBLE:
            bounds.append((min(limits.velocity, max_velocity) / length, limits.acceleration / length,
                           limits.jerk / length))
        if angle > _NEGLIGIBLE:
            bounds.append((limits.orientation_velocity / angle,
                           limits.orientation_acceleration / angle, limits.orientation_jerk / angle))
        if not bounds:  # already there
            self._profile, self.duration = None, 0.0
            return
        inp = ruckig.InputParameter(1)
        inp.current_position, inp.target_position = [0.0], [1.0]
        inp.max_velocity = [min(b[0] for b in bounds)]
        inp.max_acceleration = [min(b[1] for b in bounds)]
        inp.max_jerk = [min(b[2] for b in bounds)]
        self._profile = _calculate(inp, 1)
        self.duration = float(self._profile.duration)

    def slowed(self, factor: float):
        """The same motion stretched in time by factor ≥ 1: velocities ÷ factor, accelerations
        ÷ factor², jerks ÷ factor³, exactly (a uniform time scaling of the same profile)."""
        if not (math.isfinite(factor) and factor >= 1.0):
            raise InvalidMotionParameter(f"slow-down factor must be ≥ 1, got {factor!r}")
        clone = object.__new__(type(self))
        clone.__dict__.update(self.__dict__)
        clone.time_scale = self.time_scale * factor
        clone.duration = self.duration * factor
        return clone

    def path_state(self, t: float) -> tuple[float, float, float]:
        """u, du/dt, d²u/dt² at time t."""
        if self._profile is None or t >= self.duration:
            return 1.0, 0.0, 0.0
        k = self.time_scale
        (u,), (du,), (ddu,) = self._profile.at_time(max(t, 0.0) / k)
        return min(max(u, 0.0), 1.0), du / k, ddu / (k * k)

    def time_at(self, u: float) -> float:
        """First time the path parameter reaches u (monotonic profile from rest to rest)."""
        if self._profile is None:
            return 0.0
        if u <= 0.0:
            return 0.0
        if u >= 1.0:
            return self.duration
        t = self._profile.get_first_time_at_position(0, u)
        return self.duration if t is None else t * self.time_scale

    def sample(self, t: float) -> CartesianReference:
        if t >= self.duration:
            return self._goal
        u, du, _ = self.path_state(t)
        return self._pose_at(u, du)

    def pose_at(self, u: float) -> tuple[np.ndarray, np.ndarray]:
        """TCP position and rotation at path parameter u."""
        ref = self._pose_at(u, 0.0)
        return ref.position, ref.rotation


class CartesianLin(_PathMotion):
    """LIN: the TCP on the straight line from the start to the goal position while the orientation
    turns about one constant axis (slerp); both arrive together.

    A LIN starts and ends at rest: a path from a moving state could not stay on the line, so the
    cabinet starts it from a standstill (after the previous motion, or a Brake).
    """

    def __init__(self, start_position, start_rotation, goal_position, goal_rotation,
                 limits: CartesianLimits):
        self.start_position = _vector(start_position, 3, "start position")
        self.start_rotation = _rotation(start_rotation, "start rotation")
        self.goal_position = _vector(goal_position, 3, "goal position")
        self.goal_rotation = _rotation(goal_rotation, "goal rotation")
        self._direction = self.goal_position - self.start_position
        rotation = _rotation_vector(self.start_rotation.T @ self.goal_rotation)  # in the start frame
        angle = float(np.linalg.norm(rotation))
        # R(u) = R0·exp(uθ·k) = R0 + sin(uθ)·R0K + (1 − cos(uθ))·R0K²: two products precomputed.
        k = _skew(rotation / angle) if angle > _NEGLIGIBLE else np.zeros((3, 3))
        self._r0k, self._r0k2 = self.start_rotation @ k, self.start_rotation @ k @ k
        self._angular_direction = self.start_rotation @ rotation  # world ω per unit du
        self._goal = _standstill(self.goal_position, self.goal_rotation)
        self._plan(float(np.linalg.norm(self._direction)), angle, limits)

    def _pose_at(self, u: float, du: float) -> CartesianReference:
        a = u * self.angle
        rotation = self.start_rotation + math.sin(a) * self._r0k + (1.0 - math.cos(a)) * self._r0k2
        return CartesianReference(self.start_position + u * self._direction, rotation,
                                  du * self._direction, du * self._angular_direction)

    def path_derivative(self, u: float) -> np.ndarray:
        """d(position, orientation)/du as a 6-vector (m, rad per unit u) in the base frame."""
        return np.concatenate([self._direction, self._angular_direction])


def lin_rel_goal(position, rotation, offsets) -> tuple[np.ndarray, np.ndarray]:
    """Goal of LIN_REL: position + (x, y, z) offsets in m and the rotation turned by
    Rz(A)·Ry(B)·Rx(C) about the base axes (offsets A, B, C in rad), both in the BASE frame.
    A NaN offset means no offset in that component."""
    offsets = np.array(offsets, dtype=np.float64).reshape(-1)
    if offsets.size != 6 or np.any(np.isinf(offsets)):
        raise InvalidMotionParameter("LIN_REL takes 6 finite offsets (x, y, z, A, B, C) or NaN")
    offsets = np.where(np.isnan(offsets), 0.0, offsets)
    position = _vector(position, 3, "position")
    rotation = _rotation(rotation, "rotation")
    return position + offsets[:3], abc_to_matrix(offsets[3:]) @ rotation


class CartesianCirc(_PathMotion):
    """CIRC: the TCP on the circular arc from the start through the auxiliary point to the end
    point, orientation constant (Sunrise ignores the auxiliary point's orientation and libiiwa
    keeps the current one for both points).

    The limits apply along the arc. In addition the speed is capped at √(a_max·r) so that the
    centripetal acceleration alone never exceeds the acceleration limit on tight arcs; the vector
    norm of tangential plus centripetal acceleration can still reach √2·a_max for a moment.
    """

    MIN_POINT_DISTANCE = 1e-4  # m; closer points do not define a circle in practice
    MIN_SINE = 1e-6  # sine of the angle at the start between the chords; below it: collinear

    def __init__(self, start_position, rotation, auxiliary_position, end_position,
                 limits: CartesianLimits):
        p0 = self.start_position = _vector(start_position, 3, "start position")
        pa = self.auxiliary_position = _vector(auxiliary_position, 3, "auxiliary position")
        pe = self.goal_position = _vector(end_position, 3, "end position")
        self.rotation = _rotation(rotation, "rotation")
        a, b = pa - p0, pe - p0
        for name, d in (("start and auxiliary", a), ("start and end", b), ("auxiliary and end",
                                                                             pe - pa)):
            if np.linalg.norm(d) < self.MIN_POINT_DISTANCE:
                raise DegeneratePath(f"CIRC {name} points coincide")
        normal = np.cross(a, b)
        if np.linalg.norm(normal) < self.MIN_SINE * np.linalg.norm(a) * np.linalg.norm(b):
            raise DegeneratePath("CIRC points are collinear: no unique circle")
        self.center = p0 + np.cross(a @ a * b - b @ b * a, normal) / (2.0 * normal @ normal)
        self.radius = float(np.linalg.norm(p0 - self.center))
        # Counter-clockwise about n = a × b goes start → auxiliary → end.
        self._e1 = (p0 - self.center) / self.radius
        self._e2 = np.cross(normal / np.linalg.norm(normal), self._e1)
        self.sweep = self._angle_of(pe)
        if not 0.0 < self.sweep * self.radius < math.inf:
            # Points far apart beside a close pair (an auxiliary point 1e20 m away, say) pass the
            # collinearity test yet leave the end's angle below rounding: no arc to follow.
            raise DegeneratePath("CIRC points are numerically collinear: no arc through them")
        self.auxiliary_u = self._angle_of(pa) / self.sweep
        self._goal = _standstill(pe, self.rotation)
        self._no_rotation = np.zeros(3)
        self._no_rotation.setflags(write=False)  # shared by every sample
        self._plan(self.radius * self.sweep, 0.0, limits,
                   max_velocity=math.sqrt(limits.acceleration * self.radius))

    def _angle_of(self, p: np.ndarray) -> float:
        d = p - self.center
        return math.atan2(d @ self._e2, d @ self._e1) % (2.0 * math.pi)

    def _pose_at(self, u: float, du: float) -> CartesianReference:
        theta = u * self.sweep
        c, s = math.cos(theta), math.sin(theta)
        radial = c * self._e1 + s * self._e2
        tangent = c * self._e2 - s * self._e1
        return CartesianReference(self.center + self.radius * radial, self.rotation,
                                  (du * self.radius * self.sweep) * tangent, self._no_rotation)

    def path_derivative(self, u: float) -> np.ndarray:
        theta = u * self.sweep
        tangent = math.cos(theta) * self._e2 - math.sin(theta) * self._e1
        return np.concatenate([(self.radius * self.sweep) * tangent, self._no_rotation])
