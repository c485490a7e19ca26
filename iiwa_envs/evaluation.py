"""The evaluation's plan and bookkeeping: which episodes make up an evaluation, what a worker runs,
and the completion ratios the episodes add up to (iiwa_envs.evaluate is the command around it).

An evaluation is a set of *cells*: a policy × a base orientation (polar, azimuth) × a gap × a
friction. A gap or a friction is a fixed value or a range drawn anew per episode (``Setting``).
Each cell is one episode of at most ``max_steps`` steps, with a seed that depends on the cell alone
(not on the grid around it, nor on the order of the run), so a cell gives the same episode on any
worker, in any run, and a policy and the baseline meet the same drawn set-up in the same cell.

A worker runs one orientation at a time (every gap × friction cell of it, for one policy) on an
environment it keeps between tasks: making one starts an emulator, an episode costs far less.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import zlib
from dataclasses import asdict, dataclass, field
from typing import Dict, Iterable, List, Optional, Sequence, Tuple

import numpy as np

__all__ = ["Setting", "PolicySource", "Setup", "Task", "axis_values", "orientation_grid", "cell_key",
           "episode_seed", "run_task", "Tally", "tally", "NoReachableOrientation"]

BASELINE_ENV = "libiiwa/Extraction-v0"


class NoReachableOrientation(ValueError):
    """Not one orientation of the grid can be reached: the evaluation would measure nothing."""


@dataclass(frozen=True, order=True)
class Setting:
    """A gap [m] or friction coefficient: fixed (low == high) or drawn uniformly per episode."""

    low: float
    high: float

    def __post_init__(self) -> None:
        if not (math.isfinite(self.low) and math.isfinite(self.high) and 0 <= self.low <= self.high):
            raise ValueError(f"a value needs 0 ≤ low ≤ high, finite, got [{self.low}, {self.high}]")

    @classmethod
    def parse(cls, text: str, scale: float = 1.0) -> "Setting":
        """'0.25' (a value) or '0.1:0.5' (a range, drawn per episode), times ``scale``."""
        low, sep, high = text.partition(":")
        try:
            a = float(low) * scale
            b = float(high) * scale if sep else a
        except ValueError:
            raise ValueError(f"expected a number or LOW:HIGH, got {text!r}") from None
        return cls(a, b)

    @property
    def fixed(self) -> bool:
        return self.low == self.high

    def label(self, scale: float = 1.0) -> str:
        a, b = self.low * scale, self.high * scale
        return f"{a:g}" if self.fixed else f"{a:g}:{b:g}"

    def spec(self):
        """What iiwa_envs.Variability takes: the value as a one-element set, or a Uniform range."""
        from .scenario import Uniform

        return (self.low,) if self.fixed else Uniform(self.low, self.high)


def axis_values(low: float, high: float, step: float, closed: bool) -> List[float]:
    """``low, low + step, …`` up to ``high``: included when ``closed``, left out otherwise (as
    numpy's arange leaves it out). Steps are exact multiples, so 10° steps give 0, 10, …, never
    0.30000000000000004."""
    if not (math.isfinite(low) and math.isfinite(high) and math.isfinite(step)) or step <= 0 or high < low:
        raise ValueError(f"an axis needs low ≤ high and a step > 0, got {low}..{high} step {step}")
    count = int(math.floor((high - low) / step + 1e-9))
    values = [round(low + k * step, 9) for k in range(count + 1)]
    if not closed and values and values[-1] >= high - 1e-9 and len(values) > 1:
        values.pop()
    return values


def orientation_grid(polar: Sequence[float], azimuth: Sequence[float]) -> List[Tuple[float, float]]:
    return [(float(p), float(a)) for p in polar for a in azimuth]


@dataclass(frozen=True)
class PolicySource:
    """A policy as a worker gets it: 'baseline', or a checkpoint's bytes (a cluster's workers do
    not see the caller's files) with its digest, which also tells a resumed run it is the same one."""

    label: str
    env_id: str
    checkpoint: Optional[bytes] = None
    digest: Optional[str] = None

    @classmethod
    def baseline(cls) -> "PolicySource":
        return cls("baseline", BASELINE_ENV)

    @classmethod
    def from_file(cls, path: str, env_id: Optional[str] = None, label: Optional[str] = None) -> "PolicySource":
        from .policy import load_policy

        if not os.path.isfile(path):
            raise FileNotFoundError(f"no policy checkpoint at {path!r}")
        with open(path, "rb") as f:
            blob = f.read()
        policy = load_policy(path, blob)              # a foreign file fails here, clearly
        from . import ENV_IDS

        env_id = env_id or (policy.env_id if policy.env_id in ENV_IDS else BASELINE_ENV)
        return cls(label or os.path.basename(path), env_id, blob, hashlib.sha256(blob).hexdigest())

    def identity(self) -> dict:
        return {"env_id": self.env_id, "checkpoint_sha256": self.digest}

    def load(self):
        if self.checkpoint is None:
            from .baseline import Baseline

            return Baseline()
        from .policy import load_policy

        return load_policy(self.label, self.checkpoint)


@dataclass(frozen=True)
class Setup:
    """Everything physical that is the same in every cell: the scene (SI units, the options of
    cabinet_emulator.slotted_base.EXTRACTION_DEFAULTS), the environment's options, the step limit
    and the seed."""

    scene: Tuple[Tuple[str, object], ...] = ()
    env_options: Tuple[Tuple[str, object], ...] = ()
    max_steps: int = 100
    seed: int = 0

    def fingerprint(self) -> dict:
        def plain(value):
            return list(value) if isinstance(value, tuple) else value

        return {"scene": {k: plain(v) for k, v in self.scene}, "env_options": {k: plain(v) for k, v in self.env_options},
                "max_steps": self.max_steps, "seed": self.seed}


def cell_key(policy: str, polar: float, azimuth: float, gap: Setting, friction: Setting) -> str:
    return f"{policy}|{polar:g}|{azimuth:g}|{gap.label(1000.0)}|{friction.label()}"


def episode_seed(seed: int, polar: float, azimuth: float, gap: Setting, friction: Setting) -> int:
    """The cell's seed: its set-up's own (not the policy's, so that policies meet the same draws)."""
    text = f"{seed}|{polar:g}|{azimuth:g}|{gap.label(1000.0)}|{friction.label()}"
    return zlib.crc32(text.encode()) & 0x7FFFFFFF


@dataclass(frozen=True)
class Task:
    """One orientation's cells for one policy: what a worker runs in one go."""

    policy: PolicySource
    setup: Setup
    polar: float
    azimuth: float
    cells: Tuple[Tuple[Setting, Setting], ...]        # (gap, friction)


# A worker keeps its environments and loaded policies between tasks (a process runs one
# evaluation, so these hold one or two entries).
_ENVIRONMENTS: Dict[str, object] = {}
_POLICIES: Dict[Tuple[str, Optional[str]], object] = {}


def _environment(env_id: str, setup: Setup):
    key = json.dumps([env_id, setup.fingerprint()["scene"], setup.fingerprint()["env_options"], setup.max_steps],
                     sort_keys=True)
    env = _ENVIRONMENTS.get(key)
    if env is None:
        import logging

        import gymnasium

        # A motion the cabinet fails (a servo target out of reach) is an episode's outcome, recorded
        # as such; its warning on a worker's stderr would only bury the progress bar.
        logging.getLogger("cabinet_emulator").setLevel(logging.ERROR)

        import iiwa_envs  # noqa: F401  (registers the ids)

        # Without the passive checker: its first-step check breaks after a reset that raised Unreachable.
        env = gymnasium.make(env_id, max_episode_steps=setup.max_steps, scene=dict(setup.scene), disable_env_checker=True,
                             **dict(setup.env_options))
        _ENVIRONMENTS[key] = env
    return env


def run_task(task: Task) -> List[dict]:
    """Run a task's cells; one record per cell (an unreachable set-up is a record with ``skipped``)."""
    from .rollout import run_episode
    from .scenario import Variability

    env = _environment(task.policy.env_id, task.setup)
    policy = _POLICIES.get((task.policy.label, task.policy.digest))
    if policy is None:
        policy = _POLICIES[(task.policy.label, task.policy.digest)] = task.policy.load()
    records = []
    for gap, friction in task.cells:
        seed = episode_seed(task.setup.seed, task.polar, task.azimuth, gap, friction)
        # Fixed values are reset options; a range is the variability the reset draws from.
        env.unwrapped.variability = Variability(gaps=gap.spec(), frictions=friction.spec())
        options = {"polar": task.polar, "azimuth": task.azimuth}
        if gap.fixed:
            options["gap"] = gap.low
        if friction.fixed:
            options["friction"] = friction.low
        result = run_episode(env, policy, seed=seed, options=options)
        records.append({"key": cell_key(task.policy.label, task.polar, task.azimuth, gap, friction),
                        "policy": task.policy.label, "polar": task.polar, "azimuth": task.azimuth,
                        "gap_mm": gap.label(1000.0), "friction": friction.label(), "seed": seed,
                        "extracted": result.extracted, "stop": result.stop, "steps": result.steps,
                        "progress": result.progress, "peak_force": result.peak_force,
                        "skipped": result.skipped, "drawn": result.scenario})
    return records


@dataclass
class Tally:
    """What a group of cells adds up to. ``completion`` = extracted / episodes run: a skipped
    (unreachable) cell is not an episode, and is counted in ``skipped`` instead."""

    cells: int = 0
    skipped: int = 0
    extracted: int = 0
    force_stops: int = 0
    motion_errors: int = 0
    step_limit: int = 0
    peak_force: float = 0.0
    _steps: List[int] = field(default_factory=list, repr=False)

    @property
    def episodes(self) -> int:
        return self.cells - self.skipped

    @property
    def completion(self) -> float:
        return self.extracted / self.episodes if self.episodes else math.nan

    @property
    def mean_steps_extracted(self) -> float:
        return float(np.mean(self._steps)) if self._steps else math.nan

    def add(self, record: dict) -> None:
        self.cells += 1
        if record["skipped"] is not None:
            self.skipped += 1
            return
        if record["extracted"]:
            self.extracted += 1
            self._steps.append(int(record["steps"]))
        else:
            self.force_stops += record["stop"] == "force"
            self.motion_errors += record["stop"] == "motion_error"
            self.step_limit += record["stop"] is None
        self.peak_force = max(self.peak_force, float(record["peak_force"]))

    def as_dict(self) -> dict:
        out = {k: v for k, v in asdict(self).items() if not k.startswith("_")}
        out.update(episodes=self.episodes, completion=self.completion, mean_steps_extracted=self.mean_steps_extracted)
        return out


def tally(records: Iterable[dict], by: Sequence[str]) -> Dict[tuple, Tally]:
    """Records grouped by the fields ``by`` (e.g. ("policy", "friction", "gap_mm"))."""
    groups: Dict[tuple, Tally] = {}
    for record in records:
        groups.setdefault(tuple(record[k] for k in by), Tally()).add(record)
    return groups
