"""FollowJointTrajectory through the ROS-free core, against an in-process emulator (manual clock).

The trajectory is followed in time through the servo interface, so every test steps the goal at
the node's default trajectory rate (100 Hz) of simulated time: ``emulator.advance(dt)`` then
``bridge.step_trajectory(now)``, with ``now`` the simulated time since an arbitrary origin.
"""

from __future__ import annotations

import importlib.util
import math
from pathlib import Path

import numpy as np
import pytest

from cabinet_emulator import Emulator
from libiiwa import Command, ControlInterface, ExecutionType, LinkError
from ros_bridge import ErrorCode
from ros_bridge.core import GOAL_ACTIVE
from ros_bridge.messages import time_msg
from ros_bridge.trajectory import MAX_JOINT_ACCELERATION, MAX_JOINT_VELOCITY, STOP
from test_ros_bridge import NAMES, make_bridge, six

pytestmark = pytest.mark.timeout(120)

# The trajectories and the stepping of benchmarks/trajectory_tracking.py, whose figures the README
# gives: the first test below is its 2 s row.
_spec = importlib.util.spec_from_file_location(
    "trajectory_tracking", Path(__file__).resolve().parents[1] / "benchmarks" / "trajectory_tracking.py")
tracking = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(tracking)
Run, goal, moveit_like, point, T0 = tracking.GoalRun, tracking.goal, tracking.moveit_like, tracking.point, tracking.T0

DT = 0.01            # s, 100 Hz (GoalRun's step)


@pytest.fixture
def emulator():
    with Emulator() as emulator:
        yield emulator


@pytest.fixture
def bridge(emulator):
    bridge = make_bridge(emulator)
    bridge.start()
    return bridge


def tol(name, position=0.0, velocity=0.0, acceleration=0.0):
    """control_msgs/JointTolerance."""
    return {"name": name, "position": position, "velocity": velocity, "acceleration": acceleration}


def arm(bridge):
    return bridge.client.state().joint_position


# -- following in time ------------------------------------------------------------------------------

def test_a_two_second_moveit_trajectory_ends_on_time_and_on_its_path(emulator):
    """The figure in ros_bridge/README.md: a 2 s, 7-joint trajectory with positions, velocities and
    accelerations (MoveIt's output) ends within 20 ms (two steps) of its last time_from_start, never
    more than 15 mrad from its interpolated path."""
    bridge = make_bridge(emulator, joint_velocity_rel=1.0, joint_acceleration_rel=1.0)
    bridge.start()
    plan = moveit_like(arm(bridge))
    assert bridge.check_goal(plan, T0).accepted
    run = Run(emulator, bridge, plan)
    assert run.outcome.status == "succeeded" and run.outcome.result == {"error_code": 0, "error_string": ""}
    assert 2.0 <= run.duration <= 2.02
    assert run.deviation < 0.015
    assert arm(bridge) == pytest.approx(plan["trajectory"]["points"][-1]["positions"], abs=1e-3)
    # in time: halfway through, the arm is where the plan is at 1 s, not already further
    halfway = next(s for s in run.steps if s.feedback and s.feedback["desired"]["time_from_start"]["sec"] == 1)
    assert np.abs(halfway.feedback["error"]["positions"]).max() < 0.015


@pytest.mark.parametrize("derivatives, degree", [(0, "linear"), (1, "cubic")])
def test_positions_only_and_position_velocity_trajectories_are_followed_too(emulator, bridge, derivatives, degree):
    plan = moveit_like(arm(bridge), duration=3.0, derivatives=derivatives)
    run = Run(emulator, bridge, plan)
    assert run.outcome.status == "succeeded", run.outcome
    assert 3.0 <= run.duration <= 3.02
    # the linear interpolation's velocity steps at every point (as in JTC) cost some accuracy
    assert run.deviation < {"linear": 0.02, "cubic": 0.01}[degree]


def test_a_slow_plan_runs_as_slowly_as_planned(emulator, bridge):
    """The original ran every point at the robot's speed setting; a slow plan now takes its time."""
    start = arm(bridge)
    end = start + np.array([0.3, 0, 0, 0, 0, 0, 0])
    run = Run(emulator, bridge, goal(NAMES, [point(0, start, np.zeros(7)), point(8.0, end, np.zeros(7))]))
    assert run.outcome.status == "succeeded" and 8.0 <= run.duration <= 8.02
    midway = run.steps[int(4.0 / DT) - 1]
    assert midway.feedback["actual"]["positions"][0] == pytest.approx(start[0] + 0.15, abs=0.01)


