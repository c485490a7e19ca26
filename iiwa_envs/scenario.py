"""The physical parameters of one episode, and the distributions a reset draws them from.

Defaults are the thesis' (rl-extraction-task.md): gaps of 0-1 mm, static = dynamic friction
coefficients of 0-1 spread over fixed sets, and the base's opening direction uniform in its polar
angle over 0-180° and its azimuth over −90-90° (uniform in the two angles, as the thesis states,
not uniform over the sphere).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Optional, Sequence, Union

import numpy as np

__all__ = ["GAPS", "FRICTIONS", "POLAR_RANGE", "AZIMUTH_RANGE", "Scenario", "Uniform", "Variability"]

GAPS = (0.0, 0.10e-3, 0.25e-3, 0.50e-3, 1.00e-3)                      # m, total clearance per axis
FRICTIONS = (0.0, 0.05, 0.10, 0.15, 0.20, 0.25, 0.50, 0.75, 1.00)      # Coulomb, static = dynamic
POLAR_RANGE = (0.0, 180.0)                                              # degrees
AZIMUTH_RANGE = (-90.0, 90.0)


@dataclass(frozen=True)
class Uniform:
    """A value drawn uniformly from [low, high] at every reset."""

    low: float
    high: float

    def __post_init__(self) -> None:
        if not (math.isfinite(self.low) and math.isfinite(self.high) and self.low <= self.high):
            raise ValueError(f"a range needs finite low ≤ high, got [{self.low}, {self.high}]")

    def draw(self, rng: np.random.Generator) -> float:
        return float(rng.uniform(self.low, self.high)) if self.high > self.low else float(self.low)

    def __contains__(self, value: float) -> bool:
        return self.low <= value <= self.high


Draw = Union[Uniform, Sequence[float]]


def _draw(spec: Draw, rng: np.random.Generator) -> float:
    if isinstance(spec, Uniform):
        return spec.draw(rng)
    return float(spec[int(rng.integers(len(spec)))])


@dataclass(frozen=True)
class Scenario:
    """One set-up: gap [m], friction coefficient, the base's opening direction [degrees] (see
    cabinet_emulator.slotted_base.opening_direction) and its roll (None: the first that the arm
    can reach, see iiwa_envs.seating)."""

    gap: float
    friction: float
    polar: float
    azimuth: float
    roll: Optional[float] = None

    def __post_init__(self) -> None:
        for name in ("gap", "friction", "polar", "azimuth"):
            value = getattr(self, name)
            if not isinstance(value, (int, float)) or not math.isfinite(value):
                raise ValueError(f"{name} must be a finite number, got {value!r}")
        if self.gap < 0:
            raise ValueError(f"gap must be ≥ 0 m, got {self.gap}")
        if self.friction < 0:
            raise ValueError(f"friction must be ≥ 0, got {self.friction}")
        if self.roll is not None and not math.isfinite(self.roll):
            raise ValueError(f"roll must be a finite angle or None, got {self.roll!r}")

    def as_dict(self) -> dict:
        return asdict(self)


@dataclass(frozen=True)
class Variability:
    """Where each reset draws its scenario from: a set of values (one chosen uniformly) or a Uniform
    range per parameter."""

    gaps: Draw = GAPS
    frictions: Draw = FRICTIONS
    polar: Draw = Uniform(*POLAR_RANGE)
    azimuth: Draw = Uniform(*AZIMUTH_RANGE)

    def __post_init__(self) -> None:
        for name in ("gaps", "frictions", "polar", "azimuth"):
            spec = getattr(self, name)
            if not isinstance(spec, Uniform):
                values = tuple(float(v) for v in spec)
                if not values or not all(math.isfinite(v) for v in values):
                    raise ValueError(f"{name} needs at least one finite value, got {spec!r}")
                object.__setattr__(self, name, values)

    def sample(self, rng: np.random.Generator, **fixed) -> Scenario:
        """A scenario with every parameter not in ``fixed`` drawn (in a fixed order, so the same
        generator state gives the same scenario)."""
        drawn = {"gap": _draw(self.gaps, rng), "friction": _draw(self.frictions, rng),
                 "polar": _draw(self.polar, rng), "azimuth": _draw(self.azimuth, rng)}
        drawn.update(fixed)
        return Scenario(**drawn)
