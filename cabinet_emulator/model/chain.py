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


@jit
def local_rotations(chain, q):
    """(n, 3, 3): each joint's frame in its parent's, placement · Rz(q_i)."""
    n = q.shape[0]
    local = np.empty((n, 3, 3))
    for i in range(n):
        c, s = math.cos(q[i]), math.sin(q[i])
        for r in range(3):
            a, b = chain[i, 3 * r], chain[i, 3 * r + 1]
            local[i, r, 0] = c * a + s * b
            local[i, r, 1] = c * b - s * a
            local[i, r, 2] = chain[i, 3 * r + 2]
    return local


@jit
def forward(chain, tool, local):
    """World rotations (n + 1, 3, 3) and origins (n + 1, 3) of the joint frames, the TCP last."""
    n = local.shape[0]
    rotations = np.empty((n + 1, 3, 3))
    origins = np.empty((n + 1, 3))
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
                origins[0, r] = chain[0, _TRANSLATION + r]
            else:
                offset = tool[9:12] if i == n else chain[i, _TRANSLATION:_TRANSLATION + 3]
                origins[i, r] = origins[i - 1, r] + (rotations[i - 1, r, 0] * offset[0] + rotations[i - 1, r, 1] * offset[1]
                                                     + rotations[i - 1, r, 2] * offset[2])
    return rotations, origins


@jit
def jacobian(rotations, origins):
    """(6, n) Jacobian of the TCP (the last frame of ``forward``), LOCAL_WORLD_ALIGNED."""
    n = rotations.shape[0] - 1
    J = np.empty((6, n))
    for j in range(n):
        zx, zy, zz = rotations[j, 0, 2], rotations[j, 1, 2], rotations[j, 2, 2]
        dx, dy, dz = origins[n, 0] - origins[j, 0], origins[n, 1] - origins[j, 1], origins[n, 2] - origins[j, 2]
        J[0, j] = zy * dz - zz * dy
        J[1, j] = zz * dx - zx * dz
        J[2, j] = zx * dy - zy * dx
        J[3, j], J[4, j], J[5, j] = zx, zy, zz
    return J


@jit
def _cross(a, b, out):
    out[0] = a[1] * b[2] - a[2] * b[1]
    out[1] = a[2] * b[0] - a[0] * b[2]
    out[2] = a[0] * b[1] - a[1] * b[0]


