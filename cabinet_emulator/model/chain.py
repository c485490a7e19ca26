"""The controller's model compiled for the control tick: the iiwa's serial chain as arrays.

Pinocchio stays the description (RobotModel loads the URDF and answers every other question:
IK, planning, the tests' references); the torque laws, which run every millisecond, take the
same numbers out of it once and compute forward kinematics, the TCP Jacobian, inverse dynamics
and the mass matrix here, in compiled loops (see ``cabinet_emulator.jit``), because one call
into Pinocchio from Python costs more than the arithmetic it does on seven joints.

The chain is ``chain_array(pin_model)``: one row per joint (all revolute about their z axis, each
the child of the one before) with its placement in the parent's frame at q = 0, its link's
inertia about its centre of mass and its armature; ``tool`` is the TCP's placement in the last
joint's frame (rotation then translation, 12 values). Conventions as RobotModel: SI units,
gravity −9.81 m/s² along the base's z, the Jacobian LOCAL_WORLD_ALIGNED (rows linear xyz, then
angular xyz), the armature on the diagonal of the mass matrix and in the inverse dynamics.
"""

from __future__ import annotations

import math

import numpy as np

from ..jit import jit

__all__ = ["chain_array", "tool_array", "GRAVITY"]

GRAVITY = 9.81   # m/s², along −z of the base (Pinocchio's default, checked in chain_array)

# Columns of a joint's row: placement rotation (row-major) and translation, mass, centre of mass,
# rotational inertia about the centre of mass (row-major), armature.
_ROTATION, _TRANSLATION, _MASS, _COM, _INERTIA, _ARMATURE = 0, 9, 12, 13, 16, 25
COLUMNS = 26


