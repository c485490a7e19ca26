"""Trajectories of the emulated cabinet: PTP, LIN, LIN_REL, CIRC, servoing and braking.

Everything is SI (m, rad, s); the cabinet converts the protocol's mm before it calls in here.

* Joint motions (`JointPtp`, `Brake`, `PlannedCartesianMotion`) are planned once and then sampled:
  ``motion.sample(t) -> JointReference`` with t in seconds since the motion started. Past
  ``motion.duration`` a sample is the final state at rest.
* Cartesian motions (`CartesianLin`, `CartesianCirc`) are a geometric path p(u), R(u), u ∈ [0, 1],
  driven by one jerk-limited Ruckig profile u(t). Because every component follows the same u, the
  TCP stays on the line or arc exactly and the orientation arrives with the position.
  `plan_cartesian_motion` checks a Cartesian motion against the arm (IK along the whole path, joint
  limits, joint velocity and acceleration), slows it down if the joints need it, and returns a
  joint-space motion the position controller can follow.
* Servo motions (`JointServo`, `CartesianServo`) are re-targeted at any time and stepped
  (``step(dt)``); `CartesianToJoint` turns their Cartesian references into joint references.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol

import numpy as np
import ruckig

from libiiwa.transforms import abc_to_matrix, matrix_to_quaternion

__all__ = [
    "MotionError", "InvalidMotionParameter", "UnreachableTarget", "DegeneratePath",
    "JointReference", "CartesianReference", "JointLimits", "CartesianLimits", "JointMotion",
    "JointPtp", "Brake", "CartesianLin", "CartesianCirc", "lin_rel_goal",
    "CartesianToJoint", "plan_cartesian_motion", "PlannedCartesianMotion",
    "JointServo", "CartesianServo", "N_AXES",
]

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


# ---------------------------------------------------------------------------------------- errors

class MotionError(Exception):
    """Root of every error of motion planning; the cabinet maps it to a protocol error code."""


class InvalidMotionParameter(MotionError, ValueError):
    """A limit, factor, pose or time is malformed (NaN, zero, out of its range, wrong shape)."""


class UnreachableTarget(MotionError):
    """The goal or some point of the path is outside the joint limits or has no IK solution."""


class DegeneratePath(MotionError, ValueError):
    """The points do not define the path (coincident or collinear CIRC points)."""


# ------------------------------------------------------------------------------------ references

@dataclass(frozen=True, slots=True)
class JointReference:
    """Joint position (rad), velocity (rad/s) and acceleration (rad/s²), arrays of shape (7,).

    ``cartesian`` optionally carries the TCP reference it was derived from, for controllers that
    follow the TCP directly (then q may lag it by a few ticks and only sets the elbow's posture)."""
    q: np.ndarray
    qd: np.ndarray
    qdd: np.ndarray
    cartesian: CartesianReference | None = None

    @classmethod
    def at_rest(cls, q) -> JointReference:
        """A standstill at q. Its arrays are read-only: motions hand out the same one repeatedly."""
        arrays = _vector(q, N_AXES, "q"), np.zeros(N_AXES), np.zeros(N_AXES)
        for array in arrays:
            array.setflags(write=False)
        return cls(*arrays)


@dataclass(frozen=True, slots=True)
class CartesianReference:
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
    if r.shape != (3, 3) or not np.all(np.isfinite(r)) \
            or np.abs(r.T @ r - np.eye(3)).max() > 1e-6 or np.linalg.det(r) < 0:
        raise InvalidMotionParameter(f"{name} must be a finite 3×3 rotation matrix")
    return r


# ---------------------------------------------------------------------------------- Ruckig plans

def _calculate(inp: ruckig.InputParameter, dofs: int) -> ruckig.Trajectory:
    trajectory = ruckig.Trajectory(dofs)
    try:
        try:
            result = ruckig.Ruckig(dofs).calculate(inp, trajectory)
        except ruckig.RuckigError:
            if not all(v > 0 for v in inp.max_jerk):
                raise
            # Ruckig 0.19 fails on inputs exactly at the boundary between two profile shapes (seen:
            # a 2 mm step from rest at a = 10 m/s², j = 1000 m/s³, where 2a³/j² = 2 mm exactly). A
            # jerk limit one part in a million lower moves off the boundary and changes nothing else.
            inp.max_jerk = [v * (1.0 - 1e-6) for v in inp.max_jerk]
            result = ruckig.Ruckig(dofs).calculate(inp, trajectory)
    except ruckig.RuckigError as error:  # raised for inputs it refuses, e.g. a zero limit
        raise InvalidMotionParameter(f"trajectory generator refused the input: {error}") from None
    except ValueError as error:  # a result code the binding cannot name: −101, the motion would last too long
        raise MotionError(f"trajectory generator failed: {error}") from None
    # The offline calculate() reports Working (not Finished) on success.
    if result not in (ruckig.Result.Working, ruckig.Result.Finished):
        raise MotionError(f"trajectory generator failed: {result}")
    return trajectory


def _check_position_extrema(trajectory, limits: JointLimits, q_start: np.ndarray) -> None:
    # Community Ruckig ignores min/max_position, so an overshoot (from a start velocity towards a
    # limit) is caught here. A start already beyond a limit may move back in, not further out.
    lower = np.minimum(limits.q_min, q_start)
    upper = np.maximum(limits.q_max, q_start)
    for axis, extremum in enumerate(trajectory.position_extrema):
        if extremum.min < lower[axis] or extremum.max > upper[axis]:
            raise UnreachableTarget(
                f"A{axis + 1} would leave its range [{limits.q_min[axis]:.4f}, "
                f"{limits.q_max[axis]:.4f}] rad on the way (reaches [{extremum.min:.4f}, "
                f"{extremum.max:.4f}])")


def _joint_input(start: JointReference, limits: JointLimits) -> ruckig.InputParameter:
    inp = ruckig.InputParameter(N_AXES)
    inp.current_position = start.q.tolist()
    inp.current_velocity = start.qd.tolist()
    inp.current_acceleration = start.qdd.tolist()
    inp.max_velocity = limits.v_max.tolist()
    inp.max_acceleration = limits.a_max.tolist()
    inp.max_jerk = limits.j_max.tolist()
    return inp


def _check_start(start) -> JointReference:
    if not isinstance(start, JointReference):
        raise InvalidMotionParameter("start must be a JointReference (use JointReference.at_rest)")
    return JointReference(_vector(start.q, N_AXES, "start q"), _vector(start.qd, N_AXES, "start qd"),
                          _vector(start.qdd, N_AXES, "start qdd"))


def _check_goal(q_goal, limits: JointLimits) -> np.ndarray:
    goal = _vector(q_goal, N_AXES, "goal q")
    if not limits.contains(goal):
        outside = [f"A{i + 1}" for i in range(N_AXES)
                   if not limits.q_min[i] <= goal[i] <= limits.q_max[i]]
        raise UnreachableTarget(f"goal outside the joint limits on {', '.join(outside)}")
    return goal


class _SampledJointTrajectory:
    """A planned Ruckig joint trajectory that holds its final position at rest afterwards."""

    def __init__(self, trajectory: ruckig.Trajectory, final_q: np.ndarray):
        self._trajectory = trajectory
        self._final = JointReference.at_rest(final_q)
        self.duration = float(trajectory.duration)

    def sample(self, t: float) -> JointReference:
        if t >= self.duration:
            return self._final
        q, qd, qdd = self._trajectory.at_time(max(t, 0.0))
        return JointReference(np.array(q), np.array(qd), np.array(qdd))


class JointPtp(_SampledJointTrajectory):
    """PTP: time-optimal, jerk-limited, all axes synchronised to arrive together at q_goal at rest.

    The start may be moving (a new asynchronous motion replacing a running one): the reference
    stays continuous in position, velocity and acceleration. Raises UnreachableTarget if q_goal is
    outside the joint limits or the motion would overshoot them on the way.
    """

    def __init__(self, start: JointReference, q_goal, limits: JointLimits):
        start = _check_start(start)
        self.goal = _check_goal(q_goal, limits)
        inp = _joint_input(start, limits)
        inp.target_position = self.goal.tolist()
        trajectory = _calculate(inp, N_AXES)
        _check_position_extrema(trajectory, limits, start.q)
        super().__init__(trajectory, self.goal)


class Brake(_SampledJointTrajectory):
    """From any joint state to standstill as fast as the acceleration and jerk limits allow, then
    hold where it stopped. Position limits are not considered: a brake must not refuse.

    All axes stop together in the time of the slowest one, with proportional profiles where the
    state allows (Ruckig's phase synchronisation), so a straight joint-space motion stops on its
    line, like Sunrise's path-maintaining braking.
    """

    def __init__(self, start: JointReference, limits: JointLimits):
        start = _check_start(start)
        inp = _joint_input(start, limits)
        inp.control_interface = ruckig.ControlInterface.Velocity
        inp.target_velocity = [0.0] * N_AXES
        inp.target_acceleration = [0.0] * N_AXES
        inp.synchronization = ruckig.Synchronization.Phase
        trajectory = _calculate(inp, N_AXES)
        final_q, _, _ = trajectory.at_time(trajectory.duration)
        super().__init__(trajectory, np.array(final_q))


# ------------------------------------------------------------------------------ rotation helpers

def _skew(v: np.ndarray) -> np.ndarray:
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def _rotation_vector(r: np.ndarray) -> np.ndarray:
    """log of a rotation matrix as a rotation vector, angle in [0, π]; robust near 0 and π."""
    x, y, z, w = matrix_to_quaternion(r)  # w ≥ 0
    s = math.sqrt(x * x + y * y + z * z)
    if s < 1e-15:
        return np.zeros(3)
    return (2.0 * math.atan2(s, w) / s) * np.array([x, y, z])


def _exp_with_rate(x: float, y: float, z: float, xd: float, yd: float, zd: float):
    """exp(r) and the spatial angular velocity J_l(r)·ṙ for r = (x, y, z), in scalar arithmetic:
    per servo tick this is 10× cheaper than the same with 3-element numpy arrays."""
    angle2 = x * x + y * y + z * z
    angle = math.sqrt(angle2)
    if angle < 1e-6:  # series to second order
        a, b, c = 1.0 - angle2 / 6.0, 0.5 - angle2 / 24.0, 1.0 / 6.0
    else:
        a, b = math.sin(angle) / angle, (1.0 - math.cos(angle)) / angle2
        c = (angle - math.sin(angle)) / (angle2 * angle)
    # R = I + a·[r]× + b·[r]×², with [r]×² = r rᵀ − |r|² I
    rotation = np.array([
        [1.0 + b * (x * x - angle2), b * x * y - a * z, b * x * z + a * y],
        [b * x * y + a * z, 1.0 + b * (y * y - angle2), b * y * z - a * x],
        [b * x * z - a * y, b * y * z + a * x, 1.0 + b * (z * z - angle2)]])
    # ω = ṙ + b·(r × ṙ) + c·(r × (r × ṙ)), r × (r × ṙ) = r (r·ṙ) − |r|² ṙ
    cx, cy, cz = y * zd - z * yd, z * xd - x * zd, x * yd - y * xd
    dot = x * xd + y * yd + z * zd
    omega = np.array([xd + b * cx + c * (x * dot - angle2 * xd),
                      yd + b * cy + c * (y * dot - angle2 * yd),
                      zd + b * cz + c * (z * dot - angle2 * zd)])
    return rotation, omega


# ------------------------------------------------------------------------------ Cartesian motions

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


# ----------------------------------------------------------------------- Cartesian → joint space

def _damped_pinv_solve(jacobian: np.ndarray, twist: np.ndarray, damping: float) -> np.ndarray:
    # q̇ = Jᵀ (J Jᵀ + λ² I)⁻¹ x: least-norm joint rate, bounded near singularities.
    return jacobian.T @ np.linalg.solve(jacobian @ jacobian.T + damping**2 * np.eye(6), twist)


class CartesianToJoint:
    """Tick-by-tick conversion of Cartesian references to joint references (for servoing).

    q from `model.ik` seeded with the previous solution, q̇ = J⁺(q)·twist (damped least squares), q̈
    the finite difference of q̇ over the tick. Raises UnreachableTarget when IK fails or leaves the
    joint limits; the tracker keeps its last state so the cabinet can brake from it.
    """

    def __init__(self, model, start: JointReference, damping: float = 1e-3,
                 ik_tolerance: float = 1e-8):
        self.model = model
        self.damping = damping
        # Tighter than the model's default (1e-6) so that q and J⁺·twist agree: a 1e-6 rad error
        # in q per tick is a 1e-3 rad/s disagreement between Δq/dt and q̇. 1e-8 costs ~0.7 more
        # IK iterations per tick; tighter buys nothing over the O(dt²) discretisation.
        self.ik_tolerance = ik_tolerance
        self.reference = _check_start(start)

    def track(self, target: CartesianReference, dt: float) -> JointReference:
        if not dt > 0:
            raise InvalidMotionParameter(f"dt must be > 0, got {dt!r}")
        # Seeded with the first-order prediction q + q̇·dt, IK converges in one iteration per tick.
        seed = self.reference.q + self.reference.qd * dt
        q = self.model.ik(target.position, target.rotation, seed,
                          position_tolerance=self.ik_tolerance, rotation_tolerance=self.ik_tolerance)
        if q is None or not self.model.within_limits(q):
            raise UnreachableTarget("no IK solution within the joint limits for the TCP target")
        q = np.asarray(q, dtype=np.float64)
        twist = np.concatenate([target.linear_velocity, target.angular_velocity])
        qd = _damped_pinv_solve(self.model.jacobian(q), twist, self.damping)
        self.reference = JointReference(q, qd, (qd - self.reference.qd) / dt)
        return self.reference


class PlannedCartesianMotion:
    """A Cartesian motion checked against the arm, with its joint-space path precomputed.

    The joint path is a cubic Hermite spline in u through IK solutions every CHECK_STEP_LENGTH /
    CHECK_STEP_ANGLE; sample(t) evaluates u(t) and the spline, so a tick costs a few µs and needs
    no IK (IK per tick costs ~50 µs and would make sample() depend on the previous call). The
    spline is C¹: q̈ steps slightly at the knots (~0.1 rad/s² on a 0.5 m/s LIN).
    """

    def __init__(self, cartesian: _PathMotion, knots_q: np.ndarray, knots_dq: np.ndarray):
        self.cartesian = cartesian
        self._segments = len(knots_q) - 1
        h = 1.0 / self._segments
        q0, q1 = knots_q[:-1], knots_q[1:]
        m0, m1 = knots_dq[:-1] * h, knots_dq[1:] * h
        # q(s) = c0 + c1 s + c2 s² + c3 s³ on each segment, s ∈ [0, 1].
        self._coefficients = np.stack(
            [q0, m0, 3 * (q1 - q0) - 2 * m0 - m1, 2 * (q0 - q1) + m0 + m1], axis=1)
        self.knots_q = knots_q
        self._final = JointReference.at_rest(knots_q[-1])

    @property
    def duration(self) -> float:
        return self.cartesian.duration

    @property
    def time_scale(self) -> float:
        """How much plan_cartesian_motion slowed the Cartesian profile for the joints (≥ 1)."""
        return self.cartesian.time_scale

    def sample(self, t: float) -> JointReference:
        if t >= self.cartesian.duration:
            return self._final
        u, du, ddu = self.cartesian.path_state(t)
        n = self._segments
        x = u * n
        i = min(int(x), n - 1)
        s = x - i
        # Rows: q, dq/du, d²q/du² from the segment's cubic (one small matmul is the cheapest).
        basis = np.array([[1.0, s, s * s, s * s * s], [0.0, n, 2.0 * n * s, 3.0 * n * s * s],
                          [0.0, 0.0, 2.0 * n * n, 6.0 * n * n * s]])
        q, dq_du, d2q_du2 = basis @ self._coefficients[i]
        return JointReference(q, dq_du * du, d2q_du2 * (du * du) + dq_du * ddu)

    def sample_cartesian(self, t: float) -> CartesianReference:
        return self.cartesian.sample(t)


def plan_cartesian_motion(motion: _PathMotion, model, q_start, limits: JointLimits,
                          margin: float = 0.01, max_step_jump: float = 0.25,
                          damping: float = 1e-6, ik_tolerance: float = 1e-10
                          ) -> PlannedCartesianMotion:
    """Accept a LIN/CIRC only if the arm can follow it, slowing it down if its joints need it.

    Samples the path every CHECK_STEP_LENGTH / CHECK_STEP_ANGLE and at the end, solves IK seeded
    with the previous sample, and refuses (UnreachableTarget) if a solution is missing, outside
    the joint limits, or jumps by more than max_step_jump rad between samples (a singularity or a
    change of arm configuration). Then it stretches the profile in time by the factor that keeps
    every joint velocity and acceleration at the samples within (1 − margin) of `limits`.
    Joint jerk is not checked. IK is asked for ik_tolerance (m and rad) because the joint path
    is only as straight as its knots.
    """
    q_start = _vector(q_start, N_AXES, "q_start")
    p, r = model.tcp_pose(q_start)
    p0, r0 = motion.pose_at(0.0)
    if np.linalg.norm(p - p0) > _START_POSE_TOLERANCE or \
            np.linalg.norm(_rotation_vector(r.T @ r0)) > _START_POSE_TOLERANCE:
        raise InvalidMotionParameter("the Cartesian motion does not start at the TCP pose of q_start")
    if not motion.length <= _MAX_PATH_LENGTH:   # NaN too (points so far apart the geometry overflowed)
        raise UnreachableTarget(f"a path of {motion.length} m is longer than any the arm can follow")
    steps = max(1, math.ceil(motion.length / CHECK_STEP_LENGTH),
                math.ceil(motion.angle / CHECK_STEP_ANGLE))
    u_knots = np.linspace(0.0, 1.0, steps + 1)
    knots_q = np.empty((steps + 1, N_AXES))
    knots_dq = np.empty((steps + 1, N_AXES))
    knots_q[0] = q_start
    jacobians = [model.jacobian(q_start)]
    for k in range(1, steps + 1):
        position, rotation = motion.pose_at(u_knots[k])
        q = model.ik(position, rotation, knots_q[k - 1], position_tolerance=ik_tolerance,
                     rotation_tolerance=ik_tolerance)
        where = f"at {100 * u_knots[k]:.1f} % of the path (TCP {np.round(position, 4).tolist()} m)"
        if q is None:
            raise UnreachableTarget(f"no IK solution {where}")
        q = np.asarray(q, dtype=np.float64)
        if not model.within_limits(q):
            raise UnreachableTarget(f"IK solution outside the joint limits {where}")
        if np.abs(q - knots_q[k - 1]).max() > max_step_jump:
            raise UnreachableTarget(f"joint path jumps {where} (singularity or configuration "
                                    f"change)")
        knots_q[k] = q
        jacobians.append(model.jacobian(q))
    # Tangents dq/du: the task-space part exactly J⁺·dX/du, the null-space (elbow) part from the
    # knots themselves. J⁺·dX/du alone would disagree with where IK put the elbow, by O(step),
    # and the spline's q̈ would jump by O(1) at every knot.
    along_knots = np.gradient(knots_q, u_knots, axis=0, edge_order=2) if steps > 1 else \
        np.repeat(knots_q[1:] - knots_q[:1], 2, axis=0)
    for k, (u, jacobian) in enumerate(zip(u_knots, jacobians)):
        pinv = jacobian.T @ np.linalg.inv(jacobian @ jacobian.T + damping**2 * np.eye(6))
        knots_dq[k] = pinv @ motion.path_derivative(u) + along_knots[k] - pinv @ (
            jacobian @ along_knots[k])
    # Joint rates along the unscaled profile at each sample: q̇ = q'·u̇, q̈ = q''·u̇² + q'·ü.
    knots_ddq = np.gradient(knots_dq, u_knots, axis=0)
    slow_down = 1.0
    for k, u in enumerate(u_knots):
        _, du, ddu = motion.path_state(motion.time_at(u))
        qd = np.abs(knots_dq[k] * du)
        qdd = np.abs(knots_ddq[k] * du * du + knots_dq[k] * ddu)
        slow_down = max(slow_down, (qd / limits.v_max).max() / (1.0 - margin),
                        math.sqrt((qdd / limits.a_max).max() / (1.0 - margin)))
    slowed = motion.slowed(slow_down) if slow_down > 1.0 else motion
    return PlannedCartesianMotion(slowed, knots_q, knots_dq)


# --------------------------------------------------------------------------------------- servoing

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
        self.reference = self._reference(*self._state[:2])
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
        r = _rotation_vector(rotation @ self.start_rotation.T)
        angle = np.linalg.norm(r)
        if angle > 1e-9:  # the other representation of the same rotation, r − 2π·r̂
            other = r * (1.0 - 2.0 * math.pi / angle)
            current = np.array(self._state[0][3:])
            if np.linalg.norm(other - current) < np.linalg.norm(r - current):
                return other
        return r

    def _reference(self, x, xd) -> CartesianReference:
        rotation, angular_velocity = _exp_with_rate(x[3], x[4], x[5], xd[3], xd[4], xd[5])
        return CartesianReference(np.array(x[:3]), rotation @ self.start_rotation,
                                  np.array(xd[:3]), angular_velocity)

    def step(self, dt: float) -> CartesianReference:
        if self._trajectory is not None:
            self._t += dt
            if self._t >= self._duration:
                self._state = (self._target.tolist(), [0.0] * 6, [0.0] * 6)
            else:
                self._state = self._trajectory.at_time(self._t)
            self.reference = self._reference(*self._state[:2])
        return self.reference

    @property
    def at_goal(self) -> bool:
        return self._trajectory is None or self._t >= self._duration