def test_a_goal_reorders_its_joints_and_holds_the_ones_it_does_not_name(emulator, bridge):
    start = arm(bridge)
    names = ["iiwa_joint_4", "iiwa_joint_1"]
    end = [start[3] + 0.3, start[0] - 0.4]
    run = Run(emulator, bridge, goal(names, [point(0, start[[3, 0]]), point(2.0, end)]))
    assert run.outcome.status == "succeeded"
    q = arm(bridge)
    assert q[[3, 0]] == pytest.approx(end, abs=1e-3)
    assert q[[1, 2, 4, 5, 6]] == pytest.approx(start[[1, 2, 4, 5, 6]], abs=1e-4)
    assert all(not math.isnan(v) for v in run.targets[0])          # held joints are commanded where they were
    feedback = run.steps[50].feedback
    assert feedback["joint_names"] == names and len(feedback["desired"]["positions"]) == 2


def test_feedback_carries_desired_actual_and_error_in_the_goal_order(emulator, bridge):
    plan = moveit_like(arm(bridge), duration=3.0)
    assert bridge.start_goal(plan, T0).accepted
    for k in range(1, 51):
        emulator.advance(DT)
        step = bridge.step_trajectory(T0 + k * DT)
    state = bridge.client.state(refresh=False)
    fb = step.feedback
    assert fb["header"]["stamp"] == {"sec": 100, "nanosec": 500_000_000}
    assert fb["desired"]["time_from_start"] == {"sec": 0, "nanosec": 500_000_000}
    assert fb["joint_names"] == NAMES
    assert len(fb["desired"]["accelerations"]) == 7
    assert fb["actual"]["positions"] == state.joint_position.tolist()      # no simulated time between
    assert np.array(fb["error"]["positions"]) == pytest.approx(
        np.array(fb["desired"]["positions"]) - np.array(fb["actual"]["positions"]))
    assert bridge.take_feedback(1) == fb and bridge.take_feedback(1) is None


def test_a_future_header_stamp_starts_the_trajectory_then(emulator, bridge):
    start = arm(bridge)
    end = start + np.array([0.0, 0.2, 0, 0, 0, 0, 0])
    run = Run(emulator, bridge, goal(NAMES, [point(0, start), point(1.0, end), point(1.5, end)], stamp=T0 + 0.5))
    assert run.outcome.status == "succeeded"
    assert 2.0 <= run.duration <= 2.02                              # the stamp, then the last point's time
    positions = [s.feedback["actual"]["positions"][1] for s in run.steps if s.feedback]
    assert positions[40] == pytest.approx(start[1], abs=1e-4)       # still waiting at 0.4 s
    assert positions[120] == pytest.approx(start[1] + 0.2 * 0.7, abs=0.01)   # 1.2 s: 0.7 s into the 0.2 rad/s ramp


# -- refused up front or at the start ------------------------------------------------------------------

def test_a_trajectory_faster_than_the_limits_is_rejected_with_the_figures_and_nothing_is_sent(emulator, bridge):
    plan = moveit_like(arm(bridge), duration=1.0)
    bridge.frames.clear()
    decision = bridge.check_goal(plan, T0)
    assert not decision.accepted and decision.error_code == ErrorCode.INVALID_GOAL
    limit = 0.5 * MAX_JOINT_VELOCITY["iiwa14"][0]
    assert f"iiwa_joint_1 reaches 1.1" in decision.error_string and f"limit is {limit:.3f} rad/s" in decision.error_string
    assert bridge.frames.codes == [] and not bridge.follower.active
    assert not bridge.start_goal(plan, T0).accepted                 # the execute callback checks again
    assert bridge.frames.codes == []
    # the relative limits are the trajectories' limits: raising them admits the plan
    assert bridge.call_service("set_desired_joint_velocity_rel", {"data": 1.0}).success
    assert bridge.call_service("set_desired_joint_acceleration_rel", {"data": 1.0}).success
    assert bridge.check_goal(plan, T0).accepted


