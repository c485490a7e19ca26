"""Run episodes of an extraction environment with a policy and report how they ended.

    python -m iiwa_envs.rollout --env libiiwa/Extraction-v0 --policy baseline --episodes 20
    python -m iiwa_envs.rollout --policy runs/ppo/checkpoints/best_agent.pt --connect 127.0.0.1:12225 \\
        --task-frame 650,0,550,0,-90,0 --travel 99.5        # a daemon or a cabinet: mm and degrees

Simulated episodes draw their set-up from the thesis' sets unless ``--gap``/``--friction``/
``--polar``/``--azimuth`` fix it; an orientation fixed on the command line that the arm cannot
reach is counted as skipped. On a real cell (``--connect`` to a daemon, ``--listen`` for a
cabinet) the set-up is the task frame's, and each reset re-inserts the cube with safe motions.
The policy is 'baseline' (the thesis' scripted one) or a checkpoint of python -m iiwa_envs.train,
run unchanged: the same environment class, the 60 N force stops, the Lissajous overlay across the
slot; a checkpoint that does not fit the environment is refused before the robot moves.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from dataclasses import asdict, dataclass, field
from typing import List, Optional

import numpy as np

__all__ = ["EpisodeResult", "Summary", "run_episode", "main"]

try:
    from cabinet_emulator.seating import Unreachable
except ImportError:         # a real cell only, without the emulator: nothing is drawn, nothing unreachable
    Unreachable = ()


@dataclass
class EpisodeResult:
    seed: Optional[int]
    extracted: bool = False
    stop: Optional[str] = None          # extracted | force | motion_error | None (truncated)
    steps: int = 0
    progress: float = 0.0
    peak_force: float = 0.0             # N, the largest flange force component sampled
    skipped: Optional[str] = None       # why the set-up could not be reached
    scenario: dict = field(default_factory=dict)


def run_episode(env, policy, seed: Optional[int] = None, options: Optional[dict] = None) -> EpisodeResult:
    """One episode of ``policy`` (begin(env), act(obs)) on ``env`` (a gymnasium.make'd env)."""
    result = EpisodeResult(seed)
    try:
        observation, info = env.reset(seed=seed, options=options)
    except Unreachable as reason:
        result.skipped = str(reason)
        return result
    result.scenario = {k: info.get(k) for k in ("gap", "friction", "polar", "azimuth", "roll")}
    policy.begin(env)
    while True:
        observation, _, terminated, truncated, info = env.step(policy.act(observation))
        result.steps += 1
        result.peak_force = max(result.peak_force, max(info["peak_force"]))
        if terminated or truncated:
            break
    result.extracted, result.stop, result.progress = bool(info["extracted"]), info["stop"], float(info["progress"])
    return result


@dataclass
class Summary:
    episodes: int
    extracted: int
    skipped: int
    force_stops: int
    motion_errors: int
    truncated: int
    completion: float                  # extracted / episodes run (skipped ones excluded)
    mean_steps_extracted: Optional[float]
    peak_force: float

    @classmethod
    def of(cls, results: List[EpisodeResult]) -> "Summary":
        ran = [r for r in results if r.skipped is None]
        done = [r for r in ran if r.extracted]
        return cls(episodes=len(ran), extracted=len(done), skipped=len(results) - len(ran),
                   force_stops=sum(r.stop == "force" for r in ran),
                   motion_errors=sum(r.stop == "motion_error" for r in ran),
                   truncated=sum(r.stop is None for r in ran),
                   completion=len(done) / len(ran) if ran else math.nan,
                   mean_steps_extracted=float(np.mean([r.steps for r in done])) if done else None,
                   peak_force=max((r.peak_force for r in ran), default=0.0))

    def lines(self) -> List[str]:
        steps = "–" if self.mean_steps_extracted is None else f"{self.mean_steps_extracted:.1f}"
        return [f"completion {self.extracted}/{self.episodes} = {100 * self.completion:.1f} %"
                + (f" ({self.skipped} set-ups skipped: unreachable)" if self.skipped else ""),
                f"mean steps of the extracted: {steps}",
                f"ended by: force stop {self.force_stops}, motion error {self.motion_errors}, "
                f"step limit {self.truncated}; peak flange force {self.peak_force:.1f} N"]


def _values(text: str, count: int, what: str) -> List[float]:
    try:
        values = [float(v) for v in text.split(",")]
    except ValueError:
        values = []
    if len(values) != count or not all(math.isfinite(v) for v in values):
        raise argparse.ArgumentTypeError(f"{what} needs {count} comma-separated numbers, got {text!r}")
    return values


def _address(text: str):
    host, _, port = text.rpartition(":")
    if not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise argparse.ArgumentTypeError(f"expected HOST:PORT, got {text!r}")
    return host.strip("[]"), int(port)


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m iiwa_envs.rollout", description=__doc__.split("\n\n")[0])
    p.add_argument("--env", help="environment id (default: a checkpoint's own, else libiiwa/Extraction-v0)")
    p.add_argument("--policy", default="baseline", metavar="CHECKPOINT|baseline",
                   help="a checkpoint written by python -m iiwa_envs.train, or 'baseline' (the thesis' scripted "
                        "policy, the default)")
    p.add_argument("--episodes", type=int, default=10)
    p.add_argument("--seed", type=int, default=0, help="episode i runs with seed SEED + i")
    p.add_argument("--max-steps", type=int, default=100, help="steps per episode (the thesis evaluates 100)")
    for name, unit in (("gap", "mm"), ("friction", ""), ("polar", "degrees"), ("azimuth", "degrees"), ("roll", "degrees")):
        p.add_argument(f"--{name}", type=float, help=f"fix the {name}{f' [{unit}]' if unit else ''} (simulated)")
    p.add_argument("--no-overlay", action="store_true", help="without the 3 N, 7.5 Hz Lissajous overlay")
    p.add_argument("--force-limit", type=float, default=60.0, metavar="N",
                   help="the force stop per flange axis (default %(default)s N, the thesis')")
    real = p.add_argument_group("a real cell (the daemon or a cabinet)")
    real.add_argument("--connect", type=_address, metavar="HOST:PORT", help="a listening emulator daemon")
    real.add_argument("--listen", type=_address, metavar="IP:PORT", help="wait for a cabinet, as LibIiwa() does")
    real.add_argument("--task-frame", type=lambda t: _values(t, 6, "--task-frame"), metavar="X,Y,Z,A,B,C",
                      help="the seated cube's TCP pose: mm and degrees")
    real.add_argument("--travel", type=float, metavar="MM", help="how far the cube moves until it is clear (mm)")
    real.add_argument("--hint", type=lambda t: _values(t, 3, "--hint"), metavar="X,Y,Z",
                      help="the operator's hint (base frame) for the hinted task on a real cell")
    real.add_argument("--tool", type=int, default=0, help="the cabinet's tool index of the cube (default 0)")
    p.add_argument("--json", metavar="FILE", help="write every episode's result here")
    return p


def make_policy(name: str):
    """'baseline' or a checkpoint (raises FileNotFoundError or policy.PolicyFileError)."""
    from .baseline import Baseline

    if name == "baseline":
        return Baseline()
    from .policy import load_policy

    return load_policy(name)


def main(argv: Optional[List[str]] = None) -> int:
    import gymnasium
    from tqdm import tqdm

    import iiwa_envs  # noqa: F401  (registers the ids)
    from libiiwa import LibIiwa

    args = parser().parse_args(argv)
    if args.episodes < 1 or args.max_steps < 1:
        parser().error("--episodes and --max-steps must be ≥ 1")
    if not (math.isfinite(args.force_limit) and args.force_limit > 0):
        parser().error("--force-limit must be > 0 N")
    real = args.connect or args.listen
    if real and (args.task_frame is None or args.travel is None):
        parser().error("a real cell needs --task-frame and --travel")
    try:                                   # before anything connects: a bad file never moves a robot
        policy = make_policy(args.policy)
    except (FileNotFoundError, ValueError) as error:      # ValueError: policy.PolicyFileError
        parser().error(str(error))
    env_id = args.env or (policy.env_id if getattr(policy, "env_id", None) in iiwa_envs.ENV_IDS
                          else "libiiwa/Extraction-v0")
    kwargs = {"overlay": not args.no_overlay, "force_limit": args.force_limit}
    iiwa = None
    if real:
        from .cells import TaskFrame

        print("connecting ...", file=sys.stderr, flush=True)
        iiwa = LibIiwa.connect(*args.connect) if args.connect else LibIiwa.listen(*args.listen)
        kwargs.update(iiwa=iiwa, tool=args.tool,
                      task_frame=TaskFrame.from_pose(args.task_frame, args.travel / 1000.0, degrees=True, millimeters=True))
    options = {k: getattr(args, k) for k in ("gap", "friction", "polar", "azimuth", "roll") if getattr(args, k) is not None}
    if "gap" in options:
        options["gap"] /= 1000.0
    if args.hint is not None:
        options["hint"] = args.hint
    results = []
    env = None
    try:
        env = gymnasium.make(env_id, max_episode_steps=args.max_steps, **kwargs)
        if hasattr(policy, "observation_size"):
            policy.begin(env)              # a checkpoint's observation size against the environment's
    except ValueError as error:            # PolicyFileError, or an option the environment refuses
        if env is not None:
            env.close()
        if iiwa is not None:
            iiwa.shutdown()
        print(f"error: {error}", file=sys.stderr)
        return 2
    try:
        with tqdm(range(args.episodes), unit="episode", file=sys.stderr) as bar:
            for i in bar:
                results.append(run_episode(env, policy, args.seed + i, options or None))
                done = sum(r.extracted for r in results)
                bar.set_postfix_str(f"extracted {done}/{len(results)}")
    except KeyboardInterrupt:
        print(f"interrupted after {len(results)} episodes", file=sys.stderr)
    finally:
        env.close()
        if iiwa is not None:
            iiwa.shutdown()
    if not results:
        return 130
    summary = Summary.of(results)
    print("\n".join(summary.lines()))
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"summary": asdict(summary), "episodes": [asdict(r) for r in results]}, f, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
