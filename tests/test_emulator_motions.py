"""The emulator's motions, end to end: LibIiwa over loopback TCP, the simulated arm traced tick by tick.

Commands go through the real client (raw frames only where the client refuses to send them); the
plant is read directly from the emulator between manual-clock ticks (`record`). Every trace is also
checked against the arm's joint range and torque limits (no motor torque ever clipped).

Tolerances and their reasons:
* targets: joints within 1e-3 rad and the TCP within 1 mm after settling. The position controller
  tracks a full-speed PTP to ~1e-4 rad (measured and printed below) and converges to < 1e-6 rad at
  rest, so these bounds are loose on purpose.
* paths (LIN line, CIRC arc, auxiliary point): 1 mm. The planned path is exact to ~1e-10 m
  (IK knots every 5 mm, cubic Hermite spline); what remains is the tracking error, ~1e-4 rad on a
  ~1 m arm, i.e. ~0.1 mm.
* speed limits: +1 % of the limit. The reference respects the limit exactly (Ruckig, to rounding);
  the plant's velocity differs from the reference's by the controller's velocity error.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from libiiwa import CommandRejected, ControlInterface, Error, ExecutionType, MotionType
from libiiwa.transforms import abc_to_matrix, matrix_to_abc, matrix_to_quaternion

from emulator_fixtures import (  # noqa: F401  (fixtures are used by name)
    DT, WAIT, RawPeer, emulator, iiwa, make_emulator, raw, record, rotation_angle, run_until_idle,
    wait_for_session_end,
)

pytestmark = pytest.mark.timeout(120)

N = math.nan
NAN3 = [N, N, N]
JOINT_TOL = 1e-3      # rad
TCP_TOL = 1e-3        # m
ANGLE_TOL = 1e-3      # rad
PATH_TOL = 1e-3       # m

# A full-speed PTP that moves every joint (J1 and J7 long enough to cruise at their maximum).
FAR = np.array([1.5, -0.5, 1.0, 0.8, 1.2, -0.9, 2.0])


def home(emulator) -> np.ndarray:
    return emulator.cabinet.home.copy()


def tcp(emulator):
    """The simulated TCP pose (m, rotation matrix), from the plant's joint positions."""
    with emulator.cabinet.lock:
        return emulator.model.tcp_pose(emulator.world.q)


def settle(emulator, iiwa, extra: float = 0.2) -> float:
    """Run the motion to its end, then ``extra`` s more; the simulated time the motion took."""
    took = run_until_idle(emulator, iiwa.state)
    emulator.advance(extra)
    return took


def rotation_vector(rotation) -> np.ndarray:
    x, y, z, w = matrix_to_quaternion(rotation)
    s = math.sqrt(x * x + y * y + z * z)
    return np.zeros(3) if s < 1e-15 else (2.0 * math.atan2(s, w) / s) * np.array([x, y, z])


def rotation_of(vector) -> np.ndarray:
    angle = np.linalg.norm(vector)
    if angle < 1e-15:
        return np.eye(3)
    k = np.asarray(vector) / angle
    skew = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + math.sin(angle) * skew + (1 - math.cos(angle)) * skew @ skew


def distance_to_polyline(point, points) -> float:
    """Shortest distance from ``point`` to the polyline through ``points`` (so the spacing of the
    samples, up to 1 mm per tick at 1 m/s, does not count as a miss)."""
    a, b = points[:-1], points[1:]
    ab = b - a
    t = np.clip(np.einsum("ij,ij->i", point - a, ab) / np.maximum(np.einsum("ij,ij->i", ab, ab), 1e-30), 0, 1)
    return float(np.linalg.norm(a + t[:, None] * ab - point, axis=1).min())


# ------------------------------------------------------------------------------------------ PTP

def test_full_speed_ptp_reaches_its_target_and_tracks_closely(emulator, iiwa):
    target = home(emulator) + FAR
    assert iiwa.command_joint_position(target)
    trace = record(emulator, 3.0, until_idle=True)
    assert not trace.active[-1]
    trace.assert_within_limits(emulator.model)
    error = trace.tracking_error.max()
    lagged = np.abs(trace.ref_q - trace.q[1:]).max()
    print(f"\nfull-speed PTP ({trace.time[-1] - trace.time[0]:.3f} s): max |q_ref - q| = {error:.2e} rad "
          f"(same instant); {lagged:.2e} rad comparing arm.reference with the post-tick q (1 tick lag)")
    assert error < 5e-4
    peak_speed = (np.abs(trace.qd) / emulator.model.v_max).max()
    assert 0.99 < peak_speed < 1.01                       # J1 cruises at its maximum velocity
    emulator.advance(0.2)
    state = iiwa.state()
    assert np.abs(state.joint_position - target).max() < JOINT_TOL
    assert not state.has_active_motion and state.last_error == Error.NO_ERROR