def test_an_acceleration_beyond_the_limits_is_rejected(bridge):
    start = arm(bridge)
    # 0.05 rad in 0.2 s from rest to rest, cubic: 7.5 rad/s² at the ends, the limit is 0.5 × 8.57
    decision = bridge.check_goal(goal(["iiwa_joint_1"], [point(0, start[:1], [0]), point(0.2, start[:1] + 0.05, [0])]), T0)
    assert not decision.accepted and "acceleration limit is 4.285" in decision.error_string
    assert f"{0.5 * MAX_JOINT_ACCELERATION[0]:.3f}" == "4.285"


@pytest.mark.parametrize("names, points, code, reason", [
    (["iiwa_joint_1", "gripper"], [point(1, [0.1, 0.2])], ErrorCode.INVALID_JOINTS, "unknown joint names ['gripper']"),
    ([], [point(1, [])], ErrorCode.INVALID_JOINTS, "joint_names is empty"),
    (NAMES, [], ErrorCode.INVALID_GOAL, "no points"),
    (NAMES[:2], [point(1, [0.1, 0.2]), point(2, [0.1])], ErrorCode.INVALID_GOAL, "point 1 has 1 positions for 2"),
    (NAMES[:1], [point(1, [0.1], [0]), point(2, [0.1])], ErrorCode.INVALID_GOAL, "at every point or at none"),
    (NAMES[:1], [point(1, [0.1], [], [0])], ErrorCode.INVALID_GOAL, "accelerations but no velocities"),
    (["iiwa_joint_1", "iiwa_joint_1"], [point(1, [0.1, 0.2])], ErrorCode.INVALID_GOAL, "repeated"),
    (["iiwa_joint_2"], [point(1, [math.nan])], ErrorCode.INVALID_GOAL, "non-finite"),
    (["iiwa_joint_2"], [point(1, [2.5])], ErrorCode.INVALID_GOAL, "leaves the joint limits on ['iiwa_joint_2']"),
    (["iiwa_joint_2"], [point(1, [0.5]), point(1, [0.6])], ErrorCode.INVALID_GOAL, "strictly increasing"),
])
def test_invalid_goals_are_rejected_with_standard_codes_and_nothing_is_sent(bridge, names, points, code, reason):
    bridge.frames.clear()
    decision = bridge.check_goal(goal(names, points), T0)
    assert not decision.accepted and decision.error_code == code and reason in decision.error_string
    assert not bridge.follower.active and bridge.step_trajectory(T0).commands == []
    assert bridge.frames.codes == []


def test_malformed_goals_and_tolerances_are_rejected(bridge):
    assert bridge.check_goal({"trajectory": {}}, T0).error_code == ErrorCode.INVALID_GOAL
    one = [point(1, [0.1])]
    decision = bridge.check_goal(goal(["iiwa_joint_1"], one, tolerance=[tol("iiwa_joint_3", 0.1)]), T0)
    assert decision.error_code == ErrorCode.INVALID_JOINTS and "goal_tolerance" in decision.error_string
    decision = bridge.check_goal(goal(["iiwa_joint_1"], one, path=[tol("iiwa_joint_1", acceleration=0.5)]), T0)
    assert decision.error_code == ErrorCode.INVALID_GOAL and "does not report" in decision.error_string
    multi = dict(goal(["iiwa_joint_1"], one), multi_dof_trajectory={"joint_names": ["base"], "points": []})
    assert "multi-DOF" in bridge.check_goal(multi, T0).error_string


def test_a_trajectory_that_ended_before_it_arrived_is_an_old_header_timestamp(bridge):
    decision = bridge.check_goal(goal(["iiwa_joint_1"], [point(1.0, [0.1])], stamp=T0 - 5.0), T0)
    assert decision.error_code == ErrorCode.OLD_HEADER_TIMESTAMP and "ended 4.000 s ago" in decision.error_string


def test_the_goal_callback_checks_only_and_an_unstarted_goal_leaves_the_bridge_free(emulator, bridge):
    before = repr(emulator.cabinet.settings)
    bridge.frames.clear()
    plan = moveit_like(arm(bridge))
    assert bridge.check_goal(plan, T0).accepted
    assert bridge.check_goal(plan, T0).accepted          # rclpy failed to accept the first: nothing leaked
    assert bridge.frames.codes == [] and repr(emulator.cabinet.settings) == before
    assert not bridge.follower.active and bridge.on_joint({"name": [], "position": list(arm(bridge))}) == (True, "")


