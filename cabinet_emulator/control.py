"""Torque laws of the emulated cabinet: each turns a reference and the measured state into joint torques.

A controller is a small object with ``torque(reference, q, qd) -> τ`` (see ``Controller``); the arm
calls it once per control tick, so new laws (joint impedance, Cartesian impedance, overlays) slot in beside
the position controller without touching the arm.
"""

from __future__ import annotations

import numpy as np

from .jit import jit
from .model.chain import forward, jacobian, local_rotations, log3, mass_matrix, rnea, spd_inverse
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
        return _position_law(self.model.chain, q, qd, reference.q, reference.qd, reference.qdd, self.kp, self.kd)


@jit
def _position_law(chain, q, qd, ref_q, ref_qd, ref_qdd, kp, kd):
    acceleration = np.empty(q.shape[0])
    for i in range(q.shape[0]):
        acceleration[i] = ref_qdd[i] + kp * (ref_q[i] - q[i]) + kd * (ref_qd[i] - qd[i])
    return rnea(chain, local_rotations(chain, q), qd, acceleration)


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
        return _joint_impedance_law(self.model.chain, self.model.tool, q, qd, reference.q, reference.qd,
                                    reference.qdd, self.stiffness, self._damping_factor)


@jit
def _joint_impedance_law(chain, tool, q, qd, ref_q, ref_qd, ref_qdd, stiffness, damping_factor):
    local = local_rotations(chain, q)
    rotations, origins = forward(chain, tool, local)
    mass = mass_matrix(chain, rotations, origins)
    torque = rnea(chain, local, qd, ref_qdd)
    for i in range(q.shape[0]):
        damping = np.sqrt(damping_factor[i] * mass[i, i])
        torque[i] += stiffness[i] * (ref_q[i] - q[i]) + damping * (ref_qd[i] - qd[i])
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
        self.pattern = pattern          # a ForcePattern, or None
        # The law's settings as one array (rows: K, ζ, additional force, maximum force, velocity and
        # deviation, the overlay's position limit, then K_n, ζ_n and whether the maximum force
        # stops). A limit vector that holds only the 1e6 "no limit" stand-ins cannot trigger, so
        # it goes in as infinity, as if absent.
        def limit(values, no_limit):
            return values if np.any(values < no_limit) else np.full(6, np.inf)
        self._settings = np.array([
            self.stiffness, self.damping_ratio, self.additional_force, limit(self.max_force, NO_LIMIT),
            limit(self.max_velocity, NO_LIMIT * 1e-3), limit(self.max_deviation, NO_LIMIT * 1e-3),
            limit(self.position_limit, NO_LIMIT * 1e-3),
            [self.null_stiffness, self.null_damping_ratio, float(self.stop_on_max_force), 0.0, 0.0, 0.0]])
        # Pose-dependent dynamics kept between refreshes: rows 0-6 the null-space map, row 7 the
        # damping D of the six DOFs.
        self._dynamics = np.zeros((8, 14))
        self._out = np.zeros((3, 7))    # the last tick's torque, TCP wrench and pose error
        self._ticks_to_update = 0

    @property
    def last_force(self) -> np.ndarray:
        """The controller's TCP wrench in the last tick (TCP frame, DOF order; for tests and logs)."""
        return self._out[1, :6].copy()

    def overlay_force(self, deviation: np.ndarray) -> np.ndarray:
        """The overlay's force now, with the TCP at ``deviation`` from its set-point."""
        if self.pattern is None or self.pattern_start is None:
            return _ZERO6.copy()
        force = self.pattern.force(self.time - self.pattern_start)
        _limit_overlay(force, np.asarray(deviation, dtype=np.float64), self._settings[6])
        return force

    def torque(self, reference, q, qd):
        model, cartesian = self.model, reference.cartesian
        overlay = _ZERO6
        if self.pattern_start is not None and self.pattern is not None:
            overlay = self.pattern.force(self.time - self.pattern_start)
        refresh = self._ticks_to_update <= 0
        if refresh:
            self._ticks_to_update = MODEL_UPDATE_TICKS
        self._ticks_to_update -= 1
        if cartesian is None:
            exceeded = _cartesian_law(model.chain, model.tool, q, qd, reference.q, reference.qd, reference.qdd,
                                      False, _ZERO3, _EYE3, _ZERO3, _ZERO3, overlay, self._settings,
                                      self._dynamics, refresh, self._out)
        else:
            exceeded = _cartesian_law(model.chain, model.tool, q, qd, reference.q, reference.qd, reference.qdd,
                                      True, cartesian.position, cartesian.rotation, cartesian.linear_velocity,
                                      cartesian.angular_velocity, overlay, self._settings, self._dynamics,
                                      refresh, self._out)
        if exceeded:
            # As checked in this order, the last one found names the violation.
            if exceeded >> 12:
                self.violation = f"maximum path deviation exceeded on {_dofs(exceeded >> 12)}"
            elif exceeded >> 6 & 63:
                self.violation = f"maximum Cartesian velocity exceeded on {_dofs(exceeded >> 6 & 63)}"
            elif self.stop_on_max_force:
                self.violation = f"maximum control force exceeded on {_dofs(exceeded & 63)}"
        return self._out[0].copy()

    @property
    def last_deviation(self) -> np.ndarray:
        """Where the TCP is relative to its set-point in the last tick (TCP frame, DOF order)."""
        return -self._out[2, :6]