def test_ptp_to_a_cartesian_pose_reaches_it(emulator, iiwa):
    goal_q = home(emulator) + [0.4, 0.2, -0.3, 0.3, 0.2, -0.3, 0.5]
    with emulator.cabinet.lock:
        goal_p, goal_r = emulator.model.tcp_pose(goal_q)
    assert iiwa.command_cartesian_pose(goal_p, matrix_to_abc(goal_r))
    trace = record(emulator, 3.0, until_idle=True)
    trace.assert_within_limits(emulator.model)
    emulator.advance(0.2)
    state = iiwa.state()
    assert np.linalg.norm(state.tcp_position - goal_p) < TCP_TOL
    assert rotation_angle(state.tcp_orientation, goal_r) < ANGLE_TOL
    p, r = tcp(emulator)
    assert np.linalg.norm(p - goal_p) < TCP_TOL and rotation_angle(r, goal_r) < ANGLE_TOL


def test_nan_keeps_those_joints(emulator, iiwa):
    before = iiwa.state().joint_position.copy()
    target = [N, before[1] + 0.3, N, before[3] - 0.2, N, N, 0.4]
    assert iiwa.command_joint_position(target)
    settle(emulator, iiwa)
    after = iiwa.state().joint_position
    kept = [0, 2, 4, 5]
    assert np.abs(after[kept] - before[kept]).max() < JOINT_TOL
    assert np.abs(after[[1, 3, 6]] - np.array(target)[[1, 3, 6]]).max() < JOINT_TOL


def test_nan_keeps_those_cartesian_components(emulator, iiwa):
    start = iiwa.state()
    x = start.tcp_position[0] - 0.06
    assert iiwa.command_cartesian_pose([x, N, N], NAN3)
    settle(emulator, iiwa)
    end = iiwa.state()
    assert end.tcp_position[0] == pytest.approx(x, abs=TCP_TOL)
    assert np.abs(end.tcp_position[1:] - start.tcp_position[1:]).max() < TCP_TOL
    assert rotation_angle(end.tcp_orientation, start.tcp_orientation) < ANGLE_TOL
    # Orientation alone: C turns, position and A, B stay.
    c = end.tcp_orientation[2] + 0.2
    assert iiwa.command_cartesian_pose(NAN3, [N, N, c])
    settle(emulator, iiwa)
    last = iiwa.state()
    assert np.linalg.norm(last.tcp_position - end.tcp_position) < TCP_TOL
    assert rotation_angle(last.tcp_orientation, [*end.tcp_orientation[:2], c]) < ANGLE_TOL


def assert_nothing_moves(emulator, peer, before_q):
    emulator.advance(0.3)
    state = peer.poll()
    assert not state.has_active_motion
    assert np.abs(state.joint_position - before_q).max() < 1e-6


@pytest.mark.parametrize("joint, value", [(0, 2.97), (1, -2.1), (3, 2.1), (6, -3.06), (6, math.inf),
                                          (2, -math.inf)])
def test_joint_targets_outside_the_limits_are_refused_and_nothing_moves(emulator, raw, joint, value):
    before = raw.poll().joint_position.copy()
    target = before.copy()
    target[joint] = value
    target[0] += 0.3                                   # a valid change elsewhere must not happen either
    state = raw.send(102, *target)
    assert not state.command_status and state.last_error == Error.VALUE_ERROR
    assert_nothing_moves(emulator, raw, before)


@pytest.mark.parametrize("double", [False, True], ids=["float32", "float64"])
@pytest.mark.parametrize("joint, sign", [(6, 1.0), (6, -1.0), (3, -1.0), (5, 1.0)])
def test_joint_targets_at_a_limit_rounded_to_float32_are_taken_as_the_limit(make_emulator, joint, sign, double):
    """The original client builds float32 values in either precision: float32 of radians(175)
    lies 1.05e-7 rad beyond ±175°, of radians(120) 5.8e-8 beyond ±120°. Accepted, as the limit;
    the arm ends exactly there, never beyond."""
    emulator = make_emulator(scene="none", double_precision=double)
    peer = RawPeer(emulator.address, double)
    try:
        limit = (emulator.model.q_max if sign > 0 else emulator.model.q_min)[joint]
        target = home(emulator)
        target[joint] = float(np.float32(limit))
        assert abs(target[joint]) > abs(limit)                      # beyond it, by rounding only
        state = peer.send(102, *target)
        assert state.command_status, emulator.cabinet.last_refusal
        assert state.last_error == Error.NO_ERROR
        trace = record(emulator, 6.0, until_idle=True)
        trace.assert_within_limits(emulator.model)
        emulator.advance(0.3)
        assert emulator.world.q[joint] == pytest.approx(limit, abs=1e-6)
        beyond = target.copy()
        beyond[joint] = limit + sign * 1e-6                         # ~10 float32 steps: a real excess
        state = peer.send(102, *beyond)
        assert not state.command_status and state.last_error == Error.VALUE_ERROR
    finally:
        peer.close()


def test_ptp_at_reduced_velocity_stays_below_it(emulator, iiwa):
    assert iiwa.set_desired_joint_velocity_rel(0.3)
    assert iiwa.command_joint_position(home(emulator) + FAR)
    trace = record(emulator, 8.0, until_idle=True)
    assert not trace.active[-1]
    trace.assert_within_limits(emulator.model)
    # The wire carries float32(0.3) = 0.30000001192…, which is the factor the cabinet plans with.
    velocity_rel = emulator.cabinet.settings.joint_velocity_rel
    assert velocity_rel == pytest.approx(0.3, rel=1e-7)
    bound = velocity_rel * emulator.model.v_max
    ratio = np.abs(trace.qd).max(axis=0) / bound
    assert ratio.max() < 1.01 and ratio.max() > 0.98                  # the limit is used, not exceeded
    assert (np.abs(trace.ref_qd) <= bound * (1 + 1e-9)).all()


