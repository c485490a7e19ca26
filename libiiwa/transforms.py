"""Rotations in KUKA's A/B/C convention, rotation matrices and quaternions (numpy only).

KUKA's A rotates about Z, B about Y, C about X, applied intrinsically Z → Y' → X'', so
R = Rz(A) · Ry(B) · Rx(C). Quaternions are unit quaternions in ``xyzw`` (scalar last, the default,
as in ROS) or ``wxyz`` order.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = [
    "abc_to_matrix", "matrix_to_abc", "matrix_to_quaternion", "quaternion_to_matrix",
    "abc_to_quaternion", "quaternion_to_abc", "rotation_angle",
]

_FORMATS = ("xyzw", "wxyz")


def _vector(values, length: int, name: str) -> np.ndarray:
    array = np.asarray(values, dtype=np.float64).reshape(-1)
    if array.size != length:
        raise ValueError(f"{name} must have {length} values, got {array.size}")
    return array


def abc_to_matrix(abc) -> np.ndarray:
    """Rotation matrix of KUKA angles [A, B, C] in radians."""
    a, b, c = _vector(abc, 3, "orientation")
    ca, sa, cb, sb, cc, sc = math.cos(a), math.sin(a), math.cos(b), math.sin(b), math.cos(c), math.sin(c)
    return np.array([
        [ca * cb, ca * sb * sc - sa * cc, ca * sb * cc + sa * sc],
        [sa * cb, sa * sb * sc + ca * cc, sa * sb * cc - ca * sc],
        [-sb, cb * sc, cb * cc],
    ])


def matrix_to_abc(rotation) -> np.ndarray:
    """KUKA angles [A, B, C] in radians, A and C in (−π, π], B in [−π/2, π/2]."""
    r = np.asarray(rotation, dtype=np.float64)
    if r.shape != (3, 3):
        raise ValueError(f"a rotation matrix is 3×3, got shape {r.shape}")
    # C first, then A and B from R·Rx(C)ᵀ = Rz(A)·Ry(B): the three angles stay mutually consistent
    # near B = ±90°, where C alone is ill-conditioned (gimbal lock puts the rest on A).
    c = math.atan2(r[2, 1], r[2, 2]) if math.hypot(r[2, 1], r[2, 2]) > 1e-12 else 0.0
    cc, sc = math.cos(c), math.sin(c)
    m01 = r[0, 1] * cc - r[0, 2] * sc
    m11 = r[1, 1] * cc - r[1, 2] * sc
    m22 = r[2, 1] * sc + r[2, 2] * cc
    a = math.atan2(-m01, m11)
    b = math.atan2(-r[2, 0], m22)
    return np.array([a, b, c])


def matrix_to_quaternion(rotation, format: str = "xyzw") -> np.ndarray:
    """Unit quaternion of a rotation matrix, with a non-negative scalar part."""
    _check_format(format)
    r = np.asarray(rotation, dtype=np.float64)
    trace = r[0, 0] + r[1, 1] + r[2, 2]
    # Shepperd's method: divide by the largest of the four candidates for accuracy.
    if trace > max(r[0, 0], r[1, 1], r[2, 2]):
        s = 2.0 * math.sqrt(1.0 + trace)
        w, x, y, z = 0.25 * s, (r[2, 1] - r[1, 2]) / s, (r[0, 2] - r[2, 0]) / s, (r[1, 0] - r[0, 1]) / s
    elif r[0, 0] >= r[1, 1] and r[0, 0] >= r[2, 2]:
        s = 2.0 * math.sqrt(1.0 + r[0, 0] - r[1, 1] - r[2, 2])
        w, x, y, z = (r[2, 1] - r[1, 2]) / s, 0.25 * s, (r[0, 1] + r[1, 0]) / s, (r[0, 2] + r[2, 0]) / s
    elif r[1, 1] >= r[2, 2]:
        s = 2.0 * math.sqrt(1.0 + r[1, 1] - r[0, 0] - r[2, 2])
        w, x, y, z = (r[0, 2] - r[2, 0]) / s, (r[0, 1] + r[1, 0]) / s, 0.25 * s, (r[1, 2] + r[2, 1]) / s
    else:
        s = 2.0 * math.sqrt(1.0 + r[2, 2] - r[0, 0] - r[1, 1])
        w, x, y, z = (r[1, 0] - r[0, 1]) / s, (r[0, 2] + r[2, 0]) / s, (r[1, 2] + r[2, 1]) / s, 0.25 * s
    q = np.array([x, y, z, w])
    q /= np.linalg.norm(q)
    if q[3] < 0:
        q = -q
    return q if format == "xyzw" else q[[3, 0, 1, 2]]


def quaternion_to_matrix(quaternion, format: str = "xyzw") -> np.ndarray:
    """Rotation matrix of a quaternion; the quaternion is normalised first."""
    _check_format(format)
    q = _vector(quaternion, 4, "quaternion")
    if format == "wxyz":
        q = q[[1, 2, 3, 0]]
    norm = np.linalg.norm(q)
    if not np.isfinite(norm) or norm < 1e-12:
        raise ValueError(f"a quaternion must be finite and non-zero, got {q.tolist()}")
    x, y, z, w = q / norm
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])


def abc_to_quaternion(abc, format: str = "xyzw", degrees: bool = False) -> np.ndarray:
    angles = _vector(abc, 3, "orientation")
    return matrix_to_quaternion(abc_to_matrix(np.radians(angles) if degrees else angles), format)


def quaternion_to_abc(quaternion, format: str = "xyzw", degrees: bool = False) -> np.ndarray:
    abc = matrix_to_abc(quaternion_to_matrix(quaternion, format))
    return np.degrees(abc) if degrees else abc


def rotation_angle(r1, r2) -> float:
    """Angle in radians of the rotation that takes r1 to r2."""
    # trace(r1ᵀ·r2) = Σ r1_ij·r2_ij, in plain floats: a matrix product of 3×3 costs ten times more.
    a = np.asarray(r1, dtype=np.float64).ravel().tolist()
    b = np.asarray(r2, dtype=np.float64).ravel().tolist()
    if len(a) != 9 or len(b) != 9:
        raise ValueError("rotation matrices are 3×3")
    trace = sum(x * y for x, y in zip(a, b))
    return math.acos(max(-1.0, min(1.0, (trace - 1.0) / 2.0)))


def _check_format(format: str) -> None:
    if format not in _FORMATS:
        raise ValueError(f"quaternion format must be one of {_FORMATS}, got {format!r}")
