"""The simulated arm: plant, controller and the motion being executed, advanced one control tick at a time.

The arm knows motions and torques, not the protocol: the cabinet decides what to start and the clock
decides when to tick. Every reference the controller sees comes from a planned motion, a servo or
the hold position, so a new motion always starts from the current reference (continuous position,
velocity and acceleration).
"""

from __future__ import annotations

import logging
import math
from typing import Callable, List, Optional

import numpy as np

from libiiwa.transforms import rotation_angle

from .control import MODEL_UPDATE_TICKS, PositionController, _cartesian_law, _position_law
from .jit import jit
from .world import step_and_sense
from .motion import (
    Brake, CartesianCirc, CartesianLimits, CartesianLin, CartesianServo, CartesianToJoint,
    JointLimits, JointPtp, JointReference, JointServo, MotionError, plan_cartesian_motion, solve_path,
    solve_step,
)
from .motion.base import N_AXES
from .motion.servo import _servo_reference, reference_of
from .motion.tracking import track_arrays

__all__ = ["Arm"]

log = logging.getLogger("cabinet_emulator.arm")

# Safety supervision: a joint faster than this share of its rated speed (or predicted to be within
# the next tick) and faster than commanded stops the arm, as KUKA's safety controller monitors
# axis speed; the plant's speed saturation is the last resort behind it.
SAFETY_SPEED = 0.97
# ... and by more than this share of the rated speed beyond the commanded speed: compliant modes
# lag and overshoot a full-speed reference by a few percent without anything being wrong.
SAFETY_EXCESS = 0.15

# A controller that follows the TCP reference directly (Cartesian impedance) needs the servo's joint
# solution only for the elbow's posture: solving IK every this many ticks instead of every tick
# halves the cost of a Cartesian servo tick.
POSTURE_IK_TICKS = 10

# Position control tracks even a full-speed PTP to ~1.2e-4 rad: an arm farther than this from its
# reference when a motion starts is blocked (by contact, or where a safety stop braked it there).
BLOCKED_DEVIATION = 1e-3  # rad

# A Cartesian servo target is checked along its line at this spacing, coarser than a LIN's knots
# (which also shape its joint path): one IK for a streamed target, 1-2 cm away, and every 2 cm on
# a long line is still far finer than the workspace's holes (the base column is 0.2 m wide).
SERVO_CHECK_STEP = (0.02, math.radians(4.0))  # m, rad

# The most ticks a compiled loop runs in one call (a 15 Hz step is 67).
LOOP_TICKS = 100

# A reference slower than this on every joint counts as standing still when a Cartesian motion
# starts; a faster one is braked first, because a LIN or CIRC path starts at rest.
_AT_REST = 1e-6  # rad/s


class _Sequence:
    """Two joint motions one after the other (a brake, then the motion that replaces the old one)."""

    def __init__(self, first, second) -> None:
        self.first, self.second = first, second
        self.duration = first.duration + second.duration

    def sample(self, t: float) -> JointReference:
        if t < self.first.duration:
            return self.first.sample(t)
        return self.second.sample(t - self.first.duration)


