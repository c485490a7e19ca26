"""Where the arm must be to hold the cube seated in a base of a given orientation, if it can be.

A set-up is reachable when one joint configuration, within the joint limits and free of collisions
(the arm with itself, the table and the base's outside), seats the cube, and the arm can follow the
cube along the slot until it is clear of it (checked at a few points, each solved from the last).
The solution comes from the controller's own model (Pinocchio IK), as a robot's reset would, and
the collisions from the plant's (MuJoCo), so what is reachable here is reachable in the simulation.

The base's roll about its opening direction is not part of the thesis' description (only the polar
and azimuth angles are): unless a scenario fixes it, the first roll in ROLLS that works is taken,
and the cube may be held in any of its four 90° turns (the same set-up for a square slot).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Optional, Sequence

import mujoco
import numpy as np

from .model import HOME, RobotModel
from .slotted_base import WALLS, opening_direction, seat_rotation

__all__ = ["Seat", "Seating", "Unreachable", "ROLLS"]

#: Base rolls tried in turn (degrees) when a scenario leaves the roll open.
ROLLS = (0.0, 45.0, 22.5, 67.5)
# Points along the way out at which the arm must still reach the cube (beyond the mouth by this).
_PATH_POINTS = 4
_PATH_BEYOND = 0.02  # m
# IK seeds: HOME and HOME with the elbow up and the wrist flipped, each
# turned about A1 to face the wrist and tried with A3 locked at each posture in turn (the 7th axis'
# freedom: the elbow's turn about the shoulder-wrist line, which an unlocked IK leaves to chance).
_SEEDS = (HOME, np.radians([0.0, 45.0, 0.0, -100.0, 0.0, -45.0, 0.0]))
POSTURES = tuple(np.radians([0.0, 45.0, -45.0, 90.0, -90.0]))
# A2 or A6 near 0 lines up two axes (shoulder: A1 with A3; wrist: A5 with A7): there a straight
# move needs fast turns of the aligned pair, and a real arm's path planner refuses or slows down.
_SINGULAR = math.radians(10.0)
# Largest joint change between two of the path's points (a few cm apart): more is a flip.
_PATH_JUMP = 0.5   # rad


class Unreachable(RuntimeError):
    """No joint configuration seats the cube in this set-up (the message says why)."""


@dataclass(frozen=True)
class Seat:
    q: np.ndarray              # joint positions (rad) holding the cube seated
    rotation: np.ndarray       # the TCP's rotation there (base frame)
    roll: float                # the base's roll about its opening direction (degrees, mod 90)


class Seating:
    """Solves seats for one slotted base. ``model`` must carry the cube as its tool."""

    def __init__(self, model: RobotModel, base, seeds: Sequence[np.ndarray] = _SEEDS) -> None:
        self.model = model
        self.base = base
        world = base.world
        self._m = world.mj_model
        self._d = mujoco.MjData(self._m)
        self._qadr = world._qadr
        self._cube = self._m.geom("cube").id
        self._walls = {self._m.geom(name).id for name in WALLS}
        self._seeds = list(seeds)
        self._wrist = _WristReach(model, base.geometry["holder_length"])

    def solve(self, polar: float, azimuth: float, roll: Optional[float], gap: float, friction: float) -> Seat:
        """The seat of this set-up, with the base placed there (raises Unreachable)."""
        direction = opening_direction(polar, azimuth)
        seat = self.base.geometry["seat"]
        travel = self.base.travel + _PATH_BEYOND
        reason = self._wrist.check(seat, direction, travel)
        if reason:
            raise Unreachable(reason)
        rolls = ROLLS if roll is None else (float(roll),)
        # Fixed seeds only (no warm start from the last solution): a set-up's seat then does not
        # depend on the set-ups before it, and episodes replay to the last digit.
        seeds = self._facing(seat + self._wrist.offset * direction)
        collision = None
        for base_roll in rolls:
            for turn in (0.0, 90.0, 180.0, 270.0):
                rotation = seat_rotation(direction, base_roll + turn)
                self.base.place(seat, rotation, gap, friction)
                for seed, locked in seeds:
                    q = self.model.ik(seat, rotation, seed, locked=locked)
                    if q is None:
                        continue
                    collision = (_singular(q) or self._collision(q)
                                 or self._path_blocked(q, seat, rotation, direction, travel))
                    if collision is None:
                        return Seat(q, rotation, base_roll % 90.0)
        what = f"roll {roll}°" if roll is not None else f"any roll of {list(ROLLS)}°"
        raise Unreachable(collision or f"no joint solution within the limits seats the cube at {what}")

    def _facing(self, wrist) -> list:
        """(seed, locked joints) pairs: the seeds turned about A1 to face the wrist point (the IK
        then starts in the right half of the workspace), at each A3 posture, A3 locked."""
        turn = math.atan2(float(wrist[1]), float(wrist[0]))
        seeds = []
        for posture in POSTURES:
            for seed in self._seeds:
                seed = seed.copy()
                seed[0] = min(max(turn, self.model.q_min[0]), self.model.q_max[0])
                seed[2] = posture
                seeds.append((seed, (2,)))
        return seeds

    def _path_blocked(self, q, seat, rotation, direction, travel) -> Optional[str]:
        for s in np.linspace(0.0, travel, _PATH_POINTS + 1)[1:]:
            previous, q = q, self.model.ik(seat + s * direction, rotation, q)
            if q is None or float(np.abs(q - previous).max()) > _PATH_JUMP:
                return f"the arm cannot follow the cube {1000 * s:.0f} mm out of its seat"
            collision = _singular(q) or self._collision(q)
            if collision:
                return f"{collision} {1000 * s:.0f} mm out of the seat"
        return None

    def _collision(self, q) -> Optional[str]:
        """A contact of the arm (other than the cube inside its slot) at q, named, or None."""
        m, d = self._m, self._d
        d.qpos[:] = 0.0
        d.qpos[self._qadr] = q
        mujoco.mj_kinematics(m, d)
        mujoco.mj_collision(m, d)
        for contact in d.contact[:d.ncon]:
            pair = {int(contact.geom[0]), int(contact.geom[1])}
            if self._cube in pair and pair & self._walls:
                continue
            names = [m.body(m.geom_bodyid[g]).name for g in pair]
            return "collision of " + " with ".join(sorted(names))
        return None


def _singular(q) -> Optional[str]:
    for joint in (1, 5):
        if abs(math.sin(float(q[joint]))) < math.sin(_SINGULAR):
            return f"A{joint + 1} at {math.degrees(float(q[joint])):.1f}° (within {math.degrees(_SINGULAR):.0f}° of a singularity)"
    return None


class _WristReach:
    """A necessary condition, checked before any IK: joints 1-3 of the iiwa meet in the shoulder
    point and joints 5-7 in the wrist point, and only A4 sets the distance between the two, so the
    wrist must stay between the A4-limited fold and the stretched arm. The wrist sits on the cube's
    axis (the holder and the last link are coaxial), whatever the roll: most unreachable
    orientations fail here at no cost."""

    def __init__(self, model: RobotModel, holder_length: float) -> None:
        origins = _joint_origins(model)
        self.shoulder = origins[1]
        upper, fore = (float(np.linalg.norm(origins[i + 2] - origins[i])) for i in (1, 3))
        fold = math.pi - float(model.q_max[3])          # smallest interior angle at the elbow
        self.closest = math.sqrt(upper ** 2 + fore ** 2 - 2 * upper * fore * math.cos(fold))
        self.farthest = upper + fore
        flange, _ = model.flange_pose(np.zeros(7))
        self.offset = holder_length + float(np.linalg.norm(flange - origins[5]))   # cube centre → wrist

    def check(self, seat, direction, travel: float) -> Optional[str]:
        start = np.asarray(seat) + self.offset * direction - self.shoulder
        end = start + travel * direction
        along = -start.dot(direction)
        nearest = start + min(max(along, 0.0), travel) * direction
        low, high = float(np.linalg.norm(nearest)), max(float(np.linalg.norm(start)), float(np.linalg.norm(end)))
        if low < self.closest:
            return f"the wrist would come within {low:.3f} m of the shoulder (A4's limit allows {self.closest:.3f} m)"
        if high > self.farthest:
            return f"the wrist would be {high:.3f} m from the shoulder (the arm reaches {self.farthest:.3f} m)"
        return None


def _joint_origins(model: RobotModel) -> list:
    import pinocchio as pin

    data = model.pin_model.createData()
    pin.forwardKinematics(model.pin_model, data, np.zeros(model.pin_model.nq))
    return [data.oMi[j].translation.copy() for j in range(1, model.pin_model.njoints)]
