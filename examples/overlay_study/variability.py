"""Run-to-run variability: what changes between two runs of a real robot that seeds do not repeat.

The emulator repeats a run exactly: the same seed gives the same lateral noise and the same
physics, so every parameterisation is compared with the baseline *paired*. A real robot's runs are
not paired that way: friction, the part's seat in the grip and the force estimate's error change
from run to run. A preset draws those per run, from the run's own index in the design (not from
its overlay or its seed), so that runs are unpaired as on a robot and still reproducible to the
last digit on any executor. The lateral noise stays the seed's: the thesis shared its seeds too.

What a preset draws (each uniformly, independently, per run):
* friction: the scene's coefficients (kinetic and, with stick-slip, static) times a factor in
  [1 − r, 1 + r]: the same surfaces' state (humidity, wear, debris of a printed part);
* gap: the total clearance per axis, the scene's ± a half-range (wear, temperature; across
  re-made parts, the printing tolerance);
* seat: where the part starts within the clearance (its offset along x and z, as a fraction of the
  free play a side) and its tilt in the grip (yaw and pitch, as a fraction of the largest tilt the
  clearance allows), as the start pose's repeatability and the grasp leave it;
* force estimate: a bias per run and component (the estimate's offset, not re-zeroed between
  runs) and white noise per sample and component, added to the flange force the study samples
  (the controller does not use the estimate, so this changes the metrics, not the motion).

The values are assumptions with a stated physical reason, not measurements of the thesis' set-up;
a replication should measure them (e.g. the force estimate of the arm at rest, μ from a pull test).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Dict, Mapping, Optional

import numpy as np

from .parameters import STUDY_ENTROPY, RunSpec, parameterisations

__all__ = ["Variability", "PRESETS", "RunDraw", "draw", "run_index", "RUNS_PER_SEED"]

#: A stream of the study's randomness apart from the seeds' lateral noise (spawn_key (k,)).
VARIABILITY_STREAM = 1


@dataclass(frozen=True)
class Variability:
    name: str
    description: str
    friction: float = 0.0        # relative half-range of the friction factor
    gap: float = 0.0             # m, half-range of the total clearance around the scene's
    seat: float = 0.0            # fraction of the free play a side used by the start offset (x, z)
    tilt: float = 0.0            # fraction of the largest tilt the clearance allows (yaw, pitch)
    force_bias: float = 0.0      # N, half-range of the per-run bias of each force component
    force_noise: float = 0.0     # N, standard deviation of the per-sample noise of each component

    def __post_init__(self):
        if self.seat + self.tilt >= 1.0 or min(self.friction, self.gap, self.seat, self.tilt,
                                                self.force_bias, self.force_noise) < 0 or self.friction >= 1:
            raise ValueError(f"variability {self.name!r}: ranges must be ≥ 0, friction < 1 and seat + tilt < 1 "
                             "(the part must start inside the clearance)")

    @property
    def is_none(self) -> bool:
        return not any((self.friction, self.gap, self.seat, self.tilt, self.force_bias, self.force_noise))

    def as_dict(self) -> dict:
        return asdict(self)


# Force estimate: the iiwa estimates the external wrench from its joint torque sensors and its
# dynamic model; an offset of a few newtons at the TCP that drifts with temperature and pose, and
# newton-level noise, are typical of that principle (assumed, not from a data sheet: measure it).
_SENSOR = dict(force_bias=2.0, force_noise=1.0)

PRESETS: Dict[str, Variability] = {p.name: p for p in (
    Variability("none", "no run-to-run variability: a seed repeats its run exactly (paired comparisons)"),
    Variability("sensor", "force-estimate error only: bias ±2 N per run and component, noise σ 1 N per sample "
                          "(metrics change, the motion does not)", **_SENSOR),
    # One set-up over a day of runs: the same printed part and slot. Dry PLA's friction changes by
    # some ±15 % with humidity, wear and debris; wear of the walls over hundreds of 30 cm strokes
    # and PLA's expansion (68 µm/m/K: ±7 µm on 20 mm over ±5 K) move the clearance by ±0.02 mm;
    # the start pose repeats to ≈ ±0.15 mm (data-sheet order for the iiwa 14), more than the
    # 0.125 mm a side, so the part's seat in the clearance changes from run to run.
    Variability("robot", "one set-up run after run: friction ±15 %, gap ±0.02 mm, the part's seat (up to half "
                         "the free play) and tilt (up to 40 % of what the clearance allows), force-estimate error",
                friction=0.15, gap=0.02e-3, seat=0.5, tilt=0.4, **_SENSOR),
    # Re-made set-ups: another print of part and slot. FDM parts hold about ±0.05 mm on a
    # dimension, so the clearance of two parts spans ±0.1 mm around 0.25 mm; friction of fresh
    # and worn prints of one material spans ±30 %.
    Variability("parts", "re-printed parts between runs: friction ±30 %, gap 0.15-0.35 mm, seat, tilt and "
                         "force-estimate error as `robot`",
                friction=0.30, gap=0.10e-3, seat=0.5, tilt=0.4, **_SENSOR),
)}

#: Runs per seed in the thesis' design: the baseline and 270 parameterisations.
_GRID = {p.parameterisation: i + 1 for i, p in enumerate(parameterisations())}
RUNS_PER_SEED = 1 + len(_GRID)


def run_index(spec: RunSpec) -> int:
    """The run's number in the thesis' design, seed after seed (seed k's baseline is k·271, its
    parameterisations follow in the design's order): a run's identity, whatever executes it and
    whichever subset (--quick) it belongs to."""
    if spec.is_baseline:
        position = 0
    elif spec.parameterisation in _GRID:
        position = _GRID[spec.parameterisation]
    else:
        raise ValueError(f"{spec.parameterisation} is not in the thesis' design: variability draws need its run index")
    return int(spec.seed) * RUNS_PER_SEED + position


@dataclass(frozen=True)
class RunDraw:
    """One run's draws: scene options to overlay, the force-estimate bias, and the generator of its
    per-sample noise (advanced by the run, sample after sample)."""

    scene: Mapping[str, object]
    force_bias: np.ndarray
    force_noise: float
    rng: Optional[np.random.Generator]

    def sample_force(self, force) -> float:
        """|force + bias + noise| [N]: the magnitude the run's metrics see."""
        if self.rng is None:
            return float(np.linalg.norm(force))
        noisy = np.asarray(force, dtype=np.float64) + self.force_bias
        if self.force_noise:
            noisy = noisy + self.rng.normal(0.0, self.force_noise, 3)
        return float(np.linalg.norm(noisy))


def draw(preset: Variability, index: int, scene: Mapping[str, object]) -> RunDraw:
    """The draws of run ``index`` under ``preset``, around the (effective) scene options ``scene``.

    Depends on nothing but the preset, the index and the scene: the same call gives the same
    numbers in any process."""
    if preset.is_none:
        return RunDraw({}, np.zeros(3), 0.0, None)
    rng = np.random.default_rng(np.random.SeedSequence(STUDY_ENTROPY, spawn_key=(VARIABILITY_STREAM, int(index))))
    # A fixed number of draws in a fixed order, whatever the ranges, so that widening one range
    # does not change the others' values.
    u = rng.uniform(-1.0, 1.0, size=6)
    factor = 1.0 + preset.friction * u[0]
    options: Dict[str, object] = {"friction": float(scene["friction"]) * factor}
    if scene.get("static_friction") is not None:
        options["static_friction"] = float(scene["static_friction"]) * factor
    gap = float(scene["gap"]) + preset.gap * u[1]
    if not gap > 0:
        raise ValueError(f"variability {preset.name!r} draws a gap of {gap * 1e3:g} mm")
    half_length = float(scene["peg_size"][1]) / 2.0
    options["gap"] = gap
    options["seat_offset"] = (preset.seat * gap / 2 * u[2], preset.seat * gap / 2 * u[3])
    largest = math.asin(gap / 2 / half_length)          # the tilt at which an end touches a wall
    options["seat_tilt"] = (preset.tilt * largest * u[4], preset.tilt * largest * u[5])
    bias = preset.force_bias * rng.uniform(-1.0, 1.0, size=3)
    return RunDraw(options, bias, preset.force_noise, rng)
