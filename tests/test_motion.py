"""Trajectory generation of the emulated cabinet (cabinet_emulator.motion).

Tolerances: Ruckig's profiles meet their limits to rounding (~1e-12 relative), so limits are
checked with a relative slack of 1e-9; finite differences of a sampled profile are averages of the
sampled derivative, so they obey the same limits (mean-value theorem) up to rounding ≈ eps·|x|/dt.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from cabinet_emulator.motion import (
    Brake, CartesianCirc, CartesianLimits, CartesianLin, CartesianReference, CartesianServo,
    CartesianToJoint, DegeneratePath, InvalidMotionParameter, JointLimits, JointPtp,
    JointReference, JointServo, UnreachableTarget, lin_rel_goal, plan_cartesian_motion, solve_path,
    solve_step,
)
from libiiwa.transforms import abc_to_matrix

DT = 1e-3
SLACK = 1e-9  # relative: Ruckig meets its limits to rounding

# iiwa 14 limits from the published tables; the jerk is a made-up round number for these tests.
LIMITS = JointLimits(
    q_min=np.radians([-170, -120, -170, -120, -170, -120, -175]),
    q_max=np.radians([170, 120, 170, 120, 170, 120, 175]),
    v_max=np.radians([85, 85, 100, 75, 130, 135, 135]),
    a_max=[8.57, 8.57, 8.74, 11.36, 12.23, 15.72, 15.72],
    j_max=[80.0] * 7,
)
Q_HOME = np.array([0.0, 0.5, 0.0, -1.2, 0.0, 0.9, 0.0])


def sample_joint(motion, dt=DT, extra=0.01):
    times = np.arange(0.0, motion.duration + extra, dt)
    refs = [motion.sample(t) for t in times]
    return (times, np.array([r.q for r in refs]), np.array([r.qd for r in refs]),
            np.array([r.qdd for r in refs]))


def assert_joint_limits(q, qd, qdd, limits, dt=DT):
    v, a, j = limits.v_max * (1 + SLACK), limits.a_max * (1 + SLACK), limits.j_max * (1 + SLACK)
    assert np.all(np.abs(qd) <= v) and np.all(np.abs(qdd) <= a)
    assert np.all(q >= limits.q_min - 1e-12) and np.all(q <= limits.q_max + 1e-12)
    # Finite differences: rounding of a difference of values ~10 over 1 ms is ~1e-11.
    assert np.all(np.abs(np.diff(q, axis=0)) / dt <= v + 1e-9)
    assert np.all(np.abs(np.diff(qd, axis=0)) / dt <= a + 1e-9)
    assert np.all(np.abs(np.diff(qdd, axis=0)) / dt <= j + 1e-8)


# ------------------------------------------------------------------------------------------- PTP

def test_ptp_reaches_goal_exactly_at_rest_with_all_axes_together():
    goal = np.array([1.0, -0.5, 2.0, 1.0, -1.0, 0.3, 0.0])
    ptp = JointPtp(JointReference.at_rest(Q_HOME), goal, LIMITS)
    end = ptp.sample(ptp.duration)
    assert np.array_equal(end.q, goal) and not end.qd.any() and not end.qdd.any()
    assert np.array_equal(ptp.sample(ptp.duration + 5.0).q, goal)
    near_end = ptp.sample(ptp.duration - 1e-9)
    assert np.abs(near_end.q - goal).max() < 1e-9
    # Synchronised: no moving axis is at its goal before the end.
    late = ptp.sample(0.95 * ptp.duration)
    moving = np.abs(goal - Q_HOME) > 0
    assert np.all(np.abs(late.q - goal)[moving] > 1e-9)
    assert np.all(np.abs(late.qd[moving]) > 0)
    assert np.all(late.qd[~moving] == 0)


def test_ptp_respects_limits_by_sampling_and_finite_differences():
    limits = LIMITS.scaled(velocity_rel=0.4, acceleration_rel=[0.2, 0.5, 1, 1, 1, 1, 0.1],
                           jerk_rel=0.5)
    ptp = JointPtp(JointReference.at_rest(Q_HOME), [2.5, 1.5, -2.9, 1.5, 2.9, -1.5, 3.0], limits)
    _, q, qd, qdd = sample_joint(ptp)
    assert_joint_limits(q, qd, qdd, limits)
    # Time-optimal: the slowest axis reaches its velocity limit.
    assert np.any(np.isclose(np.abs(qd).max(axis=0), limits.v_max, rtol=1e-9))


def test_ptp_from_a_moving_start_is_continuous():
    start = JointReference(Q_HOME, np.array([0.5, -0.3, 0.2, 0.0, 0.4, -0.6, 1.0]),
                           np.array([1.0, 0.0, -2.0, 0.5, 0.0, 3.0, -1.0]))
    ptp = JointPtp(start, np.zeros(7), LIMITS)
    first = ptp.sample(0.0)
    assert np.allclose(first.q, start.q, atol=1e-15, rtol=0)
    assert np.allclose(first.qd, start.qd, atol=1e-15, rtol=0)
    assert np.allclose(first.qdd, start.qdd, atol=1e-15, rtol=0)
    _, q, qd, qdd = sample_joint(ptp)
    assert_joint_limits(q, qd, qdd, LIMITS)


def test_ptp_refuses_goal_outside_joint_limits_and_overshoot():
    with pytest.raises(UnreachableTarget, match="A2"):
        JointPtp(JointReference.at_rest(Q_HOME), [0, 2.2, 0, 0, 0, 0, 0], LIMITS)
    # Racing towards A1's limit: the goal is inside but the stop would be beyond it.
    start = JointReference(np.array([2.9, 0, 0, 0, 0, 0, 0]), np.array([1.4, 0, 0, 0, 0, 0, 0]),
                           np.zeros(7))
    with pytest.raises(UnreachableTarget, match="A1 would leave"):
        JointPtp(start, [2.95, 0, 0, 0, 0, 0, 0], LIMITS.scaled(acceleration_rel=0.1))


@pytest.mark.parametrize("factor", [0.0, float("nan"), 1.5, -0.2, [1, 1, 1, 0, 1, 1, 1]])
def test_invalid_relative_factors_are_refused(factor):
    with pytest.raises(InvalidMotionParameter):
        LIMITS.scaled(velocity_rel=factor)
    with pytest.raises(InvalidMotionParameter):
        LIMITS.scaled(jerk_rel=factor)


def test_invalid_joint_inputs_are_refused():
    with pytest.raises(InvalidMotionParameter):
        JointPtp(JointReference.at_rest(Q_HOME), [0.0] * 6, LIMITS)
    with pytest.raises(InvalidMotionParameter):
        JointPtp(JointReference.at_rest(Q_HOME), [0.0] * 6 + [float("nan")], LIMITS)
    with pytest.raises(InvalidMotionParameter):
        JointPtp(Q_HOME, np.zeros(7), LIMITS)  # a bare array is not a start state


def test_ptp_to_the_start_is_immediate():
    ptp = JointPtp(JointReference.at_rest(Q_HOME), Q_HOME, LIMITS)
    assert ptp.duration == 0.0 and np.array_equal(ptp.sample(0.0).q, Q_HOME)


joint_goal = st.tuples(*[st.floats(float(lo), float(hi)) for lo, hi in zip(LIMITS.q_min,
                                                                             LIMITS.q_max)])
factor = st.floats(0.05, 1.0)


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(goal=joint_goal, v=factor, a=factor, j=factor,
       start_rate=st.tuples(*[st.floats(-0.5, 0.5)] * 7))
def test_ptp_limits_hold_for_random_goals_and_limits(goal, v, a, j, start_rate):
    limits = LIMITS.scaled(v, a, j)
    # A start velocity within half the limit and no acceleration never needs a brake profile.
    start = JointReference(Q_HOME, np.array(start_rate) * limits.v_max, np.zeros(7))
    try:
        ptp = JointPtp(start, goal, limits)
    except UnreachableTarget:  # the start velocity would carry an axis past its limit
        return
    _, q, qd, qdd = sample_joint(ptp, dt=5e-3)
    assert_joint_limits(q, qd, qdd, limits, dt=5e-3)
    assert np.array_equal(ptp.sample(ptp.duration).q, np.array(goal))


# ----------------------------------------------------------------------------------------- brake

def test_brake_stops_within_limits_and_holds():
    start = JointReference(Q_HOME, LIMITS.v_max * [0.9, -0.9, 0.5, 0.2, -1, 1, 0.3],
                           LIMITS.a_max * [0.5, 0, -0.5, 1, 0, 0, -1])
    brake = Brake(start, LIMITS)
    _, q, qd, qdd = sample_joint(brake)
    assert_joint_limits(q, qd, qdd, LIMITS)
    end = brake.sample(brake.duration + 1.0)
    assert not end.qd.any() and not end.qdd.any()
    with pytest.raises(ValueError):  # the held reference is shared, so it is read-only
        end.q[0] = 0.0
    assert np.abs(end.q - brake.sample(brake.duration - 1e-9).q).max() < 1e-9
    # As fast as allowed: the fastest axis (A5 at full speed) needs v/a + a/j at least.
    assert brake.duration < 0.5


# ------------------------------------------------------------------------------------------- LIN

CART = CartesianLimits(velocity=0.5, acceleration=2.0, jerk=20.0)


def sample_cartesian(motion, dt=DT):
    times = np.arange(0.0, motion.duration + 0.01, dt)
    refs = [motion.sample(t) for t in times]
    return refs, np.array([r.position for r in refs]), np.array([r.linear_velocity for r in refs])


def test_lin_stays_on_the_line_and_ends_on_the_goal_pose():
    p0, p1 = np.array([0.5, -0.1, 0.6]), np.array([0.3, 0.25, 0.35])
    r0, r1 = abc_to_matrix([0.1, 0.2, 3.0]), abc_to_matrix([-0.5, 0.4, 2.5])
    lin = CartesianLin(p0, r0, p1, r1, CART)
    refs, p, v = sample_cartesian(lin)
    d = (p1 - p0) / np.linalg.norm(p1 - p0)
    off_line = (p - p0) - np.outer((p - p0) @ d, d)
    assert np.abs(off_line).max() < 1e-9
    # The velocity is along the line and within the limit; the acceleration too (finite diff).
    speed = np.linalg.norm(v, axis=1)
    assert speed.max() <= CART.velocity * (1 + SLACK)
    assert np.abs(v - np.outer(v @ d, d)).max() < 1e-9
    assert (np.linalg.norm(np.diff(v, axis=0), axis=1) / DT).max() <= CART.acceleration * (1 + 1e-6)
    end = lin.sample(lin.duration)
    assert np.array_equal(end.position, p1) and np.array_equal(end.rotation, r1)
    # Continuous into the end: 1 µs before it the profile has ~jerk·t³/6 ≈ 1e-17 of u left.
    assert np.abs(lin.sample(lin.duration - 1e-6).rotation - r1).max() < 1e-12


def test_lin_orientation_turns_about_one_axis_and_matches_angular_velocity():
    r0, r1 = abc_to_matrix([0.0, 0.0, math.pi]), abc_to_matrix([1.0, -0.3, 2.0])
    lin = CartesianLin([0.5, 0, 0.5], r0, [0.5, 0.01, 0.5], r1, CART)
    assert lin.angle > 1.0 and lin.duration > 0
    refs, _, _ = sample_cartesian(lin)
    for a, b in zip(refs[:-1], refs[1:]):
        # ω from the rotation change over one tick, to O(dt²)
        delta = b.rotation @ a.rotation.T
        omega = np.array([delta[2, 1] - delta[1, 2], delta[0, 2] - delta[2, 0],
                          delta[1, 0] - delta[0, 1]]) / (2 * DT)
        assert np.abs(omega - 0.5 * (a.angular_velocity + b.angular_velocity)).max() < 1e-4
    # The angular speed obeys the derived orientation limit.
    assert max(np.linalg.norm(r.angular_velocity) for r in refs) <= CART.orientation_velocity * (
        1 + SLACK)
    axes = np.array([r.angular_velocity for r in refs[1:-11]])
    axes /= np.linalg.norm(axes, axis=1, keepdims=True)
    assert np.abs(axes - axes[0]).max() < 1e-9


def test_lin_without_motion_is_immediate_and_bad_poses_are_refused():
    lin = CartesianLin([0.5, 0, 0.5], np.eye(3), [0.5, 0, 0.5], np.eye(3), CART)
    assert lin.duration == 0.0
    with pytest.raises(InvalidMotionParameter):
        CartesianLin([0.5, 0, 0.5], np.eye(3) * 2, [0.6, 0, 0.5], np.eye(3), CART)
    with pytest.raises(InvalidMotionParameter):
        CartesianLin([0.5, 0, 0.5], np.eye(3), [math.nan, 0, 0.5], np.eye(3), CART)
    with pytest.raises(InvalidMotionParameter):
        CartesianLimits(velocity=0.0, acceleration=1.0, jerk=1.0)
    with pytest.raises(InvalidMotionParameter):
        CartesianLimits(velocity=math.nan, acceleration=1.0, jerk=1.0)


def test_lin_rel_offsets_in_the_base_frame_with_nan_for_none():
    p0, r0 = np.array([0.5, 0.1, 0.4]), abc_to_matrix([0.3, -0.2, 2.9])
    p, r = lin_rel_goal(p0, r0, [0.01, math.nan, -0.06, math.nan, math.nan, math.nan])
    assert np.allclose(p, p0 + [0.01, 0, -0.06], atol=1e-15) and np.array_equal(r, r0)
    _, r = lin_rel_goal(p0, r0, [math.nan, math.nan, math.nan, 0.5, math.nan, math.nan])
    assert np.allclose(r, abc_to_matrix([0.5, 0, 0]) @ r0, atol=1e-15)
    # About the base axes, not the tool's: the tool x axis turns about base z.
    assert np.allclose(r[2], r0[2], atol=1e-15)
    with pytest.raises(InvalidMotionParameter):
        lin_rel_goal(p0, r0, [0.0] * 5)
    with pytest.raises(InvalidMotionParameter):
        lin_rel_goal(p0, r0, [math.inf] + [0.0] * 5)


# ------------------------------------------------------------------------------------------ CIRC

def test_circ_passes_through_the_auxiliary_point_and_respects_limits():
    rotation = abc_to_matrix([0.2, 0.1, 3.1])
    p0, pa, pe = np.array([0.5, 0.0, 0.5]), np.array([0.55, 0.1, 0.45]), np.array([0.5, 0.2, 0.5])
    circ = CartesianCirc(p0, rotation, pa, pe, CART)
    refs, p, v = sample_cartesian(circ)
    assert np.linalg.norm(circ.sample(circ.time_at(circ.auxiliary_u)).position - pa) < 1e-6
    assert np.array_equal(circ.sample(circ.duration).position, pe)
    assert np.abs(np.linalg.norm(p - circ.center, axis=1) - circ.radius).max() < 1e-12
    normal = np.cross(pa - p0, pe - p0)
    assert np.abs((p - p0) @ normal).max() < 1e-12
    assert all(np.array_equal(r.rotation, rotation) and not r.angular_velocity.any() for r in refs)
    speed = np.linalg.norm(v, axis=1)
    assert speed.max() <= CART.velocity * (1 + SLACK)
    tangential = np.abs(np.diff(speed)) / DT
    assert tangential.max() <= CART.acceleration * (1 + 1e-6)
    assert (speed**2 / circ.radius).max() <= CART.acceleration * (1 + SLACK)
    # Velocity is the derivative of position (central difference, O(dt²) error).
    assert np.abs((p[2:] - p[:-2]) / (2 * DT) - v[1:-1]).max() < 1e-5


def test_circ_refuses_degenerate_points():
    r = np.eye(3)
    with pytest.raises(DegeneratePath, match="collinear"):
        CartesianCirc([0, 0, 0.5], r, [0.1, 0.1, 0.5], [0.2, 0.2, 0.5], CART)
    with pytest.raises(DegeneratePath, match="coincide"):
        CartesianCirc([0, 0, 0.5], r, [0, 0, 0.5], [0.2, 0.2, 0.5], CART)
    with pytest.raises(DegeneratePath, match="coincide"):
        CartesianCirc([0, 0, 0.5], r, [0.1, 0.2, 0.5], [0, 0, 0.5], CART)
    # An auxiliary point 1e20 m away beside a close start and end: the end's angle on that circle
    # is below rounding (found by the fuzz test as a ZeroDivisionError that killed the frame).
    with pytest.raises(DegeneratePath, match="numerically collinear"):
        CartesianCirc([0.5, 0, 0.6], r, [-1.4267738509897323e20, -1.3504510003701391e19, -7.695146401767057e19],
                      [-0.9227417685154136, 0.25845279091298756, 0.0314505458523574], CART)


def test_circ_tight_arc_caps_speed_by_centripetal_acceleration():
    circ = CartesianCirc([0.5, 0, 0.5], np.eye(3), [0.51, 0.01, 0.5], [0.52, 0, 0.5], CART)
    _, _, v = sample_cartesian(circ)
    speed = np.linalg.norm(v, axis=1)
    assert speed.max() <= math.sqrt(CART.acceleration * circ.radius) * (1 + SLACK)


def test_slowed_motion_is_the_same_path_stretched_in_time():
    lin = CartesianLin([0.5, 0, 0.5], np.eye(3), [0.2, 0.3, 0.4], np.eye(3), CART)
    slow = lin.slowed(2.0)
    assert slow.duration == 2 * lin.duration
    a, b = lin.sample(0.3), slow.sample(0.6)
    assert np.array_equal(a.position, b.position)
    assert np.allclose(a.linear_velocity, 2 * b.linear_velocity, rtol=1e-15, atol=0)
    with pytest.raises(InvalidMotionParameter):
        lin.slowed(0.5)


# --------------------------------------------------------------------------------------- servoing

def test_joint_servo_retargets_without_stopping_and_reaches_the_last_target():
    limits = LIMITS.scaled(0.5, 0.5, 0.5)
    servo = JointServo(JointReference.at_rest(Q_HOME), limits)
    assert servo.at_goal and np.array_equal(servo.step(DT).q, Q_HOME)
    servo.set_target(Q_HOME + 0.8)
    refs = [servo.step(DT) for _ in range(300)]
    assert not servo.at_goal and np.abs(refs[-1].qd).max() > 0.1
    servo.set_target(Q_HOME - 0.3)  # mid-motion, against the current direction
    refs += [servo.step(DT) for _ in range(4000)]
    assert servo.at_goal
    q = np.array([r.q for r in refs])
    qd = np.array([r.qd for r in refs])
    qdd = np.array([r.qdd for r in refs])
    assert_joint_limits(q, qd, qdd, limits)  # includes continuity of q, q̇, q̈ over each tick
    assert np.array_equal(refs[-1].q, Q_HOME - 0.3) and not refs[-1].qd.any()
    with pytest.raises(UnreachableTarget):
        servo.set_target(np.full(7, 3.1))


def test_joint_servo_honours_its_minimum_trajectory_time():
    servo = JointServo(JointReference.at_rest(Q_HOME), LIMITS, minimum_duration=0.1)
    servo.set_target(Q_HOME + 1e-4)  # would take ~20 ms at full speed
    steps = 0
    while not servo.at_goal:
        servo.step(DT)
        steps += 1
    assert steps == pytest.approx(100, abs=1)
    with pytest.raises(InvalidMotionParameter):
        JointServo(JointReference.at_rest(Q_HOME), LIMITS, minimum_duration=-1.0)


def test_cartesian_servo_retargets_and_reports_consistent_twists():
    r0 = abc_to_matrix([0.0, 0.0, math.pi])
    servo = CartesianServo([0.5, 0.0, 0.5], r0, CartesianLimits(0.2, 1.0, 10.0, 0.5, 2.0, 20.0))
    servo.set_target([0.6, 0.1, 0.4], abc_to_matrix([0.5, 0.2, 2.8]))
    refs = [servo.step(DT) for _ in range(200)]
    goal_r = abc_to_matrix([-0.4, 0.0, -2.9])
    servo.set_target([0.45, -0.05, 0.55], goal_r)  # mid-motion
    refs += [servo.step(DT) for _ in range(5000)]
    assert servo.at_goal
    assert np.allclose(refs[-1].position, [0.45, -0.05, 0.55], atol=1e-12)
    assert np.abs(refs[-1].rotation - goal_r).max() < 1e-12
    for a, b in zip(refs[:-1], refs[1:]):
        # Continuous: no step larger than the speed limit allows (per axis, 0.2 m/s).
        assert np.abs(b.position - a.position).max() <= 0.2 * DT * (1 + 1e-6)
        delta = b.rotation @ a.rotation.T
        omega = np.array([delta[2, 1] - delta[1, 2], delta[0, 2] - delta[2, 0],
                          delta[1, 0] - delta[0, 1]]) / (2 * DT)
        assert np.abs(omega - 0.5 * (a.angular_velocity + b.angular_velocity)).max() < 1e-4


def test_cartesian_servo_turns_the_short_way_past_pi():
    servo = CartesianServo([0.5, 0.0, 0.5], np.eye(3), CartesianLimits(0.2, 1.0, 10.0))
    servo.set_target([0.5, 0.0, 0.5], abc_to_matrix([3.0, 0, 0]))
    while not servo.at_goal:
        servo.step(DT)
    goal = abc_to_matrix([-3.0, 0, 0])  # 2π − 6 ≈ 0.28 rad further on, not 6 rad back
    servo.set_target([0.5, 0.0, 0.5], goal)
    turned = 0.0
    while not servo.at_goal:
        turned += np.linalg.norm(servo.step(DT).angular_velocity) * DT
    assert turned < 0.3 and np.abs(servo.reference.rotation - goal).max() < 1e-12


def test_cartesian_servo_samples_ahead_what_it_would_step_to_the_bit():
    """The compiled servo loop takes a batch of the servo's states at once (``sample_ahead``, in
    compiled code from Ruckig's profiles): the same states as ``advance`` tick by tick, and
    ``skip`` leaves the servo where those ticks would have, re-targeted as a stream is."""
    rng = np.random.default_rng(4)
    servo = CartesianServo([0.5, 0.0, 0.5], np.eye(3), CartesianLimits(0.2, 1.0, 10.0, 0.5, 2.0, 20.0))
    out, compiled = np.empty((100, 12)), 0
    for step in range(150):
        position = servo.reference.position + rng.uniform(-0.02, 0.02, 3)
        servo.set_target(position, abc_to_matrix(rng.uniform(-0.3, 0.3, 3)) if step % 3 else servo.reference.rotation)
        count = int(rng.integers(2, 100))
        n = servo.sample_ahead(DT, count, out)
        compiled += isinstance(servo._profiles, tuple)     # read, and sampled in compiled code
        before, rows = (servo._t, servo._state), []
        while len(rows) < count and not servo.at_goal:
            x, xd = servo.advance(DT)
            rows.append(list(x) + list(xd))
        assert n == len(rows) and out[:n].tolist() == rows, step
        servo._t, servo._state = before
        taken = int(rng.integers(0, n + 1))
        for _ in range(taken):
            servo.advance(DT)
        stepped = (servo._t, list(servo._state))
        servo._t, servo._state = before
        servo.skip(DT, taken)
        assert (servo._t, list(servo._state)) == stepped, step
        servo.reference = servo.reference_at(*servo._state[:2])
    assert compiled == 150
    # At its target the servo rests: every row is the state its reference was made of, and
    # skipping moves the time on and leaves the state, as advance does.
    while not servo.at_goal:
        servo.step(DT)
    rested = servo._state
    assert servo.resting and servo.advance(DT) is None and servo._state is rested
    assert servo.sample_ahead(DT, 40, out) == 40
    assert out[:40].tolist() == [rested[0] + rested[1]] * 40 and rested[1] == [0.0] * 6
    np.testing.assert_array_equal(servo.reference_at(*rested[:2]).rotation, servo.reference.rotation)
    t = servo._t
    for _ in range(40):
        t += DT
    servo.skip(DT, 40)
    assert servo._state is rested and servo._t == t


def test_the_compiled_sampling_of_ruckig_plans_is_ruckigs_own_to_the_bit():
    """Ruckig plans as a servo makes them (six DoFs, phase synchronisation), from states that
    need a brake pre-trajectory too: the compiled sampling gives Trajectory.at_time's states to
    the last bit at every tick; a plan whose own sampling disagrees is left to Ruckig."""
    import ruckig
    from cabinet_emulator.motion.servo import _profile_arrays, _sample_state

    rng, otg, state = np.random.default_rng(8), ruckig.Ruckig(6), np.empty((3, 6))
    braking = samples = 0
    for _ in range(300):
        inp = ruckig.InputParameter(6)
        inp.current_position = rng.uniform(-0.1, 0.1, 6).tolist()
        inp.current_velocity = (rng.uniform(-0.3, 0.3, 6) * (rng.random() < 0.7)).tolist()
        inp.current_acceleration = (rng.uniform(-2, 2, 6) * (rng.random() < 0.5)).tolist()
        inp.target_position = (np.array(inp.current_position) + rng.uniform(-0.02, 0.02, 6) * (rng.random(6) < 0.8)).tolist()
        inp.max_velocity, inp.max_acceleration, inp.max_jerk = [0.2] * 3 + [0.5] * 3, [1.0] * 3 + [2.0] * 3, [10.0] * 3 + [20.0] * 3
        inp.synchronization = ruckig.Synchronization.Phase
        trajectory = ruckig.Trajectory(6)
        assert otg.calculate(inp, trajectory) in (ruckig.Result.Working, ruckig.Result.Finished)
        arrays = _profile_arrays(trajectory, trajectory.duration)
        assert arrays is not None
        braking += arrays[1][:, 0].max() > 0
        for t in np.arange(1, int(trajectory.duration / DT)) * DT:
            _sample_state(*arrays, t, state)
            assert [row.tolist() for row in state] == list(trajectory.at_time(t)), t
            samples += 1
    assert braking > 50 and samples > 50_000

    class Disagreeing:          # a Ruckig whose sampling is not the one the compiled code follows
        def __init__(self, plan):
            self.profiles, self.duration, self._plan = plan.profiles, plan.duration, plan
        def at_time(self, t):
            x, xd, xdd = self._plan.at_time(t)
            return [x[0] + 1e-9] + x[1:], xd, xdd
    assert _profile_arrays(Disagreeing(trajectory), trajectory.duration) is None
    servo = CartesianServo([0.5, 0.0, 0.5], np.eye(3), CartesianLimits(0.2, 1.0, 10.0))
    servo.set_target([0.51, 0.0, 0.5], np.eye(3))
    servo._trajectory = Disagreeing(servo._trajectory)
    servo._profiles = _profile_arrays(servo._trajectory, servo._duration)
    out = np.empty((5, 12))
    assert servo._profiles is None and servo.sample_ahead(DT, 5, out) == 5
    assert out[0, 0] == servo._trajectory.at_time(DT)[0][0]


# ------------------------------------------------------------------ Cartesian → joint (with IK)

class DhIiwa14:
    """A stand-in with the RobotModel API: iiwa 14 DH kinematics (flange as TCP), DLS IK.

    Independent of cabinet_emulator.model so the planner's tests do not depend on its internals.
    """
    D = [0.36, 0.0, 0.42, 0.0, 0.40, 0.0, 0.126]
    ALPHA = [-math.pi / 2, math.pi / 2, math.pi / 2, -math.pi / 2, -math.pi / 2, math.pi / 2, 0.0]
    q_min, q_max = LIMITS.q_min, LIMITS.q_max
    v_max, a_max, j_max = LIMITS.v_max, LIMITS.a_max, LIMITS.j_max

    def _frames(self, q):
        t = np.eye(4)
        frames = [t]
        for theta, d, alpha in zip(q, self.D, self.ALPHA):
            ct, st_, ca, sa = math.cos(theta), math.sin(theta), math.cos(alpha), math.sin(alpha)
            t = t @ np.array([[ct, -st_ * ca, st_ * sa, 0], [st_, ct * ca, -ct * sa, 0],
                              [0, sa, ca, d], [0, 0, 0, 1]])
            frames.append(t)
        return frames

    def tcp_pose(self, q):
        t = self._frames(q)[-1]
        return t[:3, 3].copy(), t[:3, :3].copy()

    def jacobian(self, q):
        frames = self._frames(q)
        p = frames[-1][:3, 3]
        j = np.zeros((6, 7))
        for i in range(7):
            z, o = frames[i][:3, 2], frames[i][:3, 3]
            j[:3, i], j[3:, i] = np.cross(z, p - o), z
        return j

    def within_limits(self, q):
        return bool(np.all(q >= self.q_min) and np.all(q <= self.q_max))

    def ik(self, p, r, q_seed, position_tolerance=1e-6, rotation_tolerance=1e-6):
        q = np.array(q_seed, dtype=float)
        for _ in range(50):
            pc, rc = self.tcp_pose(q)
            d = r @ rc.T
            err = np.concatenate([p - pc, 0.5 * np.array([d[2, 1] - d[1, 2], d[0, 2] - d[2, 0],
                                                          d[1, 0] - d[0, 1]])])
            if np.linalg.norm(err[:3]) <= position_tolerance and \
                    np.linalg.norm(err[3:]) <= rotation_tolerance:
                return q
            j = self.jacobian(q)
            q = q + j.T @ np.linalg.solve(j @ j.T + 1e-12 * np.eye(6), err)
        return None


def models():
    yield pytest.param(DhIiwa14(), id="dh-stand-in")
    try:
        from cabinet_emulator.model import RobotModel
    except ImportError:
        return
    yield pytest.param(RobotModel("iiwa14"), id="RobotModel")


MODELS = list(models())


@pytest.mark.parametrize("model", MODELS)
def test_planned_lin_follows_the_line_in_joint_space_within_joint_limits(model):
    p0, r0 = model.tcp_pose(Q_HOME)
    lin = CartesianLin(p0, r0, p0 + [-0.15, 0.25, -0.2], abc_to_matrix([0.3, 0, 0]) @ r0, CART)
    limits = JointLimits.from_model(model)
    planned = plan_cartesian_motion(lin, model, Q_HOME, limits)
    d = (lin.goal_position - p0) / np.linalg.norm(lin.goal_position - p0)
    times, q, qd, qdd = sample_joint(planned)
    for t, qi in zip(times[::20], q[::20]):
        p, r = model.tcp_pose(qi)
        # Spline through IK solutions every 5 mm: interpolation error ∝ step⁴, here ~1e-9 m.
        assert np.linalg.norm((p - p0) - ((p - p0) @ d) * d) < 1e-7
        assert np.abs(r - planned.sample_cartesian(t).rotation).max() < 1e-7
    assert np.array_equal(planned.sample(planned.duration).q, planned.knots_q[-1])
    assert np.allclose(model.tcp_pose(q[-1])[0], lin.goal_position, atol=1e-12)
    assert np.all(np.abs(qd) <= limits.v_max) and np.all(np.abs(qdd) <= limits.a_max * 1.01)
    # q̇ and q̈ are the derivatives of q (central differences, O(dt²)).
    assert np.abs((q[2:] - q[:-2]) / (2 * DT) - qd[1:-1]).max() < 1e-4


@pytest.mark.parametrize("model", MODELS)
def test_planned_rotation_only_lin_keeps_the_tcp_in_place(model):
    p0, r0 = model.tcp_pose(Q_HOME)
    lin = CartesianLin(p0, r0, p0, abc_to_matrix([0.0, 0.4, -0.3]) @ r0, CART)
    assert lin.length == 0.0 and lin.angle > 0.4
    planned = plan_cartesian_motion(lin, model, Q_HOME, JointLimits.from_model(model))
    for t in np.linspace(0, planned.duration, 17):
        p, r = model.tcp_pose(planned.sample(t).q)
        assert np.linalg.norm(p - p0) < 1e-7
        assert np.abs(r - planned.sample_cartesian(t).rotation).max() < 1e-7


@pytest.mark.parametrize("model", MODELS)
def test_planner_slows_a_lin_the_joints_cannot_follow(model):
    p0, r0 = model.tcp_pose(Q_HOME)
    fast = CartesianLimits(velocity=2.0, acceleration=10.0, jerk=100.0)
    lin = CartesianLin(p0, r0, p0 + [0.0, 0.3, 0.0], r0, fast)
    limits = JointLimits.from_model(model, velocity_rel=0.2)
    planned = plan_cartesian_motion(lin, model, Q_HOME, limits)
    assert planned.time_scale > 1.0 and planned.duration > lin.duration
    _, _, qd, _ = sample_joint(planned)
    peak = (np.abs(qd) / limits.v_max).max()
    assert 0.95 < peak <= 1.0  # the limit is reached (minus the margin), never exceeded


@pytest.mark.parametrize("model", MODELS)
def test_planner_refuses_paths_out_of_reach_or_off_the_start(model):
    p0, r0 = model.tcp_pose(Q_HOME)
    limits = JointLimits.from_model(model)
    far = CartesianLin(p0, r0, p0 + [1.5, 0, 0], r0, CART)
    with pytest.raises(UnreachableTarget):
        plan_cartesian_motion(far, model, Q_HOME, limits)
    elsewhere = CartesianLin(p0 + [0.01, 0, 0], r0, p0, r0, CART)
    with pytest.raises(InvalidMotionParameter, match="does not start"):
        plan_cartesian_motion(elsewhere, model, Q_HOME, limits)


@pytest.mark.parametrize("model", MODELS)
def test_a_path_step_is_refused_when_out_of_reach_beyond_a_joint_limit_or_a_jump(model):
    """solve_step, the rule of every sample of solve_path (LIN and CIRC plans, Cartesian servo
    targets): the joints for the pose, near the previous ones, within the limits."""
    p0, r0 = model.tcp_pose(Q_HOME)
    q = solve_step(model, p0 + [0.01, 0.0, 0.0], r0, Q_HOME)
    assert np.allclose(model.tcp_pose(q)[0], p0 + [0.01, 0.0, 0.0], atol=1e-6)
    assert np.abs(q - Q_HOME).max() < 0.05
    with pytest.raises(UnreachableTarget, match="no IK solution at the end"):
        solve_step(model, p0 + [1.5, 0.0, 0.0], r0, Q_HOME, where="at the end")
    with pytest.raises(UnreachableTarget, match="jumps"):     # a small step that needs a large turn
        solve_step(model, p0, abc_to_matrix([0.5, 0.0, 0.0]) @ r0, Q_HOME, max_step_jump=0.1)
    # The same line, sampled finer or coarser: every sample obeys the rule; the ends are exact.
    line = CartesianLin(p0, r0, p0 + [0.0, 0.2, 0.0], r0, CART)
    for step in (0.005, 0.02):
        u, knots = solve_path(line, model, Q_HOME, step_length=step)
        assert len(u) == round(0.2 / step) + 1 and u[-1] == 1.0
        assert np.allclose(model.tcp_pose(knots[-1])[0], p0 + [0.0, 0.2, 0.0], atol=1e-6)


@pytest.mark.parametrize("model", MODELS)
def test_planned_circ_in_joint_space(model):
    p0, r0 = model.tcp_pose(Q_HOME)
    circ = CartesianCirc(p0, r0, p0 + [0.05, 0.1, 0.0], p0 + [0.0, 0.2, 0.0], CART)
    planned = plan_cartesian_motion(circ, model, Q_HOME, JointLimits.from_model(model))
    for t in np.linspace(0, planned.duration, 23):
        p, r = model.tcp_pose(planned.sample(t).q)
        assert abs(np.linalg.norm(p - circ.center) - circ.radius) < 1e-7
        assert np.abs(r - r0).max() < 1e-7
    assert np.allclose(model.tcp_pose(planned.sample(planned.duration).q)[0], circ.goal_position,
                       atol=1e-12)


def test_tracker_converts_a_cartesian_servo_to_joint_references():
    # The tracker runs on the model's compiled chain (it tracks inside the compiled servo loop),
    # so it takes the real model, not the DH stand-in.
    from cabinet_emulator.model import RobotModel
    model = RobotModel("iiwa14")
    p0, r0 = model.tcp_pose(Q_HOME)
    servo = CartesianServo(p0, r0, CartesianLimits(0.2, 1.0, 10.0))
    tracker = CartesianToJoint(model, JointReference.at_rest(Q_HOME))
    servo.set_target(p0 + [0.05, -0.05, 0.03], abc_to_matrix([0.2, 0, 0]) @ r0)
    previous = tracker.reference
    for _ in range(800):
        ref = tracker.track(servo.step(DT), DT)
        # q̇ from J⁺·twist is consistent with the IK positions to the order of one tick.
        assert np.abs((ref.q - previous.q) / DT - 0.5 * (ref.qd + previous.qd)).max() < 1e-3
        previous = ref
    assert servo.at_goal
    p, _ = model.tcp_pose(tracker.reference.q)
    assert np.allclose(p, p0 + [0.05, -0.05, 0.03], atol=1e-10)
    with pytest.raises(UnreachableTarget):
        tracker.track(CartesianReference(np.array([3.0, 0, 0]), r0, np.zeros(3), np.zeros(3)), DT)


def test_a_step_exactly_on_a_profile_boundary_is_still_planned():
    """Ruckig 0.19 fails on a 2 mm step from rest at a = 10 m/s², j = 1000 m/s³ (2a³/j² = 2 mm:
    exactly between two profile shapes); the overlay study hit it. The servo must still plan it."""
    p0 = np.array([0.55319091796875, 0.2693441162109375, 0.3497145690917969])
    servo = CartesianServo(p0, np.eye(3), CartesianLimits(1.0, 10.0, 1000.0))
    target = np.array([0.557681640625, 0.2740759887695313, 0.3517145690917969])
    servo.set_target(target, np.eye(3))
    reference = servo.step(1.0)
    assert servo.at_goal and np.allclose(reference.position, target, atol=1e-12)