# ------------------------------------------------------------------------------------------ LIN

def lin_trace(emulator, iiwa, goal_p, goal_r, seconds=5.0):
    assert iiwa.command_cartesian_pose(goal_p, matrix_to_abc(goal_r))
    trace = record(emulator, seconds, until_idle=True)
    assert not trace.active[-1], "LIN did not end"
    trace.assert_within_limits(emulator.model)
    return trace


def assert_straight_with_interpolated_orientation(positions, rotations, p0, r0, goal_p, goal_r):
    """Sampled TCP poses on the line p0 → goal_p, each turned by the slerp share of its position."""
    line = goal_p - p0
    length = np.linalg.norm(line)
    along = (positions - p0) @ line / length**2                          # path parameter of each sample
    off_line = np.linalg.norm((positions - p0) - along[:, None] * line, axis=1)
    turn = rotation_vector(r0.T @ goal_r)
    # Orientation error against the slerp at the same path parameter: position and orientation
    # follow one profile, so a sample a fraction s along the line has turned s of the rotation.
    orientation_error = max(rotation_angle(r, r0 @ rotation_of(np.clip(s, 0, 1) * turn))
                            for s, r in zip(along, rotations))
    assert off_line.max() < PATH_TOL
    assert orientation_error < 2e-3
    assert along.min() > -1e-3 and along.max() < 1 + 1e-3               # no overshoot of the ends
    return off_line.max(), orientation_error


def test_lin_is_straight_and_interpolates_the_orientation(emulator, iiwa):
    assert iiwa.set_motion_type(MotionType.LIN)
    p0, r0 = tcp(emulator)
    goal_p = p0 + [0.10, -0.15, 0.08]
    goal_r = rotation_of([0.1, -0.25, 0.2]) @ r0
    trace = lin_trace(emulator, iiwa, goal_p, goal_r)
    deviation, orientation = assert_straight_with_interpolated_orientation(
        trace.tcp_position, trace.tcp_rotation, p0, r0, goal_p, goal_r)
    print(f"\nLIN 200 mm + 0.33 rad ({trace.time[-1] - trace.time[0]:.3f} s): max distance from the line "
          f"{deviation * 1e3:.4f} mm, max orientation error {orientation:.2e} rad, peak TCP speed "
          f"{trace.tcp_speed().max():.3f} m/s")
    assert trace.tcp_speed().max() < 1.0 * 1.01                        # 204's default 1000 mm/s
    emulator.advance(0.2)
    state = iiwa.state()
    assert np.linalg.norm(state.tcp_position - goal_p) < TCP_TOL
    assert rotation_angle(state.tcp_orientation, goal_r) < ANGLE_TOL


def test_lin_tcp_speed_stays_below_the_cartesian_velocity(emulator, iiwa):
    assert iiwa.set_motion_type(MotionType.LIN)
    assert iiwa.set_desired_cartesian_velocity(0.25)
    assert iiwa.set_desired_cartesian_acceleration(5.0) and iiwa.set_desired_cartesian_jerk(50.0)
    p0, r0 = tcp(emulator)
    trace = lin_trace(emulator, iiwa, p0 + [-0.1, 0.2, 0.0], r0)
    speed = trace.tcp_speed()
    assert speed.max() < 0.25 * 1.01
    assert speed.max() > 0.25 * 0.98                                   # cruising at the limit


def test_lin_rel_offsets_in_the_base_frame_nan_means_no_offset(emulator, iiwa):
    assert iiwa.set_motion_type(MotionType.LIN_REL)
    p0, r0 = tcp(emulator)
    assert iiwa.command_cartesian_pose([0.05, N, -0.03], [N, N, 0.2])
    trace = record(emulator, 3.0, until_idle=True)
    trace.assert_within_limits(emulator.model)
    # R_goal = Rz(A)·Ry(B)·Rx(C)·R_now with A = B = 0: a turn of 0.2 rad about the BASE x axis.
    goal_p, goal_r = p0 + [0.05, 0.0, -0.03], abc_to_matrix([0, 0, 0.2]) @ r0
    assert_straight_with_interpolated_orientation(trace.tcp_position, trace.tcp_rotation, p0, r0,
                                                      goal_p, goal_r)
    emulator.advance(0.2)
    p, r = tcp(emulator)
    assert np.linalg.norm(p - goal_p) < TCP_TOL and rotation_angle(r, goal_r) < ANGLE_TOL
    # A second LIN_REL starts from where the first ended; all NaN is no motion at all.
    assert iiwa.command_cartesian_pose([N, 0.04, N], NAN3)
    settle(emulator, iiwa)
    p2, r2 = tcp(emulator)
    assert np.linalg.norm(p2 - (p + [0, 0.04, 0])) < TCP_TOL and rotation_angle(r2, r) < ANGLE_TOL
    assert iiwa.command_cartesian_pose(NAN3, NAN3)
    settle(emulator, iiwa)
    p3, r3 = tcp(emulator)
    assert np.linalg.norm(p3 - p2) < 1e-5 and rotation_angle(r3, r2) < 1e-5


