"""Stop conditions (211, 212) on real contact and pushes, end to end through the client.

Contact with the table is stiff (MuJoCo solref 0.002 s): an arm that arrives at v hits it with an
impulse of about 13 N per mm/s of approach speed (measured; the arm's effective mass at the flange
times the contact's 1/τ deceleration). A force condition can only stop at its threshold if that
impact stays below it, so the approaches run at 1 mm/s (≈ 13 N), starting 2 mm above the table.
Afterwards the force builds up through the controller's stiffness and crosses the threshold
smoothly, which the 1 ms condition check catches within one tick.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from compliance_fixtures import make_sim, report  # noqa: F401  (make_sim is a fixture)
from libiiwa import ControlInterface, ControlMode, Error, ExecutionType, MotionType

THRESHOLD, TOLERANCE = 20.0, 10.0


def _above_the_table(sim, mode, height=0.002):
    """LIN down to ``height`` above the table (synchronously), then select ``mode``."""
    iiwa = sim.iiwa
    iiwa.set_motion_type(MotionType.LIN)
    iiwa.set_execution_type(ExecutionType.SYNCHRONOUS)
    p0 = np.array(iiwa.state().tcp_position)
    assert iiwa.command_cartesian_pose([p0[0], p0[1], height])
    iiwa.set_execution_type(ExecutionType.ASYNCHRONOUS)
    if mode == ControlMode.CARTESIAN_IMPEDANCE:
        iiwa.set_cartesian_stiffness((5000.0,) * 3)
    iiwa.set_control_mode(mode)
    return iiwa, p0


@pytest.mark.parametrize("mode", [ControlMode.POSITION, ControlMode.CARTESIAN_IMPEDANCE])
def test_force_condition_stops_a_lin_pressing_into_the_table(make_sim, mode):
    sim = make_sim(scene="table")
    iiwa, p0 = _above_the_table(sim, mode)
    iiwa.set_force_condition([math.nan, math.nan, THRESHOLD], [TOLERANCE] * 3)
    iiwa.set_desired_cartesian_velocity(0.001)
    iiwa.command_cartesian_pose([p0[0], p0[1], -0.010])     # 10 mm into the table: must not get there
    fired_at = None
    for _ in range(6000):                                   # ≤ 6 s, checked every tick
        sim.advance(0.001)
        if sim.arm.broken and fired_at is None:
            fired_at = sim.world.flange_wrench()[2]         # what the condition saw on that tick
        if not sim.arm.motion_active:
            break
    state = iiwa.state()
    assert state.has_fired_condition and not state.has_active_motion
    assert fired_at is not None
    settled = state.flange_force[2]
    overshoot = abs(fired_at) - THRESHOLD
    report(f"table, {mode.name}, 1 mm/s", f"force at the firing tick {fired_at:.3f} N (threshold 20), "
                                          f"after braking {settled:.3f} N, overshoot {overshoot:+.3f} N")
    assert THRESHOLD <= abs(fired_at) <= THRESHOLD + TOLERANCE
    assert abs(settled) <= THRESHOLD + TOLERANCE
    assert state.tcp_position[2] > -0.001                   # stopped on the surface (≤ 1 mm into it)
    # The robot stays put, the flag stays set (reading it does not clear it).
    before = np.array(state.tcp_position)
    sim.advance(1.0)
    later = iiwa.state()
    drift = np.abs(np.array(later.tcp_position) - before).max()
    report(f"table, {mode.name}: drift over 1 s after the break", f"{drift * 1e6:.3f} µm")
    assert drift < 5e-5       # 50 µm; measured ~9 µm in position mode (friction creep), < 0.01 µm in mode 43
    assert later.has_fired_condition and iiwa.state().has_fired_condition
    # A new motion (away from the table: the force falls below the threshold) clears the flag.
    iiwa.command_cartesian_pose([p0[0], p0[1], 0.010])
    assert not iiwa.state().has_fired_condition
    sim.run_until_idle()
    state = iiwa.state()
    assert not state.has_fired_condition and abs(state.tcp_position[2] - 0.010) < 1e-4


def test_a_motion_that_starts_above_the_threshold_breaks_at_once(make_sim):
    """Observed (and as on KUKA, where a break condition that holds at the start stops the motion
    at once): pressing with more than the threshold, a new motion is broken on its first tick."""
    sim = make_sim()
    iiwa = sim.iiwa
    iiwa.set_force_condition([THRESHOLD, math.nan, math.nan])
    sim.push("flange", [0.0, 0.0, -30.0, 0, 0, 0])       # home: flange x = base −x, z = base −z
    q = np.array(iiwa.state().joint_position)
    iiwa.command_joint_position(q + np.radians([10.0, 0, 0, 0, 0, 0, 0]))
    sim.advance(0.005)
    state = iiwa.state()
    report("motion started at 30 N with a 20 N condition", f"flange force {np.round(state.flange_force, 2).tolist()} N, "
                                                          f"fired by {sim.cabinet.conditions.fired_by!r}")
    # The push of −30 N along base z is +30 N along flange z: only the X condition is armed, so
    # nothing fires; arm the Z axis and it fires on the first tick of the next motion.
    assert not state.has_fired_condition
    iiwa.set_force_condition([math.nan, math.nan, THRESHOLD])
    iiwa.command_joint_position(q + np.radians([10.0, 0, 0, 0, 0, 0, 0]))
    sim.advance(0.002)
    state = iiwa.state()
    assert state.has_fired_condition
    moved = np.abs(np.array(state.joint_position) - q).max()
    assert moved < np.radians(0.1)


def _ramped_push(sim, direction, rate, seconds, stop=lambda: False):
    """Push the flange with a force growing at ``rate`` N/s along ``direction`` (world frame),
    re-applied every tick; returns the push magnitude when ``stop()`` became true."""
    direction = np.asarray(direction, dtype=float)
    for k in range(1, int(round(seconds / 0.001)) + 1):
        sim.clear_pushes()
        sim.push("flange", np.concatenate([direction * rate * k * 0.001, np.zeros(3)]))
        sim.advance(0.001)
        if stop():
            return rate * k * 0.001
    return None


def test_joint_torque_condition_fires_under_a_push(make_sim):
    sim = make_sim()
    iiwa = sim.iiwa
    lower, upper = -5.0, 5.0
    iiwa.set_joint_torque_condition([lower, math.nan, math.nan, math.nan, math.nan, math.nan, math.nan],
                                    [upper, math.nan, math.nan, math.nan, math.nan, math.nan, math.nan])
    iiwa.set_desired_joint_velocity_rel(0.05)
    q = np.array(iiwa.state().joint_position)
    iiwa.command_joint_position(q + np.radians([0, 0, 0, 0, 0, 10.0, 0]))   # slow A6 motion
    sim.advance(0.2)
    seen = {}

    def fired():
        if sim.arm.broken:
            seen["tau"] = sim.world.external_torque()[0]
            return True
        return False

    # A sideways push (base +y) at the flange, 0.56 m from the A1 axis: τ_1 grows at ~5.6 Nm/s.
    push = _ramped_push(sim, [0.0, 1.0, 0.0], 10.0, 2.0, fired)
    assert push is not None, "the condition never fired"
    sim.advance(0.3)
    state = iiwa.state()
    report("joint torque condition A1 ∈ [−5, 5]", f"fired at τ_1 = {seen['tau']:.4f} Nm with a {push:.2f} N push")
    assert state.has_fired_condition and not state.has_active_motion
    assert upper <= seen["tau"] <= upper + 0.05        # one tick of the 10 N/s ramp: 5.6 mNm
    # Drop the push: a new motion starts clean and clears the flag.
    sim.clear_pushes()
    iiwa.command_joint_position(q)
    assert not iiwa.state().has_fired_condition
    sim.run_until_idle()
    assert not iiwa.state().has_fired_condition


def test_force_condition_fires_under_a_ramped_push_at_the_threshold(make_sim):
    sim = make_sim()
    iiwa = sim.iiwa
    iiwa.set_force_condition([math.nan, 15.0, math.nan], [TOLERANCE] * 3)
    iiwa.set_desired_joint_velocity_rel(0.05)
    q = np.array(iiwa.state().joint_position)
    iiwa.command_joint_position(q + np.radians([0, 0, 0, 0, 0, 10.0, 0]))
    sim.advance(0.2)
    seen = {}

    def fired():
        if sim.arm.broken:
            seen["f"] = sim.world.flange_wrench()[1]
            return True
        return False

    push = _ramped_push(sim, [0.0, 1.0, 0.0], 20.0, 2.0, fired)   # flange y = base y at home
    assert push is not None
    report("force condition flange Y 15 N under a 20 N/s push", f"fired at {seen['f']:.4f} N (push {push:.3f} N)")
    assert 15.0 <= abs(seen["f"]) <= 15.0 + 0.05       # one tick of the ramp: 0.02 N


def test_conditions_do_not_break_servo_motions(make_sim):
    """Observed: in the servo interface the motion goes on under a force far above the threshold,
    reaches its target and holds it; has_fired_condition stays 0 (servo motions carry no
    conditions, as in the original application)."""
    sim = make_sim()
    iiwa = sim.iiwa
    iiwa.set_force_condition([5.0, 5.0, 5.0])
    iiwa.set_joint_torque_condition([-1.0] * 7, [1.0] * 7)
    iiwa.set_control_interface(ControlInterface.SERVO)
    iiwa.set_control_mode(ControlMode.CARTESIAN_IMPEDANCE)
    q = np.array(iiwa.state().joint_position)
    target = q + np.radians([10.0, 0, 0, 0, 0, 0, 0])
    sim.push("flange", [0.0, 30.0, 0.0, 0, 0, 0])
    iiwa.command_joint_position(target)
    sim.advance(2.0)
    state = iiwa.state()
    report("servo under a 30 N push with 5 N / 1 Nm conditions",
           f"flange force {np.round(state.flange_force, 2).tolist()} N, fired {state.has_fired_condition}, "
           f"active {state.has_active_motion}, A1 reached {math.degrees(state.joint_position[0] - q[0]):.3f}°")
    assert not state.has_fired_condition and state.has_active_motion
    assert np.abs(state.flange_force).max() > 5.0
    assert state.last_error == Error.NO_ERROR
    # It yields to the push as mode 43 should: 30 N / 2000 N/m = 15 mm sideways at 0.56 m ≈ 1.5° of A1.
    yielded = math.degrees(0.015 / 0.556)
    assert abs(math.degrees(state.joint_position[0] - q[0]) - 10.0 - yielded) < 0.5


@pytest.mark.parametrize("code, args, error", [
    (211, [-1.0, math.nan, math.nan, 10, 10, 10], Error.VALUE_ERROR),
    (211, [20.0, math.nan, math.nan, 0.0, 10, 10], Error.VALUE_ERROR),
    (211, [20.0, math.nan, math.nan, -5.0, 10, 10], Error.VALUE_ERROR),
    (211, [math.inf, 1.0, 1.0, 10, 10, 10], Error.VALUE_ERROR),
    (211, [1.0, 1.0, 1.0, math.inf, -math.inf, 10], Error.VALUE_ERROR),
    (212, [0, 5.0, 5.0], Error.VALUE_ERROR),
    (212, [3, 10.0, -10.0], Error.VALUE_ERROR),
    (212, [7, -1.0, 1.0], Error.INVALID_JOINT_ERROR),
    (212, [-1, -1.0, 1.0], Error.INVALID_JOINT_ERROR),
    (212, [1e9, -1.0, 1.0], Error.INVALID_JOINT_ERROR),
    (212, [math.nan, -1.0, 1.0], Error.INVALID_JOINT_ERROR),
    (212, [math.inf, -1.0, 1.0], Error.INVALID_JOINT_ERROR),
])
def test_invalid_condition_arguments_are_refused_and_never_crash(make_sim, code, args, error):
    sim = make_sim()
    sim.raw(102, *np.radians([10.0, 30.0, 0.0, -90.0, 0.0, 60.0, 0.0]))     # moving: the refusal stops it
    sim.advance(0.05)
    state = sim.raw(code, *args)
    assert not state.command_status and state.last_error == error
    sim.advance(1.0)
    state = sim.raw(0)
    assert not state.has_active_motion and np.isfinite(np.array(state.joint_position)).all()
    assert sim.raw(101).command_status                                     # still serving
