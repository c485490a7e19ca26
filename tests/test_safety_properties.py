"""Safety properties over sequences of accepted commands (hypothesis stateful testing).

A ``RuleBasedStateMachine`` drives a manual-clock Emulator through a strict=False ``LibIiwa`` with
valid commands only: PTP joint targets within the limits, Cartesian PTP/LIN/LIN_REL/CIRC moves near
the current pose, servo targets, interface/mode/execution switches (impedance modes 42–44 with
random valid parameters and overlays), stop conditions, pushes and advancing time in small chunks.
A command the cabinet still refuses (an IK failure, a target the servo cannot reach) simply is not
part of the sequence; the properties are about what the arm does.

Checked after every control tick (``PlantWatch`` wraps the clock's tick, so synchronous motions
simulated inside a reply are covered too) and after every rule:
* joint positions within [q_min, q_max], velocities within v_max, motor torques within tau_max
  (margins: see test_fuzz.py), no NaN/inf in the simulation;
* after a stop (101), with pushes cleared, the commanded motion is over and the arm stands still
  within BRAKING_BOUND of simulated time;
* a force condition fires when a push beyond its threshold acts during a standard motion.

Bounded: fixed seed (derandomize), max_examples and stateful_step_count small, no shrinking in
the regular run (a failure prints the full sequence; set SAFETY_SHRINK=1 to shrink it).
"""

from __future__ import annotations

import os

import numpy as np
import pytest
from hypothesis import HealthCheck, Phase, settings
from hypothesis import strategies as st
from hypothesis.stateful import RuleBasedStateMachine, invariant, rule

from cabinet_emulator.emulator import Emulator
from libiiwa import LibIiwa
from libiiwa.protocol import (
    CartesianDOF, CartesianPlane, ControlInterface, ControlMode, Error, ExecutionType, MotionType,
)
from test_fuzz import POSITION_MARGIN, VELOCITY_MARGIN, PlantWatch, UnexpectedErrors

pytestmark = pytest.mark.timeout(180)

DT = 1e-3
BRAKING_BOUND = 1.0        # s of simulated time from a stop to standstill
STANDSTILL = 1e-3          # rad/s on every joint
# Pushes the arm can hold against at any pose: 60 N at ≤ 1.3 m from A2 is ≤ 80 Nm, well within
# the 320/176 Nm of the big axes, and ≤ 6 Nm on a wrist joint (40 Nm).
MAX_PUSH = 60.0            # N
PUSH_BODIES = ["iiwa_link_4", "iiwa_link_5", "iiwa_link_7", "flange"]

finite = dict(allow_nan=False, allow_infinity=False)
unit = st.floats(0.0, 1.0, **finite)


def _stiffness(dof):
    return st.floats(0.0, 5000.0 if dof <= CartesianDOF.Z else 300.0, **finite)


