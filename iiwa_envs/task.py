"""The extraction MDP's arithmetic (rl-extraction-task.md), free of any robot: observations,
rewards and hints from positions, forces and actions.

Units: positions in metres in the robot's base frame, forces in newtons, actions in centimetres
(an action component of 1 is a 1 cm step).
"""

from __future__ import annotations

import math
from typing import List

import numpy as np

__all__ = ["WINDOW", "ACTION_SCALE", "Track", "hint_reward", "perturbed_hint", "spherical", "from_spherical"]

#: The observation's reference position is the TCP position this many steps earlier.
WINDOW = 15
#: Metres per unit of action.
ACTION_SCALE = 0.01


class Track:
    """The TCP positions of one episode: the observation's window and the task reward.

    ``observation(force)`` is ``[p_t − p_{t−W}, p_t − p_{t−1}, F]`` with the window clamped at the
    episode's start (the thesis' sliding window: in a 15-step training episode the reference is
    the start throughout). ``task_reward`` is ``‖Σ_{i≤t} (p_i − p_{i−1})‖``, which telescopes to
    the distance from the episode's start: it pays for consistent motion in any one direction.
    """

    def __init__(self, start, window: int = WINDOW) -> None:
        if window < 1:
            raise ValueError(f"window must be ≥ 1 step, got {window}")
        self.window = int(window)
        self.positions: List[np.ndarray] = [np.array(start, dtype=np.float64).reshape(3)]

    @property
    def steps(self) -> int:
        return len(self.positions) - 1

    @property
    def position(self) -> np.ndarray:
        return self.positions[-1]

    def append(self, position) -> None:
        self.positions.append(np.array(position, dtype=np.float64).reshape(3))

    def observation(self, force) -> np.ndarray:
        p = self.positions
        reference = p[max(len(p) - 1 - self.window, 0)]
        previous = p[-2] if len(p) > 1 else p[-1]
        return np.concatenate([p[-1] - reference, p[-1] - previous, np.asarray(force, dtype=np.float64)])

    @property
    def task_reward(self) -> float:
        return float(np.linalg.norm(self.positions[-1] - self.positions[0]))


def hint_reward(action, hint) -> float:
    """``clip(‖a‖, 0, 1) · exp(−5 ρ)`` with ``ρ = ½ ‖ĥ − â‖``: 1 for a full-length step along the hint,
    falling to e⁻⁵ against it. ``â`` is the action's direction; the magnitude factor uses the
    action's own length (in the unit box), so short steps earn less. A zero action earns 0."""
    a = np.asarray(action, dtype=np.float64)
    length = float(np.linalg.norm(a))
    if length == 0.0:
        return 0.0
    h = np.asarray(hint, dtype=np.float64)
    rho = 0.5 * float(np.linalg.norm(h / np.linalg.norm(h) - a / length))
    return min(length, 1.0) * math.exp(-5.0 * rho)


def spherical(direction) -> tuple:
    """(polar from +z, azimuth from +x about z) of a vector, in degrees."""
    x, y, z = np.asarray(direction, dtype=np.float64) / np.linalg.norm(direction)
    return math.degrees(math.acos(max(-1.0, min(1.0, z)))), math.degrees(math.atan2(y, x))


def from_spherical(polar_deg: float, azimuth_deg: float) -> np.ndarray:
    theta, phi = math.radians(polar_deg), math.radians(azimuth_deg)
    return np.array([math.sin(theta) * math.cos(phi), math.sin(theta) * math.sin(phi), math.cos(theta)])


def perturbed_hint(direction, max_angle_deg: float, rng: np.random.Generator) -> np.ndarray:
    """The thesis' simulated hint: the true direction with each of its spherical angles moved by up
    to ``max_angle_deg`` (uniformly), then given a random sense (an operator's push shows an axis;
    which way along it is for the policy to find out)."""
    if not (math.isfinite(max_angle_deg) and 0 <= max_angle_deg <= 180):
        raise ValueError(f"the hint's perturbation must be an angle in [0, 180]°, got {max_angle_deg!r}")
    polar, azimuth = spherical(direction)
    d_polar, d_azimuth = rng.uniform(-max_angle_deg, max_angle_deg, size=2)
    sense = 1.0 if rng.random() < 0.5 else -1.0
    return sense * from_spherical(polar + d_polar, azimuth + d_azimuth)
