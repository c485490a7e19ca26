"""From Cartesian paths to joint references: checked, time-scaled plans and tick-by-tick IK."""

from __future__ import annotations

import math

import numpy as np

from .base import (
    CHECK_STEP_ANGLE, CHECK_STEP_LENGTH, CartesianReference, InvalidMotionParameter,
    JointLimits, JointReference, N_AXES, UnreachableTarget, _MAX_PATH_LENGTH,
    _START_POSE_TOLERANCE, _vector,
)
from .joint import _check_start
from .rotation import _rotation_vector
from .cartesian import _PathMotion
from ..jit import jit
from ..model.chain import forward_as_pinocchio, ik as _ik, jacobian as _jacobian, spd_solve


@jit
def _joint_rate(J, linear_velocity, angular_velocity, damping):
    """q̇ = Jᵀ·(J·Jᵀ + λ²·I)⁻¹·twist: the least-norm joint rate, bounded near singularities."""
    twist = np.concatenate((linear_velocity, angular_velocity))
    A = np.empty((6, 6))
    for r in range(6):
        for c in range(6):
            total = damping * damping if r == c else 0.0
            for k in range(J.shape[1]):
                total += J[r, k] * J[c, k]
            A[r, c] = total
    y = spd_solve(A, twist)
    qd = np.empty(J.shape[1])
    for j in range(J.shape[1]):
        total = 0.0
        for r in range(6):
            total += J[r, j] * y[r]
        qd[j] = total
    return qd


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

    def arrays(self):
        """What ``track_arrays`` takes after the target and the previous solution: the model's
        arrays, the IK's settings and the damping (for callers that track in compiled code)."""
        model = self.model
        return (model.chain, model.tool, model.q_min, model.q_max, float(self.ik_tolerance) ** 2,
                model.unlocked, model.max_ik_step, float(self.damping))

    def track(self, target: CartesianReference, dt: float) -> JointReference:
        if not dt > 0:
            raise InvalidMotionParameter(f"dt must be > 0, got {dt!r}")
        reference = self.reference
        reached, q, qd, qdd = track_arrays(target.position, target.rotation, target.linear_velocity,
                                           target.angular_velocity, reference.q, reference.qd, dt, *self.arrays())
        if not reached:
            raise UnreachableTarget("no IK solution within the joint limits for the TCP target")
        self.reference = JointReference(q, qd, qdd)
        return self.reference


@jit
def track_arrays(position, rotation, linear_velocity, angular_velocity, q_previous, qd_previous, dt, chain, tool,
                 q_min, q_max, tol2, unlocked, max_step, damping):
    """One tick of CartesianToJoint.track: (reached, q, q̇, q̈). The IK is seeded with the
    first-order prediction q + q̇·dt, from which it converges in one iteration per tick; reached is
    False when it does not converge or leaves the joint limits. The Jacobian of q̇ is Pinocchio's
    to the bit (``forward_as_pinocchio``), as when Pinocchio computed it."""
    n = q_previous.shape[0]
    seed = q_previous + qd_previous * dt
    q, _, converged = _ik(chain, tool, rotation, position, seed, q_min, q_max, tol2, tol2, 100, unlocked, max_step)
    qd, qdd = np.zeros(n), np.zeros(n)
    if not converged:
        return False, q, qd, qdd
    for i in range(n):
        if not q_min[i] <= q[i] <= q_max[i]:
            return False, q, qd, qdd
    rotations, origins, J = np.empty((n + 1, 3, 3)), np.empty((n + 1, 3)), np.empty((6, n))
    forward_as_pinocchio(chain, tool, q, rotations, origins)
    _jacobian(rotations, origins, J)
    qd = _joint_rate(J, linear_velocity, angular_velocity, damping)
    for i in range(n):
        qdd[i] = (qd[i] - qd_previous[i]) / dt
    return True, q, qd, qdd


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