@jit
def _limit_overlay(force, deviation, position_limit):
    """The position limit bounds the deflection the overlay may cause: past it, the overlay stops
    pushing outward on that DOF (it may still pull back). In place."""
    for i in range(6):
        if abs(deviation[i]) >= position_limit[i] and np.sign(force[i]) == np.sign(deviation[i]):
            force[i] = 0.0


@jit
def _to_tcp_frame(vector, rotation, out):
    """A base-frame (linear, angular) 6-vector in the TCP frame, in the DOF order X, Y, Z, A, B, C
    (A, B, C about z, y, x)."""
    for c in range(3):
        out[c] = rotation[0, c] * vector[0] + rotation[1, c] * vector[1] + rotation[2, c] * vector[2]
        out[5 - c] = rotation[0, c] * vector[3] + rotation[1, c] * vector[4] + rotation[2, c] * vector[5]


@jit
def _cartesian_law(chain, tool, q, qd, ref_q, ref_qd, ref_qdd, has_target, target_position, target_rotation,
                   target_linear_velocity, target_angular_velocity, overlay, settings, dynamics, refresh, out):
    """One tick of the Cartesian impedance law (see CartesianImpedanceController). Writes the
    torque, the TCP wrench and the pose error into ``out``; returns which DOFs exceeded the
    maximum force (bits 0-5), velocity (bits 6-11) and path deviation (bits 12-17)."""
    n = q.shape[0]
    local = local_rotations(chain, q)
    rotations, origins = forward(chain, tool, local)
    J = jacobian(rotations, origins)
    rotation, position = rotations[n], origins[n]
    if has_target:
        ref_rotations, ref_origins = rotations, origins      # unused
        ref_position, ref_rotation = target_position, target_rotation
    else:
        ref_rotations, ref_origins = forward(chain, tool, local_rotations(chain, ref_q))
        ref_position, ref_rotation = ref_origins[n], ref_rotations[n]
    # Pose error and its rate in the base frame, then in the TCP frame.
    base_error, base_rate, twist = np.empty(6), np.zeros(6), np.empty(6)
    for r in range(3):
        base_error[r] = ref_position[r] - position[r]
    relative = np.empty((3, 3))   # R_ref·Rᵀ
    for r in range(3):
        for c in range(3):
            relative[r, c] = ref_rotation[r, 0] * rotation[c, 0] + ref_rotation[r, 1] * rotation[c, 1] \
                + ref_rotation[r, 2] * rotation[c, 2]
    log3(relative, base_error[3:])
    if has_target:
        for r in range(3):
            base_rate[r], base_rate[3 + r] = target_linear_velocity[r], target_angular_velocity[r]
    elif np.any(ref_qd != 0.0):
        J_ref = jacobian(ref_rotations, ref_origins)
        for r in range(6):
            for j in range(n):
                base_rate[r] += J_ref[r, j] * ref_qd[j]
    for r in range(6):
        total = 0.0
        for j in range(n):
            total += J[r, j] * qd[j]
        twist[r] = total
        base_rate[r] -= total
    error, rate = np.empty(6), np.empty(6)
    _to_tcp_frame(base_error, rotation, error)
    _to_tcp_frame(base_rate, rotation, rate)
    if refresh:
        _refresh_dynamics(chain, rotations, origins, J, rotation, settings, dynamics)
    # The spring and damper, the overlay, the maximum force.
    deviation, force, overlay = np.empty(6), np.empty(6), overlay.copy()
    for i in range(6):
        deviation[i] = -error[i]
    _limit_overlay(overlay, deviation, settings[6])
    exceeded = 0
    for i in range(6):
        f = settings[0, i] * error[i] + dynamics[7, i] * rate[i] + settings[2, i] + overlay[i]
        limit = settings[3, i]
        if abs(f) > limit:
            exceeded |= 1 << i
            f = min(max(f, -limit), limit)
        force[i] = f
        out[1, i], out[2, i] = f, error[i]
    velocity = np.empty(6)
    _to_tcp_frame(twist, rotation, velocity)
    for i in range(6):
        if abs(velocity[i]) > settings[4, i]:
            exceeded |= 1 << (6 + i)
        if abs(error[i]) > settings[5, i]:
            exceeded |= 1 << (12 + i)
    # τ = Jᵀ·F (F back in the base frame) + the arm's own dynamics along the reference
    # (M·q̈_ref + C·q̇ + g, fed forward so that the spring only answers external forces and
    # tracking error) + the null-space term P·(K_n·(q_ref − q) − D_n·q̇).
    wrench = np.empty(6)
    for r in range(3):
        wrench[r] = rotation[r, 0] * force[0] + rotation[r, 1] * force[1] + rotation[r, 2] * force[2]
        wrench[3 + r] = rotation[r, 2] * force[3] + rotation[r, 1] * force[4] + rotation[r, 0] * force[5]
    torque = rnea(chain, local, qd, ref_qdd)
    for j in range(n):
        total = 0.0
        for r in range(6):
            total += J[r, j] * wrench[r]
        for k in range(n):
            total += dynamics[j, k] * (ref_q[k] - q[k]) + dynamics[j, n + k] * qd[k]
        out[0, j] = torque[j] + total
    return exceeded