def _alignment(axis) -> np.ndarray:
    """A rotation whose z axis is ``axis`` (the identity for z itself)."""
    z = np.asarray(axis, dtype=np.float64) / np.linalg.norm(axis)
    helper = np.array([1.0, 0.0, 0.0]) if abs(z[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    x = helper - helper.dot(z) * z
    x /= np.linalg.norm(x)
    return np.column_stack([x, np.cross(z, x), z])


def chain_array(pin_model):
    """(the (n, 26) chain array, the last joint's alignment) of a Pinocchio model of a serial
    chain of revolute joints. A joint turning about another axis than its z (the iiwa 7's URDF
    has y and −y axes) gets a frame rotated by an alignment A with A·z = axis, and everything
    expressed in its frame follows (inertia, the child's placement, the tool: see tool_array)."""
    gravity = np.asarray(pin_model.gravity.linear)
    if not np.allclose(gravity, (0.0, 0.0, -GRAVITY), rtol=0, atol=1e-12):
        raise ValueError(f"the compiled chain assumes gravity (0, 0, {-GRAVITY}), the model has {gravity}")
    rows, parent_alignment = [], np.eye(3)
    q0 = np.zeros(pin_model.nq)
    for i in range(1, pin_model.njoints):
        joint = pin_model.joints[i]
        motion = joint.createData()
        joint.calc(motion, q0)
        subspace = np.asarray(motion.S).ravel()
        if joint.nq != 1 or pin_model.parents[i] != i - 1 or np.any(subspace[:3] != 0):
            raise ValueError("the compiled chain needs a serial chain of revolute joints")
        alignment = _alignment(subspace[3:])
        placement, inertia = pin_model.jointPlacements[i], pin_model.inertias[i]
        rotation = parent_alignment.T @ placement.rotation @ alignment
        translation = parent_alignment.T @ placement.translation
        com = alignment.T @ inertia.lever
        rotational = alignment.T @ inertia.inertia @ alignment
        rows.append(np.concatenate([rotation.ravel(), translation, [inertia.mass], com, rotational.ravel(),
                                    [pin_model.armature[i - 1]]]))
        parent_alignment = alignment
    return np.ascontiguousarray(rows, dtype=np.float64), parent_alignment


def tool_array(alignment, rotation, translation) -> np.ndarray:
    """The TCP's placement (rotation, translation) in the last joint's frame, as the chain's
    kernels take it (in the frame of that joint's alignment)."""
    return np.concatenate([(alignment.T @ np.asarray(rotation, dtype=np.float64)).ravel(),
                           alignment.T @ np.asarray(translation, dtype=np.float64)])


# Kernels write into arrays the caller owns and keep 3-vectors in tuples: an array allocated
# inside a compiled function costs as much as a short kernel's arithmetic, tuples cost nothing.

@jit
def _cross(a, b):
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


@jit
def _add(a, b):
    return (a[0] + b[0], a[1] + b[1], a[2] + b[2])


@jit
def _turn(R, v):
    """R·v for a 3×3 array R."""
    return (R[0, 0] * v[0] + R[0, 1] * v[1] + R[0, 2] * v[2], R[1, 0] * v[0] + R[1, 1] * v[1] + R[1, 2] * v[2],
            R[2, 0] * v[0] + R[2, 1] * v[1] + R[2, 2] * v[2])


@jit
def _turn_back(R, v):
    """Rᵀ·v for a 3×3 array R."""
    return (R[0, 0] * v[0] + R[1, 0] * v[1] + R[2, 0] * v[2], R[0, 1] * v[0] + R[1, 1] * v[1] + R[2, 1] * v[2],
            R[0, 2] * v[0] + R[1, 2] * v[1] + R[2, 2] * v[2])


@jit
def _row3(array, i, start):
    return (array[i, start], array[i, start + 1], array[i, start + 2])


@jit
def _inertia_times(chain, i, v):
    k = _INERTIA
    return (chain[i, k] * v[0] + chain[i, k + 1] * v[1] + chain[i, k + 2] * v[2],
            chain[i, k + 3] * v[0] + chain[i, k + 4] * v[1] + chain[i, k + 5] * v[2],
            chain[i, k + 6] * v[0] + chain[i, k + 7] * v[1] + chain[i, k + 8] * v[2])


@jit
def local_rotations(chain, q, local):
    """Each joint's frame in its parent's, placement · Rz(q_i), into ``local`` (n, 3, 3)."""
    for i in range(q.shape[0]):
        c, s = math.cos(q[i]), math.sin(q[i])
        for r in range(3):
            a, b = chain[i, 3 * r], chain[i, 3 * r + 1]
            local[i, r, 0] = c * a + s * b
            local[i, r, 1] = c * b - s * a
            local[i, r, 2] = chain[i, 3 * r + 2]


@jit
def forward(chain, tool, local, rotations, origins):
    """World rotations (n + 1, 3, 3) and origins (n + 1, 3) of the joint frames, the TCP last."""
    n = local.shape[0]
    for i in range(n + 1):
        for r in range(3):
            for c in range(3):
                if i == 0:
                    rotations[0, r, c] = local[0, r, c]
                elif i < n:
                    rotations[i, r, c] = (rotations[i - 1, r, 0] * local[i, 0, c] + rotations[i - 1, r, 1] * local[i, 1, c]
                                          + rotations[i - 1, r, 2] * local[i, 2, c])
                else:
                    rotations[n, r, c] = (rotations[n - 1, r, 0] * tool[c] + rotations[n - 1, r, 1] * tool[3 + c]
                                          + rotations[n - 1, r, 2] * tool[6 + c])
        if i == 0:
            for r in range(3):
                origins[0, r] = chain[0, _TRANSLATION + r]
        else:
            offset = (tool[9], tool[10], tool[11]) if i == n else _row3(chain, i, _TRANSLATION)
            moved = _turn(rotations[i - 1], offset)
            for r in range(3):
                origins[i, r] = origins[i - 1, r] + moved[r]


@jit
def jacobian(rotations, origins, J):
    """The (6, n) Jacobian of the TCP (the last frame of ``forward``), LOCAL_WORLD_ALIGNED."""
    n = rotations.shape[0] - 1
    for j in range(n):
        zx, zy, zz = rotations[j, 0, 2], rotations[j, 1, 2], rotations[j, 2, 2]
        dx, dy, dz = origins[n, 0] - origins[j, 0], origins[n, 1] - origins[j, 1], origins[n, 2] - origins[j, 2]
        J[0, j] = zy * dz - zz * dy
        J[1, j] = zz * dx - zx * dz
        J[2, j] = zx * dy - zy * dx
        J[3, j], J[4, j], J[5, j] = zx, zy, zz


@jit
def _eigen_row(r, a0, a1, a2, b0, b1, b2):
    """Row r of a 3×3 product's entry as Eigen sums it in Pinocchio's build: rows 0 and 1 as a
    packet, k = 0, 1, 2 in turn; row 2 alone, the last two products first."""
    if r < 2:
        return (a0 * b0 + a1 * b1) + a2 * b2
    return a0 * b0 + (a1 * b1 + a2 * b2)


@jit
def forward_as_pinocchio(chain, tool, q, rotations, origins):
    """``forward`` in the order of operations of Pinocchio's forward kinematics for joints about
    their z axes (the iiwa 14's): the same frames, to the bit, as Pinocchio computes them (it
    turns the placement by Rz(q) as c·x + s·y for the first column and z × that for the second).
    The servo's posture IK takes its Jacobian from here, so that it runs in compiled code and
    the runs stay the same as when it asked Pinocchio; ``forward`` (the torque laws') keeps its
    own order for the same reason. tests/test_model.py compares both with Pinocchio."""
    n = q.shape[0]
    for i in range(n + 1):
        if i < n:
            c, s = math.cos(q[i]), math.sin(q[i])
            x = (c * chain[i, 0] + s * chain[i, 1], c * chain[i, 3] + s * chain[i, 4], c * chain[i, 6] + s * chain[i, 7])
            z = (chain[i, 2], chain[i, 5], chain[i, 8])
            y = _cross(z, x)
            offset = _row3(chain, i, _TRANSLATION)
        else:
            x, y, z = (tool[0], tool[3], tool[6]), (tool[1], tool[4], tool[7]), (tool[2], tool[5], tool[8])
            offset = (tool[9], tool[10], tool[11])
        for r in range(3):
            if i == 0:
                rotations[0, r, 0], rotations[0, r, 1], rotations[0, r, 2] = x[r], y[r], z[r]
                origins[0, r] = offset[r]
            else:
                a0, a1, a2 = rotations[i - 1, r, 0], rotations[i - 1, r, 1], rotations[i - 1, r, 2]
                rotations[i, r, 0] = _eigen_row(r, a0, a1, a2, x[0], x[1], x[2])
                rotations[i, r, 1] = _eigen_row(r, a0, a1, a2, y[0], y[1], y[2])
                rotations[i, r, 2] = _eigen_row(r, a0, a1, a2, z[0], z[1], z[2])
                origins[i, r] = origins[i - 1, r] + _eigen_row(r, a0, a1, a2, offset[0], offset[1], offset[2])


@jit
def rnea(chain, local, qd, qdd, tau, links):
    """Inverse dynamics τ = M(q)·q̈ + C(q, q̇)·q̇ + g(q) into ``tau``: Newton-Euler in the links'
    frames, ``links`` (n, 6) holding each link's force and moment."""
    n = qd.shape[0]
    # The parent's angular velocity and acceleration and its origin's acceleration, in its frame:
    # the base accelerates upwards instead of gravity pulling down.
    w, dw, a = (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, GRAVITY)
    for i in range(n):
        p = _row3(chain, i, _TRANSLATION)
        R = local[i]
        a = _turn_back(R, _add(_add(a, _cross(dw, p)), _cross(w, _cross(w, p))))
        w_in, dw_in = _turn_back(R, w), _turn_back(R, dw)
        # ω_i = Rᵀω + q̇·z, α_i = Rᵀα + q̈·z + (Rᵀω) × q̇·z
        w = (w_in[0], w_in[1], w_in[2] + qd[i])
        dw = (dw_in[0] + w_in[1] * qd[i], dw_in[1] - w_in[0] * qd[i], dw_in[2] + qdd[i])
        com, mass = _row3(chain, i, _COM), chain[i, _MASS]
        acceleration = _add(_add(a, _cross(dw, com)), _cross(w, _cross(w, com)))
        force = (mass * acceleration[0], mass * acceleration[1], mass * acceleration[2])
        moment = _add(_add(_inertia_times(chain, i, dw), _cross(w, _inertia_times(chain, i, w))), _cross(com, force))
        for r in range(3):
            links[i, r], links[i, 3 + r] = force[r], moment[r]
    for i in range(n - 1, -1, -1):
        if i < n - 1:          # the child's force and moment, carried into this frame
            R = local[i + 1]
            force = _turn(R, _row3(links, i + 1, 0))
            moment = _add(_turn(R, _row3(links, i + 1, 3)), _cross(_row3(chain, i + 1, _TRANSLATION), force))
            for r in range(3):
                links[i, r] += force[r]
                links[i, 3 + r] += moment[r]
        tau[i] = links[i, 5] + chain[i, _ARMATURE] * qdd[i]


@jit
def mass_matrix(chain, rotations, origins, M, jacobians):
    """M(q) (n, n) into ``M``, symmetric, armature on the diagonal: Σ over links of the centre of
    mass Jacobians' mass and inertia terms, in the base frame (``jacobians``: (3, n) scratch)."""
    n = rotations.shape[0] - 1
    for j in range(n):
        for k in range(n):
            M[j, k] = 0.0
    for i in range(n):
        R = rotations[i]
        com = _add(_row3(origins, i, 0), _turn(R, _row3(chain, i, _COM)))
        mass = chain[i, _MASS]
        for j in range(i + 1):
            z = (rotations[j, 0, 2], rotations[j, 1, 2], rotations[j, 2, 2])
            v = _cross(z, (com[0] - origins[j, 0], com[1] - origins[j, 1], com[2] - origins[j, 2]))
            for r in range(3):
                jacobians[r, j] = v[r]
        for j in range(i + 1):
            # The inertia term zⱼᵀ·(R·I·Rᵀ)·z_k, with z in the link's frame.
            zj = _turn_back(R, (rotations[j, 0, 2], rotations[j, 1, 2], rotations[j, 2, 2]))
            izj = _inertia_times(chain, i, zj)
            for k in range(j + 1):
                zk = _turn_back(R, (rotations[k, 0, 2], rotations[k, 1, 2], rotations[k, 2, 2]))
                M[j, k] += mass * (jacobians[0, j] * jacobians[0, k] + jacobians[1, j] * jacobians[1, k]
                                   + jacobians[2, j] * jacobians[2, k]) + izj[0] * zk[0] + izj[1] * zk[1] + izj[2] * zk[2]
    for j in range(n):
        M[j, j] += chain[j, _ARMATURE]
        for k in range(j):
            M[k, j] = M[j, k]


@jit
def cholesky(A, L):
    """The lower factor L of a symmetric positive-definite A = L·Lᵀ, into ``L``."""
    n = A.shape[0]
    for j in range(n):
        total = A[j, j]
        for k in range(j):
            total -= L[j, k] * L[j, k]
        L[j, j] = math.sqrt(total)
        for i in range(j + 1, n):
            total = A[i, j]
            for k in range(j):
                total -= L[i, k] * L[j, k]
            L[i, j] = total / L[j, j]
        for i in range(j):
            L[i, j] = 0.0


@jit
def spd_inverse(A, inverse, work):
    """The inverse of a symmetric positive-definite matrix into ``inverse`` (``work``: (2, n, n))."""
    n = A.shape[0]
    L, Linv = work[0], work[1]
    cholesky(A, L)
    # L⁻¹ by forward substitution, then A⁻¹ = L⁻ᵀ·L⁻¹.
    for j in range(n):
        for i in range(j):
            Linv[i, j] = 0.0
        Linv[j, j] = 1.0 / L[j, j]
        for i in range(j + 1, n):
            total = 0.0
            for k in range(j, i):
                total -= L[i, k] * Linv[k, j]
            Linv[i, j] = total / L[i, i]
    for i in range(n):
        for j in range(i + 1):
            total = 0.0
            for k in range(i, n):
                total += Linv[k, i] * Linv[k, j]
            inverse[i, j] = inverse[j, i] = total


@jit
def log3(R):
    """The rotation vector of R (angle in [0, π]), from its quaternion: robust near 0 and π."""
    trace = R[0, 0] + R[1, 1] + R[2, 2]
    # Shepperd: the largest of w, x, y, z first, for precision.
    if trace >= R[0, 0] and trace >= R[1, 1] and trace >= R[2, 2]:
        w = 0.5 * math.sqrt(max(1.0 + trace, 0.0))
        f = 0.25 / w
        x, y, z = (R[2, 1] - R[1, 2]) * f, (R[0, 2] - R[2, 0]) * f, (R[1, 0] - R[0, 1]) * f
    elif R[0, 0] >= R[1, 1] and R[0, 0] >= R[2, 2]:
        x = 0.5 * math.sqrt(max(1.0 + R[0, 0] - R[1, 1] - R[2, 2], 0.0))
        f = 0.25 / x
        w, y, z = (R[2, 1] - R[1, 2]) * f, (R[0, 1] + R[1, 0]) * f, (R[0, 2] + R[2, 0]) * f
    elif R[1, 1] >= R[2, 2]:
        y = 0.5 * math.sqrt(max(1.0 + R[1, 1] - R[0, 0] - R[2, 2], 0.0))
        f = 0.25 / y
        w, x, z = (R[0, 2] - R[2, 0]) * f, (R[0, 1] + R[1, 0]) * f, (R[1, 2] + R[2, 1]) * f
    else:
        z = 0.5 * math.sqrt(max(1.0 + R[2, 2] - R[0, 0] - R[1, 1], 0.0))
        f = 0.25 / z
        w, x, y = (R[1, 0] - R[0, 1]) * f, (R[0, 2] + R[2, 0]) * f, (R[1, 2] + R[2, 1]) * f
    if w < 0.0:
        w, x, y, z = -w, -x, -y, -z
    s = math.sqrt(x * x + y * y + z * z)
    if s < 1e-300:
        return (0.0, 0.0, 0.0)
    scale = 2.0 * math.atan2(s, w) / s
    return (scale * x, scale * y, scale * z)


@jit
def spd_solve(A, b):
    """x with A·x = b for a symmetric positive-definite A (Cholesky)."""
    n = A.shape[0]
    L = np.empty((n, n))
    cholesky(A, L)
    y = np.empty(n)
    for i in range(n):
        total = b[i]
        for k in range(i):
            total -= L[i, k] * y[k]
        y[i] = total / L[i, i]
    x = np.empty(n)
    for i in range(n - 1, -1, -1):
        total = y[i]
        for k in range(i + 1, n):
            total -= L[k, i] * x[k]
        x[i] = total / L[i, i]
    return x


@jit
def log6(R, p):
    """The twist (linear, angular) of the rigid motion (R, p), as Pinocchio's log6:
    ω = log3(R), v = V(ω)⁻¹·p with V⁻¹ = I − ½[ω] + β·[ω]², β = (1 − (θ/2)·cot(θ/2))/θ²."""
    w = log3(R)
    theta2 = w[0] * w[0] + w[1] * w[1] + w[2] * w[2]
    if theta2 < 1e-6:
        beta = 1.0 / 12.0 + theta2 / 720.0 + theta2 * theta2 / 30240.0
    else:
        half = 0.5 * math.sqrt(theta2)
        beta = (1.0 - half * math.cos(half) / math.sin(half)) / theta2
    # [ω]²·p = ω·(ω·p) − θ²·p
    wp = w[0] * p[0] + w[1] * p[1] + w[2] * p[2]
    cross = _cross(w, p)
    return (p[0] - 0.5 * cross[0] + beta * (w[0] * wp - theta2 * p[0]),
            p[1] - 0.5 * cross[1] + beta * (w[1] * wp - theta2 * p[1]),
            p[2] - 0.5 * cross[2] + beta * (w[2] * wp - theta2 * p[2]), w[0], w[1], w[2])


@jit
def ik(chain, tool, target_rotation, target_position, q_seed, q_min, q_max, tol_p2, tol_r2, max_iterations,
       locked, max_step):
    """Damped least squares toward the TCP pose (see RobotModel.ik): (q, iterations, converged)."""
    n = q_seed.shape[0]
    q = np.minimum(np.maximum(q_seed, q_min), q_max)
    local, rotations, origins = np.empty((n, 3, 3)), np.empty((n + 1, 3, 3)), np.empty((n + 1, 3))
    relative, world, J, A = np.empty((3, 3)), np.empty((6, n)), np.empty((6, n)), np.empty((6, 6))
    twist, dq = np.empty(6), np.empty(n)
    for iteration in range(max_iterations + 1):
        local_rotations(chain, q, local)
        forward(chain, tool, local, rotations, origins)
        R, p = rotations[n], origins[n]
        # T_current⁻¹·T_target = (Rᵀ·R_t, Rᵀ·(p_t − p))
        offset = _turn_back(R, (target_position[0] - p[0], target_position[1] - p[1], target_position[2] - p[2]))
        for r in range(3):
            for c in range(3):
                relative[r, c] = R[0, r] * target_rotation[0, c] + R[1, r] * target_rotation[1, c] \
                    + R[2, r] * target_rotation[2, c]
        error = log6(relative, offset)
        for r in range(6):
            twist[r] = error[r]
        ep2 = offset[0] * offset[0] + offset[1] * offset[1] + offset[2] * offset[2]
        er2 = error[3] * error[3] + error[4] * error[4] + error[5] * error[5]
        if ep2 <= tol_p2 and er2 <= tol_r2:
            return q, iteration, True
        if iteration == max_iterations:
            break
        jacobian(rotations, origins, world)
        for j in range(n):     # the TCP's LOCAL Jacobian: both halves in the TCP frame
            linear = _turn_back(R, (world[0, j], world[1, j], world[2, j]))
            angular = _turn_back(R, (world[3, j], world[4, j], world[5, j]))
            for r in range(3):  # a locked joint takes no part in the step
                J[r, j] = 0.0 if locked[j] else linear[r]
                J[3 + r, j] = 0.0 if locked[j] else angular[r]
        # Error-proportional damping (Levenberg-Marquardt after Sugihara 2011) plus a small floor
        # that bounds steps near singularities.
        damping = 1e-10 + 0.1 * (ep2 + er2)
        for r in range(6):
            for c in range(6):
                total = 0.0
                for k in range(n):
                    total += J[r, k] * J[c, k]
                A[r, c] = total + (damping if r == c else 0.0)
        y = spd_solve(A, twist)
        step = 0.0
        for j in range(n):
            total = 0.0
            for r in range(6):
                total += J[r, j] * y[r]
            dq[j] = total
            step = max(step, abs(total))
        scale = max_step / step if step > max_step else 1.0   # keep the linearisation valid
        for j in range(n):
            q[j] = min(max(q[j] + dq[j] * scale, q_min[j]), q_max[j])
    return q, max_iterations, False


@jit
def ik_along_line(chain, tool, rotation, start, direction, length, steps, q_start, q_min, q_max, tol2, locked,
                  max_step, max_jump, give_up):
    """Follow the TCP from ``start`` along ``direction`` for ``length`` (m) at a fixed rotation, in
    ``steps`` equal steps, each IK seeded with the first-order prediction from the two solutions
    before it (as a servo's tracking is). Returns (q where it stopped, how far (m) it got: ``length``
    when every step converged within ``max_jump`` (rad) of the last, the smallest distance (rad) of
    any joint from its limits over the steps solved), early once that margin is ``give_up`` or less."""
    n = q_start.shape[0]
    q, previous, seed, target = q_start.copy(), q_start.copy(), np.empty(n), np.empty(3)
    margin = np.inf
    for k in range(1, steps + 1):
        s = length * k / steps
        for i in range(n):
            seed[i] = q[i] + (q[i] - previous[i])
        for r in range(3):
            target[r] = start[r] + s * direction[r]
        solution, _, converged = ik(chain, tool, rotation, target, seed, q_min, q_max, tol2, tol2, 100, locked,
                                    max_step)
        if not converged:
            return q, length * (k - 1) / steps, margin
        jump = 0.0
        for i in range(n):
            jump = max(jump, abs(solution[i] - q[i]))
        if jump > max_jump:
            return q, length * (k - 1) / steps, margin
        previous[:] = q
        q[:] = solution
        for i in range(n):
            margin = min(margin, q[i] - q_min[i], q_max[i] - q[i])
        if margin <= give_up:
            return q, s, margin
    return q, length, margin


def kinematics_size(n: int) -> int:
    """How many values ``kinematics_views`` carves out of a scratch array, for n joints."""
    return 9 * n + 9 * (n + 1) + 3 * (n + 1) + 6 * n + 6 * n


@jit
def kinematics_views(work, n):
    """(local, rotations, origins, jacobian, links): the arrays of one kinematics and dynamics
    pass as views of the scratch array ``work`` (a caller's, allocated once)."""
    a = 9 * n
    b = a + 9 * (n + 1)
    c = b + 3 * (n + 1)
    d = c + 6 * n
    return (work[:a].reshape((n, 3, 3)), work[a:b].reshape((n + 1, 3, 3)), work[b:c].reshape((n + 1, 3)),
            work[c:d].reshape((6, n)), work[d:d + 6 * n].reshape((n, 6)))