def solve_path(motion: _PathMotion, model, q_start, max_step_jump: float = 0.25,
               ik_tolerance: float = 1e-6, step_length: float = CHECK_STEP_LENGTH,
               step_angle: float = CHECK_STEP_ANGLE) -> tuple[np.ndarray, np.ndarray]:
    """(u, q) at samples of a Cartesian path every step_length / step_angle and at its end, by IK
    seeded with the previous sample from q_start (u = 0); the arm can follow the path only if they
    exist. Raises UnreachableTarget if a solution is missing, outside the joint limits, or jumps by
    more than max_step_jump rad between samples (a singularity or a change of arm configuration)."""
    if not motion.length <= _MAX_PATH_LENGTH:   # NaN too (points so far apart the geometry overflowed)
        raise UnreachableTarget(f"a path of {motion.length} m is longer than any the arm can follow")
    steps = max(1, math.ceil(motion.length / step_length), math.ceil(motion.angle / step_angle))
    u_knots = np.linspace(0.0, 1.0, steps + 1)
    knots_q = np.empty((steps + 1, N_AXES))
    knots_q[0] = q_start
    for k in range(1, steps + 1):
        position, rotation = motion.pose_at(u_knots[k])
        knots_q[k] = solve_step(model, position, rotation, knots_q[k - 1], max_step_jump, ik_tolerance,
                                f"at {100 * u_knots[k]:.1f} % of the path")
    return u_knots, knots_q


def solve_step(model, position, rotation, q_previous, max_step_jump: float = 0.25,
               ik_tolerance: float = 1e-6, where: str = "") -> np.ndarray:
    """The joints placing the TCP at (position, rotation), one step of a path from q_previous: IK
    seeded there, within the joint limits and no more than max_step_jump rad from it (else
    UnreachableTarget, saying ``where``)."""
    q = model.ik(position, rotation, q_previous, position_tolerance=ik_tolerance,
                 rotation_tolerance=ik_tolerance)
    if q is None:
        raise UnreachableTarget(f"no IK solution {where} (TCP {np.round(position, 4).tolist()} m)")
    q = np.asarray(q, dtype=np.float64)
    if not model.within_limits(q):
        raise UnreachableTarget(f"IK solution outside the joint limits {where} (TCP {np.round(position, 4).tolist()} m)")
    if np.abs(q - q_previous).max() > max_step_jump:
        raise UnreachableTarget(f"joint path jumps {where} (TCP {np.round(position, 4).tolist()} m: "
                                f"singularity or configuration change)")
    return q


def plan_cartesian_motion(motion: _PathMotion, model, q_start, limits: JointLimits,
                          margin: float = 0.01, max_step_jump: float = 0.25,
                          damping: float = 1e-6, ik_tolerance: float = 1e-10
                          ) -> PlannedCartesianMotion:
    """Accept a LIN/CIRC only if the arm can follow it, slowing it down if its joints need it.

    The path's samples come from solve_path (which refuses what the arm cannot follow). Then it
    stretches the profile in time by the factor that keeps every joint velocity and acceleration
    at the samples within (1 − margin) of `limits`.
    Joint jerk is not checked. IK is asked for ik_tolerance (m and rad) because the joint path
    is only as straight as its knots.
    """
    q_start = _vector(q_start, N_AXES, "q_start")
    p, r = model.tcp_pose(q_start)
    p0, r0 = motion.pose_at(0.0)
    if np.linalg.norm(p - p0) > _START_POSE_TOLERANCE or \
            np.linalg.norm(_rotation_vector(r.T @ r0)) > _START_POSE_TOLERANCE:
        raise InvalidMotionParameter("the Cartesian motion does not start at the TCP pose of q_start")
    u_knots, knots_q = solve_path(motion, model, q_start, max_step_jump, ik_tolerance)
    steps = len(u_knots) - 1
    knots_dq = np.empty((steps + 1, N_AXES))
    jacobians = [model.jacobian(q) for q in knots_q]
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
