"""Rotation vectors and their rates (SO(3) exp/log with the left Jacobian)."""

from __future__ import annotations

import math

import numpy as np

from libiiwa.transforms import matrix_to_quaternion

from ..jit import jit


def _skew(v: np.ndarray) -> np.ndarray:
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def _rotation_vector(r: np.ndarray) -> np.ndarray:
    """log of a rotation matrix as a rotation vector, angle in [0, π]; robust near 0 and π."""
    x, y, z, w = matrix_to_quaternion(r)  # w ≥ 0
    s = math.sqrt(x * x + y * y + z * z)
    if s < 1e-15:
        return np.zeros(3)
    return (2.0 * math.atan2(s, w) / s) * np.array([x, y, z])


@jit
def exp_with_rate(r, r_rate, start, rotation, angular_velocity):
    """exp(r)·start into ``rotation`` and the spatial angular velocity J_l(r)·ṙ into ``angular_velocity``
    (J_l(r) = I + (1 − cos θ)/θ²·[r] + (θ − sin θ)/θ³·[r]², θ = |r|; series below 1e-3 rad, where
    the closed forms lose digits)."""
    theta2 = r[0] * r[0] + r[1] * r[1] + r[2] * r[2]
    theta = math.sqrt(theta2)
    if theta < 1e-3:
        a = 1.0 - theta2 / 6.0 + theta2 * theta2 / 120.0             # sin θ / θ
        b = 0.5 - theta2 / 24.0 + theta2 * theta2 / 720.0            # (1 − cos θ) / θ²
        c = 1.0 / 6.0 - theta2 / 120.0 + theta2 * theta2 / 5040.0    # (θ − sin θ) / θ³
    else:
        half = math.sin(0.5 * theta)
        a = math.sin(theta) / theta
        b = 2.0 * half * half / theta2
        c = (theta - math.sin(theta)) / (theta2 * theta)
    x, y, z = r[0], r[1], r[2]
    # [r] and [r]² = r·rᵀ − θ²·I
    k = ((0.0, -z, y), (z, 0.0, -x), (-y, x, 0.0))
    for i in range(3):     # row i of exp(r) = I + a·[r] + b·[r]², then times start
        e0 = (1.0 if i == 0 else 0.0) + a * k[i][0] + b * (r[i] * r[0] - (theta2 if i == 0 else 0.0))
        e1 = (1.0 if i == 1 else 0.0) + a * k[i][1] + b * (r[i] * r[1] - (theta2 if i == 1 else 0.0))
        e2 = (1.0 if i == 2 else 0.0) + a * k[i][2] + b * (r[i] * r[2] - (theta2 if i == 2 else 0.0))
        for j in range(3):
            rotation[i, j] = e0 * start[0, j] + e1 * start[1, j] + e2 * start[2, j]
    for i in range(3):
        total = r_rate[i]
        for j in range(3):
            k2 = r[i] * r[j] - (theta2 if i == j else 0.0)
            total += (b * k[i][j] + c * k2) * r_rate[j]
        angular_velocity[i] = total
