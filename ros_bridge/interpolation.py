"""Joint trajectories interpolated in time, as ros2_controllers' joint_trajectory_controller does.

A ``JointSpline`` passes through knots (time [s], positions [rad], optionally velocities [rad/s] and
accelerations [rad/s²]) with one polynomial per segment and per joint, of the degree the knots
pin down:

  * positions only → linear (constant velocity within a segment, as JTC);
  * positions and velocities → cubic Hermite (position and velocity continuous);
  * positions, velocities and accelerations → quintic (all three continuous: MoveIt's output).

Before the first knot the spline holds the first knot; after the last it holds the last knot at
rest. ``sample(t)`` accepts a scalar or an array of times, so the bridge can check a whole
trajectory against the joint limits before it moves anything (``extremes``).
"""

from __future__ import annotations

from typing import Optional, Tuple

import numpy as np

__all__ = ["JointSpline"]

# Samples per segment when looking for the largest velocity and acceleration: their polynomials
# have degree ≤ 4, so a 64-step grid misses a peak by less than (1/64)²/8 of its curvature.
_EXTREMES_GRID = 64


class JointSpline:
    def __init__(self, times, positions, velocities=None, accelerations=None) -> None:
        t = np.asarray(times, dtype=np.float64).reshape(-1)
        q = np.atleast_2d(np.asarray(positions, dtype=np.float64))
        if q.shape[0] != t.size:
            raise ValueError(f"{t.size} times for {q.shape[0]} knots")
        if np.any(np.diff(t) <= 0):
            raise ValueError("knot times must increase strictly")
        if accelerations is not None and velocities is None:
            raise ValueError("accelerations need velocities")
        v = None if velocities is None else np.asarray(velocities, dtype=np.float64).reshape(q.shape)
        a = None if accelerations is None else np.asarray(accelerations, dtype=np.float64).reshape(q.shape)
        self.times, self.positions = t, q
        self.degree = 1 if v is None else 3 if a is None else 5
        self._end = (q[-1], np.zeros(q.shape[1]), np.zeros(q.shape[1]))
        self._coefficients = _coefficients(t, q, v, a, self.degree) if t.size > 1 else None

    @property
    def start_time(self) -> float:
        return float(self.times[0])

    @property
    def end_time(self) -> float:
        return float(self.times[-1])

    def sample(self, t) -> Tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(position, velocity, acceleration) at time(s) t: shapes (joints,) or (len(t), joints)."""
        scalar = np.ndim(t) == 0
        t = np.atleast_1d(np.asarray(t, dtype=np.float64))
        count, joints = t.size, self.positions.shape[1]
        q, qd, qdd = np.empty((count, joints)), np.zeros((count, joints)), np.zeros((count, joints))
        before, after = t < self.times[0], t >= self.times[-1]
        q[before] = self.positions[0]
        q[after] = self._end[0]
        inside = ~(before | after)
        if inside.any():
            segment = np.searchsorted(self.times, t[inside], side="right") - 1
            tau = (t[inside] - self.times[segment])[:, None]
            c = self._coefficients[segment]                      # (n, degree + 1, joints)
            q[inside], qd[inside], qdd[inside] = _evaluate(c, tau)
        if scalar:
            return q[0], qd[0], qdd[0]
        return q, qd, qdd

    def extremes(self) -> Tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Per joint: (the times of) the largest |velocity| and |acceleration| over the whole spline.

        Returns (peak velocity [rad/s], peak acceleration [rad/s²], the time of each, shape (2, joints))."""
        if self._coefficients is None:
            zeros = np.zeros(self.positions.shape[1])
            return zeros, zeros, np.full((2, zeros.size), self.start_time)
        t = self._grid()
        t[-1] = np.nextafter(self.end_time, -np.inf)    # the end itself is "at rest"
        _, qd, qdd = self.sample(t)
        iv, ia = np.abs(qd).argmax(axis=0), np.abs(qdd).argmax(axis=0)
        joints = np.arange(qd.shape[1])
        return np.abs(qd[iv, joints]), np.abs(qdd[ia, joints]), np.stack([t[iv], t[ia]])

    def position_range(self) -> Tuple[np.ndarray, np.ndarray]:
        """Per joint: the lowest and highest position the spline passes (cubic and quintic
        segments can swing beyond their knots)."""
        if self._coefficients is None:
            return self.positions[0].copy(), self.positions[0].copy()
        q, _, _ = self.sample(self._grid())
        return np.minimum(q.min(axis=0), self.positions.min(axis=0)), np.maximum(q.max(axis=0), self.positions.max(axis=0))


    def _grid(self) -> np.ndarray:
        """Every segment's times at _EXTREMES_GRID + 1 evenly spaced points, ends included."""
        grid = np.linspace(0.0, 1.0, _EXTREMES_GRID + 1)
        return (self.times[:-1, None] + np.diff(self.times)[:, None] * grid).reshape(-1)


def _coefficients(t, q, v: Optional[np.ndarray], a: Optional[np.ndarray], degree: int) -> np.ndarray:
    """Polynomial coefficients per segment, in powers of the time since the segment's start:
    shape (segments, degree + 1, joints)."""
    T = np.diff(t)[:, None]
    q0, q1 = q[:-1], q[1:]
    h = q1 - q0
    c = np.zeros((T.shape[0], degree + 1, q.shape[1]))
    c[:, 0] = q0
    if degree == 1:
        c[:, 1] = h / T
        return c
    v0, v1 = v[:-1], v[1:]
    c[:, 1] = v0
    if degree == 3:
        c[:, 2] = (3.0 * h - (2.0 * v0 + v1) * T) / T ** 2
        c[:, 3] = (-2.0 * h + (v0 + v1) * T) / T ** 3
        return c
    a0, a1 = a[:-1], a[1:]
    c[:, 2] = a0 / 2.0
    c[:, 3] = (20.0 * h - (8.0 * v1 + 12.0 * v0) * T - (3.0 * a0 - a1) * T ** 2) / (2.0 * T ** 3)
    c[:, 4] = (-30.0 * h + (14.0 * v1 + 16.0 * v0) * T + (3.0 * a0 - 2.0 * a1) * T ** 2) / (2.0 * T ** 4)
    c[:, 5] = (12.0 * h - 6.0 * (v1 + v0) * T + (a1 - a0) * T ** 2) / (2.0 * T ** 5)
    return c


def _evaluate(c: np.ndarray, tau: np.ndarray):
    """Position, velocity and acceleration of polynomials c (n, k, joints) at tau (n, 1), by Horner."""
    degree = c.shape[1] - 1
    q = c[:, degree].copy()
    qd = np.zeros_like(q)
    qdd = np.zeros_like(q)
    for k in range(degree - 1, -1, -1):
        qdd = qdd * tau + 2.0 * qd
        qd = qd * tau + q
        q = q * tau + c[:, k]
    return q, qd, qdd