def test_lin_issued_while_moving_brakes_first_then_goes_straight(emulator, iiwa):
    assert iiwa.set_motion_type(MotionType.LIN)            # 102 is a PTP under any motion type
    assert iiwa.command_joint_position(home(emulator) + [0.8, 0, 0, 0, 0, 0, 0])
    emulator.advance(0.3)
    assert np.abs(iiwa.state().joint_velocity).max() > 0.5
    p_now, r_now = tcp(emulator)
    goal_p = p_now + [-0.05, 0.0, 0.10]
    trace = lin_trace(emulator, iiwa, goal_p, r_now)
    # The reference comes to rest (the brake) before the line starts; from there it is straight.
    reference_speed = np.abs(trace.ref_qd).max(axis=1)
    seam = int(np.argmin(reference_speed[:-10]))
    assert reference_speed[seam] < 1e-4 and 0 < seam
    assert np.abs(trace.qd[seam + 1]).max() < 0.01                      # the plant is at rest too
    p_seam, r_seam = trace.tcp_position[seam + 1], trace.tcp_rotation[seam + 1]
    assert_straight_with_interpolated_orientation(
        trace.tcp_position[seam + 1:], trace.tcp_rotation[seam + 1:], p_seam, r_seam, goal_p, r_now)
    emulator.advance(0.2)
    assert np.linalg.norm(tcp(emulator)[0] - goal_p) < TCP_TOL


# ----------------------------------------------------------------------------------------- CIRC

def circ_points(p0):
    """A half circle of radius 80 mm in a vertical plane: up through the auxiliary point and down
    again to the end point 160 mm further along y."""
    return p0 + [0.0, 0.08, 0.08], p0 + [0.0, 0.16, 0.0]


def test_circ_passes_the_auxiliary_point_and_ends_at_the_end_point(emulator, iiwa):
    p0, r0 = tcp(emulator)
    auxiliary, end = circ_points(p0)
    assert iiwa.command_circular_motion(auxiliary, end)
    trace = record(emulator, 5.0, until_idle=True)
    assert not trace.active[-1]
    trace.assert_within_limits(emulator.model)
    miss = distance_to_polyline(auxiliary, trace.tcp_position)
    center = p0 + [0.0, 0.08, 0.0]
    radial = np.abs(np.linalg.norm(trace.tcp_position - center, axis=1) - 0.08).max()
    out_of_plane = np.abs(trace.tcp_position[:, 0] - p0[0]).max()
    turned = max(rotation_angle(r, r0) for r in trace.tcp_rotation)
    print(f"\nCIRC r = 80 mm ({trace.time[-1] - trace.time[0]:.3f} s): auxiliary point missed by "
          f"{miss * 1e3:.4f} mm, max radial error {radial * 1e3:.4f} mm, out of plane "
          f"{out_of_plane * 1e3:.4f} mm, orientation drift {turned:.2e} rad")
    assert miss < PATH_TOL and radial < PATH_TOL and out_of_plane < PATH_TOL
    assert turned < ANGLE_TOL
    assert trace.tcp_speed().max() < 1.0 * 1.01
    emulator.advance(0.2)
    state = iiwa.state()
    assert np.linalg.norm(state.tcp_position - end) < TCP_TOL
    assert rotation_angle(state.tcp_orientation, r0) < ANGLE_TOL


def test_circ_ignores_the_motion_type(emulator, iiwa):
    assert iiwa.set_motion_type(MotionType.LIN_REL)
    p0, _ = tcp(emulator)
    auxiliary, end = circ_points(p0)
    assert iiwa.command_circular_motion(auxiliary, end)
    settle(emulator, iiwa)
    assert np.linalg.norm(tcp(emulator)[0] - end) < TCP_TOL


@pytest.mark.parametrize("case", ["collinear", "auxiliary at start", "end at start", "same points",
                                  "nan auxiliary", "nan end", "unreachable end"])
def test_degenerate_or_invalid_circ_is_refused_with_11(emulator, raw, case):
    before = raw.poll()
    p0 = before.tcp_position
    d = np.array([0.0, 0.05, 0.02])
    auxiliary, end = {
        "collinear": (p0 + d, p0 + 2 * d),
        "auxiliary at start": (p0, p0 + d),
        "end at start": (p0 + d, p0),
        "same points": (p0 + d, p0 + d),
        "nan auxiliary": (p0 + [N, 0, 0], p0 + d),
        "nan end": (p0 + d, p0 + [0, 0, N]),
        "unreachable end": (p0 + [0.5, 0.5, 0.5], p0 + [1.2, 0.0, 0.0]),
    }[case]
    state = raw.send(104, *(np.asarray(auxiliary) * 1000), *(np.asarray(end) * 1000))
    assert not state.command_status and state.last_error == Error.VALUE_ERROR
    assert_nothing_moves(emulator, raw, before.joint_position)


