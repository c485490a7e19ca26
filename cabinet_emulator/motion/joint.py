"""Joint-space plans with Ruckig: synchronized PTP and braking to standstill."""

from __future__ import annotations

import threading

import numpy as np
import ruckig

from .base import (
    InvalidMotionParameter, JointLimits, JointReference, MotionError, N_AXES, UnreachableTarget,
    _vector,
)


# One generator per number of axes and thread: an offline calculate() keeps nothing between calls
# but works in the generator's buffers, and a servo re-plans at every target (a learning
# environment's every step), where making a generator cost a fifth of the plan.
_GENERATORS = threading.local()


def _generator(dofs: int) -> ruckig.Ruckig:
    generators = getattr(_GENERATORS, "by_axes", None)
    if generators is None:
        generators = _GENERATORS.by_axes = {}
    generator = generators.get(dofs)
    if generator is None:
        generator = generators[dofs] = ruckig.Ruckig(dofs)
    return generator


def _calculate(inp: ruckig.InputParameter, dofs: int) -> ruckig.Trajectory:
    trajectory = ruckig.Trajectory(dofs)
    try:
        try:
            result = _generator(dofs).calculate(inp, trajectory)
        except ruckig.RuckigError:
            if not all(v > 0 for v in inp.max_jerk):
                raise
            # Ruckig 0.19 fails on inputs exactly at the boundary between two profile shapes (seen:
            # a 2 mm step from rest at a = 10 m/s², j = 1000 m/s³, where 2a³/j² = 2 mm exactly). A
            # jerk limit one part in a million lower moves off the boundary and changes nothing else.
            inp.max_jerk = [v * (1.0 - 1e-6) for v in inp.max_jerk]
            result = _generator(dofs).calculate(inp, trajectory)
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

    def sample_into(self, t: float, out: np.ndarray) -> None:
        """``sample(t)`` into the rows of ``out`` (3, 7): q, q̇, q̈, without making arrays."""
        if t >= self.duration:
            out[0], out[1:] = self._final.q, 0.0
        else:
            out[:] = self._trajectory.at_time(max(t, 0.0))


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
        # No axis accelerates beyond its limit: a reference that claims to (the finite-difference
        # acceleration of a Cartesian servo's posture reaches 50 rad/s²) is no state a drive is
        # in, and braking from it would first ramp that acceleration down at the jerk limit,
        # coasting for seconds and whole turns. Such a brake starts from the velocity alone.
        if (np.abs(start.qdd) > limits.a_max).any():
            start = JointReference(start.q, start.qd, np.zeros(N_AXES))
        inp = _joint_input(start, limits)
        inp.control_interface = ruckig.ControlInterface.Velocity
        inp.target_velocity = [0.0] * N_AXES
        inp.target_acceleration = [0.0] * N_AXES
        inp.synchronization = ruckig.Synchronization.Phase
        trajectory = _calculate(inp, N_AXES)
        final_q, _, _ = trajectory.at_time(trajectory.duration)
        super().__init__(trajectory, np.array(final_q))