def test_a_start_away_from_the_arm_or_a_moving_arm_does_not_start(emulator, bridge):
    start = arm(bridge)
    away = goal(NAMES, [point(0, start + 0.05), point(2, start + 0.1)])
    assert bridge.check_goal(away, T0).accepted                     # the goal alone is fine
    decision = bridge.start_goal(away, T0)
    assert not decision.accepted and decision.error_code == ErrorCode.INVALID_GOAL
    assert "starts 0.0500 rad from the arm" in decision.error_string and not bridge.follower.active
    bridge.on_joint({"name": ["iiwa_joint_1"], "position": [start[0] + 0.5]})
    emulator.advance(0.3)
    bridge.frames.clear()
    decision = bridge.start_goal(goal(NAMES, [point(2, start)]), T0)
    assert not decision.accepted and "the arm is moving" in decision.error_string
    assert bridge.frames.codes == []                                # the poll only: nothing stopped it


def test_a_trajectory_stamped_in_the_past_and_under_way_cannot_be_joined_from_rest(bridge):
    plan = moveit_like(arm(bridge), duration=3.0)
    plan["trajectory"]["header"]["stamp"] = time_msg(T0 - 0.5)
    assert bridge.check_goal(plan, T0).accepted                     # it has not ended
    decision = bridge.start_goal(plan, T0)
    assert not decision.accepted and decision.error_code == ErrorCode.INVALID_GOAL
    assert "is 0.500 s under way and 0.0675 rad from the arm on iiwa_joint_1" in decision.error_string


# -- tolerances ---------------------------------------------------------------------------------------

def test_leaving_the_path_tolerance_aborts_and_stops_the_arm(emulator, bridge):
    plan = moveit_like(arm(bridge), duration=3.0)
    plan["path_tolerance"] = [tol("iiwa_joint_5", position=0.001)]
    run = Run(emulator, bridge, plan)
    assert run.outcome.status == "aborted" and run.outcome.error_code == ErrorCode.PATH_TOLERANCE_VIOLATED
    assert "iiwa_joint_5 is 0.00" in run.outcome.error_string and "path tolerance 0.001 rad" in run.outcome.error_string
    assert run.duration < 1.0 and run.steps[-1].commands[-1] == STOP
    emulator.advance(1.0)
    assert not bridge.client.state().has_active_motion


def test_a_velocity_path_tolerance_is_checked_too(emulator, bridge):
    plan = moveit_like(arm(bridge), duration=3.0)
    plan["path_tolerance"] = [tol("iiwa_joint_7", velocity=0.002)]
    run = Run(emulator, bridge, plan)
    assert run.outcome.error_code == ErrorCode.PATH_TOLERANCE_VIOLATED and "rad/s off the planned velocity" in \
        run.outcome.error_string


def test_a_soft_arm_under_a_load_misses_the_goal_and_is_told_so_after_the_goal_time(emulator, bridge):
    """Joint impedance at 20 Nm/rad under a 3 N push cannot come within 0.01 rad of the goal."""
    assert bridge.call_service("set_joint_stiffness", {"data": [20.0] * 7}).success
    assert bridge.call_service("set_control_mode", {"data": "joint_impedance"}).success
    emulator.push("iiwa_link_7", [0, 0, -3.0, 0, 0, 0])
    emulator.advance(2.0)
    plan = moveit_like(arm(bridge), duration=2.5)
    plan["path_tolerance"] = [tol(n, position=-1.0) for n in NAMES]   # −1: not checked
    plan["goal_time_tolerance"] = time_msg(0.3)
    run = Run(emulator, bridge, plan)
    assert run.outcome.status == "aborted" and run.outcome.error_code == ErrorCode.GOAL_TOLERANCE_VIOLATED
    assert run.duration == pytest.approx(2.8 + DT, abs=DT)
    assert "from the last point (goal tolerance 0.01 rad), 0.3 s after the trajectory's end" in run.outcome.error_string
    # with the default path tolerance (0.05 rad) the same trajectory ends earlier, off its path
    emulator.clear_pushes()
    emulator.advance(2.0)
    emulator.push("iiwa_link_7", [0, 0, -3.0, 0, 0, 0])
    emulator.advance(2.0)
    run = Run(emulator, bridge, moveit_like(arm(bridge), duration=2.5), now=T0 + 50)
    assert run.outcome.error_code == ErrorCode.PATH_TOLERANCE_VIOLATED


