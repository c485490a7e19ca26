"""Rotation vectors and their rates (SO(3) exp/log with the left Jacobian)."""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin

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


def _exp_with_rate(r: np.ndarray, r_rate: np.ndarray):
    """exp(r) and the spatial angular velocity J_l(r)·ṙ, with J_l(r) = J_r(r)ᵀ (Pinocchio's exp3 and
    Jexp3 are exact near 0 and cost a fraction of the same in numpy per servo tick)."""
    return pin.exp3(r), pin.Jexp3(r).T.dot(r_rate)
