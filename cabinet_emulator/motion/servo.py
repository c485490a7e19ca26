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
        self._profiles = None   # the plan's Ruckig profiles as arrays (_profile_arrays), read when first sampled ahead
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
        self._profiles = _UNREAD      # a servo ticked one at a time (the daemon's) never reads them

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

    @property
    def resting(self) -> bool:
        """A target is set and reached: the state and the reference stay as they are (``advance``
        gives None) until the next target."""
        return self._trajectory is not None and self._t >= self._duration

    def advance(self, dt: float):
        """Move the plan on by dt: the new Ruckig state (position and rotation vector, their
        rates: two lists of 6), or None when resting at the target (the reference stays). The
        caller makes the reference of that state (``step`` does)."""
        was_at_goal = self._t >= self._duration
        self._t += dt
        if was_at_goal:
            return None
        self._state = self._state_at(self._t)
        return self._state[0], self._state[1]

    def _state_at(self, t: float):
        """The plan's Ruckig state at t (Ruckig's three lists), the target at rest from its end."""
        if t >= self._duration:
            return self._target.tolist(), [0.0] * 6, [0.0] * 6
        return self._trajectory.at_time(t)

    def sample_ahead(self, dt: float, count: int, out: np.ndarray) -> int:
        """The states the next ``advance(dt)`` calls would give, while the servo moves, up to
        ``count`` of them, into the rows of ``out`` (x then ẋ, 12 values); returns how many. When
        it rests, ``count`` rows of the state it rests in (the one its reference was made of). The
        servo itself does not move: ``skip`` moves it on by the ticks that were run."""
        trajectory, duration, t = self._trajectory, self._duration, self._t
        if trajectory is None:
            return 0
        if t >= duration:
            out[:count, :6], out[:count, 6:] = self._state[0], self._state[1]
            return count
        if self._profiles is _UNREAD:
            self._profiles = _profile_arrays(trajectory, duration)
        if self._profiles is not None:
            return _sample_ahead(*self._profiles, t, dt, duration, self._target, count, out)
        rows = []
        while len(rows) < count and t < duration:
            t += dt                      # accumulated as advance does, to the same times
            x, xd, _ = self._state_at(t)
            rows.append(x + xd)
        if rows:
            out[:len(rows)] = rows
        return len(rows)

    def skip(self, dt: float, ticks: int) -> None:
        """``ticks`` calls of ``advance(dt)``, without their states but the last."""
        if ticks == 0:
            return
        resting = self._t >= self._duration
        for _ in range(ticks):
            self._t += dt
        if not resting:          # a resting servo's state stays, as advance leaves it
            self._state = self._state_at(self._t)

    def step(self, dt: float) -> CartesianReference:
        if self._trajectory is not None:
            state = self.advance(dt)
            if state is not None:
                self.reference = self.reference_at(*state)
        return self.reference

    @property
    def at_goal(self) -> bool:
        return self._trajectory is None or self._t >= self._duration


_UNREAD = object()


def _profile_arrays(trajectory, duration: float):
    """A Ruckig plan's profiles as arrays for ``_sample_ahead``: per DoF a row of its seven phase
    durations, jerks and the eight phase-start positions, velocities and accelerations, and a row
    of its brake pre-trajectory (duration, two phases' durations, positions, velocities,
    accelerations and jerks). None when the compiled sampling does not give Ruckig's own states
    to the bit at three times of the plan (another Ruckig than the one it was written against):
    then the servo samples through Ruckig."""
    sections = trajectory.profiles
    if len(sections) != 1:
        return None
    phases, brakes = [], np.zeros((len(sections[0]), 11))
    for dof, profile in enumerate(sections[0]):
        phases.append(profile.t + profile.j + profile.p + profile.v + profile.a)
        brake = profile.brake
        if brake.duration > 0:
            brakes[dof] = [brake.duration] + brake.t + brake.p + brake.v + brake.a + brake.j
    arrays = (np.array(phases), brakes)
    if arrays[0].shape != (len(phases), 38):
        return None
    state = np.empty((3, len(phases)))
    for t in (0.25 * duration, 0.5 * duration, 0.9 * duration):
        _sample_state(*arrays, t, state)
        if [row.tolist() for row in state] != list(trajectory.at_time(t)):
            return None
    return arrays


@jit
def _integrate(t, p, v, a, j):
    """Ruckig's state t after a phase start, in its arithmetic."""
    return p + t * (v + t * (a / 2 + t * j / 6)), v + t * (a + t * j / 2), a + t * j


@jit
def _sample_state(phases, brakes, time, state):
    """Ruckig's Trajectory.at_time(time) of a one-section plan before its end, into ``state``
    (positions, velocities, accelerations): per DoF the brake pre-trajectory first, then the phase
    the time falls in (the last one held on past a DoF's own end), as Ruckig samples it."""
    for d in range(phases.shape[0]):
        t = time
        if brakes[d, 0] > 0:
            if t < brakes[d, 0]:
                k = 0 if t < brakes[d, 1] else 1
                if k > 0:
                    t -= brakes[d, 1]
                state[0, d], state[1, d], state[2, d] = _integrate(t, brakes[d, 3 + k], brakes[d, 5 + k],
                                                                   brakes[d, 7 + k], brakes[d, 9 + k])
                continue
            t -= brakes[d, 0]
        ends, k = 0.0, 0          # the phases' end times, summed as Ruckig sums them
        while k < 7:
            end = phases[d, 0] if k == 0 else ends + phases[d, k]
            if end > t:
                break
            ends, k = end, k + 1
        if k == 7:                 # past this DoF's profile: its last state, accelerating on
            state[0, d], state[1, d], state[2, d] = _integrate(t - ends, phases[d, 21], phases[d, 29],
                                                               phases[d, 37], 0.0)
            continue
        if k > 0:
            t -= ends
        state[0, d], state[1, d], state[2, d] = _integrate(t, phases[d, 14 + k], phases[d, 22 + k],
                                                           phases[d, 30 + k], phases[d, 7 + k])


@jit
def _sample_ahead(phases, brakes, t, dt, duration, target, count, out):
    """CartesianServo.sample_ahead in compiled code: up to ``count`` ticks' states (x, ẋ) while
    the plan runs, at the times ``advance`` reaches (t += dt), the target at rest from its end."""
    state = np.empty((3, phases.shape[0]))
    n = 0
    while n < count and t < duration:
        t += dt
        if t >= duration:
            for d in range(phases.shape[0]):
                out[n, d], out[n, 6 + d] = target[d], 0.0
        else:
            _sample_state(phases, brakes, t, state)
            for d in range(phases.shape[0]):
                out[n, d], out[n, 6 + d] = state[0, d], state[1, d]
        n += 1
    return n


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