class Safety(RuleBasedStateMachine):
    """One fresh emulator per example; every command through the public client."""

    def __init__(self) -> None:
        super().__init__()
        self.emulator = Emulator().start()
        self.watch = PlantWatch(self.emulator)
        self.errors = UnexpectedErrors().__enter__()
        self.iiwa = self.emulator.client(timeout=60.0, strict=False)
        self.model = self.emulator.model
        self.pushing = False

    def teardown(self) -> None:
        self.errors.__exit__()
        self.emulator.close()

    # -- helpers --------------------------------------------------------------------------------

    @property
    def settings(self):
        return self.emulator.cabinet.settings

    def advance(self, seconds: float, step: float = 0.01) -> None:
        for _ in range(max(1, int(round(seconds / step)))):
            self.emulator.advance(step)
            self.watch.check(f"t = {self.emulator.world.time:.3f} s")

    def _standard_async(self) -> None:
        if self.settings.control_interface != ControlInterface.STANDARD:
            assert self.iiwa.set_control_interface(ControlInterface.STANDARD)
        if self.settings.execution_type != ExecutionType.ASYNCHRONOUS:
            assert self.iiwa.set_execution_type(ExecutionType.ASYNCHRONOUS)

    # -- motions --------------------------------------------------------------------------------

    @rule(fraction=st.lists(st.floats(0.05, 0.95, **finite), min_size=7, max_size=7))
    def ptp_joint(self, fraction):
        """A PTP (or, in the servo interface, a joint servo target) anywhere within the limits."""
        target = self.model.q_min + np.array(fraction) * (self.model.q_max - self.model.q_min)
        self.iiwa.command_joint_position(target)

    @rule(kind=st.sampled_from([MotionType.PTP, MotionType.LIN, MotionType.LIN_REL]),
          offset=st.lists(st.floats(-0.05, 0.05, **finite), min_size=3, max_size=3),
          turn=st.lists(st.floats(-0.2, 0.2, **finite), min_size=3, max_size=3))
    def cartesian(self, kind, offset, turn):
        """A Cartesian move near the current pose: PTP/LIN to it, or LIN_REL by the offsets."""
        if self.settings.motion_type != kind:
            assert self.iiwa.set_motion_type(kind)
        state = self.iiwa.state()
        if kind == MotionType.LIN_REL:
            self.iiwa.command_cartesian_pose(offset, turn)
        else:
            self.iiwa.command_cartesian_pose(state.tcp_position + np.array(offset),
                                             state.tcp_orientation + np.array(turn))

    @rule(auxiliary=st.lists(st.floats(-0.05, 0.05, **finite), min_size=3, max_size=3),
          end=st.lists(st.floats(-0.05, 0.05, **finite), min_size=3, max_size=3))
    def circ(self, auxiliary, end):
        if self.settings.control_interface != ControlInterface.STANDARD:
            assert self.iiwa.set_control_interface(ControlInterface.STANDARD)
        p = np.array(self.iiwa.state().tcp_position)
        self.iiwa.command_circular_motion(p + auxiliary, p + end)

    @rule(offset=st.lists(st.floats(-0.3, 0.3, **finite), min_size=7, max_size=7),
          count=st.integers(1, 4))
    def servo(self, offset, count):
        """Joint servo targets near the current position, re-targeted a few times."""
        if self.settings.execution_type != ExecutionType.ASYNCHRONOUS:
            assert self.iiwa.set_execution_type(ExecutionType.ASYNCHRONOUS)
        if self.settings.control_interface != ControlInterface.SERVO:
            assert self.iiwa.set_control_interface(ControlInterface.SERVO)
        if self.settings.motion_type != MotionType.PTP:
            assert self.iiwa.set_motion_type(MotionType.PTP)
        for k in range(count):
            q = np.clip(self.iiwa.state().joint_position + np.array(offset) * (k + 1) / count,
                        self.model.q_min + 0.01, self.model.q_max - 0.01)
            self.iiwa.command_joint_position(q)
            self.advance(0.02)

    # -- settings -------------------------------------------------------------------------------

    @rule(interface=st.sampled_from([ControlInterface.STANDARD, ControlInterface.SERVO]))
    def switch_interface(self, interface):
        if interface == ControlInterface.SERVO and self.settings.execution_type == ExecutionType.SYNCHRONOUS:
            assert self.iiwa.set_execution_type(ExecutionType.ASYNCHRONOUS)
        assert self.iiwa.set_control_interface(interface)

    @rule(execution=st.sampled_from([ExecutionType.ASYNCHRONOUS, ExecutionType.SYNCHRONOUS]))
    def switch_execution(self, execution):
        if execution == ExecutionType.SYNCHRONOUS and self.settings.control_interface == ControlInterface.SERVO:
            assert self.iiwa.set_control_interface(ControlInterface.STANDARD)
        assert self.iiwa.set_execution_type(execution)

    @rule(velocity=st.floats(0.5, 1.0, **finite), acceleration=st.floats(0.5, 1.0, **finite),
          cartesian=st.floats(50.0, 1000.0, **finite))
    def limits(self, velocity, acceleration, cartesian):
        assert self.iiwa.set_desired_joint_velocity_rel(velocity)
        assert self.iiwa.set_desired_joint_acceleration_rel(acceleration)
        assert self.iiwa.set_desired_cartesian_velocity(cartesian)

    @rule(mode=st.sampled_from([ControlMode.POSITION, ControlMode.JOINT_IMPEDANCE, ControlMode.CARTESIAN_IMPEDANCE,
                                ControlMode.CARTESIAN_SINE_IMPEDANCE, ControlMode.CARTESIAN_SINE_IMPEDANCE]),
          data=st.data())
    def control_mode(self, mode, data):
        """Valid random parameters for the mode, then the mode (a mode takes them when selected)."""
        draw = data.draw
        if mode == ControlMode.JOINT_IMPEDANCE:
            assert self.iiwa.set_joint_stiffness(draw(st.lists(st.floats(0.0, 5000.0, **finite), min_size=7, max_size=7)))
            assert self.iiwa.set_joint_damping(draw(st.lists(unit, min_size=7, max_size=7)))
        elif mode in (ControlMode.CARTESIAN_IMPEDANCE, ControlMode.CARTESIAN_SINE_IMPEDANCE):
            if mode == ControlMode.CARTESIAN_SINE_IMPEDANCE:
                self._overlay(draw)
            assert self.iiwa.set_cartesian_stiffness(
                draw(st.lists(st.floats(0.0, 5000.0, **finite), min_size=3, max_size=3)),
                draw(st.lists(st.floats(0.0, 300.0, **finite), min_size=3, max_size=3)),
                draw(st.floats(0.0, 200.0, **finite)))
            assert self.iiwa.set_cartesian_damping(
                draw(st.lists(st.floats(0.1, 1.0, **finite), min_size=3, max_size=3)),
                draw(st.lists(st.floats(0.1, 1.0, **finite), min_size=3, max_size=3)),
                draw(st.floats(0.3, 1.0, **finite)))
            if mode == ControlMode.CARTESIAN_IMPEDANCE and draw(st.booleans()):
                assert self.iiwa.set_cartesian_additional_control_force(
                    draw(st.lists(st.floats(-30.0, 30.0, **finite), min_size=3, max_size=3)),
                    draw(st.lists(st.floats(-3.0, 3.0, **finite), min_size=3, max_size=3)))
        assert self.iiwa.set_control_mode(mode)

    def _overlay(self, draw):
        frequency = draw(st.floats(0.0, 15.0, **finite))
        amplitude = draw(st.one_of(st.floats(0.0, 100.0, **finite), st.sampled_from([1e3, 1e6])))
        kind = draw(st.sampled_from(["force", "sine", "lissajous", "spiral"]))
        if kind in ("force", "sine"):
            dof = draw(st.sampled_from(list(CartesianDOF)))
            stiffness = draw(_stiffness(dof))
            if kind == "force":
                assert self.iiwa.overlay_desired_force(dof, draw(st.floats(-100.0, 100.0, **finite)), stiffness)
            else:
                assert self.iiwa.overlay_sine_pattern(dof, frequency, amplitude, stiffness)
        else:
            plane = draw(st.sampled_from(list(CartesianPlane)))
            stiffness = draw(st.floats(0.0, 5000.0, **finite))
            if kind == "lissajous":
                assert self.iiwa.overlay_lissajous_pattern(plane, frequency, amplitude, stiffness)
            else:
                assert self.iiwa.overlay_spiral_pattern(plane, frequency, amplitude, stiffness,
                                                        draw(st.floats(0.1, 10.0, **finite)))

    @rule(threshold=st.floats(5.0, 80.0, **finite))
    def force_condition(self, threshold):
        assert self.iiwa.set_force_condition([threshold] * 3)

    # -- the environment and time -----------------------------------------------------------

    @rule(body=st.sampled_from(PUSH_BODIES),
          force=st.lists(st.floats(-MAX_PUSH, MAX_PUSH, **finite), min_size=3, max_size=3))
    def push(self, body, force):
        force = np.array(force)
        norm = np.linalg.norm(force)
        if norm > MAX_PUSH:
            force *= MAX_PUSH / norm
        self.emulator.push(body, np.concatenate([force, np.zeros(3)]))
        self.pushing = True

    @rule()
    def clear_pushes(self):
        self.emulator.clear_pushes()
        self.pushing = False

    @rule(seconds=st.sampled_from([0.01, 0.05, 0.1, 0.3]))
    def advance_time(self, seconds):
        self.advance(seconds)

    # -- the properties ---------------------------------------------------------------------

    @rule()
    def stop_brings_the_arm_to_standstill(self):
        """A stop ends the commanded motion within the braking bound in every mode. Under position
        control the arm then stands still too. In the impedance modes the arm settles with the
        spring-damper the user chose, which valid parameters make arbitrarily slow (a stiffness
        of 0 has no damping either), so there only the motion's end is a property; the sine mode's
        overlay after a stop is test_a_stop_in_sine_impedance_ends_the_overlay."""
        self.emulator.clear_pushes()
        self.pushing = False
        assert self.iiwa.command_stop()
        position_control = self.settings.control_mode == ControlMode.POSITION
        start = self.emulator.world.time
        while True:
            self.advance(0.01)
            arm = self.emulator.arm
            speed = float(np.abs(self.emulator.world.qd).max())
            if not arm.motion_active and not arm.reference.qd.any() and (speed < STANDSTILL or not position_control):
                break
            elapsed = self.emulator.world.time - start
            assert elapsed < BRAKING_BOUND, (
                f"not at standstill {elapsed:.2f} s after a stop in {self.settings.control_mode.name}: "
                f"|q̇| max {speed:.4g} rad/s, motion active {arm.motion_active}")

    @rule(threshold=st.floats(5.0, 40.0, **finite), direction=st.sampled_from(list(range(6))),
          joint=st.integers(0, 6), data=st.data())
    def force_condition_fires_on_a_push(self, threshold, direction, joint, data):
        """A standard motion under a force condition, pushed at the flange beyond the threshold."""
        self.emulator.clear_pushes()
        self.pushing = False
        self._standard_async()
        assert self.iiwa.set_force_condition([threshold] * 3)
        q = np.array(self.iiwa.state().joint_position)
        target = q.copy()
        target[joint] += 0.6 if q[joint] < 0 else -0.6      # a long enough motion
        # Valid commands only: the arm may stand up to POSITION_MARGIN beyond a limit (pressed
        # there), and the client refuses such a position as a target.
        target = np.clip(target, self.model.q_min, self.model.q_max)
        if not self.iiwa.command_joint_position(target):
            return
        self.advance(0.03)
        arm = self.emulator.arm
        if not self.iiwa.state().has_active_motion or arm.failed:
            # Over already, or aborted by the cabinet's safety supervision (a violent overlay, say):
            # what runs then is a brake, which conditions do not break.
            return
        force = np.zeros(6)
        force[direction // 2] = (1 if direction % 2 else -1) * 2.0 * threshold   # ≥ 2/√3 × threshold on a flange axis
        self.emulator.push("flange", force)
        fired = False
        for _ in range(100):
            self.advance(0.001, step=0.001)
            if self.iiwa.state().has_fired_condition:
                fired = True
                break
            if arm.failed:
                break
        self.emulator.clear_pushes()
        if arm.failed and not fired:
            return
        assert fired, (f"a {2 * threshold:.1f} N push along base axis {direction // 2} did not fire a "
                       f"{threshold:.1f} N force condition within 0.1 s in {self.settings.control_mode.name}")
        # The cabinet stops the motion: no more active motion once it has braked.
        self.advance(BRAKING_BOUND)
        assert not self.iiwa.state().has_active_motion

    @invariant()
    def limits_hold(self):
        self.watch.check("invariant")
        assert not self.errors.records, self.errors.records


SAFETY_SETTINGS = settings(
    max_examples=20, stateful_step_count=30, derandomize=True, database=None, deadline=None,
    suppress_health_check=list(HealthCheck),
    phases=[Phase.explicit, Phase.generate] + ([Phase.shrink] if os.environ.get("SAFETY_SHRINK") else []),
)

TestSafety = Safety.TestCase
TestSafety.settings = SAFETY_SETTINGS


class TickLog:
    """Every control tick's joint speeds and accelerations, and the first tick after which the
    cabinet reported an asynchronous error (the safety stop)."""

    def __init__(self, emulator: Emulator) -> None:
        self.emulator = emulator
        self.speed, self.acceleration, self.commanded = [], [], []
        self.stopped_at = None
        clock = emulator.cabinet.clock
        self._tick, clock.tick = clock.tick, self._logged_tick

    def _logged_tick(self) -> None:
        self._tick()
        world, arm = self.emulator.world, self.emulator.arm
        self.speed.append(world.qd)
        self.acceleration.append(world.qdd)
        self.commanded.append(arm.reference.qd.copy())
        if self.stopped_at is None and self.emulator.cabinet.settings.last_error == Error.ASYNCHRONOUS_MOTION_ERROR:
            self.stopped_at = len(self.speed) - 1


def test_the_supervision_stops_a_runaway_joint_at_the_tick_it_nears_its_rated_speed():
    """20 N on a DOF of zero stiffness accelerates the arm without bound. The supervision must stop
    it at the first tick where a joint, faster than commanded, is at (or would within the next
    tick reach) 97 % of its rated speed: not later, and before the plant's speed saturation (the
    last resort behind it, which would hold a joint at exactly v_max) ever engages."""
    emulator = Emulator(scene="none").start()
    try:
        iiwa = emulator.client(timeout=60.0)
        log = TickLog(emulator)
        v_max, dt = emulator.model.v_max, emulator.arm.dt
        assert iiwa.overlay_desired_force(CartesianDOF.Z, 20.0, 0.0)
        assert iiwa.set_control_mode(ControlMode.CARTESIAN_SINE_IMPEDANCE)
        emulator.advance(2.0)
        assert log.stopped_at is not None, "no safety stop"
        assert "safety stop" in emulator.cabinet.last_refusal
        speed, reach = np.abs(np.array(log.speed)), np.array(log.speed) + np.array(log.acceleration) * dt
        near = np.maximum(speed, np.abs(reach)) / v_max                   # this tick's or the next one's
        k = log.stopped_at
        joint = int(emulator.cabinet.last_refusal.split("joint A")[1].split()[0]) - 1
        assert near[k, joint] >= 0.97                                      # it stopped for a reason …
        assert (near[:k] < 0.97).all(), "it should have stopped earlier"   # … at the first chance
        assert np.abs(np.array(log.commanded)[k - 1]).max() == 0.0          # holding: nothing commanded
        assert (speed / v_max).max() < 0.99                                # never near the saturation
        emulator.advance(1.0)
        state = iiwa.state()
        assert not state.has_active_motion
        assert np.abs(state.joint_velocity).max() < 1e-3                   # braked to rest
        report_line = f"stopped at t = {k * dt:.3f} s on A{joint + 1} ({near[k, joint]:.3f} × v_max)"
        print(f"\n[measured] supervision: {report_line}, peak {(speed / v_max).max():.3f} × v_max")
    finally:
        emulator.close()


def test_the_supervision_lets_a_planned_full_speed_ptp_use_the_rated_speed():
    """A PTP at full speed cruises at v_max by plan: commanded, so no safety stop."""
    emulator = Emulator(scene="none").start()
    try:
        iiwa = emulator.client(timeout=60.0)
        log = TickLog(emulator)
        target = emulator.cabinet.home + np.array([1.5, -0.5, 1.0, 0.8, 1.2, -0.9, 2.0])
        assert iiwa.command_joint_position(target)
        emulator.advance(4.0)
        assert log.stopped_at is None
        state = iiwa.state()
        assert state.last_error == Error.NO_ERROR and not state.has_active_motion
        assert np.abs(np.array(log.speed)[:, 0]).max() / emulator.model.v_max[0] > 0.99   # A1 paces the PTP
    finally:
        emulator.close()


def _stop_after_a_ptp(mode: ControlMode, configure=lambda iiwa: None):
    """Select ``mode``, start a PTP, stop it after 0.3 s; returns (emulator, client, speeds [rad/s]
    sampled every 0.1 s over the 2 s after the stop, motion-active flags alongside)."""
    emulator = Emulator().start()
    iiwa = emulator.client(timeout=60.0)
    configure(iiwa)
    assert iiwa.set_control_mode(mode)
    q = np.array(iiwa.state().joint_position)
    q[0] += 0.5
    assert iiwa.command_joint_position(q)
    emulator.advance(0.3)
    assert iiwa.command_stop()
    speeds, active = [], []
    for _ in range(20):
        emulator.advance(0.1)
        speeds.append(float(np.abs(emulator.world.qd).max()))
        active.append(iiwa.state().has_active_motion)
    return emulator, iiwa, np.array(speeds), active


@pytest.mark.parametrize("mode", [ControlMode.POSITION, ControlMode.JOINT_IMPEDANCE, ControlMode.CARTESIAN_IMPEDANCE])
def test_a_stop_with_default_parameters_reaches_standstill_within_the_bound(mode):
    emulator, _iiwa, speeds, active = _stop_after_a_ptp(mode)
    try:
        within = int(round(BRAKING_BOUND / 0.1)) - 1
        assert not active[within]
        assert speeds[within:].max() < STANDSTILL, speeds
    finally:
        emulator.close()


def test_a_stop_in_sine_impedance_ends_the_overlay():
    emulator, _iiwa, speeds, active = _stop_after_a_ptp(
        ControlMode.CARTESIAN_SINE_IMPEDANCE, lambda iiwa: iiwa.overlay_sine_pattern(CartesianDOF.X, 1.0, 10.0, 500.0))
    try:
        # The overlay ends with the stop; what is left is the ringing of the soft 500 N/m spring
        # (ω ≈ 10 rad/s on a few kg, ζ = 0.7), down to ~5e-3 rad/s after 1 s and ~2e-4 after
        # 1.3 s. So the standstill window starts half a second later than for the default stiffness.
        within = int(round((BRAKING_BOUND + 0.5) / 0.1)) - 1
        assert not active[within]
        assert speeds[within:].max() < STANDSTILL, f"|q̇| max after the stop, every 0.1 s: {np.round(speeds, 4)}"
    finally:
        emulator.close()