@pytest.mark.parametrize("motion_type", [MotionType.PTP, MotionType.LIN])
@pytest.mark.parametrize("goal_mm", [[2000, 0, 500], [0, 0, 1400], [400, 0, -700]])
def test_unreachable_cartesian_target_is_refused_with_11_and_nothing_moves(emulator, raw, motion_type,
                                                                           goal_mm):
    assert raw.send(303, int(motion_type)).command_status
    before = raw.poll()
    state = raw.send(103, *goal_mm, *before.tcp_orientation)
    assert not state.command_status and state.last_error == Error.VALUE_ERROR
    assert_nothing_moves(emulator, raw, before.joint_position)


def test_lin_whose_straight_path_leaves_the_workspace_is_refused(emulator, raw):
    """Both ends reachable, the line between them not: it passes through the base column."""
    assert raw.send(303, 22).command_status
    before = raw.poll()
    p0 = before.tcp_position * 1000
    goal = [-p0[0], p0[1], p0[2]]                     # mirrored through the base's z axis
    state = raw.send(103, *goal, N, N, N)
    assert not state.command_status and state.last_error == Error.VALUE_ERROR
    assert_nothing_moves(emulator, raw, before.joint_position)


@pytest.mark.parametrize("motion_type, goal", [(MotionType.PTP, "beyond reach"), (MotionType.LIN, "beyond reach"),
                                               (MotionType.LIN, "line through the base")],
                         ids=["joint servo", "Cartesian servo", "Cartesian servo, line through the base"])
def test_unreachable_servo_target_is_refused_up_front_with_11(emulator, raw, motion_type, goal):
    """The same rule as a standard motion: the first target of a servo, and a later one while it
    moves, is refused at once (no servo motion behind a refused first target; a running one goes
    on to its previous target), instead of leaving the line and ending in a safety stop."""
    assert raw.send(302, 32).command_status and raw.send(303, int(motion_type)).command_status
    before = raw.poll()
    p0 = before.tcp_position * 1000
    unreachable = [1500, 0, 500] if goal == "beyond reach" else [-p0[0], p0[1], p0[2]]   # mirrored
    state = raw.send(103, *unreachable, *before.tcp_orientation)
    assert not state.command_status and state.last_error == Error.VALUE_ERROR, emulator.cabinet.last_refusal
    assert not state.has_active_motion
    assert_nothing_moves(emulator, raw, before.joint_position)
    # A running servo: a reachable target, then an unreachable one while moving there.
    reachable = p0 + [0.0, 60.0, 0.0]
    assert raw.send(103, *reachable, *before.tcp_orientation).command_status
    emulator.advance(0.1)
    state = raw.send(103, *unreachable, *before.tcp_orientation)
    assert not state.command_status and state.last_error == Error.VALUE_ERROR
    emulator.advance(3.0)
    state = raw.poll()
    assert state.has_active_motion and state.last_error == Error.VALUE_ERROR   # no −14: nothing failed
    assert np.linalg.norm(state.tcp_position * 1000 - reachable) < 1.0
    assert rotation_angle(state.tcp_orientation, before.tcp_orientation) < ANGLE_TOL


# ------------------------------------------------------------------------ synchronous, asynchronous

def test_synchronous_motion_answers_when_it_has_ended(emulator, iiwa):
    assert iiwa.set_execution_type(ExecutionType.SYNCHRONOUS)
    target = home(emulator) + [0.6, 0.2, 0, -0.3, 0, 0.2, 0.5]
    t0 = emulator.world.time
    assert iiwa.command_joint_position(target)
    state = iiwa.state(refresh=False)                   # the reply to the motion command itself
    took = emulator.world.time - t0
    assert not state.has_active_motion
    assert np.abs(state.joint_position - target).max() < JOINT_TOL
    assert took > 0.4                                   # the reply waited for the simulated motion
    # LIN and CIRC too.
    assert iiwa.set_motion_type(MotionType.LIN)
    p0, r0 = tcp(emulator)
    assert iiwa.command_cartesian_pose(p0 + [0, 0.05, 0.05], matrix_to_abc(r0))
    state = iiwa.state(refresh=False)
    assert not state.has_active_motion
    assert np.linalg.norm(state.tcp_position - (p0 + [0, 0.05, 0.05])) < TCP_TOL
    p1, _ = tcp(emulator)
    auxiliary, end = circ_points(p1)
    assert iiwa.command_circular_motion(auxiliary, end)
    state = iiwa.state(refresh=False)
    assert not state.has_active_motion and np.linalg.norm(state.tcp_position - end) < TCP_TOL
    # A refused synchronous motion answers at once.
    t1 = emulator.world.time
    with pytest.raises(CommandRejected) as refused:
        iiwa.command_cartesian_pose([2.0, 0, 0.5])
    assert refused.value.error == Error.VALUE_ERROR and emulator.world.time == t1


def test_asynchronous_motion_answers_at_once(emulator, iiwa):
    t0 = emulator.world.time
    start = iiwa.state().joint_position.copy()
    assert iiwa.command_joint_position(home(emulator) + [0.5, 0, 0, 0, 0, 0, 0])
    state = iiwa.state(refresh=False)
    assert state.has_active_motion
    assert emulator.world.time == t0                    # manual clock: nothing ran yet
    assert np.array_equal(state.joint_position, start)
    took = settle(emulator, iiwa)
    assert 0.4 < took < 1.0