@jit
def rnea(chain, local, qd, qdd):
    """Inverse dynamics τ = M(q)·q̈ + C(q, q̇)·q̇ + g(q) (Newton-Euler in the links' frames)."""
    n = qd.shape[0]
    forces = np.empty((n, 3))
    moments = np.empty((n, 3))
    w = np.zeros(3)            # angular velocity, acceleration and the origin's linear acceleration
    dw = np.zeros(3)           # of the parent, in the parent's frame: the base accelerates upwards
    a = np.array([0.0, 0.0, GRAVITY])   # instead of gravity pulling down
    t1, t2, t3 = np.empty(3), np.empty(3), np.empty(3)
    ap, wi, dwi = np.empty(3), np.empty(3), np.empty(3)
    for i in range(n):
        p = chain[i, _TRANSLATION:_TRANSLATION + 3]
        # the origin's acceleration in the parent's frame: a + dw × p + w × (w × p)
        _cross(dw, p, t1)
        _cross(w, p, t2)
        _cross(w, t2, t3)
        for r in range(3):
            ap[r] = a[r] + t1[r] + t3[r]
        for c in range(3):     # into this link's frame (local rotation transposed)
            a[c] = local[i, 0, c] * ap[0] + local[i, 1, c] * ap[1] + local[i, 2, c] * ap[2]
            wi[c] = local[i, 0, c] * w[0] + local[i, 1, c] * w[1] + local[i, 2, c] * w[2]
            dwi[c] = local[i, 0, c] * dw[0] + local[i, 1, c] * dw[1] + local[i, 2, c] * dw[2]
        # ω_i = Rᵀω + q̇ z, α_i = Rᵀα + q̈ z + (Rᵀω) × q̇ z
        dwi[0] += wi[1] * qd[i]
        dwi[1] -= wi[0] * qd[i]
        dwi[2] += qdd[i]
        wi[2] += qd[i]
        for r in range(3):
            w[r], dw[r] = wi[r], dwi[r]
        com = chain[i, _COM:_COM + 3]
        mass = chain[i, _MASS]
        _cross(dw, com, t1)
        _cross(w, com, t2)
        _cross(w, t2, t3)
        for r in range(3):
            forces[i, r] = mass * (a[r] + t1[r] + t3[r])
        for r in range(3):     # I·α and I·ω about the centre of mass
            t1[r] = (chain[i, _INERTIA + 3 * r] * dw[0] + chain[i, _INERTIA + 3 * r + 1] * dw[1]
                     + chain[i, _INERTIA + 3 * r + 2] * dw[2])
            t2[r] = (chain[i, _INERTIA + 3 * r] * w[0] + chain[i, _INERTIA + 3 * r + 1] * w[1]
                     + chain[i, _INERTIA + 3 * r + 2] * w[2])
        _cross(w, t2, t3)
        _cross(com, forces[i], t2)
        for r in range(3):
            moments[i, r] = t1[r] + t3[r] + t2[r]
    tau = np.empty(n)
    for i in range(n - 1, -1, -1):
        if i < n - 1:          # add the child's force and moment, carried into this frame
            p = chain[i + 1, _TRANSLATION:_TRANSLATION + 3]
            for r in range(3):
                t1[r] = (local[i + 1, r, 0] * forces[i + 1, 0] + local[i + 1, r, 1] * forces[i + 1, 1]
                         + local[i + 1, r, 2] * forces[i + 1, 2])
                t2[r] = (local[i + 1, r, 0] * moments[i + 1, 0] + local[i + 1, r, 1] * moments[i + 1, 1]
                         + local[i + 1, r, 2] * moments[i + 1, 2])
            _cross(p, t1, t3)
            for r in range(3):
                forces[i, r] += t1[r]
                moments[i, r] += t2[r] + t3[r]
        tau[i] = moments[i, 2] + chain[i, _ARMATURE] * qdd[i]
    return tau


@jit
def mass_matrix(chain, rotations, origins):
    """M(q) (n, n), symmetric, armature on the diagonal: Σ over links of the centre-of-mass
    Jacobians' mass and inertia terms, in the base frame."""
    n = rotations.shape[0] - 1
    M = np.zeros((n, n))
    jv = np.empty((3, n))
    jw = np.empty((3, n))
    com = np.empty(3)
    inertia = np.empty((3, 3))
    for i in range(n):
        R = rotations[i]
        for r in range(3):
            com[r] = origins[i, r] + R[r, 0] * chain[i, _COM] + R[r, 1] * chain[i, _COM + 1] + R[r, 2] * chain[i, _COM + 2]
        for r in range(3):     # R·I·Rᵀ
            for c in range(3):
                total = 0.0
                for k in range(3):
                    for m in range(3):
                        total += R[r, k] * chain[i, _INERTIA + 3 * k + m] * R[c, m]
                inertia[r, c] = total
        for j in range(i + 1):
            zx, zy, zz = rotations[j, 0, 2], rotations[j, 1, 2], rotations[j, 2, 2]
            dx, dy, dz = com[0] - origins[j, 0], com[1] - origins[j, 1], com[2] - origins[j, 2]
            jv[0, j], jv[1, j], jv[2, j] = zy * dz - zz * dy, zz * dx - zx * dz, zx * dy - zy * dx
            jw[0, j], jw[1, j], jw[2, j] = zx, zy, zz
        mass = chain[i, _MASS]
        for j in range(i + 1):
            for k in range(j + 1):
                value = mass * (jv[0, j] * jv[0, k] + jv[1, j] * jv[1, k] + jv[2, j] * jv[2, k])
                for r in range(3):
                    value += jw[r, j] * (inertia[r, 0] * jw[0, k] + inertia[r, 1] * jw[1, k] + inertia[r, 2] * jw[2, k])
                M[j, k] += value
    for j in range(n):
        M[j, j] += chain[j, _ARMATURE]
        for k in range(j):
            M[k, j] = M[j, k]
    return M


