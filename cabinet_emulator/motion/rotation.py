"""Rotation vectors and their rates (SO(3) exp/log with the left Jacobian), numpy only."""

from __future__ import annotations

import math

import numpy as np

from libiiwa.transforms import matrix_to_quaternion


def _skew(v: np.ndarray) -> np.ndarray:
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def _rotation_vector(r: np.ndarray) -> np.ndarray:
    """log of a rotation matrix as a rotation vector, angle in [0, π]; robust near 0 and π."""
    x, y, z, w = matrix_to_quaternion(r)  # w ≥ 0
    s = math.sqrt(x * x + y * y + z * z)
    if s < 1e-15:
        return np.zeros(3)
    return (2.0 * math.atan2(s, w) / s) * np.array([x, y, z])


def _exp_with_rate(x: float, y: float, z: float, xd: float, yd: float, zd: float):
    """exp(r) and the spatial angular velocity J_l(r)·ṙ for r = (x, y, z), in scalar arithmetic:
    per servo tick this is 10× cheaper than the same with 3-element numpy arrays."""
    angle2 = x * x + y * y + z * z
    angle = math.sqrt(angle2)
    if angle < 1e-6:  # series to second order
        a, b, c = 1.0 - angle2 / 6.0, 0.5 - angle2 / 24.0, 1.0 / 6.0
    else:
        a, b = math.sin(angle) / angle, (1.0 - math.cos(angle)) / angle2
        c = (angle - math.sin(angle)) / (angle2 * angle)
    # R = I + a·[r]× + b·[r]×², with [r]×² = r rᵀ − |r|² I
    rotation = np.array([
        [1.0 + b * (x * x - angle2), b * x * y - a * z, b * x * z + a * y],
        [b * x * y + a * z, 1.0 + b * (y * y - angle2), b * y * z - a * x],
        [b * x * z - a * y, b * y * z + a * x, 1.0 + b * (z * z - angle2)]])
    # ω = ṙ + b·(r × ṙ) + c·(r × (r × ṙ)), r × (r × ṙ) = r (r·ṙ) − |r|² ṙ
    cx, cy, cz = y * zd - z * yd, z * xd - x * zd, x * yd - y * xd
    dot = x * xd + y * yd + z * zd
    omega = np.array([xd + b * cx + c * (x * dot - angle2 * xd),
                      yd + b * cy + c * (y * dot - angle2 * yd),
                      zd + b * cz + c * (z * dot - angle2 * zd)])
    return rotation, omega
