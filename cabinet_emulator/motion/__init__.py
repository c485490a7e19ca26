"""Trajectories of the emulated cabinet: PTP, LIN, LIN_REL, CIRC, servoing and braking.

Everything is SI (m, rad, s); the cabinet converts the protocol's mm before it calls in here.

* Joint motions (`JointPtp`, `Brake`, `PlannedCartesianMotion`) are planned once and then sampled:
  ``motion.sample(t) -> JointReference`` with t in seconds since the motion started. Past
  ``motion.duration`` a sample is the final state at rest.
* Cartesian motions (`CartesianLin`, `CartesianCirc`) are a geometric path p(u), R(u), u ∈ [0, 1],
  driven by one jerk-limited Ruckig profile u(t). Because every component follows the same u, the
  TCP stays on the line or arc exactly and the orientation arrives with the position.
  `plan_cartesian_motion` checks a Cartesian motion against the arm (IK along the whole path, joint
  limits, joint velocity and acceleration), slows it down if the joints need it, and returns a
  joint-space motion the position controller can follow.
* Servo motions (`JointServo`, `CartesianServo`) are re-targeted at any time and stepped
  (``step(dt)``); `CartesianToJoint` turns their Cartesian references into joint references.
"""

from __future__ import annotations

from .base import (
    MotionError, InvalidMotionParameter, UnreachableTarget, DegeneratePath, JointReference,
    CartesianReference, JointLimits, CartesianLimits, JointMotion, N_AXES,
)
from .joint import JointPtp, Brake
from .cartesian import CartesianLin, CartesianCirc, lin_rel_goal
from .tracking import CartesianToJoint, plan_cartesian_motion, PlannedCartesianMotion, solve_path, solve_step
from .servo import JointServo, CartesianServo

__all__ = [
    "MotionError",
    "InvalidMotionParameter",
    "UnreachableTarget",
    "DegeneratePath",
    "JointReference",
    "CartesianReference",
    "JointLimits",
    "CartesianLimits",
    "JointMotion",
    "JointPtp",
    "Brake",
    "CartesianLin",
    "CartesianCirc",
    "lin_rel_goal",
    "CartesianToJoint",
    "plan_cartesian_motion",
    "solve_path",
    "solve_step",
    "PlannedCartesianMotion",
    "JointServo",
    "CartesianServo",
    "N_AXES",
]
