"""The controller's model of the iiwa: Pinocchio on the URDF files in this folder.

The emulated cabinet uses this model the way a real Sunrise cabinet uses its own: for forward
kinematics, Jacobians, gravity and inverse dynamics, and for inverse kinematics of Cartesian
motions. The MuJoCo plant (`cabinet_emulator.world`) loads the very same URDF file.

Conventions: SI units (m, rad, N, Nm); poses are (position (3,), rotation matrix (3, 3)) of a
frame in the robot's base frame; Jacobians are LOCAL_WORLD_ALIGNED (the frame origin's linear
velocity and the angular velocity, both expressed in the base frame), rows linear xyz then
angular xyz.
"""

from __future__ import annotations

import pathlib

import numpy as np
import pinocchio as pin

from . import chain as _chain
from .chain import chain_array, tool_array

__all__ = ["RobotModel", "ARMATURE", "HOME"]

_HERE = pathlib.Path(__file__).resolve().parent

# Reflected rotor inertia per joint (kg m^2). URDF cannot carry it, so it lives here and World
# copies it into MuJoCo. Neither KUKA nor the public models give a value; 0.1 is an
# order-of-magnitude stand-in for a small motor behind a ~1:100+ harmonic drive, part of which a
# torque-controlled joint hides anyway. It also keeps the light wrist (link_7 Izz = 0.001) from
# being numerically stiff at a 1 ms step.
ARMATURE = 0.1

# Joint accelerations (rad/s^2). iiwa14: drake's values (measured, Larsen 2019, table B.1).
# iiwa7: nothing is published; the iiwa14 values are reused as a stand-in (lighter links, but
# also lower torque limits), not as a specification.
_A_MAX = {
    "iiwa14": (8.57, 8.57, 8.74, 11.36, 12.23, 15.72, 15.72),
    "iiwa7": (8.57, 8.57, 8.74, 11.36, 12.23, 15.72, 15.72),
}
# No jerk limit is published. 10 x a_max reaches full acceleration in 0.1 s, about the
# bandwidth of a position-controlled joint carrying its own link inertia.
_JERK_PER_ACCEL = 10.0
#: Where the emulated arm starts: elbow and wrist bent, the flange pointing down 0.56 m in front of
#: the base, away from the stretched-out singularity of q = 0.
HOME = np.radians([0.0, 30.0, 0.0, -90.0, 0.0, 60.0, 0.0])

# Largest joint change of one IK iteration (rad).
_MAX_IK_STEP = 0.5


def is_rotation(rows, tolerance: float = 1e-6, unit_tolerance: float | None = None) -> bool:
    """Whether a 3×3 matrix (rows of floats) is a proper rotation: finite, its columns' dot
    products within ``tolerance`` of 0 and within ``unit_tolerance`` (default: the same) of 1, and
    right-handed. In plain floats: numpy's matrix products, ``allclose`` and determinant cost ten
    times as much on a 3×3, and a servo target is checked at every step, a tool at every reset."""
    unit = tolerance if unit_tolerance is None else unit_tolerance
    columns = tuple(zip(*rows))
    for j in range(3):
        for k in range(j, 3):
            dot = columns[j][0] * columns[k][0] + columns[j][1] * columns[k][1] + columns[j][2] * columns[k][2]
            if not abs(dot - (1.0 if j == k else 0.0)) <= (unit if j == k else tolerance):   # NaN and ∞ fail
                return False
    (a, b, c), (d, e, f), (g, h, i) = rows
    return a * (e * i - f * h) - b * (d * i - f * g) + c * (d * h - e * g) >= 0