def test_a_second_async_motion_replaces_the_first_smoothly(emulator, iiwa):
    first = home(emulator) + [1.5, 0, 0.8, 0, 0, 0, 0]
    second = home(emulator) + [-0.5, 0.3, -0.4, 0.3, 0, -0.2, 0.6]
    assert iiwa.command_joint_position(first)

    def replace(k):
        if k == 350:                                     # mid-motion, J1 near full speed
            assert iiwa.command_joint_position(second)

    trace = record(emulator, 5.0, between=replace, until_idle=True)
    assert not trace.active[-1]
    trace.assert_within_limits(emulator.model)
    model = emulator.model
    # The reference's velocity changes by at most a_max·dt per tick (continuous, no jump) …
    assert (np.abs(np.diff(trace.ref_qd, axis=0)) <= model.a_max * DT * (1 + 1e-6)).all()
    # … and so does the plant's, up to the controller's acceleration error (measured ≲ 2 %).
    plant_accel = np.abs(np.diff(trace.qd, axis=0)).max(axis=0) / DT
    print(f"\nreplacing a PTP: peak plant acceleration / a_max = {(plant_accel / model.a_max).max():.4f}, "
          f"peak |torque| / tau_max = {(np.abs(trace.torque) / model.tau_max).max():.3f}")
    assert (plant_accel <= model.a_max * 1.05).all(), plant_accel / model.a_max
    assert np.abs(trace.qd[350, 0]) > 1.0                 # it really was moving fast when replaced
    emulator.advance(0.2)
    assert np.abs(iiwa.state().joint_position - second).max() < JOINT_TOL


# ---------------------------------------------------------------------------------------- stop

def test_stop_during_a_fast_ptp_brakes_within_the_acceleration_limits(emulator, iiwa):
    assert iiwa.command_joint_position(home(emulator) + FAR)
    stop_at = 400

    def stop(k):
        if k == stop_at:
            assert iiwa.command_stop()

    trace = record(emulator, 3.0, between=stop, until_idle=True)
    trace.assert_within_limits(emulator.model)
    model = emulator.model
    braking = slice(stop_at, None)
    assert np.abs(trace.qd[stop_at]).max() > 1.0
    assert (np.abs(trace.ref_qdd[braking]) <= model.a_max * (1 + 1e-9)).all()
    plant_accel = np.abs(np.diff(trace.qd[stop_at:], axis=0)).max(axis=0) / DT
    assert (plant_accel <= model.a_max * 1.05).all(), plant_accel / model.a_max
    brake_time = trace.time[-1] - trace.time[stop_at]
    print(f"\nstop at {trace.qd[stop_at, 0]:.3f} rad/s: standstill after {brake_time:.3f} s, peak plant "
          f"acceleration / a_max = {(plant_accel / model.a_max).max():.4f}")
    # From 1.48 rad/s at 8.57 rad/s² with the 0.1 s jerk ramps: ≈ 0.17 + 0.1 s.
    assert brake_time < 0.4
    emulator.advance(0.05)
    state = iiwa.state()
    assert np.abs(state.joint_velocity).max() < 1e-3 and not state.has_active_motion
    assert np.abs(state.joint_position - (home(emulator) + FAR)).max() > 0.5


# ---------------------------------------------------------------------------------------- servo

def test_joint_servo_follows_streamed_targets_without_stopping(emulator, iiwa):
    assert iiwa.set_control_interface(ControlInterface.SERVO)
    q0 = iiwa.state().joint_position.copy()
    speed = 0.5                                          # rad/s of the streamed J1 target
    velocities = []
    for k in range(50):                                  # a new target every 20 ms, 40 ms ahead
        target = q0.copy()
        target[0] += speed * (k * 0.02 + 0.04)
        assert iiwa.command_joint_position(target)
        state = iiwa.state(refresh=False)
        assert state.has_active_motion
        trace = record(emulator, 0.02)
        trace.assert_within_limits(emulator.model)
        velocities.append(trace.qd[1:, 0])
    velocities = np.concatenate(velocities)
    settled = velocities[200:]                           # after the first 0.2 s of speeding up
    print(f"\njoint servo streaming at {speed} rad/s: J1 velocity {settled.min():.3f} … "
          f"{settled.max():.3f} rad/s")
    assert settled.min() > 0.3                            # never ~0 between targets
    assert np.mean(settled[-300:]) == pytest.approx(speed, rel=0.05)
    # It holds the last target, still active, until 101.
    emulator.advance(2.0)
    state = iiwa.state()
    assert state.has_active_motion
    assert state.joint_position[0] == pytest.approx(q0[0] + speed * (49 * 0.02 + 0.04), abs=JOINT_TOL)
    assert iiwa.command_stop()
    settle(emulator, iiwa)
    assert not iiwa.state().has_active_motion


@pytest.mark.parametrize("motion_type", [MotionType.PTP, MotionType.LIN],
                         ids=["joint servo", "Cartesian servo"])