class Arm:
    """The iiwa as the cabinet drives it: ``tick()`` runs one control cycle of ``world.timestep``.

    Standard motions (``move_*``) run until they end, are replaced, stopped or broken by a monitor;
    servo motions (``servo_*``) stay active, holding their last target, until stopped.
    """

    def __init__(self, model, world, controller=None) -> None:
        self.model = model
        self.world = world
        self.dt = float(world.mj_model.opt.timestep)
        self.controller = controller or PositionController(model)
        self.full_limits = JointLimits.from_model(model)
        self.reference = JointReference.at_rest(world.q)
        self._motion = None          # a planned joint motion being followed
        self._elapsed = 0.0
        self._breakable = False      # standard motions obey monitors; brakes and servos do not
        self._joint_servo: Optional[JointServo] = None
        self._cartesian_servo: Optional[CartesianServo] = None
        self._tracker: Optional[CartesianToJoint] = None
        self._ticks_since_ik = 0
        #: Called every tick during a breakable motion; returning True breaks it (stop conditions).
        #: A monitor with a true ``idle`` attribute cannot fire now, and a tick need not ask it.
        self.monitors: List[Callable[["Arm"], bool]] = []
        #: Called with a message when a running motion fails (the cabinet reports it as an async error).
        self.on_motion_error: Optional[Callable[[str], None]] = None
        #: Called when a standard or servo motion starts, and when a standard motion ends by itself.
        self.on_motion_start: Optional[Callable[[], None]] = None
        self.on_motion_end: Optional[Callable[[], None]] = None
        self.broken = False          # the last standard motion was broken by a monitor
        self.failed = False          # the last motion was aborted by an error (e.g. a controller limit)
        # Python floats: the supervision runs every tick, on 7 values.
        self._safe_speed_list = (SAFETY_SPEED * model.v_max).tolist()
        self._speed_reserve_list = (SAFETY_EXCESS * model.v_max).tolist()
        self._safe_speed_min = min(self._safe_speed_list)
        self._speed_reserve_min = min(self._speed_reserve_list)
        self._safety_braking = False
        # The compiled servo loop's inputs and outputs, allocated once.
        self._ahead = np.empty((LOOP_TICKS, 12))            # a servo's Ruckig states x, ẋ per tick
        self._postures = np.empty((LOOP_TICKS, 3, N_AXES))  # the posture reference (q, q̇, q̈) per tick
        self._solved = np.zeros(LOOP_TICKS, dtype=np.bool_)  # ... and whether its posture IK ran on it
        self._loop_state = np.zeros(3, dtype=np.int64)   # refresh countdown, world quiet, exceeded bits
        self._times = np.zeros(1)                         # the last tick's start time
        self._ahead_joint = np.empty((LOOP_TICKS, 3, N_AXES))  # a joint motion's q, q̇, q̈ per tick

    # -- measurements ---------------------------------------------------------------------------

    @property
    def time(self) -> float:
        return self.world.time

    @property
    def q(self) -> np.ndarray:
        return self.world.q

    @property
    def qd(self) -> np.ndarray:
        return self.world.qd

    def tcp_pose(self):
        return self.model.tcp_pose(self.world.q)

    def reference_tcp_pose(self):
        return self.model.tcp_pose(self.reference.q)

    @property
    def motion_active(self) -> bool:
        """A motion is commanded: a standard motion (or its brake) runs, or a servo is alive."""
        return self._motion is not None or self.servo_active

    @property
    def motion_duration(self) -> float:
        """Planned duration [s] of the standard motion being executed (0 when there is none)."""
        return self._motion.duration if self._motion is not None else 0.0

    @property
    def servo_active(self) -> bool:
        return self._joint_servo is not None or self._cartesian_servo is not None

    # -- standard motions -------------------------------------------------------------------------

    def move_ptp(self, q_goal, limits: JointLimits) -> None:
        """Synchronized joint motion from the current reference (raises MotionError if impossible)."""
        released = self._released()
        self._start(JointPtp(released or self.reference, q_goal, limits), released)

    def move_lin(self, position, rotation, cartesian: CartesianLimits, joints: JointLimits) -> None:
        released = self._released()
        start, q_start = self._path_start(released or self.reference)
        p, r = self.model.tcp_pose(q_start)
        path = CartesianLin(p, r, position, rotation, cartesian)
        self._start(self._after(start, plan_cartesian_motion(path, self.model, q_start, joints)), released)

    def move_circ(self, auxiliary, end, cartesian: CartesianLimits, joints: JointLimits) -> None:
        released = self._released()
        start, q_start = self._path_start(released or self.reference)
        p, r = self.model.tcp_pose(q_start)
        path = CartesianCirc(p, r, auxiliary, end, cartesian)
        self._start(self._after(start, plan_cartesian_motion(path, self.model, q_start, joints)), released)

    def _path_start(self, reference: JointReference):
        """Where a path motion can begin: here, or where braking the current motion ends."""
        if np.abs(reference.qd).max() <= _AT_REST:
            return None, reference.q
        brake = Brake(reference, self.full_limits)
        return brake, brake.sample(brake.duration).q

    def _released(self) -> Optional[JointReference]:
        """Where a new motion starts when position control finds the arm blocked far from its
        reference (pressing into contact, or braked there by a safety stop): the arm's actual
        state, as a real controller takes over from the measured position after a stop. From the
        set-point inside the obstacle it would press on at full torque until the reference had
        passed the arm, and then let it go with a jolt. None: start from the reference."""
        if not isinstance(self.controller, PositionController):
            return None   # impedance modes are deflected on purpose: the spring keeps its set-point
        world, reference = self.world, self.reference
        # The arm's state is one tick ahead of the reference the last tick aimed it at.
        if max(map(abs, (world.q - reference.q - reference.qd * self.dt).tolist())) <= BLOCKED_DEVIATION:
            return None
        return JointReference(world.q, world.qd, _ZEROS)

    @staticmethod
    def _after(first, motion):
        return motion if first is None else _Sequence(first, motion)

    def _start(self, motion, released: Optional[JointReference] = None) -> None:
        self._drop_servos()
        if released is not None:
            self.reference = released
        # A motion starts from the reference the last tick used, i.e. its t = 0 is one tick ago:
        # sampling it at 0 again would hold the reference for a tick (a v·dt step back).
        self._motion, self._elapsed, self._breakable = motion, self.dt, True
        self.broken = self.failed = False
        self._started()

    def _started(self) -> None:
        self.controller.violation = None
        if self.on_motion_start is not None:
            self.on_motion_start()

    def set_controller(self, controller) -> None:
        """Switch the torque law; it follows the same reference from the next tick on."""
        controller.time = self.world.time
        self.controller = controller

    def rebase(self) -> None:
        """Hold where the arm actually is (after a mode change, so a stiffer law does not jump to
        a set-point the arm was pushed away from). Only when nothing moves."""
        if not self.motion_active and not self.reference.qd.any():
            self.reference = JointReference.at_rest(self.world.q)

    def place(self, q) -> None:
        """Stand the arm still at q with simulated time back at 0: a simulation host's reset, not
        a motion (nothing runs, nothing is broken or failed afterwards)."""
        self._motion = None
        self._joint_servo = self._cartesian_servo = self._tracker = None
        self._breakable = self._safety_braking = False
        self.broken = self.failed = False
        self.world.reset(q)
        self.reference = JointReference.at_rest(self.world.q)

    def stop(self) -> None:
        """Brake whatever moves to standstill as fast as the axes allow, and end any servo."""
        self._drop_servos()
        if np.abs(self.reference.qd).max() > _AT_REST or np.abs(self.reference.qdd).max() > _AT_REST:
            self._motion, self._elapsed = Brake(self.reference, self.full_limits), self.dt
        else:
            self._motion = None
        self._breakable = False

    # -- servo motions --------------------------------------------------------------------------

    def servo_joint(self, q_goal, limits: JointLimits) -> None:
        """Re-target the joint servo (created from the current reference on first use)."""
        if self._joint_servo is None:
            released = self._released()
            servo = JointServo(released or self.reference, limits, minimum_duration=0.001)
            servo.set_target(q_goal)     # an unreachable first target leaves no servo behind
            self._drop_servos()
            self._motion = None
            if released is not None:
                self.reference = released
            self._joint_servo, self.failed = servo, False
            self._started()
            return
        self._joint_servo.set_target(q_goal)

    def servo_cartesian(self, position, rotation, cartesian: CartesianLimits) -> None:
        """Re-target the Cartesian (straight-line) servo. A target the arm cannot reach along the
        line from the servo's reference raises MotionError, as a LIN to it would (the servo
        follows its previous target meanwhile)."""
        servo, released = self._cartesian_servo, None
        if servo is None:
            released = self._released()
            start = released or self.reference
            (start_position, start_rotation), posture = self.model.tcp_pose(start.q), start.q
        else:
            start_position, start_rotation = servo.reference.position, servo.reference.rotation
            posture = self._tracker.reference.q
        if _distance(position, start_position) <= SERVO_CHECK_STEP[0] and \
                rotation_angle(start_rotation, rotation) <= SERVO_CHECK_STEP[1]:
            solve_step(self.model, position, rotation, posture, where="at the servo target")   # one sample: the end
        else:
            line = CartesianLin(start_position, start_rotation, position, rotation, cartesian)
            solve_path(line, self.model, posture, step_length=SERVO_CHECK_STEP[0], step_angle=SERVO_CHECK_STEP[1])
        if servo is None:
            servo = CartesianServo(start_position, start_rotation, cartesian, minimum_duration=0.001)
            servo.set_target(position, rotation)
            self._drop_servos()
            self._motion = None
            if released is not None:
                self.reference = released
            self._cartesian_servo, self._tracker = servo, CartesianToJoint(self.model, self.reference)
            self._ticks_since_ik = 0
            self.failed = False
            self._started()
            return
        servo.set_target(position, rotation)

    def _drop_servos(self) -> None:
        if self._cartesian_servo is not None and self._ticks_since_ik > 0:
            # The posture was solved a few ticks ago: whatever follows starts from an exact one.
            try:
                self.reference = self._tracker.track(self._cartesian_servo.reference, self._ticks_since_ik * self.dt)
            except MotionError:
                pass
        self._joint_servo = self._cartesian_servo = self._tracker = None

    # -- the control cycle ----------------------------------------------------------------------

    def tick(self) -> None:
        # Tested here, not in the method: a PTP or a hold pays no extra call per tick for it.
        if self._cartesian_servo is not None and self._following_servo_tick():
            return
        reference = self._next_reference()
        self.reference = reference
        world, controller = self.world, self.controller
        controller.time = world.time
        world.step(controller.torque(reference, world.position, world.velocity))
        self._after_step()

    def run_ticks(self, count: int) -> None:
        """``count`` control cycles, the same as ``count`` calls of ``tick()``: a moving Cartesian
        servo under a law that follows the TCP runs its ticks between two posture IKs in one
        compiled loop (``_servo_ticks``), a planned joint motion or a hold under position control
        likewise (``_joint_ticks``, up to the tick that ends the motion); the others run one at a time."""
        while count > 0:
            if self._cartesian_servo is not None:
                done = self._loop_servo_ticks(count)
            elif self._joint_servo is None:        # a planned motion, or holding still
                done = self._loop_joint_ticks(count)
            else:
                done = 0
            if done == 0:
                self.tick()
                done = 1
            count -= done

    def _loop_servo_ticks(self, count: int) -> int:
        """Up to ``count`` ticks of a Cartesian servo (moving, or resting at its target between two
        targets of a stream) under a law that follows the TCP in one compiled call, with MuJoCo's
        step called from there (``native``); returns how many ran (0: none could, the caller
        ticks). Nothing a servo tick computes before its law depends on the physics: the servo's
        states come from its Ruckig plan and the posture IK of every POSTURE_IK_TICKS-th tick from
        those states and the IK before it. So they are computed first, as ``tick()`` would, in
        compiled code too (``CartesianServo.sample_ahead``, ``_servo_plan``), and the loop
        (``_servo_ticks``) runs the laws, the steps and the sensing. It leaves a tick to Python
        where it needs Python (a limit of the law exceeded, constraint rows other than contacts, a
        joint near its speed limit; an IK that fails ends the plan before its tick), and that tick
        is finished here as ``tick()`` would; tests/test_compiled.py checks that both give the
        same runs to the last bit."""
        servo, controller, world, tracker = self._cartesian_servo, self.controller, self.world, self._tracker
        if count < 2 or self._motion is not None or not controller.follows_cartesian or \
                not (servo.moving or servo.resting):
            return 0
        stepping = world.compiled_stepping()
        if stepping is None:
            return 0
        dt, ahead, postures, solved = self.dt, self._ahead, self._postures, self._solved
        start_posture, since = tracker.reference, self._ticks_since_ik
        n = servo.sample_ahead(dt, min(count, LOOP_TICKS), ahead)
        values = np.empty(18)
        n = _servo_plan(ahead, n, since, POSTURE_IK_TICKS, servo.start_rotation, values, start_posture.q,
                        start_posture.qd, dt, postures, solved, *tracker.arrays())
        if n < 2:                                   # not worth a call (or the IK fails now): tick() does it
            return 0
        model = controller.model
        pattern, pattern_on, pattern_start = controller.overlay_inputs()
        loop = self._loop_state
        loop[0], loop[1] = controller.refresh_countdown, world.quiet
        done, status = _servo_ticks(ahead, n, servo.start_rotation, values, model.chain, model.tool, world.position,
                                    world.velocity, world.acceleration, postures, pattern, pattern_on, pattern_start,
                                    *controller.law_arrays, controller.stop_on_max_force, world.command, loop,
                                    self._times, *stepping, dt, self._safe_speed_min, self._speed_reserve_min)
        ticked = done + (status != _LOOP_DONE)      # the last one perhaps unfinished
        servo.skip(dt, ticked)
        last = -1                                   # the last posture IK's tick among those
        for k in range(ticked):
            if solved[k]:
                last = k
        if last >= 0:
            tracker.reference = JointReference(postures[last, 0].copy(), postures[last, 1].copy(),
                                               postures[last, 2].copy())
        self._ticks_since_ik = ticked - 1 - last if last >= 0 else self._ticks_since_ik + ticked
        controller.time = float(self._times[0])
        controller.refresh_countdown, world.quiet = int(loop[0]), bool(loop[1])
        servo.reference = reference_of(values)
        if last == ticked - 1:                      # it ended on the posture IK's tick
            joint = tracker.reference
            self.reference = JointReference(joint.q, joint.qd, joint.qdd, servo.reference)
        else:
            posture = tracker.reference
            self.reference = JointReference(posture.q, posture.qd, _ZEROS, servo.reference)
        if status == _LOOP_EXCEEDED:                # before the step: the rest of the tick as in Python
            controller.report(int(loop[2]))
            world.step_commanded()
            self._after_step()
        elif status == _LOOP_SENSE:                 # stepped, not sensed
            world.finish_step()
            self._after_step()
        elif status == _LOOP_SUPERVISE:             # stepped and sensed, not supervised
            self._after_step()
        return ticked

    def _loop_joint_ticks(self, count: int) -> int:
        """Up to ``count`` ticks of a planned joint motion, or of holding still, under position
        control in one compiled call (``_joint_ticks``), while no stop condition may fire; returns
        how many ran (0: none could). As with ``_loop_servo_ticks``, a tick the loop leaves to
        Python is finished here, and tests/test_compiled.py compares the runs to the last bit."""
        motion, controller, world = self._motion, self.controller, self.world
        if type(controller) is not PositionController or count < 2 or \
                (self._breakable and any(not getattr(m, "idle", False) for m in self.monitors)):
            return 0
        stepping = world.compiled_stepping()
        if stepping is None:
            return 0
        dt, ahead = self.dt, self._ahead_joint
        ticks, n, times = min(count, LOOP_TICKS), 0, []
        if motion is None:
            hold = self._next_reference()
            if hold is not self.reference:        # not settled yet: the tick makes its reference
                return 0
            ahead[:ticks, 0], ahead[:ticks, 1], ahead[:ticks, 2] = hold.q, hold.qd, hold.qdd
            n = ticks
        else:
            elapsed, end = self._elapsed, motion.duration + 0.5 * dt
            sample_into = getattr(motion, "sample_into", None)
            while n < ticks:      # the references are the plan's: known ahead, up to the tick that ends it
                if sample_into is not None:
                    sample_into(elapsed, ahead[n])
                else:
                    reference = motion.sample(elapsed)
                    ahead[n, 0], ahead[n, 1], ahead[n, 2] = reference.q, reference.qd, reference.qdd
                elapsed += dt
                if elapsed > end:
                    break
                times.append(elapsed)
                n += 1
            if n < 2:
                return 0
        self._loop_state[1] = world.quiet
        done, status = _joint_ticks(ahead, n, controller.model.chain, world.position, world.velocity,
                                    world.acceleration, *controller.law_arrays, world.command, self._loop_state,
                                    self._times, *stepping, dt, self._safe_speed_min, self._speed_reserve_min,
                                    self._safety_braking)
        ticked = done + (status != _LOOP_DONE)
        if motion is not None:
            last = ahead[ticked - 1]
            self._elapsed = times[ticked - 1]
            self.reference = JointReference(last[0].copy(), last[1].copy(), last[2].copy())
        controller.time = float(self._times[0])
        world.quiet = bool(self._loop_state[1])
        if status == _LOOP_SENSE:
            world.finish_step()
            self._after_step()
        elif status == _LOOP_SUPERVISE:
            self._after_step()
        return ticked

    def _following_servo_tick(self) -> bool:
        """The tick of a moving Cartesian servo under a law that follows the TCP directly (every
        tick of the learning environments and of the overlay study, but the posture IK's), in
        fewer steps: the servo's reference, the law and the motors' command in one compiled call
        (``_servo_law``). The general tick's arithmetic in its order, so the same to the last bit
        (tests/test_compiled.py runs both). A Cartesian servo must exist; False, having done
        nothing: another case."""
        servo, controller = self._cartesian_servo, self.controller
        if self._motion is not None or not controller.follows_cartesian or not servo.moving \
                or self._ticks_since_ik + 1 >= POSTURE_IK_TICKS:
            return False
        x, xd = servo.advance(self.dt)
        world, model, values = self.world, controller.model, np.empty(18)
        controller.time = world.time
        pattern, pattern_time, refresh = controller.tick_inputs()
        posture = self._tracker.reference
        controller.report(_servo_law(tuple(x), tuple(xd), servo.start_rotation, values, model.chain, model.tool,
                                     world.position, world.velocity, posture.q, posture.qd, _ZEROS, pattern,
                                     pattern_time, *controller.law_arrays, refresh, world.command))
        servo.reference = reference_of(values)
        self._ticks_since_ik += 1
        self.reference = JointReference(posture.q, posture.qd, _ZEROS, servo.reference)
        world.step_commanded()
        self._after_step()
        return True

    def _after_step(self) -> None:
        """What follows the physics' step in every tick: the law's violations, the stop conditions
        of a standard motion and the safety supervision."""
        controller = self.controller
        if controller.violation is not None:
            violation, controller.violation = controller.violation, None
            if self.motion_active and self._breakable or self.servo_active:
                self.failed = True
                self._fail(violation)
        if self._breakable and self._motion is not None and self.monitors:
            for monitor in self.monitors:
                if monitor(self):
                    self.broken = True
                    self.stop()
                    break
        self._supervise()

    def _supervise(self) -> None:
        """Stop the arm when a joint nears its rated speed without being commanded to (an impedance
        mode yielding to a push or an overlay on a free DOF); planned motions may use the full speed."""
        if self._safety_braking:
            if self._motion is None:
                # Braked: hold where the arm is, as a real arm's brakes do. In contact the brake
                # ramp may end inside the obstacle, and holding that would press with full torque.
                self._safety_braking = False
                self.reference = JointReference.at_rest(self.world.q)
            return
        world, dt = self.world, self.dt
        qd, qdd = world.velocity, world.acceleration
        if not _near_speed_limit(qd, qdd, self.reference.qd, dt, self._safe_speed_min, self._speed_reserve_min):
            return
        speeds, accelerations = qd.tolist(), qdd.tolist()
        for joint, (v, a, commanded, safe, reserve) in enumerate(zip(
                speeds, accelerations, self.reference.qd.tolist(), self._safe_speed_list, self._speed_reserve_list)):
            speed = max(abs(v), abs(v + a * dt))
            if speed > safe and speed > abs(commanded) + reserve:
                self.safety_stop(f"safety stop: joint A{joint + 1} at {v:.3f} rad/s, "
                                 f"commanded {commanded:.3f} rad/s, near its speed limit")
                return

    def safety_stop(self, reason: str) -> None:
        """Brake from where the arm actually is under stiff position control, whatever the mode.

        The next motion (or mode change) brings the configured controller back."""
        self._drop_servos()
        actual = JointReference(self.world.q, self.world.qd, _ZEROS)
        self.reference = actual
        self.controller = PositionController(self.model)
        self.controller.time = self.world.time
        self._motion, self._elapsed, self._breakable = Brake(actual, self.full_limits), 0.0, False  # starts now
        self._safety_braking = True
        self.failed = True
        log.warning("%s", reason)
        if self.on_motion_error is not None:
            self.on_motion_error(reason)

    def _next_reference(self) -> JointReference:
        dt = self.dt
        if self._motion is not None:
            motion = self._motion
            reference = motion.sample(self._elapsed)
            self._elapsed += dt
            if self._elapsed > motion.duration + 0.5 * dt:
                standard, self._motion, self._breakable = self._breakable, None, False
                if standard and self.on_motion_end is not None:
                    self.on_motion_end()
            return reference
        if self._joint_servo is not None:
            return self._joint_servo.step(dt)
        if self._cartesian_servo is not None:
            target = self._cartesian_servo.step(dt)
            self._ticks_since_ik += 1
            if self.controller.follows_cartesian and self._ticks_since_ik < POSTURE_IK_TICKS:
                posture = self._tracker.reference
                return JointReference(posture.q, posture.qd, _ZEROS, target)
            try:
                joint = self._tracker.track(target, self._ticks_since_ik * dt)
            except MotionError as error:
                self._fail(f"Cartesian servo target unreachable: {error}")
                return self.reference
            self._ticks_since_ik = 0
            return JointReference(joint.q, joint.qd, joint.qdd, target)
        reference = self.reference
        if reference.cartesian is None:
            if reference.qd is _ZEROS:
                return reference                  # holding still already: the cheap common case
            if not reference.qd.any():
                return JointReference(reference.q, _ZEROS, reference.qdd)
        return JointReference(reference.q, _ZEROS, _ZEROS)

    def _fail(self, message: str) -> None:
        log.warning("%s", message)
        self.stop()
        if self.on_motion_error is not None:
            self.on_motion_error(message)