@jit
def _refresh_dynamics(chain, rotations, origins, J, rotation, settings, dynamics):
    """Operational-space inertia Λ = (J·M⁻¹·Jᵀ)⁻¹, the damping it gives each DOF and the
    null-space projector I − Jᵀ·Λ·J·M⁻¹. They change with the pose only, slowly next to the 1 ms
    tick, so they are refreshed every MODEL_UPDATE_TICKS."""
    n = J.shape[1]
    mass = mass_matrix(chain, rotations, origins)
    mass_inv = spd_inverse(mass)
    jm = np.zeros((6, n))
    for r in range(6):
        for c in range(n):
            for k in range(n):
                jm[r, c] += J[r, k] * mass_inv[k, c]
    inverse_lambda = np.zeros((6, 6))
    for r in range(6):
        for c in range(6):
            for k in range(n):
                inverse_lambda[r, c] += jm[r, k] * J[c, k]
        inverse_lambda[r, r] += 1e-9      # keeps Λ finite at a singularity
    lam = spd_inverse(inverse_lambda)     # base frame
    # diag(R6ᵀ·Λ·R6) in the DOF order: each TCP axis' inertia.
    axes = np.zeros((6, 6))
    for c in range(3):
        for r in range(3):
            axes[r, c] = rotation[r, c]
            axes[3 + r, 5 - c] = rotation[r, c]
    for c in range(6):
        inertia = 0.0
        for r in range(6):
            for k in range(6):
                inertia += axes[r, c] * lam[r, k] * axes[k, c]
        dynamics[7, c] = 2.0 * settings[1, c] * np.sqrt(settings[0, c] * max(inertia, 0.0))
    null_stiffness, null_damping_ratio = settings[7, 0], settings[7, 1]
    lam_jm = np.zeros((6, n))
    for r in range(6):
        for c in range(n):
            for k in range(6):
                lam_jm[r, c] += lam[r, k] * jm[k, c]
    null_damping = np.empty(n)
    for k in range(n):
        null_damping[k] = 2.0 * null_damping_ratio * np.sqrt(null_stiffness * mass[k, k])
    for j in range(n):
        for k in range(n):
            projector = 1.0 if j == k else 0.0
            for r in range(6):
                projector -= J[r, j] * lam_jm[r, k]
            # τ_null = P·(K_n·(q_ref − q) − D_n·q̇) as one product with the stacked (q_ref − q, q̇).
            dynamics[j, k] = projector * null_stiffness
            dynamics[j, n + k] = -projector * null_damping[k]


_ZERO3 = np.zeros(3)
_ZERO6 = np.zeros(6)
_EYE3 = np.eye(3)


def _dofs(bits: int) -> str:
    """The DOFs whose bits are set (bit 0: X ... bit 5: C)."""
    return ", ".join(name for i, name in enumerate(("X", "Y", "Z", "A", "B", "C")) if bits >> i & 1)