def test_streamed_cartesian_targets_retarget_the_servo_without_stopping(emulator, iiwa, motion_type):
    """103 under PTP goes to the joint servo (through IK), under LIN to the Cartesian servo."""
    assert iiwa.set_control_interface(ControlInterface.SERVO)
    assert iiwa.set_motion_type(motion_type)
    # The Cartesian servo copies 204–206 when it is created; 206's default 1 m/s³ would take
    # ~0.6 s to reach the streamed speed.
    assert iiwa.set_desired_cartesian_jerk(20.0)
    p0, r0 = tcp(emulator)
    abc = matrix_to_abc(r0)
    speed = 0.1                                          # m/s of the streamed TCP target along y
    speeds = []
    for k in range(40):                                  # a new target every 20 ms, 40 ms ahead
        assert iiwa.command_cartesian_pose(p0 + [0, speed * (k * 0.02 + 0.04), 0], abc)
        assert iiwa.state(refresh=False).has_active_motion
        trace = record(emulator, 0.02)
        trace.assert_within_limits(emulator.model)
        speeds.append(trace.tcp_speed()[1:])
    settled = np.concatenate(speeds)[200:]
    print(f"\n103 streamed at {speed} m/s ({motion_type.name}): TCP speed {settled.min():.3f} … "
          f"{settled.max():.3f} m/s")
    assert settled.min() > 0.5 * speed                   # never ~0 between targets
    emulator.advance(1.0)
    state = iiwa.state()
    assert state.has_active_motion                       # holding the last target
    assert np.linalg.norm(state.tcp_position - (p0 + [0, speed * (39 * 0.02 + 0.04), 0])) < TCP_TOL
    assert rotation_angle(state.tcp_orientation, r0) < ANGLE_TOL
    assert iiwa.command_stop()
    settle(emulator, iiwa)
    assert not iiwa.state().has_active_motion


def test_servo_copies_its_limits_when_it_is_created(emulator, iiwa):
    assert iiwa.set_control_interface(ControlInterface.SERVO)
    q = iiwa.state().joint_position.copy()
    assert iiwa.command_joint_position(q)                # the servo is created at full speed
    assert iiwa.set_desired_joint_velocity_rel(0.2)      # does not stop, does not reach the servo
    assert iiwa.command_joint_position(q + [1.0, 0, 0, 0, 0, 0, 0])
    fast = record(emulator, 1.5)
    assert np.abs(fast.qd[:, 0]).max() > 0.9 * emulator.model.v_max[0]
    assert iiwa.command_stop()
    settle(emulator, iiwa)
    assert iiwa.command_joint_position(q)                # a new servo, created at 0.2
    slow = record(emulator, 1.5)
    assert np.abs(slow.qd[:, 0]).max() < 0.2 * emulator.model.v_max[0] * 1.01


def test_servo_refuses_synchronous_execution_and_circ_with_16(emulator, iiwa):
    assert iiwa.set_control_interface(ControlInterface.SERVO)
    p0, _ = tcp(emulator)
    auxiliary, end = circ_points(p0)
    with pytest.raises(CommandRejected) as refused:
        iiwa.command_circular_motion(auxiliary, end)
    assert refused.value.error == Error.INVALID_CONFIGURATION_ERROR
    assert iiwa.set_execution_type(ExecutionType.SYNCHRONOUS)
    q = iiwa.state().joint_position
    for command in (lambda: iiwa.command_joint_position(q + 0.1),
                    lambda: iiwa.command_cartesian_pose(p0 + [0, 0.02, 0])):
        assert iiwa.set_desired_joint_velocity_rel(0.5)       # a success in between (sticky code)
        with pytest.raises(CommandRejected) as refused:
            command()
        assert refused.value.error == Error.INVALID_CONFIGURATION_ERROR
    emulator.advance(0.3)
    state = iiwa.state()
    assert not state.has_active_motion and np.abs(state.joint_position - q).max() < 1e-6


# ----------------------------------------------------------------------------------- precisions

@pytest.mark.parametrize("double", [False, True], ids=["float32", "float64"])
def test_reported_joint_positions_are_exact_in_the_wire_precision(make_emulator, double):
    emulator = make_emulator(double_precision=double)
    client = emulator.client(timeout=WAIT)
    assert client.codec.double_precision == double
    target = home(emulator) + [0.3, -0.2, 0.1, 0.4, -0.1, 0.2, 0.3]
    assert client.command_joint_position(target)
    settle(emulator, client)
    emulator.advance(0.0123)                             # somewhere off any round number
    state = client.state()
    with emulator.cabinet.lock:
        q = emulator.world.q
    expected = q if double else q.astype(np.float32).astype(np.float64)
    assert np.array_equal(state.joint_position, expected)
    if not double:
        assert not np.array_equal(state.joint_position, q)   # float32 really did round them
    assert np.abs(state.joint_position - target).max() < JOINT_TOL


# ------------------------------------------------------------------------------------ reconnect