@jit
def spd_inverse(A):
    """The inverse of a symmetric positive-definite matrix, by Cholesky factorisation."""
    n = A.shape[0]
    L = np.zeros((n, n))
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
    # L⁻¹ by forward substitution, then A⁻¹ = L⁻ᵀ·L⁻¹.
    Linv = np.zeros((n, n))
    for j in range(n):
        Linv[j, j] = 1.0 / L[j, j]
        for i in range(j + 1, n):
            total = 0.0
            for k in range(j, i):
                total -= L[i, k] * Linv[k, j]
            Linv[i, j] = total / L[i, i]
    inverse = np.empty((n, n))
    for i in range(n):
        for j in range(i + 1):
            total = 0.0
            for k in range(i, n):
                total += Linv[k, i] * Linv[k, j]
            inverse[i, j] = inverse[j, i] = total
    return inverse


@jit
def log3(R, out):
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
        out[0] = out[1] = out[2] = 0.0
        return
    scale = 2.0 * math.atan2(s, w) / s
    out[0], out[1], out[2] = scale * x, scale * y, scale * z


@jit
def spd_solve(A, b):
    """x with A·x = b for a symmetric positive-definite A (Cholesky)."""
    n = A.shape[0]
    L = np.zeros((n, n))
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
def log6(R, p, out):
    """The twist (linear, angular) of the rigid motion (R, p), as Pinocchio's log6:
    ω = log3(R), v = V(ω)⁻¹·p with V⁻¹ = I − ½[ω] + β·[ω]², β = (1 − (θ/2)·cot(θ/2))/θ²."""
    w = out[3:]
    log3(R, w)
    theta2 = w[0] * w[0] + w[1] * w[1] + w[2] * w[2]
    if theta2 < 1e-6:
        beta = 1.0 / 12.0 + theta2 / 720.0 + theta2 * theta2 / 30240.0
    else:
        half = 0.5 * math.sqrt(theta2)
        beta = (1.0 - half * math.cos(half) / math.sin(half)) / theta2
    # [ω]²·p = ω·(ω·p) − θ²·p
    wp = w[0] * p[0] + w[1] * p[1] + w[2] * p[2]
    cross = np.empty(3)
    _cross(w, p, cross)
    for r in range(3):
        out[r] = p[r] - 0.5 * cross[r] + beta * (w[r] * wp - theta2 * p[r])


@jit
def ik(chain, tool, target_rotation, target_position, q_seed, q_min, q_max, tol_p2, tol_r2, max_iterations,
       locked, max_step):
    """Damped least squares toward the TCP pose (see RobotModel.ik): (q, iterations, converged)."""
    n = q_seed.shape[0]
    q = np.minimum(np.maximum(q_seed, q_min), q_max)
    twist, offset = np.empty(6), np.empty(3)
    relative = np.empty((3, 3))
    J = np.empty((6, n))
    A = np.empty((6, 6))
    for iteration in range(max_iterations + 1):
        rotations, origins = forward(chain, tool, local_rotations(chain, q))
        R, p = rotations[n], origins[n]
        # T_current⁻¹·T_target = (Rᵀ·R_t, Rᵀ·(p_t − p))
        for r in range(3):
            offset[r] = (R[0, r] * (target_position[0] - p[0]) + R[1, r] * (target_position[1] - p[1])
                         + R[2, r] * (target_position[2] - p[2]))
            for c in range(3):
                relative[r, c] = R[0, r] * target_rotation[0, c] + R[1, r] * target_rotation[1, c] \
                    + R[2, r] * target_rotation[2, c]
        log6(relative, offset, twist)
        ep2 = offset[0] * offset[0] + offset[1] * offset[1] + offset[2] * offset[2]
        er2 = twist[3] * twist[3] + twist[4] * twist[4] + twist[5] * twist[5]
        if ep2 <= tol_p2 and er2 <= tol_r2:
            return q, iteration, True
        if iteration == max_iterations:
            break
        world = jacobian(rotations, origins)
        for j in range(n):     # the TCP's LOCAL Jacobian: both halves in the TCP frame
            for r in range(3):
                if locked[j]:   # a locked joint takes no part in the step
                    J[r, j] = J[3 + r, j] = 0.0
                else:
                    J[r, j] = R[0, r] * world[0, j] + R[1, r] * world[1, j] + R[2, r] * world[2, j]
                    J[3 + r, j] = R[0, r] * world[3, j] + R[1, r] * world[4, j] + R[2, r] * world[5, j]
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
        dq = np.empty(n)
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
