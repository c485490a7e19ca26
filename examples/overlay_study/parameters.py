"""The sweep: which overlays, where, how fast, how strong, and with which seeds.

As in the thesis (overlay-study.md): sine on X, Y or Z; Lissajous and spiral in the XY, XZ or YZ
plane; 2.5 to 15 Hz in steps of 2.5 Hz; 1 to 5 N; 5 seeds shared by every parameterisation (seed k
draws the same lateral noise whatever the overlay, so comparisons are paired); plus the baseline
without overlay: 6 × 5 × 9 × 5 + 5 = 1355 runs.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Iterator, List

import numpy as np

__all__ = ["RunSpec", "PATTERNS", "FREQUENCIES", "AMPLITUDES", "SEEDS", "STUDY_ENTROPY",
           "full_sweep", "quick_sweep", "rng_for", "parameterisations", "confirmation"]

#: Overlay type → where it acts (a TCP-frame axis for sine, a plane for the others).
PATTERNS = {"sine": ("X", "Y", "Z"), "lissajous": ("XY", "XZ", "YZ"), "spiral": ("XY", "XZ", "YZ")}
FREQUENCIES = (2.5, 5.0, 7.5, 10.0, 12.5, 15.0)      # Hz
AMPLITUDES = (1.0, 2.0, 3.0, 4.0, 5.0)               # N
SEEDS = 5
#: The study's root of randomness: seed k of every run is SeedSequence(STUDY_ENTROPY, spawn_key=(k,)),
#: so a run's noise depends on nothing but its seed index (not on the executor, worker or order).
STUDY_ENTROPY = 0x11A5_2023

BASELINE = "none"


@dataclass(frozen=True, order=True)
class RunSpec:
    """One run: an overlay parameterisation (or the baseline) and a seed index."""

    pattern: str          # "sine", "lissajous", "spiral" or "none" (baseline)
    place: str            # "X"/"Y"/"Z" or "XY"/"XZ"/"YZ"; "" for the baseline
    frequency: float      # Hz (0 for the baseline)
    amplitude: float      # N (0 for the baseline)
    seed: int             # index into the shared seeds

    @property
    def is_baseline(self) -> bool:
        return self.pattern == BASELINE

    @property
    def parameterisation(self) -> str:
        if self.is_baseline:
            return "baseline"
        return f"{self.pattern}-{self.place}-{self.frequency:g}Hz-{self.amplitude:g}N"

    @property
    def key(self) -> str:
        """Unique within a sweep; the resume bookkeeping uses it."""
        return f"{self.parameterisation}/seed{self.seed}"

    def as_dict(self) -> dict:
        return asdict(self)


def baseline(seed: int) -> RunSpec:
    return RunSpec(BASELINE, "", 0.0, 0.0, seed)


def parameterisations() -> Iterator[RunSpec]:
    """Every overlay parameterisation once (seed 0)."""
    for pattern, places in PATTERNS.items():
        for place in places:
            for frequency in FREQUENCIES:
                for amplitude in AMPLITUDES:
                    yield RunSpec(pattern, place, frequency, amplitude, 0)


def full_sweep(seeds: int = SEEDS) -> List[RunSpec]:
    runs = [baseline(s) for s in range(seeds)]
    runs += [RunSpec(p.pattern, p.place, p.frequency, p.amplitude, s)
             for p in parameterisations() for s in range(seeds)]
    return runs


#: A handful of parameterisations: the thesis' three winners (and the setting its RL experiments
#: later used, Lissajous 3 N at 7.5 Hz, in the plane perpendicular to the motion), one overlay along
#: the extraction axis for contrast, and the baseline.
QUICK = (("lissajous", "XZ", 7.5, 3.0), ("spiral", "XZ", 7.5, 3.0), ("sine", "X", 10.0, 3.0),
         ("sine", "Y", 10.0, 3.0))


def quick_sweep(seeds: int = 1) -> List[RunSpec]:
    runs = [baseline(s) for s in range(seeds)]
    runs += [RunSpec(*p, seed=s) for p in QUICK for s in range(seeds)]
    return runs


def confirmation(name: str, runs: int = 20, first_seed: int = SEEDS) -> List[RunSpec]:
    """Fresh runs of one parameterisation (named as RunSpec.parameterisation, e.g.
    "spiral-XZ-5Hz-4N") and of the baseline, on seeds the sweep did not use: the test of a
    sweep's best, which was selected on the sweep's own runs and is biased by that selection."""
    known = {p.parameterisation: p for p in parameterisations()}
    if name not in known:
        raise ValueError(f"unknown parameterisation {name!r}; names look like "
                         f"{next(iter(known))!r} (overlay-place-frequency-amplitude)")
    p = known[name]
    seeds = range(first_seed, first_seed + runs)
    return [baseline(s) for s in seeds] + [RunSpec(p.pattern, p.place, p.frequency, p.amplitude, s) for s in seeds]


def rng_for(seed: int) -> np.random.Generator:
    """The lateral-noise generator of seed index ``seed`` (the same for every parameterisation)."""
    return np.random.default_rng(np.random.SeedSequence(STUDY_ENTROPY, spawn_key=(int(seed),)))