@jit
def _servo_law(x, xd, start_rotation, values, chain, tool, q, qd, ref_q, ref_qd, ref_qdd, pattern, pattern_time,
               settings, dynamics, work, out, refresh, command):
    """A Cartesian servo's reference from its Ruckig state into ``values`` (``_servo_reference``),
    then the Cartesian impedance law towards it (``_cartesian_law``), its torque into the motors'
    ``command``; returns the law's exceeded-limit bits."""
    _servo_reference(x, xd, start_rotation, values)
    exceeded = _cartesian_law(chain, tool, q, qd, ref_q, ref_qd, ref_qdd, True, values[:3],
                              values[3:12].reshape((3, 3)), values[12:15], values[15:], pattern, pattern_time,
                              settings, dynamics, refresh, work, out)
    for i in range(command.shape[0]):
        command[i] = out[0, i]
    return exceeded


@jit
def _servo_plan(ahead, n, since, ik_ticks, start_rotation, values, q_start, qd_start, dt, postures, solved, chain,
                tool, q_min, q_max, tol2, unlocked, max_step, damping):
    """The posture references of ``n`` servo ticks with the Ruckig states ``ahead``, as
    ``Arm._next_reference`` makes them: the previous posture IK's q and q̇ (and no q̈), and every
    ``ik_ticks``-th tick (counting on from ``since``) a new one (``track_arrays``: CartesianToJoint.track)
    towards that tick's reference, marked in ``solved``. Returns how many ticks are planned: all
    ``n`` but when a posture IK fails, up to that tick (which then fails in Python)."""
    q, qd = q_start.copy(), qd_start.copy()
    for k in range(n):
        if since + 1 < ik_ticks:
            since += 1
            postures[k, 0], postures[k, 1], postures[k, 2] = q, qd, 0.0
            solved[k] = False
            continue
        _servo_reference(ahead[k, :6], ahead[k, 6:], start_rotation, values)
        reached, q, qd, qdd = track_arrays(values[:3], values[3:12].reshape((3, 3)), values[12:15], values[15:], q,
                                           qd, (since + 1) * dt, chain, tool, q_min, q_max, tol2, unlocked, max_step,
                                           damping)
        if not reached:
            return k
        since = 0
        postures[k, 0], postures[k, 1], postures[k, 2] = q, qd, qdd
        solved[k] = True
    return n


