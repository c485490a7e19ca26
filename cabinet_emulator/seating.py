"""Where the arm must be to hold the cube seated in a base of a given orientation, if it can be.

A set-up is reachable when one joint configuration, within the joint limits and free of collisions
(the arm with itself, the table and the base's outside), seats the cube, and the arm can follow the
cube along the slot until it is clear of it: free of collisions at a few points (each solved from
the last), and in the servo's own small steps. Among the seats that qualify, one whose way out
keeps the joints clear of their limits is preferred.
The solution comes from the controller's own model (Pinocchio IK), as a robot's reset would, and
the collisions from the plant's (MuJoCo), so what is reachable here is reachable in the simulation.

The base's roll about its opening direction is not part of the thesis' description (only the polar
and azimuth angles are): unless a scenario fixes it, the first roll in ROLLS that works is taken,
and the cube may be held in any of its four 90° turns (the same set-up for a square slot).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Optional

import mujoco
import numpy as np

from .model import HOME, RobotModel
from .slotted_base import WALLS, opening_direction, seat_rotation

__all__ = ["Seat", "Seating", "Unreachable", "ROLLS"]

#: Base rolls tried in turn (degrees) when a scenario leaves the roll open.
ROLLS = (0.0, 45.0, 22.5, 67.5)
# Points along the way out at which the arm must still reach the cube without a collision (beyond
# the mouth by this).
_PATH_POINTS = 4
_PATH_BEYOND = 0.02  # m
# The way out is followed as the Cartesian servo's tracking follows it (motion/tracking.py): IK in
# steps of about what it moves between two of its solutions (1.5 mm at the environments' 1 m/s),
# each seeded with the first-order prediction, to its tolerance. Solved only at a few points, an IK
# finds configurations the servo never reaches (another swivel of the elbow), and seats were taken
# whose way out drives A6 into its limit 2 cm out of the slot.
_PATH_STEP = 0.002   # m
_PATH_TOLERANCE = 1e-8   # m and rad, CartesianToJoint's
# The 7th axis leaves the elbow free to swivel about the shoulder-wrist line. An IK left to itself
# picks the swivel nearest its seed, often the elbow straight up, where A2 is near 0 (A1 and A3 in
# line: a singularity). So each seed puts the elbow at a chosen swivel angle (from straight up,
# about the shoulder-wrist line), with A1 and A2 locked there, and the IK solves the rest.
SWIVELS = tuple(np.radians([60.0, -60.0, 120.0, -120.0, 0.0, 180.0]))
# A2 or A6 near 0 lines up two axes (shoulder: A1 with A3; wrist: A5 with A7): there a straight
# move needs fast turns of the aligned pair, and a real arm's path planner refuses or slows down.
_SINGULAR = math.radians(10.0)
# Largest joint change between two of the path's points (a few cm apart): more is a flip.
_PATH_JUMP = 0.5   # rad
# A seat whose way out keeps every joint this far from its limits is taken at once; otherwise the
# candidate whose way out keeps the largest margin. Pressed a fraction of a millimetre off the
# slot's axis, the arm takes joints a little beyond the axis' own path, and a way out that grazes
# a limit (polar 60°, azimuth 60°: A6 at 97 % of its travel) stops there with a motion error.
# Required outright, a margin rejects set-ups that extract fine (all of polar 180°), so it is a
# preference only.
_PATH_MARGIN = math.radians(1.0)


class Unreachable(RuntimeError):
    """No joint configuration seats the cube in this set-up (the message says why)."""


@dataclass(frozen=True)
class Seat:
    q: np.ndarray              # joint positions (rad) holding the cube seated
    rotation: np.ndarray       # the TCP's rotation there (base frame)
    roll: float                # the base's roll about its opening direction (degrees, mod 90)


class Seating:
    """Solves seats for one slotted base. ``model`` must carry the cube as its tool."""

    def __init__(self, model: RobotModel, base) -> None:
        self.model = model
        self.base = base
        world = base.world
        self._m = world.mj_model
        self._d = mujoco.MjData(self._m)
        self._qadr = world._qadr
        self._cube = self._m.geom("cube").id
        self._walls = {self._m.geom(name).id for name in WALLS}
        self._arm = _ArmGeometry(model, base.geometry["holder_length"])

    def solve(self, polar: float, azimuth: float, roll: Optional[float], gap: float, friction: float) -> Seat:
        """The seat of this set-up, with the base placed there (raises Unreachable)."""
        direction = opening_direction(polar, azimuth)
        seat = self.base.geometry["seat"]
        travel = self.base.travel + _PATH_BEYOND
        reason = self._arm.check(seat, direction, travel)
        if reason:
            raise Unreachable(reason)
        rolls = ROLLS if roll is None else (float(roll),)
        # Fixed seeds only (no warm start from the last solution): a set-up's seat then does not
        # depend on the set-ups before it, and episodes replay to the last digit.
        wrist = seat + self._arm.offset * direction
        seeds = [self._arm.elbow_seed(wrist, swivel) for swivel in SWIVELS]
        last, best = None, None
        for base_roll in rolls:
            for turn in (0.0, 90.0, 180.0, 270.0):
                rotation = seat_rotation(direction, base_roll + turn)
                self.base.place(seat, rotation, gap, friction)
                for seed in seeds:
                    q = self.model.ik(seat, rotation, seed, locked=(0, 1))
                    if q is None:
                        continue
                    last = (q, rotation)
                    margin = self._margin(q, seat, rotation, direction, travel, -math.inf if best is None else best[0])
                    if margin is None:
                        continue
                    candidate = Seat(q, rotation, base_roll % 90.0)
                    if margin >= _PATH_MARGIN:
                        return candidate
                    best = (margin, candidate)
        if best is not None:
            self.base.place(seat, best[1].rotation, gap, friction)
            return best[1]
        what = f"roll {roll}°" if roll is not None else f"any roll of {list(ROLLS)}°"
        raise Unreachable(last and self._why(last, seat, rotation, direction, travel, gap, friction)
                          or f"no joint solution within the limits seats the cube at {what}")

    def _why(self, last, seat, rotation, direction, travel, gap, friction) -> str:
        """What blocked the ``last`` (q, rotation) candidate, the base left as it lies (at ``rotation``)."""
        q, its_rotation = last
        if its_rotation is not rotation:
            self.base.place(seat, its_rotation, gap, friction)
        try:
            return self._blocked(q, seat, its_rotation, direction, travel)
        finally:
            if its_rotation is not rotation:
                self.base.place(seat, rotation, gap, friction)

    def _margin(self, q, seat, rotation, direction, travel, beat: float) -> Optional[float]:
        """The way out's margin (rad, the smallest distance of a joint from its limits) of a seat
        that qualifies and is taken over one of margin ``beat``; None for any other.

        ``_blocked``'s checks with the costly ones last, so that a candidate that cannot be taken
        costs little (a set-up where no seat keeps the preferred margin tries all 96): the way out
        in steps gives up once its margin is no better than ``beat`` (margins only fall along
        it); the points' check runs only for a seat that would be taken. Same seats as taking
        every check of every candidate, measured to the bit."""
        if _singular(q) or self._collision(q):
            return None
        blocked, margin = self._path_blocked_in_steps(q, seat, rotation, direction, travel, give_up=beat)
        if blocked or margin <= beat or self._path_blocked_at_points(q, seat, rotation, direction, travel):
            return None
        return margin

    def _blocked(self, q, seat, rotation, direction, travel) -> Optional[str]:
        """Why the arm cannot hold the cube at q and follow it out, or None."""
        # Both path checks, not the stepped one alone: the points' check also looks for collisions,
        # and taken alone the stepped one would admit seats the points' check refused for good
        # reason (tried: polar 50°, azimuth 60° then got a seat that jams at 56 % of the way out).
        return _singular(q) or self._collision(q) or self._path_blocked_at_points(q, seat, rotation, direction, travel) \
            or self._path_blocked_in_steps(q, seat, rotation, direction, travel)[0]

    def _path_blocked_at_points(self, q, seat, rotation, direction, travel) -> Optional[str]:
        for s in np.linspace(0.0, travel, _PATH_POINTS + 1)[1:]:
            previous, q = q, self.model.ik(seat + s * direction, rotation, q)
            if q is None or float(np.abs(q - previous).max()) > _PATH_JUMP:
                return f"the arm cannot follow the cube {1000 * s:.0f} mm out of its seat"
            collision = _singular(q) or self._collision(q)
            if collision:
                return f"{collision} {1000 * s:.0f} mm out of the seat"
        return None

    def _path_blocked_in_steps(self, q, seat, rotation, direction, travel,
                               give_up: float = -math.inf) -> tuple[Optional[str], float]:
        _, reached, margin = self.model.ik_along_line(seat, direction, travel, rotation, q, step=_PATH_STEP,
                                                      tolerance=_PATH_TOLERANCE, max_jump=_PATH_JUMP,
                                                      give_up=give_up)
        if margin <= give_up:
            return None, margin
        if reached < travel:
            return f"the arm cannot follow the cube {1000 * reached:.0f} mm out of its seat", margin
        return None, margin

    def _collision(self, q) -> Optional[str]:
        """A contact of the arm (other than the cube inside its slot) at q, named, or None."""
        m, d = self._m, self._d
        d.qpos[:] = 0.0
        d.qpos[self._qadr] = q
        mujoco.mj_kinematics(m, d)
        mujoco.mj_collision(m, d)
        # The contacts' geom pairs as one array: a wrapper per contact costs ~1 µs, and a seated
        # cube touches the base at dozens of points, checked for up to a hundred candidate seats.
        for first, second in d.contact.geom[:d.ncon].tolist():
            pair = {first, second}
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


class _ArmGeometry:
    """The iiwa's arm as two links between a spherical shoulder and a spherical wrist: joints 1-3
    meet in the shoulder point, joints 5-7 in the wrist point, and only A4 sets their distance.

    ``check`` is a necessary condition, before any IK: the wrist must stay between the A4-limited
    fold and the stretched arm. The wrist sits on the cube's axis (the holder and the last link
    are coaxial), whatever the roll, so most unreachable orientations fail here at no cost.
    ``elbow_seed`` puts the elbow at a swivel angle about the shoulder-wrist line."""

    def __init__(self, model: RobotModel, holder_length: float) -> None:
        origins = _joint_origins(model)
        self.shoulder = origins[1]
        upper, fore = (float(np.linalg.norm(origins[i + 2] - origins[i])) for i in (1, 3))
        self.upper, self.fore = upper, fore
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


    def elbow_seed(self, wrist, swivel: float) -> np.ndarray:
        """Joint angles with the elbow at ``swivel`` (rad, 0: as high as it goes) about the
        shoulder-wrist line: A1 and A2 aim the upper arm at that elbow, A4 folds the forearm to the
        wrist; A3 and the wrist are HOME's, for the IK to finish."""
        reach = np.asarray(wrist, dtype=np.float64) - self.shoulder
        r = min(max(float(np.linalg.norm(reach)), self.closest), self.farthest)
        axis = reach / np.linalg.norm(reach)
        up = np.array([0.0, 0.0, 1.0]) - axis[2] * axis
        up = up / np.linalg.norm(up) if np.linalg.norm(up) > 1e-9 else np.array([1.0, 0.0, 0.0])
        side = np.cross(axis, up)
        opening = math.acos(min(1.0, (self.upper ** 2 + r ** 2 - self.fore ** 2) / (2 * self.upper * r)))
        elbow = math.cos(opening) * axis + math.sin(opening) * (math.cos(swivel) * up + math.sin(swivel) * side)
        fold = math.acos(max(-1.0, min(1.0, (self.upper ** 2 + self.fore ** 2 - r ** 2) / (2 * self.upper * self.fore))))
        q = HOME.copy()
        q[0], q[1], q[2], q[3] = math.atan2(elbow[1], elbow[0]), math.acos(max(-1.0, min(1.0, elbow[2]))), 0.0, fold - math.pi
        return q


def _joint_origins(model: RobotModel) -> list:
    import pinocchio as pin

    data = model.pin_model.createData()
    pin.forwardKinematics(model.pin_model, data, np.zeros(model.pin_model.nq))
    return [data.oMi[j].translation.copy() for j in range(1, model.pin_model.njoints)]
