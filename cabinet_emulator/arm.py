"""The simulated arm: plant, controller and the motion being executed, advanced one control tick at a time.

The arm knows motions and torques, not the protocol: the cabinet decides what to start and the clock
decides when to tick. Every reference the controller sees comes from a planned motion, a servo or
the hold position, so a new motion always starts from the current reference (continuous position,
velocity and acceleration).
"""

from __future__ import annotations

import logging
from typing import Callable, List, Optional

import numpy as np

from .control import PositionController
from .motion import (
    Brake, CartesianCirc, CartesianLimits, CartesianLin, CartesianServo, CartesianToJoint,
    JointLimits, JointPtp, JointReference, JointServo, MotionError, plan_cartesian_motion,
)

__all__ = ["Arm"]

log = logging.getLogger("cabinet_emulator.arm")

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
        #: Called every tick during a breakable motion; returning True breaks it (stop conditions).
        self.monitors: List[Callable[["Arm"], bool]] = []
        #: Called with a message when a running motion fails (the cabinet reports it as an async error).
        self.on_motion_error: Optional[Callable[[str], None]] = None
        self.broken = False          # the last standard motion was broken by a monitor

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
    def servo_active(self) -> bool:
        return self._joint_servo is not None or self._cartesian_servo is not None

    # -- standard motions -------------------------------------------------------------------------

    def move_ptp(self, q_goal, limits: JointLimits) -> None:
        """Synchronized joint motion from the current reference (raises MotionError if impossible)."""
        self._start(JointPtp(self.reference, q_goal, limits))

    def move_lin(self, position, rotation, cartesian: CartesianLimits, joints: JointLimits) -> None:
        start, q_start = self._path_start()
        p, r = self.model.tcp_pose(q_start)
        path = CartesianLin(p, r, position, rotation, cartesian)
        self._start(self._after(start, plan_cartesian_motion(path, self.model, q_start, joints)))

    def move_circ(self, auxiliary, end, cartesian: CartesianLimits, joints: JointLimits) -> None:
        start, q_start = self._path_start()
        p, r = self.model.tcp_pose(q_start)
        path = CartesianCirc(p, r, auxiliary, end, cartesian)
        self._start(self._after(start, plan_cartesian_motion(path, self.model, q_start, joints)))

    def _path_start(self):
        """Where a path motion can begin: here, or where braking the current motion ends."""
        if np.abs(self.reference.qd).max() <= _AT_REST:
            return None, self.reference.q
        brake = Brake(self.reference, self.full_limits)
        return brake, brake.sample(brake.duration).q

    @staticmethod
    def _after(first, motion):
        return motion if first is None else _Sequence(first, motion)

    def _start(self, motion, breakable: bool = True) -> None:
        self._drop_servos()
        self._motion, self._elapsed, self._breakable = motion, 0.0, breakable
        if breakable:
            self.broken = False

    def stop(self) -> None:
        """Brake whatever moves to standstill as fast as the axes allow, and end any servo."""
        self._drop_servos()
        if np.abs(self.reference.qd).max() > _AT_REST or np.abs(self.reference.qdd).max() > _AT_REST:
            self._motion, self._elapsed = Brake(self.reference, self.full_limits), 0.0
        else:
            self._motion = None
        self._breakable = False

    # -- servo motions --------------------------------------------------------------------------

    def servo_joint(self, q_goal, limits: JointLimits) -> None:
        """Re-target the joint servo (created from the current reference on first use)."""
        if self._joint_servo is None:
            self._drop_servos()
            self._motion = None
            self._joint_servo = JointServo(self.reference, limits, minimum_duration=0.001)
        self._joint_servo.set_target(q_goal)

    def servo_cartesian(self, position, rotation, cartesian: CartesianLimits) -> None:
        """Re-target the Cartesian (straight-line) servo."""
        if self._cartesian_servo is None:
            self._drop_servos()
            self._motion = None
            p, r = self.model.tcp_pose(self.reference.q)
            self._cartesian_servo = CartesianServo(p, r, cartesian, minimum_duration=0.001)
            self._tracker = CartesianToJoint(self.model, self.reference)
        self._cartesian_servo.set_target(position, rotation)

    def _drop_servos(self) -> None:
        self._joint_servo = self._cartesian_servo = self._tracker = None

    # -- the control cycle ----------------------------------------------------------------------

    def tick(self) -> None:
        reference = self._next_reference()
        self.reference = reference
        world = self.world
        world.step(self.controller.torque(reference, world.q, world.qd))
        if self._breakable and self._motion is not None and self.monitors:
            if any(monitor(self) for monitor in self.monitors):
                self.broken = True
                self.stop()

    def _next_reference(self) -> JointReference:
        dt = self.dt
        if self._motion is not None:
            motion = self._motion
            reference = motion.sample(self._elapsed)
            self._elapsed += dt
            if self._elapsed > motion.duration + 0.5 * dt:
                self._motion = None
                self._breakable = False
            return reference
        if self._joint_servo is not None:
            return self._joint_servo.step(dt)
        if self._cartesian_servo is not None:
            try:
                return self._tracker.track(self._cartesian_servo.step(dt), dt)
            except MotionError as error:
                self._fail(f"Cartesian servo target unreachable: {error}")
                return self.reference
        return JointReference(self.reference.q, _ZEROS, _ZEROS) if self.reference.qd.any() else self.reference

    def _fail(self, message: str) -> None:
        log.warning("%s", message)
        self.stop()
        if self.on_motion_error is not None:
            self.on_motion_error(message)


_ZEROS = np.zeros(7)