# How _servo_ticks ended: all its ticks done, or the last one stopped where Python takes over.
_LOOP_DONE, _LOOP_EXCEEDED, _LOOP_SENSE, _LOOP_SUPERVISE = 0, 1, 2, 3


@jit
def _servo_ticks(ahead, n, start_rotation, values, chain, tool, q, qd, qdd, postures, pattern,
                 pattern_on, pattern_start, settings, dynamics, work, out, stop_on_force, command, loop, times, step,
                 model, data,
                 counts, time, qfrc_constraint, qfrc_contact, qfrc_push, start, estimate, gain, velocity,
                 speed_limit, dt, safe_speed, reserve):
    """``n`` ticks of a Cartesian servo (``Arm._following_servo_tick``, and the posture IK's ticks)
    with the servo's Ruckig states ``ahead`` (rows x, ẋ) and the posture references ``postures``
    (q, q̇, q̈ per tick), World.step_commanded's step and sensing, and the arm's supervision bound,
    in the same order and arithmetic. ``loop`` carries the law's refresh countdown and the world's quiet
    flag in and out (and the exceeded bits out, when they name a violation: path deviation,
    velocity, or the control force with ``stop_on_force``), ``times`` the last tick's start time. Returns
    (ticks done, how the loop ended: _LOOP_*); unless done, the tick after those is left for
    Python to finish from where the status says."""
    countdown, quiet = loop[0], loop[1] != 0
    for k in range(n):
        now = time[0]
        times[0] = now
        refresh = countdown <= 0
        if refresh:
            countdown = MODEL_UPDATE_TICKS
        countdown -= 1
        exceeded = _servo_law(ahead[k, :6], ahead[k, 6:], start_rotation, values, chain, tool, q, qd, postures[k, 0],
                              postures[k, 1], postures[k, 2], pattern, now - pattern_start if pattern_on else 0.0,
                              settings, dynamics, work, out, refresh, command)
        if exceeded >> 6 != 0 or (exceeded != 0 and stop_on_force):
            loop[0], loop[1], loop[2] = countdown, quiet, exceeded
            return k, _LOOP_EXCEEDED
        sensed, quiet = step_and_sense(step, model, data, counts, qfrc_constraint, qfrc_contact, qfrc_push, start,
                                       estimate, gain, velocity, speed_limit, quiet)
        if not sensed:
            loop[0], loop[1] = countdown, quiet
            return k, _LOOP_SENSE
        if _near_speed_limit(qd, qdd, postures[k, 1], dt, safe_speed, reserve):
            loop[0], loop[1] = countdown, quiet
            return k, _LOOP_SUPERVISE
    loop[0], loop[1] = countdown, quiet
    return n, _LOOP_DONE