def test_a_client_leaving_mid_motion_stops_the_arm_and_the_next_gets_a_fresh_session(emulator):
    first = emulator.client(timeout=WAIT)
    assert first.set_desired_joint_velocity_rel(0.8)
    assert first.set_motion_type(MotionType.LIN)
    target = home(emulator) + [2.0, 0, 0, 0, 0, 0, 0]
    assert first.command_joint_position(target)
    emulator.advance(0.5)
    with emulator.cabinet.lock:
        q_left, qd_left = emulator.world.q, emulator.world.qd
    assert qd_left[0] > 1.0
    with pytest.raises(CommandRejected):
        first.set_tool(0)                                # no tools: −16, and 400 stops the arm …
    assert first.command_joint_position(target)          # … so move again before leaving
    emulator.advance(0.5)
    with emulator.cabinet.lock:
        q_left, qd_left = emulator.world.q, emulator.world.qd
    assert qd_left[0] > 1.0 and first.state().last_error == Error.INVALID_CONFIGURATION_ERROR
    first.shutdown()
    wait_for_session_end(emulator)
    emulator.advance(1.0)                                # the brake runs on simulated time
    with emulator.cabinet.lock:
        q_stopped = emulator.world.q
    # Stopped by braking, not by finishing: J1 went on by about the braking distance only
    # (v²/2a = 1.19²/(2·8.57) ≈ 0.08 rad, plus the jerk ramps).
    assert 0.0 < q_stopped[0] - q_left[0] < 0.3
    assert abs(q_stopped[0] - target[0]) > 0.5
    second = emulator.client(timeout=WAIT)
    state = second.state()
    assert state.last_error == Error.NO_ERROR
    assert not state.has_active_motion
    assert np.array_equal(state.joint_position, q_stopped.astype(np.float32).astype(np.float64))
    settings = emulator.cabinet.settings
    assert settings.joint_velocity_rel == 1.0 and settings.motion_type == MotionType.PTP
    emulator.advance(0.5)
    assert np.abs(second.state().joint_position - state.joint_position).max() < 1e-6
    assert second.command_joint_position(home(emulator))
    settle(emulator, second)
    assert np.abs(second.state().joint_position - home(emulator)).max() < JOINT_TOL


@pytest.mark.parametrize("scene", ["table", "slot"])
def test_a_warmed_up_cabinet_runs_as_a_fresh_one_to_the_last_digit(scene):
    """The daemon warms its cabinet up before it serves (every kind of motion for a few ticks, so
    that their compiled code is loaded then): afterwards the cabinet is a fresh one, the same
    state frame, settings and time, and a run from there is a fresh cabinet's to the last digit."""
    from cabinet_emulator.cabinet import Cabinet
    from libiiwa.protocol import Command, ControlMode, command_frame

    def run(cabinet):
        frames = [cabinet.handle(command_frame(Command.EMPTY))]
        q = cabinet.world.q.copy()
        for frame in (command_frame(Command.SET_CONTROL_MODE, ControlMode.JOINT_IMPEDANCE),
                      command_frame(Command.JOINT_POSITION, *(q + 0.05)),
                      command_frame(Command.SET_CONTROL_INTERFACE, ControlInterface.SERVO),
                      command_frame(Command.JOINT_POSITION, *(q - 0.02))):
            frames.append(cabinet.handle(frame))
            cabinet.advance(0.2)
        frames.append(cabinet.handle(command_frame(Command.EMPTY)))
        return np.array(frames)

    fresh, warmed = Cabinet(clock="manual", scene=scene), Cabinet(clock="manual", scene=scene)
    before = warmed.handle(command_frame(Command.EMPTY))
    warmed.warm_up()
    assert np.array_equal(warmed.handle(command_frame(Command.EMPTY)), before)
    assert warmed.world.time == 0.0 and repr(warmed.settings) == repr(fresh.settings)
    assert np.array_equal(run(warmed), run(fresh))


def test_the_motion_limits_follow_their_settings_each_time_they_change():
    """The cabinet keeps the joint and Cartesian limits it last made and makes them again only
    when their settings change: a PTP (and a LIN) after each change takes the time its limits give."""
    from cabinet_emulator.cabinet import Cabinet
    from libiiwa.protocol import Command, command_frame

    cabinet = Cabinet(clock="manual")
    home = cabinet.world.q.copy()

    def ptp(q):
        cabinet.handle(command_frame(Command.JOINT_POSITION, *q))
        duration = cabinet.arm.motion_duration
        cabinet.advance(duration + 0.5)
        return duration

    def lin(dx):
        p = cabinet.handle(command_frame(Command.EMPTY))[22:28]
        cabinet.handle(command_frame(Command.SET_MOTION_TYPE, MotionType.LIN))
        cabinet.handle(command_frame(Command.CARTESIAN_POSE, p[0] + dx, *p[1:]))
        duration = cabinet.arm.motion_duration
        cabinet.advance(duration + 0.5)
        cabinet.handle(command_frame(Command.SET_MOTION_TYPE, MotionType.PTP))
        return duration

    full = ptp(home + 0.3)
    cabinet.handle(command_frame(Command.SET_DESIRED_JOINT_VELOCITY_REL, 0.25))
    slow = ptp(home)
    cabinet.handle(command_frame(Command.SET_DESIRED_JOINT_VELOCITY_REL, 1.0))
    assert slow > 1.5 * full and ptp(home + 0.3) == pytest.approx(full, rel=1e-6)   # (from where the last one settled)
    fast_lin = lin(50.0)
    cabinet.handle(command_frame(Command.SET_DESIRED_CARTESIAN_VELOCITY, 20.0))
    slow_lin = lin(-50.0)
    assert slow_lin > 2.0 * fast_lin and slow_lin > 50.0 / 20.0
