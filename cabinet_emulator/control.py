"""Torque laws of the emulated cabinet: each turns a reference and the measured state into joint torques.

A controller is a small object with ``torque(reference, q, qd) -> τ`` (see ``Controller``); the arm
calls it once per control tick, so new laws (joint impedance, Cartesian impedance, overlays) slot in beside
the position controller without touching the arm.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from .settings import NO_LIMIT

__all__ = ["Controller", "PositionController", "JointImpedanceController", "CartesianImpedanceController"]


class Controller:
    """What the arm and the cabinet expect of every torque law (the defaults are the plain case)."""

    time = 0.0                 # s, set by the arm every tick
    violation = None           # a message when a limit of the law asks to abort the motion
    follows_cartesian = False  # takes a reference's TCP pose directly when it carries one
    pattern = None             # the overlay ForcePattern, for the sine mode
    pattern_start = None       # when that pattern (re)started; None: not running

    def torque(self, reference, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        raise NotImplementedError


class PositionController(Controller):
    """Stiff joint-space tracking, as KUKA's position controller behaves: computed torque.

    τ = RNEA(q, q̇, q̈_ref + Kp·e + Kd·ė) with Kp = ω², Kd = 2ω (critically damped error dynamics).
    Pinocchio is the controller's own model of the arm, as the real cabinet has one; the plant is
    MuJoCo, so model and plant agree but are separate code paths.
    """

    def __init__(self, model, bandwidth: float = 200.0) -> None:
        # ω·dt must stay well below ~0.8 at 1 ms for the discrete loop to be stable; 200 rad/s
        # tracks a PTP to ~1e-4 rad with a wide margin.
        self.model = model
        self.kp = bandwidth * bandwidth
        self.kd = 2.0 * bandwidth

    def torque(self, reference, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        # In place: the tick is Python, where each temporary array costs a few tenths of a µs.
        acceleration = reference.q - q
        acceleration *= self.kp
        acceleration += reference.qdd
        rate_error = reference.qd - qd
        rate_error *= self.kd
        acceleration += rate_error
        return self.model.rnea(q, qd, acceleration)


class JointImpedanceController(Controller):
    """A spring-damper per joint around the reference, with the arm's dynamics compensated.

    τ = RNEA(q, q̇, q̈_ref) + K·(q_ref − q) + D·(q̇_ref − q̇), D_i = 2·ζ_i·√(K_i·M_ii): at rest an
    external torque τ_ext deflects joint i by τ_ext,i / K_i exactly, since gravity is compensated
    at the measured position.
    """

    def __init__(self, model, stiffness, damping_ratio) -> None:
        self.model = model
        self.stiffness = np.array(stiffness, dtype=np.float64)
        self.damping_ratio = np.array(damping_ratio, dtype=np.float64)
        self._damping_factor = 4.0 * self.damping_ratio**2 * self.stiffness   # D² = 4ζ²·K·M_ii

    def torque(self, reference, q, qd):
        damping = np.sqrt(self._damping_factor * self.model.mass_diagonal(q))
        torque = self.model.rnea(q, qd, reference.qdd)
        torque += self.stiffness * (reference.q - q)
        torque += damping * (reference.qd - qd)
        return torque


# How often the Cartesian controller refreshes its pose-dependent dynamics (Λ, damping, projector).
MODEL_UPDATE_TICKS = 10


class CartesianImpedanceController(Controller):
    """A spring-damper at the TCP, in the TCP frame, around the pose of the reference.

    F = K·e + D·ė + F_add + F_overlay(t), clamped to the maximum control force, applied as
    τ = Jᵀ·F + M(q)·q̈_ref + C(q, q̇)·q̇ + g(q) + τ_null. The damping of each DOF is D_i = 2·ζ_i·√(K_i·Λ_ii) with
    Λ the operational-space inertia at the TCP (a unit-mass damping is unstable on the light wrist
    at 1 ms). The null-space term (I − Jᵀ·Λ·J·M⁻¹)·(K_n·(q_ref − q) − D_n·q̇) holds the elbow at the
    reference without changing the TCP's behaviour.

    The spring follows the reference of whatever motion runs (PTP, LIN, CIRC, servo): its set-point
    is the TCP pose of the joint reference. Limits that abort the motion (maximum control force
    with a stop condition, maximum Cartesian velocity, maximum path deviation) are reported in
    ``violation`` for the arm to act on.
    """

    follows_cartesian = True   # takes a reference's TCP pose directly when it carries one

    def __init__(self, model, parameters, pattern=None) -> None:
        self.model = model
        p = parameters
        self.stiffness = np.array(p.stiffness, dtype=np.float64)
        self.damping_ratio = np.array(p.damping, dtype=np.float64)
        self.null_stiffness = float(p.null_space_stiffness)
        self.null_damping_ratio = float(p.null_space_damping)
        self.additional_force = np.array(p.additional_control_force, dtype=np.float64)
        self.max_force = np.array(p.max_control_force, dtype=np.float64)
        self.stop_on_max_force = bool(p.stop_on_max_control_force)
        # Wire units are mm and mm/s for the translational limits; the control law is SI.
        scale = np.array([1e-3] * 3 + [1.0] * 3)
        self.max_velocity = np.array(p.max_cartesian_velocity, dtype=np.float64) * scale
        self.max_deviation = np.array(p.max_path_deviation, dtype=np.float64) * scale
        self.position_limit = np.array(getattr(p, "position_limit", np.full(6, np.inf)), dtype=np.float64) * scale
        # Checks that cannot trigger at the 1e6 "no limit" stand-ins are skipped (cost per tick).
        self._limits_force = bool(np.any(self.max_force < NO_LIMIT))
        self._limits_velocity = bool(np.any(self.max_velocity < NO_LIMIT * 1e-3))
        self._limits_deviation = bool(np.any(self.max_deviation < NO_LIMIT * 1e-3))
        self._limits_position = bool(np.any(self.position_limit < NO_LIMIT * 1e-3))
        self.pattern = pattern          # a ForcePattern, or None
        self.last_force = np.zeros(6)   # the controller's TCP wrench, TCP frame (for tests and logs)
        self._additional = bool(np.any(self.additional_force != 0.0))
        self._r6 = np.zeros((6, 6))
        self._base = np.zeros((2, 6))
        self._error = np.zeros(6)
        self._null_state = np.zeros(14)
        self._null_map = np.zeros((7, 14))
        self._ticks_to_update = 0


    def overlay_force(self, deviation: np.ndarray) -> np.ndarray:
        if self.pattern is None or self.pattern_start is None:
            return _ZERO6
        force = self.pattern.force(self.time - self.pattern_start)
        if not self._limits_position:
            return force
        # The position limit bounds the deflection the overlay may cause: past it, the overlay
        # stops pushing outward on that DOF (it may still pull back).
        outward = (np.abs(deviation) >= self.position_limit) & (np.sign(force) == np.sign(deviation))
        if outward.any():
            force = np.where(outward, 0.0, force)
        return force

    def torque(self, reference, q, qd):
        # Written for few numpy calls (each costs a few tenths of a microsecond at these sizes, and
        # `a @ b` three times `a.dot(b)`): error and rate share one 2×6 array and one change of frame.
        model = self.model
        position, rotation, jacobian = model.tcp_pose_and_jacobian(q)
        cartesian = reference.cartesian
        if cartesian is None:
            ref_position, ref_rotation = model.tcp_pose(reference.q)
        else:
            ref_position, ref_rotation = cartesian.position, cartesian.rotation
        # Base → TCP frame, columns in the DOF order X, Y, Z, A, B, C (A, B, C about z, y, x).
        r6 = self._r6
        r6[:3, :3] = rotation
        r6[3:, 3:] = rotation[:, ::-1]
        base = self._base            # rows: pose error and its rate, base frame
        np.subtract(ref_position, position, out=base[0, :3])
        base[0, 3:] = pin.log3(ref_rotation.dot(rotation.T))
        if cartesian is not None:
            base[1, :3] = cartesian.linear_velocity
            base[1, 3:] = cartesian.angular_velocity
        elif reference.qd.any():
            base[1] = model.jacobian(reference.q).dot(reference.qd)
        else:
            base[1] = 0.0
        twist = jacobian.dot(qd)
        base[1] -= twist
        error, error_rate = base.dot(r6)
        if self._ticks_to_update <= 0:
            self._update_dynamics(q, jacobian, r6)
        self._ticks_to_update -= 1
        force = self.stiffness * error
        force += self._damping * error_rate
        if self._additional:
            force += self.additional_force
        self._error = error
        if self.pattern_start is not None:
            force += self.overlay_force(-error)
        if self._limits_force and (np.abs(force) > self.max_force).any():
            over = np.abs(force) > self.max_force
            if self.stop_on_max_force:
                self.violation = f"maximum control force exceeded on {_dofs(over)}"
            force = np.clip(force, -self.max_force, self.max_force)
        self.last_force = force
        if self._limits_velocity:
            velocity = np.abs(twist.dot(r6))
            if (velocity > self.max_velocity).any():
                self.violation = f"maximum Cartesian velocity exceeded on {_dofs(velocity > self.max_velocity)}"
        if self._limits_deviation and (np.abs(error) > self.max_deviation).any():
            self.violation = f"maximum path deviation exceeded on {_dofs(np.abs(error) > self.max_deviation)}"
        null = self._null_state
        np.subtract(reference.q, q, out=null[:7])
        null[7:] = qd
        # The arm's own dynamics along the reference (M·q̈_ref + C·q̇ + g) are fed forward, so the
        # spring only answers external forces and tracking error.
        torque = r6.dot(force).dot(jacobian)
        torque += model.rnea(q, qd, reference.qdd)
        torque += self._null_map.dot(null)
        return torque

    @property
    def last_deviation(self) -> np.ndarray:
        """Where the TCP is relative to its set-point in the last tick (TCP frame, DOF order)."""
        return -self._error

    def _update_dynamics(self, q, jacobian, r6) -> None:
        """Operational-space inertia, damping and null-space projector. They change with the pose
        only, slowly next to the 1 ms tick, so they are refreshed every MODEL_UPDATE_TICKS (M⁻¹, a
        6×6 inversion and the projector would otherwise dominate the control cycle)."""
        mass_inv = self.model.mass_matrix_inverse(q)
        jm = jacobian.dot(mass_inv)
        lam = np.linalg.inv(jm.dot(jacobian.T) + _LAMBDA_REGULARISATION)   # base frame
        lam_tcp = (r6 * lam.dot(r6)).sum(axis=0)                          # diag(R6ᵀ Λ R6), DOF order
        self._damping = 2.0 * self.damping_ratio * np.sqrt(self.stiffness * np.maximum(lam_tcp, 0.0))
        null_damping = 2.0 * self.null_damping_ratio * np.sqrt(self.null_stiffness * self.model.mass_diagonal(q))
        projector = _EYE7 - jacobian.T.dot(lam).dot(jm)
        # τ_null = P·(K_n·(q_ref − q) − D_n·q̇) as one product with the stacked (q_ref − q, q̇).
        np.multiply(projector, self.null_stiffness, out=self._null_map[:, :7])
        np.multiply(projector, -null_damping, out=self._null_map[:, 7:])
        self._ticks_to_update = MODEL_UPDATE_TICKS


_ZERO6 = np.zeros(6)
_EYE7 = np.eye(7)
_LAMBDA_REGULARISATION = 1e-9 * np.eye(6)   # keeps Λ = (J M⁻¹ Jᵀ)⁻¹ finite at a singularity


def _dofs(mask) -> str:
    return ", ".join(name for name, hit in zip(("X", "Y", "Z", "A", "B", "C"), mask) if hit)