def test_a_single_later_point_is_reached_from_the_arm(emulator, bridge):
    start = arm(bridge)
    run = Run(emulator, bridge, goal(["iiwa_joint_1"], [point(1.5, start[:1] + 0.2)]))
    assert run.outcome.status == "succeeded" and 1.5 <= run.duration <= 1.55   # a linear end: the servo brakes
    halfway = run.steps[74].feedback
    assert halfway["desired"]["positions"] == pytest.approx([start[0] + 0.1], abs=1e-3)   # linear from the arm
    assert halfway["actual"]["positions"] == pytest.approx([start[0] + 0.1], abs=0.01)


def test_an_erased_goal_tolerance_accepts_any_position_but_still_waits_for_rest(emulator, bridge):
    start = arm(bridge)
    plan = goal(["iiwa_joint_1"], [point(0, start[:1]), point(1.5, start[:1] + 0.2)],
                tolerance=[tol("iiwa_joint_1", position=-1.0)])
    run = Run(emulator, bridge, plan)
    assert run.outcome.status == "succeeded" and run.duration >= 1.5
    assert np.abs(bridge.client.state().joint_velocity).max() <= 0.01


# -- one goal at a time, cancel, stop, failures -------------------------------------------------------------

def test_a_second_goal_and_motion_commands_wait_for_the_running_one(emulator, bridge):
    plan = moveit_like(arm(bridge), duration=3.0)
    assert bridge.start_goal(plan, T0).accepted
    second = bridge.check_goal(plan, T0)
    assert not second.accepted and "cancel it first" in second.error_string
    assert not bridge.start_goal(plan, T0).accepted
    assert bridge.on_joint({"name": [], "position": list(arm(bridge))}) == (False, GOAL_ACTIVE)
    for name, request in (("set_control_mode", {"data": "position"}), ("set_desired_joint_velocity_rel", {"data": 0.2})):
        assert bridge.call_service(name, request).message == GOAL_ACTIVE
    assert bridge.call_service("set_cartesian_stiffness", six(100, 100, 100, 10, 10, 10, boolean_param=False,
                                                              float_param=10)).success   # parameters are fine


def test_cancel_stops_the_arm_short_of_the_goal_and_restores_the_settings(emulator, bridge):
    s = emulator.cabinet.settings
    assert bridge.call_service("set_execution_type", {"data": "synchronous"}).success
    start = arm(bridge)
    plan = moveit_like(start, duration=3.0)
    assert not bridge.cancel_goal()                                 # nothing to cancel
    decision = bridge.start_goal(plan, T0)
    # prepared: servo, asynchronous, the full relative limits (the trajectory keeps to its own)
    assert (s.control_interface, s.execution_type) == (ControlInterface.SERVO, ExecutionType.ASYNCHRONOUS)
    assert (s.joint_velocity_rel, s.joint_acceleration_rel, s.joint_jerk_rel) == (1.0, 1.0, 1.0)
    for k in range(1, 101):
        emulator.advance(DT)
        bridge.step_trajectory(T0 + k * DT)
    assert not bridge.cancel_goal(decision.goal_id + 1)             # another goal's id: not this one
    bridge.frames.clear()
    assert bridge.cancel_goal(decision.goal_id)
    assert bridge.frames.codes[0] == Command.STOP
    outcome = bridge.wait_outcome(decision.goal_id, timeout=0)
    assert outcome.status == "canceled" and outcome.error_code == ErrorCode.SUCCESSFUL
    emulator.advance(1.0)
    state = bridge.client.state()
    assert not state.has_active_motion and np.abs(state.joint_velocity).max() < 1e-3
    assert np.abs(state.joint_position - plan["trajectory"]["points"][-1]["positions"]).max() > 0.3
    assert (s.control_interface, s.execution_type) == (ControlInterface.STANDARD, ExecutionType.SYNCHRONOUS)
    assert (s.joint_velocity_rel, s.joint_acceleration_rel, s.joint_jerk_rel) == (0.5, 0.5, 0.5)
    assert not bridge.follower.active and not bridge.cancel_goal()


