"""Torque laws of the emulated cabinet: each turns a reference and the measured state into joint torques.

A controller is a small object with ``torque(reference, q, qd) -> τ`` (see ``Controller``); the arm
calls it once per control tick, so new laws (joint impedance, Cartesian impedance, overlays) slot in beside
the position controller without touching the arm.
"""

from __future__ import annotations

import math

import numpy as np

from .jit import jit
from .model.chain import (
    _turn, _turn_back, forward, jacobian, kinematics_size, kinematics_views, local_rotations, log3, mass_matrix,
    rnea, spd_inverse,
)
from .overlays import ForcePattern, pattern_force
from .settings import NO_LIMIT, OverlaySettings

__all__ = ["Controller", "PositionController", "JointImpedanceController", "CartesianImpedanceController"]


class Controller:
    """What the arm and the cabinet expect of every torque law (the defaults are the plain case)."""

    time = 0.0                 # s, set by the arm every tick
    violation = None           # a message when a limit of the law asks to abort the motion
    follows_cartesian = False  # takes a reference's TCP pose directly when it carries one
    pattern = None             # the overlay ForcePattern, for the sine mode
    pattern_start = None       # when that pattern (re)started; None: not running

    def torque(self, reference, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        """Joint torques (Nm) for this tick, in an array the controller reuses at its next call."""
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
        self.kp = float(bandwidth) * float(bandwidth)
        self.kd = 2.0 * float(bandwidth)
        self._work = np.zeros(kinematics_size(7) + 7)
        self._torque = np.zeros(7)

    @property
    def law_arrays(self):
        """(Kp, Kd, scratch, output torque) for a caller that runs ``_position_law`` inside a
        compiled function of its own (the arm's loop over a joint motion's ticks)."""
        return self.kp, self.kd, self._work, self._torque

    def torque(self, reference, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        _position_law(self.model.chain, q, qd, reference.q, reference.qd, reference.qdd, self.kp, self.kd,
                      self._work, self._torque)
        return self._torque


@jit
def _position_law(chain, q, qd, ref_q, ref_qd, ref_qdd, kp, kd, work, torque):
    n = q.shape[0]
    local, _, _, _, links = kinematics_views(work, n)
    acceleration = work[work.shape[0] - n:]
    for i in range(n):
        acceleration[i] = ref_qdd[i] + kp * (ref_q[i] - q[i]) + kd * (ref_qd[i] - qd[i])
    local_rotations(chain, q, local)
    rnea(chain, local, qd, acceleration, torque, links)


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
        self._work = np.zeros(kinematics_size(7) + 49)
        self._torque = np.zeros(7)

    def torque(self, reference, q, qd):
        _joint_impedance_law(self.model.chain, self.model.tool, q, qd, reference.q, reference.qd, reference.qdd,
                             self.stiffness, self._damping_factor, self._work, self._torque)
        return self._torque


@jit
def _joint_impedance_law(chain, tool, q, qd, ref_q, ref_qd, ref_qdd, stiffness, damping_factor, work, torque):
    n = q.shape[0]
    local, rotations, origins, jacobians, links = kinematics_views(work, n)
    mass = work[work.shape[0] - n * n:].reshape((n, n))
    local_rotations(chain, q, local)
    forward(chain, tool, local, rotations, origins)
    mass_matrix(chain, rotations, origins, mass, jacobians)
    rnea(chain, local, qd, ref_qdd, torque, links)
    for i in range(n):
        damping = math.sqrt(damping_factor[i] * mass[i, i])
        torque[i] += stiffness[i] * (ref_q[i] - q[i]) + damping * (ref_qd[i] - qd[i])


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
        self._work = np.zeros(2 * kinematics_size(7))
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
        pattern, pattern_time, refresh = self.tick_inputs()
        if cartesian is None:
            exceeded = _cartesian_law(model.chain, model.tool, q, qd, reference.q, reference.qd, reference.qdd,
                                      False, _ZERO3, _EYE3, _ZERO3, _ZERO3, pattern, pattern_time, self._settings,
                                      self._dynamics, refresh, self._work, self._out)
        else:
            exceeded = _cartesian_law(model.chain, model.tool, q, qd, reference.q, reference.qd, reference.qdd,
                                      True, cartesian.position, cartesian.rotation, cartesian.linear_velocity,
                                      cartesian.angular_velocity, pattern, pattern_time, self._settings, self._dynamics,
                                      refresh, self._work, self._out)
        self.report(exceeded)
        return self._out[0]

    def tick_inputs(self):
        """(overlay parameters, the overlay's time, whether Λ and the projector are refreshed) for
        this tick's law; counts the tick towards the next refresh."""
        pattern, pattern_time = _NO_PATTERN, 0.0
        if self.pattern_start is not None and self.pattern is not None:
            pattern, pattern_time = self.pattern.parameters, self.time - self.pattern_start
        refresh = self._ticks_to_update <= 0
        if refresh:
            self._ticks_to_update = MODEL_UPDATE_TICKS
        self._ticks_to_update -= 1
        return pattern, pattern_time, refresh

    def overlay_inputs(self):
        """(overlay parameters, whether the overlay runs, when it started) for a caller that works
        out each tick's overlay time itself, as ``tick_inputs`` does."""
        if self.pattern_start is not None and self.pattern is not None:
            return self.pattern.parameters, True, float(self.pattern_start)
        return _NO_PATTERN, False, 0.0

    #: Ticks until Λ and the projector are refreshed (``tick_inputs`` counts them down; a compiled
    #: loop over ticks reads and writes it).
    @property
    def refresh_countdown(self) -> int:
        return self._ticks_to_update

    @refresh_countdown.setter
    def refresh_countdown(self, ticks: int) -> None:
        self._ticks_to_update = int(ticks)

    @property
    def law_arrays(self):
        """The law's own arrays (settings, pose-dependent dynamics, scratch, output), for a caller
        that runs ``_cartesian_law`` inside a compiled function of its own (the arm's servo tick)."""
        return self._settings, self._dynamics, self._work, self._out

    def report(self, exceeded: int) -> None:
        """Name the violation of the limits ``_cartesian_law`` found exceeded (its bits), if any."""
        if exceeded:
            # As checked in this order, the last one found names the violation.
            if exceeded >> 12:
                self.violation = f"maximum path deviation exceeded on {_dofs(exceeded >> 12)}"
            elif exceeded >> 6 & 63:
                self.violation = f"maximum Cartesian velocity exceeded on {_dofs(exceeded >> 6 & 63)}"
            elif self.stop_on_max_force:
                self.violation = f"maximum control force exceeded on {_dofs(exceeded & 63)}"

    @property
    def last_deviation(self) -> np.ndarray:
        """Where the TCP is relative to its set-point in the last tick (TCP frame, DOF order)."""
        return -self._out[2, :6]


@jit
def _overlay_push(push, deviation, position_limit):
    """The position limit bounds the deflection the overlay may cause: past it, the overlay stops
    pushing outward on that DOF (it may still pull back)."""
    if abs(deviation) >= position_limit and np.sign(push) == np.sign(deviation):
        return 0.0
    return push


@jit
def _limit_overlay(force, deviation, position_limit):
    for i in range(6):
        force[i] = _overlay_push(force[i], deviation[i], position_limit[i])


@jit
def _to_tcp_frame(linear, angular, rotation):
    """A base-frame (linear, angular) pair in the TCP frame, as a 6-tuple in the DOF order
    X, Y, Z, A, B, C (A, B, C about z, y, x)."""
    x = _turn_back(rotation, linear)
    w = _turn_back(rotation, angular)
    return (x[0], x[1], x[2], w[2], w[1], w[0])


@jit
def _cartesian_law(chain, tool, q, qd, ref_q, ref_qd, ref_qdd, has_target, target_position, target_rotation,
                   target_linear_velocity, target_angular_velocity, pattern, pattern_time, settings, dynamics,
                   refresh, work, out):
    """One tick of the Cartesian impedance law (see CartesianImpedanceController). Writes the
    torque, the TCP wrench and the pose error into ``out``; returns which DOFs exceeded the
    maximum force (bits 0-5), velocity (bits 6-11) and path deviation (bits 12-17)."""
    n = q.shape[0]
    size = work.shape[0] // 2
    local, rotations, origins, J, links = kinematics_views(work[:size], n)
    local_rotations(chain, q, local)
    forward(chain, tool, local, rotations, origins)
    jacobian(rotations, origins, J)
    rotation, position = rotations[n], origins[n]
    ref_twist = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    if has_target:
        ref_position, ref_rotation = target_position, target_rotation
        ref_twist = (target_linear_velocity[0], target_linear_velocity[1], target_linear_velocity[2],
                     target_angular_velocity[0], target_angular_velocity[1], target_angular_velocity[2])
    else:   # the TCP pose (and twist) of the joint reference
        ref_local, ref_rotations, ref_origins, J_ref, _ = kinematics_views(work[size:], n)
        local_rotations(chain, ref_q, ref_local)
        forward(chain, tool, ref_local, ref_rotations, ref_origins)
        ref_position, ref_rotation = ref_origins[n], ref_rotations[n]
        if np.any(ref_qd != 0.0):
            jacobian(ref_rotations, ref_origins, J_ref)
            ref_twist = _times(J_ref, ref_qd)
    twist = _times(J, qd)
    # Pose error (log of R_ref·Rᵀ for the rotation) and its rate in the base frame, then in the TCP frame.
    relative = links[:3, :3]          # scratch until rnea
    for r in range(3):
        for c in range(3):
            relative[r, c] = ref_rotation[r, 0] * rotation[c, 0] + ref_rotation[r, 1] * rotation[c, 1] \
                + ref_rotation[r, 2] * rotation[c, 2]
    error = _to_tcp_frame((ref_position[0] - position[0], ref_position[1] - position[1], ref_position[2] - position[2]),
                          log3(relative), rotation)
    rate = _to_tcp_frame((ref_twist[0] - twist[0], ref_twist[1] - twist[1], ref_twist[2] - twist[2]),
                         (ref_twist[3] - twist[3], ref_twist[4] - twist[4], ref_twist[5] - twist[5]), rotation)
    velocity = _to_tcp_frame((twist[0], twist[1], twist[2]), (twist[3], twist[4], twist[5]), rotation)
    if refresh:
        _refresh_dynamics(chain, rotations, origins, J, rotation, settings, dynamics)
    # The spring and damper, the overlay (within its position limit), the maximum force; the
    # velocity and deviation limits.
    exceeded = 0
    position_limit = settings[6]
    overlay = links[3]                # scratch until rnea: the overlay's force now
    pattern_force(pattern, pattern_time, overlay)
    for i in range(6):
        push = _overlay_push(overlay[i], -error[i], position_limit[i])
        f = settings[0, i] * error[i] + dynamics[7, i] * rate[i] + settings[2, i] + push
        limit = settings[3, i]
        if abs(f) > limit:
            exceeded |= 1 << i
            f = min(max(f, -limit), limit)
        out[1, i], out[2, i] = f, error[i]
        if abs(velocity[i]) > settings[4, i]:
            exceeded |= 1 << (6 + i)
        if abs(error[i]) > settings[5, i]:
            exceeded |= 1 << (12 + i)
    # τ = Jᵀ·F (F back in the base frame) + the arm's own dynamics along the reference
    # (M·q̈_ref + C·q̇ + g, fed forward so that the spring only answers external forces and
    # tracking error) + the null-space term P·(K_n·(q_ref − q) − D_n·q̇).
    force = _turn(rotation, (out[1, 0], out[1, 1], out[1, 2]))
    moment = _turn(rotation, (out[1, 5], out[1, 4], out[1, 3]))
    torque = out[0]
    rnea(chain, local, qd, ref_qdd, torque, links)
    for j in range(n):
        total = (J[0, j] * force[0] + J[1, j] * force[1] + J[2, j] * force[2]
                 + J[3, j] * moment[0] + J[4, j] * moment[1] + J[5, j] * moment[2])
        for k in range(n):
            total += dynamics[j, k] * (ref_q[k] - q[k]) + dynamics[j, n + k] * qd[k]
        torque[j] += total
    return exceeded


@jit
def _times(J, v):
    """J·v as a 6-tuple."""
    t0 = t1 = t2 = t3 = t4 = t5 = 0.0
    for j in range(J.shape[1]):
        t0 += J[0, j] * v[j]
        t1 += J[1, j] * v[j]
        t2 += J[2, j] * v[j]
        t3 += J[3, j] * v[j]
        t4 += J[4, j] * v[j]
        t5 += J[5, j] * v[j]
    return (t0, t1, t2, t3, t4, t5)


@jit
def _refresh_dynamics(chain, rotations, origins, J, rotation, settings, dynamics):
    """Operational-space inertia Λ = (J·M⁻¹·Jᵀ)⁻¹, the damping it gives each DOF and the
    null-space projector I − Jᵀ·Λ·J·M⁻¹. They change with the pose only, slowly next to the 1 ms
    tick, so they are refreshed every MODEL_UPDATE_TICKS."""
    n = J.shape[1]
    mass, mass_inv, scratch = np.empty((n, n)), np.empty((n, n)), np.empty((2, n, n))
    mass_matrix(chain, rotations, origins, mass, scratch[0])
    spd_inverse(mass, mass_inv, scratch)
    jm = np.zeros((6, n))
    for r in range(6):
        for c in range(n):
            for k in range(n):
                jm[r, c] += J[r, k] * mass_inv[k, c]
    inverse_lambda, lam, scratch6 = np.zeros((6, 6)), np.empty((6, 6)), np.empty((2, 6, 6))
    for r in range(6):
        for c in range(6):
            for k in range(n):
                inverse_lambda[r, c] += jm[r, k] * J[c, k]
        inverse_lambda[r, r] += 1e-9      # keeps Λ finite at a singularity
    spd_inverse(inverse_lambda, lam, scratch6)     # base frame
    # diag(R6ᵀ·Λ·R6) in the DOF order: each TCP axis' inertia.
    for c in range(3):
        for part in range(2):
            axis = (rotation[0, c], rotation[1, c], rotation[2, c])
            block = 3 * part
            inertia = 0.0
            for r in range(3):
                for k in range(3):
                    inertia += axis[r] * lam[block + r, block + k] * axis[k]
            dof = c if part == 0 else 5 - c
            dynamics[7, dof] = 2.0 * settings[1, dof] * math.sqrt(settings[0, dof] * max(inertia, 0.0))
    null_stiffness, null_damping_ratio = settings[7, 0], settings[7, 1]
    lam_jm = np.zeros((6, n))
    for r in range(6):
        for c in range(n):
            for k in range(6):
                lam_jm[r, c] += lam[r, k] * jm[k, c]
    for j in range(n):
        for k in range(n):
            projector = 1.0 if j == k else 0.0
            for r in range(6):
                projector -= J[r, j] * lam_jm[r, k]
            # τ_null = P·(K_n·(q_ref − q) − D_n·q̇) as one product with the stacked (q_ref − q, q̇).
            dynamics[j, k] = projector * null_stiffness
            dynamics[j, n + k] = -projector * 2.0 * null_damping_ratio * math.sqrt(null_stiffness * mass[k, k])


_ZERO3 = np.zeros(3)
_NO_PATTERN = ForcePattern(OverlaySettings()).parameters   # silent
_ZERO6 = np.zeros(6)
_EYE3 = np.eye(3)


def _dofs(bits: int) -> str:
    """The DOFs whose bits are set (bit 0: X ... bit 5: C)."""
    return ", ".join(name for i, name in enumerate(("X", "Y", "Z", "A", "B", "C")) if bits >> i & 1)