@jit
def _joint_ticks(ahead, n, chain, q, qd, qdd, kp, kd, work, torque, command, loop, times, step, model, data,
                  counts, time, qfrc_constraint, qfrc_contact, qfrc_push, start, estimate, gain, velocity,
                  speed_limit, dt, safe_speed, reserve, braking):
    """``n`` ticks of a planned joint motion or a hold under position control (``_position_law``)
    with their references ``ahead`` (q, q̇, q̈ per tick), stepped, sensed and supervised as ``_servo_ticks``
    does (a brake's ticks are not supervised: ``braking``). ``loop[1]`` carries the world's quiet
    flag in and out, ``times`` the last tick's start time. Returns (ticks done, _LOOP_*)."""
    quiet = loop[1] != 0
    for k in range(n):
        times[0] = time[0]
        _position_law(chain, q, qd, ahead[k, 0], ahead[k, 1], ahead[k, 2], kp, kd, work, torque)
        for i in range(command.shape[0]):
            command[i] = torque[i]
        sensed, quiet = step_and_sense(step, model, data, counts, qfrc_constraint, qfrc_contact, qfrc_push, start,
                                       estimate, gain, velocity, speed_limit, quiet)
        if not sensed:
            loop[1] = quiet
            return k, _LOOP_SENSE
        if not braking and _near_speed_limit(qd, qdd, ahead[k, 1], dt, safe_speed, reserve):
            loop[1] = quiet
            return k, _LOOP_SUPERVISE
    loop[1] = quiet
    return n, _LOOP_DONE


@jit
def _near_speed_limit(qd, qdd, commanded, dt, safe_speed, reserve):
    """Bounds over all joints first: on this tick's and the next's speed, and on how much faster
    than commanded a joint may be. Below the lowest thresholds nothing needs a closer look (a
    planned motion lags by ~1e-4 rad/s)."""
    change = 0.0
    for i in range(qd.shape[0]):
        change = max(change, abs(qdd[i]) * dt)
    fastest = excess = 0.0
    for i in range(qd.shape[0]):
        fastest = max(fastest, abs(qd[i]))
        excess = max(excess, abs(qd[i] - commanded[i]))
    return fastest + change > safe_speed and excess + change > reserve


def _distance(a, b) -> float:
    """|a − b| of two 3-vectors, in plain floats (numpy costs microseconds on three numbers)."""
    (x, y, z), (u, v, w) = a.tolist(), b.tolist()
    return math.sqrt((x - u) ** 2 + (y - v) ** 2 + (z - w) ** 2)


_ZEROS = np.zeros(7)