def test_after_a_goal_the_next_servo_motion_gets_the_restored_limits(emulator):
    bridge = make_bridge(emulator, servo_interface=True)
    bridge.start()
    run = Run(emulator, bridge, moveit_like(arm(bridge)))
    assert run.outcome.status == "succeeded"
    s = emulator.cabinet.settings
    assert s.control_interface == ControlInterface.SERVO and s.joint_velocity_rel == 0.5
    assert not bridge.client.state().has_active_motion                # the goal's servo was ended
    # a joint command now runs at half speed: 0.5 rad on J1 takes ≥ 0.5 / (0.5 · 1.48) s
    target = arm(bridge) + np.array([0.5, 0, 0, 0, 0, 0, 0])
    assert bridge.on_joint({"name": [], "position": list(target)}) == (True, "")
    emulator.advance(0.6)
    assert abs(arm(bridge)[0] - target[0]) > 0.02
    emulator.advance(1.5)
    assert arm(bridge)[0] == pytest.approx(target[0], abs=1e-3)


def test_the_stop_topic_aborts_a_goal_even_when_the_stop_itself_fails(emulator, bridge):
    plan = moveit_like(arm(bridge), duration=3.0)
    decision = bridge.start_goal(plan, T0)
    emulator.advance(DT)
    bridge.step_trajectory(T0 + DT)
    assert bridge.on_stop() == (True, "")
    outcome = bridge.wait_outcome(decision.goal_id, timeout=0)
    assert outcome.error_code == ErrorCode.PATH_TOLERANCE_VIOLATED and "stop" in outcome.error_string
    decision = bridge.start_goal(moveit_like(arm(bridge), duration=3.0), T0)
    bridge.client._exchange = lambda frame: (_ for _ in ()).throw(LinkError("cable pulled"))
    ok, message = bridge.on_stop()
    assert not ok and "cable pulled" in message
    assert not bridge.follower.active and bridge.wait_outcome(decision.goal_id, timeout=0).status == "aborted"


def test_a_refused_target_aborts_the_goal(emulator, bridge):
    decision = bridge.start_goal(moveit_like(arm(bridge), duration=3.0), T0)
    emulator.cabinet.settings.execution_type = ExecutionType.SYNCHRONOUS      # behind the bridge's back:
    emulator.advance(DT)                                                       # servo + synchronous is −16
    step = bridge.step_trajectory(T0 + DT)
    assert step.outcome.status == "aborted" and step.outcome.error_code == ErrorCode.INVALID_GOAL
    assert "INVALID_CONFIGURATION_ERROR" in step.outcome.error_string
    assert [c.method for c in step.commands] == ["command_joint_position", "command_stop"]
    assert bridge.wait_outcome(decision.goal_id, timeout=0) == step.outcome


def test_a_lost_link_ends_the_goal_aborted_and_close_ends_a_running_one(emulator, bridge):
    decision = bridge.start_goal(moveit_like(arm(bridge), duration=3.0), T0)
    emulator.advance(DT)
    bridge.step_trajectory(T0 + DT)
    bridge.client.shutdown()
    with pytest.raises(LinkError):
        bridge.step_trajectory(T0 + 2 * DT)
    outcome = bridge.wait_outcome(decision.goal_id, timeout=0)
    assert outcome.status == "aborted" and "link" in outcome.error_string and not bridge.follower.active


def test_close_stops_a_running_goal_and_refuses_new_ones(emulator, bridge):
    decision = bridge.start_goal(moveit_like(arm(bridge), duration=3.0), T0)
    for k in range(1, 51):
        emulator.advance(DT)
        bridge.step_trajectory(T0 + k * DT)
    bridge.frames.clear()
    bridge.close()
    assert bridge.frames.codes == [Command.STOP]                   # stopped before the link closed
    outcome = bridge.wait_outcome(decision.goal_id, timeout=0)
    assert outcome.status == "aborted" and "shutting down" in outcome.error_string
    assert bridge.closed and bridge.client._link is None
    assert not bridge.start_goal(moveit_like(emulator.arm.q.copy()), T0).accepted
    bridge.close()                                                  # twice is fine