class RobotModel:
    """Kinematics and rigid-body dynamics of one iiwa, with an optional TCP offset.

    One instance keeps one `pinocchio.Data` and reuses it, so it is not thread-safe: give each
    thread its own RobotModel (construction takes a few milliseconds).
    """

    #: Largest joint change of one IK iteration (rad).
    max_ik_step = _MAX_IK_STEP

    def __init__(self, robot: str = "iiwa14"):
        if robot not in _A_MAX:
            raise ValueError(f"unknown robot {robot!r}; known: {sorted(_A_MAX)}")
        self.name = robot
        self.urdf_path = _HERE / f"{robot}.urdf"
        model = pin.buildModelFromUrdf(str(self.urdf_path))
        model.armature = np.full(model.nv, ARMATURE)
        self.armature = model.armature.copy()
        self.joint_names = tuple(model.names[1:])
        self.q_min = model.lowerPositionLimit.copy()
        self.q_max = model.upperPositionLimit.copy()
        self._q_min_list, self._q_max_list = self.q_min.tolist(), self.q_max.tolist()
        self._lower = np.tril_indices(model.nv, -1)
        self.v_max = model.velocityLimit.copy()
        self.tau_max = model.effortLimit.copy()
        self.a_max = np.array(_A_MAX[robot], dtype=float)
        self.j_max = _JERK_PER_ACCEL * self.a_max

        self._flange = model.getFrameId("flange")
        flange = model.frames[self._flange]
        # The TCP is a frame of its own so Pinocchio computes its pose and Jacobian directly;
        # set_tool only moves its placement.
        self._tcp = model.addFrame(
            pin.Frame("tcp", flange.parentJoint, self._flange, flange.placement, pin.FrameType.OP_FRAME)
        )
        self._flange_in_joint = pin.SE3(flange.placement)
        self._T_flange_tcp = np.eye(4)
        self.pin_model = model
        #: The same model as arrays for the compiled torque laws (model/chain.py); ``tool`` is
        #: the TCP in the last joint's frame, changed in place by set_tool.
        self.chain, self._last_alignment = chain_array(model)
        self.tool = tool_array(self._last_alignment, flange.placement.rotation, flange.placement.translation)
        self._data = model.createData()
        #: The IK's mask of locked joints when none is (``ik``'s default).
        self.unlocked = np.zeros(model.nv, dtype=bool)
        self.last_ik_iterations = 0
        # Pinocchio versions differ on whether crba fills the lower triangle; check once.
        M = pin.crba(model, self._data, np.full(model.nq, 0.5))
        self._crba_fills_lower = bool(np.array_equal(M, M.T))

    # ---------------------------------------------------------------- tool
    def set_tool(self, T_flange_tcp: np.ndarray | None) -> None:
        """Set the TCP as a 4x4 homogeneous transform from the flange (None = the flange)."""
        T = np.eye(4) if T_flange_tcp is None else np.array(T_flange_tcp, dtype=float)
        if T.shape != (4, 4):
            raise ValueError("T_flange_tcp must be a 4x4 homogeneous transform")
        R = T[:3, :3]
        # The tolerances of np.allclose(RᵀR, I, atol=1e-9), which this check replaced.
        if T_flange_tcp is not None and not is_rotation(R.tolist(), 1e-9, 1e-9 + 1e-5):
            raise ValueError("T_flange_tcp rotation is not a proper rotation matrix")
        self._T_flange_tcp = T
        placement = self._flange_in_joint * pin.SE3(R, T[:3, 3])
        self.pin_model.frames[self._tcp].placement = placement
        self.tool[:] = tool_array(self._last_alignment, placement.rotation, placement.translation)

    @property
    def T_flange_tcp(self) -> np.ndarray:
        return self._T_flange_tcp.copy()

    # ---------------------------------------------------------------- kinematics
    def _frame_pose(self, q, frame_id):
        pin.forwardKinematics(self.pin_model, self._data, q)
        oMf = pin.updateFramePlacement(self.pin_model, self._data, frame_id)
        return oMf.translation.copy(), oMf.rotation.copy()

    def flange_pose(self, q):
        return self._frame_pose(q, self._flange)

    def tcp_pose(self, q):
        return self._frame_pose(q, self._tcp)

    def jacobian(self, q) -> np.ndarray:
        """(6, 7) Jacobian of the TCP origin, LOCAL_WORLD_ALIGNED."""
        return pin.computeFrameJacobian(self.pin_model, self._data, q, self._tcp, pin.LOCAL_WORLD_ALIGNED)

    def within_limits(self, q) -> bool:
        # Python floats: asked by the servo's IK every few ticks, on 7 values.
        values = np.asarray(q, dtype=np.float64).reshape(-1).tolist()
        return len(values) == len(self._q_min_list) and all(
            low <= x <= high for low, x, high in zip(self._q_min_list, values, self._q_max_list))

    # ---------------------------------------------------------------- dynamics
    def gravity(self, q) -> np.ndarray:
        return pin.computeGeneralizedGravity(self.pin_model, self._data, q).copy()

    def mass_matrix(self, q) -> np.ndarray:
        M = pin.crba(self.pin_model, self._data, q).copy()
        if not self._crba_fills_lower:
            M[self._lower] = M.T[self._lower]
        return M

    def rnea(self, q, v, a) -> np.ndarray:
        return pin.rnea(self.pin_model, self._data, q, v, a).copy()

    def nonlinear_effects(self, q, v) -> np.ndarray:
        return pin.nonLinearEffects(self.pin_model, self._data, q, v).copy()

    # ---------------------------------------------------------------- inverse kinematics
    def ik(self, p, R, q_seed, *, position_tolerance=1e-6, rotation_tolerance=1e-6, max_iterations=100,
           locked=()):
        """Joint angles placing the TCP at (p, R), or None if not reached within tolerance.

        ``locked`` joints (0-based) keep the seed's value: locking A3 picks one of the 7-axis arm's
        postures (the elbow's turn about the shoulder-wrist line) and leaves a 6-axis problem.

        Damped least squares on the SE(3) error log6(T_current⁻¹ T_target) with the TCP's LOCAL
        Jacobian, kept inside [q_min, q_max]. The damping grows with the error and steps are
        capped, so far from the goal the iteration stays tame and near it convergence is
        quadratic: from a seed one control tick away it takes one iteration.
        `last_ik_iterations` records how many Jacobian steps the last call took.
        """
        mask = self.unlocked
        if locked:
            mask = np.zeros(self.pin_model.nv, dtype=bool)
            mask[list(locked)] = True
        q, iterations, converged = _chain.ik(
            self.chain, self.tool, np.asarray(R, dtype=np.float64), np.asarray(p, dtype=np.float64),
            np.asarray(q_seed, dtype=np.float64), self.q_min, self.q_max, float(position_tolerance) ** 2,
            float(rotation_tolerance) ** 2, int(max_iterations), mask, _MAX_IK_STEP)
        self.last_ik_iterations = iterations
        return q if converged else None

    def ik_along_line(self, start, direction, length: float, rotation, q_start, *, step: float,
                      tolerance: float = 1e-8, max_jump: float = 0.5, give_up: float = -np.inf):
        """How far (m, up to ``length``) the TCP can follow the straight line from ``start`` along
        the unit vector ``direction`` at ``rotation``, solved as a servo tracks it: IK in steps of
        at most ``step``, each seeded with the first-order prediction from the solutions before,
        to ``tolerance``, no joint moving more than ``max_jump`` rad in a step. Returns (q where it
        stopped, that distance, the smallest distance (rad) of a joint from its limits on the way).
        It stops early once that margin is ``give_up`` or less (for a caller who then has no use for
        the rest). One compiled call for the whole line."""
        steps = max(1, int(np.ceil(length / step)))
        return _chain.ik_along_line(
            self.chain, self.tool, np.asarray(rotation, dtype=np.float64), np.asarray(start, dtype=np.float64),
            np.asarray(direction, dtype=np.float64), float(length), steps, np.asarray(q_start, dtype=np.float64),
            self.q_min, self.q_max, float(tolerance) ** 2, self.unlocked, _MAX_IK_STEP, float(max_jump), float(give_up))
