"""Train an extraction policy with skrl on vectorised emulators, as the thesis trained its policies.

    python -m iiwa_envs.train --env libiiwa/HintedExtraction-v0 --agent ppo --envs 4 \\
        --timesteps 20000 --out runs/hinted --time-limit 60
    python -m iiwa_envs.train --resume runs/hinted --timesteps 40000        # go on from the last checkpoint

N worker processes (Gymnasium's AsyncVectorEnv), one in-process emulator each; sub-environment i
of segment k resets with seed ``SEED + 100000·k + i``. A timestep steps all N (skrl's count: the
thesis' 20 000 PPO timesteps on 1024 environments are 20.48 M transitions). The run directory gets:

    config.json             the exact configuration, one entry per (resumed) segment
    episodes.csv            every finished episode: timestep, return, length, extracted, how it ended
    learning_curve.png      mean return and extracted fraction over the last 100 episodes
    tensorboard/            skrl's TensorBoard logs (tensorboard --logdir DIR/tensorboard)
    checkpoints/best_agent.pt   the policy with the best mean return over the last 100 episodes
                                (at checkpoints, as skrl and the thesis select), iiwa_envs.policy format
    checkpoints/last_agent.pt   the policy when the run stopped; agent_<timestep>.pt at each checkpoint
    checkpoints/resume.pt       the whole agent (networks, optimisers, scalers) and the run's counters

Episodes that reach the step limit (15 steps, as the thesis trained) are *truncated*, not ended:
the observation has no clock and the cube could go on moving, so PPO bootstraps the return there
with the value of the true last observation (skrl's time-limit bootstrap, fed the observation
before the automatic reset); an episode that ends by extraction, force stop or motion error is
terminal (no future reward). SAC bootstraps every non-terminal transition anyway.

``--time-limit MINUTES``, Ctrl-C (once) and SIGTERM stop after the current step and still write
everything; a second Ctrl-C aborts.
"""

from __future__ import annotations

import argparse
import csv
import datetime
import functools
import json
import math
import os
import platform
import signal
import sys
import time
from collections import deque
from typing import Dict, List, Optional

import numpy as np

__all__ = ["main", "parser", "RESUME_FORMAT"]

RESUME_FORMAT = "libiiwa-train-resume/1"
SEGMENT_SEED_STRIDE = 100_000
WINDOW = 100                    # episodes in the mean return that selects the best policy (skrl's, curves')
EPISODE_FIELDS = ("timestep", "seconds", "env", "return", "length", "extracted", "stop")


class TrainingError(RuntimeError):
    """Input or state that training cannot go on with; the message says what to change."""


# -- the environments ----------------------------------------------------------------------------

def make_env(env_id: str, max_episode_steps: int, options: Dict):
    """One worker's environment (called in the worker process). Ctrl-C and SIGTERM are the
    trainer's to handle: a worker that died of one would take the vector environment down before
    the trainer could write its checkpoints (workers are daemons: they end with the trainer)."""
    import gymnasium

    import iiwa_envs  # noqa: F401  (registers the ids)

    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    return gymnasium.make(env_id, max_episode_steps=max_episode_steps, **options)


def check_env(env_id: str, max_episode_steps: int, options: Dict):
    """Build the environment once here, where a bad id or option is a clear error, not a dead worker."""
    import gymnasium

    import iiwa_envs  # noqa: F401

    try:
        gymnasium.spec(env_id)
    except Exception:
        raise TrainingError(f"unknown environment {env_id!r}; the extraction tasks are "
                            f"{', '.join(iiwa_envs.ENV_IDS)}") from None
    try:
        env = gymnasium.make(env_id, max_episode_steps=max_episode_steps, **options)
    except (TypeError, ValueError) as error:
        raise TrainingError(f"{env_id} does not take {options}: {error}") from None
    spaces = env.observation_space, env.action_space
    env.close()
    return spaces


def vector_env(env_id: str, num_envs: int, max_episode_steps: int, options: Dict):
    from gymnasium.vector import AsyncVectorEnv, AutoresetMode

    # SAME_STEP: an ended episode's last observation comes back in info["final_obs"], the step's
    # observation is the next episode's first; so every returned transition is a real one.
    return AsyncVectorEnv([functools.partial(make_env, env_id, max_episode_steps, options)] * num_envs,
                          autoreset_mode=AutoresetMode.SAME_STEP)


# -- the command line ----------------------------------------------------------------------------

def _option(text: str):
    name, equals, value = text.partition("=")
    if not equals or not name.isidentifier():
        raise argparse.ArgumentTypeError(f"expected NAME=VALUE, got {text!r}")
    try:
        return name, json.loads(value)
    except json.JSONDecodeError:
        return name, value


def _positive(kind):
    def parse(text: str):
        try:
            value = kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected a {kind.__name__}, got {text!r}") from None
        if not (math.isfinite(value) and value > 0):
            raise argparse.ArgumentTypeError(f"must be > 0, got {text!r}")
        return value
    return parse


def parser() -> argparse.ArgumentParser:
    from .agents import AGENTS

    p = argparse.ArgumentParser(prog="python -m iiwa_envs.train", description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--env", help="environment id (default libiiwa/HintedExtraction-v0)")
    p.add_argument("--agent", choices=AGENTS, help="skrl agent (default ppo)")
    p.add_argument("--envs", type=_positive(int),
                   help="worker processes, one emulator each (default 1; with --resume, the run's last)")
    p.add_argument("--timesteps", type=_positive(int), required=True,
                   help="total timesteps (each steps all N environments); with --resume, the new total")
    p.add_argument("--out", help="the run's directory (new or empty; with --resume, the run's own)")
    p.add_argument("--resume", metavar="RUN|CHECKPOINT", help="continue a run: its directory or its resume.pt")
    p.add_argument("--time-limit", type=_positive(float), metavar="MINUTES",
                   help="stop cleanly after this much wall-clock time, writing everything")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--max-episode-steps", type=_positive(int), default=15,
                   help="steps per training episode (the thesis: 15, i.e. 1 s at 15 Hz)")
    p.add_argument("--env-option", type=_option, action="append", default=[], metavar="NAME=VALUE",
                   help="an environment constructor argument, e.g. hint_weight=0.2 or overlay=false")
    p.add_argument("--set", type=_option, action="append", default=[], metavar="NAME=VALUE", dest="settings",
                   help="an agent setting other than the thesis' default, e.g. rollouts=32 (see agents.DEFAULTS)")
    p.add_argument("--checkpoint-interval", type=_positive(int), metavar="TIMESTEPS",
                   help="write a checkpoint and consider the best this often (default: about every "
                        "tenth of the run, at most 1000, a multiple of PPO's rollouts)")
    p.add_argument("--torch-threads", type=_positive(int), default=1,
                   help="torch's threads (default 1: the networks are small, the cores go to the emulators)")
    return p


def _checkpoint_interval(requested: Optional[int], timesteps: int, agent: str, settings: Dict) -> int:
    if requested is not None:
        return int(requested)
    unit = int(settings["rollouts"]) if agent == "ppo" else 1
    wanted = max(unit, min(1000, timesteps // 10))
    return unit * max(1, round(wanted / unit))


# -- the run's files -----------------------------------------------------------------------------

class RunDirectory:
    def __init__(self, path: str) -> None:
        self.path = os.path.abspath(path)
        self.checkpoints = os.path.join(self.path, "checkpoints")
        self.config = os.path.join(self.path, "config.json")
        self.episodes = os.path.join(self.path, "episodes.csv")
        self.curve = os.path.join(self.path, "learning_curve.png")
        self.resume = os.path.join(self.checkpoints, "resume.pt")
        self.best = os.path.join(self.checkpoints, "best_agent.pt")
        self.last = os.path.join(self.checkpoints, "last_agent.pt")

    def create(self) -> None:
        if os.path.exists(self.path) and not os.path.isdir(self.path):
            raise TrainingError(f"--out {self.path!r} is a file, not a directory")
        if os.path.isdir(self.path) and os.listdir(self.path):
            raise TrainingError(f"--out {self.path!r} is not empty: choose a new directory, or continue the run "
                                f"there with --resume {self.path}")
        os.makedirs(self.checkpoints, exist_ok=True)

    def write_config(self, config: Dict) -> None:
        _write_atomically(self.config, json.dumps(config, indent=1) + "\n")


def _write_atomically(path: str, text: str) -> None:
    with open(f"{path}.part", "w") as f:
        f.write(text)
    os.replace(f"{path}.part", path)


def _resume_paths(given: str) -> RunDirectory:
    if os.path.isdir(given):
        run = RunDirectory(given)
    elif os.path.isfile(given) and os.path.basename(os.path.dirname(os.path.abspath(given))) == "checkpoints":
        run = RunDirectory(os.path.dirname(os.path.dirname(os.path.abspath(given))))
        run.resume = os.path.abspath(given)
    elif os.path.exists(given):
        raise TrainingError(f"--resume {given!r}: give a run's directory or its checkpoints/resume.pt")
    else:
        raise TrainingError(f"--resume {given!r}: no such run directory or checkpoint")
    for path, what in ((run.config, "config.json"), (run.resume, "checkpoints/resume.pt")):
        if not os.path.isfile(path):
            raise TrainingError(f"--resume {given!r}: no {what} there ({path}); is it a training run's directory?")
    return run


# -- bookkeeping ---------------------------------------------------------------------------------

class Episodes:
    """Returns and outcomes of the episodes under way and of the last WINDOW finished ones."""

    def __init__(self, num_envs: int, path: str, recent: List = ()) -> None:
        self.returns = np.zeros(num_envs)
        self.lengths = np.zeros(num_envs, dtype=int)
        self.recent = deque(recent, maxlen=WINDOW)        # (return, extracted)
        new = not os.path.isfile(path)
        self.file = open(path, "a", newline="")
        self.writer = csv.writer(self.file)
        if new:
            self.writer.writerow(EPISODE_FIELDS)
        self.finished = 0

    def record(self, timestep: int, seconds: float, rewards, done, final_info) -> List[int]:
        self.returns += rewards
        self.lengths += 1
        ended = np.flatnonzero(done)
        for i in ended:
            extracted = bool(final_info["extracted"][i])
            stop = final_info["stop"][i]
            self.writer.writerow((timestep, f"{seconds:.2f}", int(i), f"{self.returns[i]:.6g}", int(self.lengths[i]),
                                  int(extracted), stop if stop is not None else "step limit"))
            self.recent.append((float(self.returns[i]), extracted))
            self.returns[i], self.lengths[i] = 0.0, 0
            self.finished += 1
        return list(ended)

    @property
    def mean_return(self) -> Optional[float]:
        return float(np.mean([r for r, _ in self.recent])) if self.recent else None

    @property
    def extracted(self) -> Optional[float]:
        return float(np.mean([e for _, e in self.recent])) if self.recent else None

    def close(self) -> None:
        self.file.close()


# -- the agent's state ---------------------------------------------------------------------------

def _agent_state(agent) -> Dict:
    state = {name: module.state_dict() for name, module in agent.checkpoint_modules.items()}
    if hasattr(agent, "log_entropy_coefficient"):       # SAC's learnt temperature is not a module
        state["log_entropy_coefficient"] = agent.log_entropy_coefficient.detach().clone()
    return state


def _load_agent_state(agent, state: Dict) -> None:
    for name, module in agent.checkpoint_modules.items():
        if name not in state:
            raise TrainingError(f"the resume checkpoint has no {name!r}: it was written by another agent")
        module.load_state_dict(state[name])
    if hasattr(agent, "log_entropy_coefficient") and "log_entropy_coefficient" in state:
        with __import__("torch").no_grad():
            agent.log_entropy_coefficient.copy_(state["log_entropy_coefficient"])


def _save_torch(path: str, record: Dict) -> None:
    import torch

    torch.save(record, f"{path}.part")
    os.replace(f"{path}.part", path)


# -- training ------------------------------------------------------------------------------------

class _Stop:
    """Why the loop should stop: set by the time limit, SIGTERM or the first Ctrl-C."""

    def __init__(self) -> None:
        self.reason: Optional[str] = None
        self.previous = {}

    def install(self) -> None:
        def first(signum, _frame):
            self.reason = "interrupted" if signum == signal.SIGINT else "terminated"
            signal.signal(signal.SIGINT, signal.default_int_handler)     # a second Ctrl-C aborts
            print(f"\n{self.reason}: stopping after this step and writing everything "
                  "(Ctrl-C again to abort)", file=sys.stderr, flush=True)

        for sig in (signal.SIGINT, signal.SIGTERM):
            self.previous[sig] = signal.signal(sig, first)

    def uninstall(self) -> None:
        for sig, handler in self.previous.items():
            signal.signal(sig, handler)


def main(argv: Optional[List[str]] = None) -> int:
    args = parser().parse_args(argv)
    try:
        return train(args)
    except TrainingError as error:
        print(f"python -m iiwa_envs.train: error: {error}", file=sys.stderr)
        return 2


def train(args) -> int:
    import torch
    from tqdm import tqdm

    from . import curves
    from .agents import deployable, describe, make_agent, resolved_config
    from .policy import save_policy

    settings_given = dict(args.settings)
    env_options = dict(args.env_option)
    if args.resume:
        run = _resume_paths(args.resume)
        if args.out is not None and os.path.abspath(args.out) != run.path:
            raise TrainingError(f"--resume continues the run in its own directory {run.path}; leave out --out")
        with open(run.config) as f:
            config = json.load(f)
        for name, given, saved in (("--env", args.env, config["env"]), ("--agent", args.agent, config["agent"])):
            if given is not None and given != saved:
                raise TrainingError(f"{name} {given} differs from the run's {saved}: a resumed run keeps its own")
        if settings_given or env_options:
            raise TrainingError("a resumed run keeps its agent settings and environment options (config.json); "
                                "leave out --set and --env-option")
        env_id, agent_name = config["env"], config["agent"]
        settings, env_options = config["agent_settings"], config["env_options"]
        max_episode_steps = config["max_episode_steps"]
        record = torch.load(run.resume, map_location="cpu", weights_only=True)
        if not isinstance(record, dict) or record.get("format") != RESUME_FORMAT:
            raise TrainingError(f"{run.resume} is not a {RESUME_FORMAT} checkpoint")
        start = int(record["timestep"])
        if args.timesteps <= start:
            raise TrainingError(f"the run is at timestep {start} already: give a --timesteps total above it")
        segment = len(config["segments"])
        if args.envs is None:
            args.envs = int(config["segments"][-1]["envs"])
    else:
        if args.out is None:
            raise TrainingError("give --out DIR, where the run's checkpoints, logs and curve go")
        env_id = args.env or "libiiwa/HintedExtraction-v0"
        agent_name = args.agent or "ppo"
        try:
            settings = resolved_config(agent_name, settings_given)
        except ValueError as error:
            raise TrainingError(str(error)) from None
        max_episode_steps = args.max_episode_steps
        args.envs = args.envs or 1
        run, record, start, segment = RunDirectory(args.out), None, 0, 0
        config = None
    observation_space, action_space = check_env(env_id, max_episode_steps, env_options)
    if record is None:
        run.create()

    torch.set_num_threads(args.torch_threads)
    seed = args.seed + SEGMENT_SEED_STRIDE * segment
    torch.manual_seed(seed)
    np.random.seed(seed % 2**32)
    interval = _checkpoint_interval(args.checkpoint_interval, args.timesteps, agent_name, settings)
    write_interval = max(1, min(interval, args.timesteps // 100 or 1))
    agent = make_agent(agent_name, observation_space, action_space, args.envs, settings, run.path, write_interval)

    from skrl.trainers.torch import SequentialTrainerCfg   # only to give skrl's init its own cfg type

    agent.init(trainer_cfg=SequentialTrainerCfg(timesteps=args.timesteps))
    best = {"reward": -math.inf, "timestep": None}
    recent = []
    if record is not None:
        _load_agent_state(agent, record["agent"])
        torch.set_rng_state(record["torch_rng"])
        best = {"reward": float(record["best_reward"]), "timestep": record["best_timestep"]}
        recent = [(float(r), bool(e)) for r, e in zip(record["recent_returns"], record["recent_extracted"])]
    agent.enable_training_mode(True)

    segment_record = {"started": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
                      "argv": sys.argv[1:], "from_timestep": start, "to_timestep": args.timesteps,
                      "envs": args.envs, "seed": seed, "time_limit_minutes": args.time_limit,
                      "checkpoint_interval": interval, "torch_threads": args.torch_threads}
    if config is None:
        config = {"env": env_id, "agent": agent_name, "max_episode_steps": max_episode_steps,
                  "env_options": env_options, "agent_settings": settings, "skrl": describe(agent),
                  "timestep_means": "one step of every environment (skrl's count)",
                  "truncation": ("bootstrapped with V(last observation)" if agent_name == "ppo"
                                 else "not terminal (SAC bootstraps all but terminal transitions)"),
                  "versions": _versions(), "segments": []}
    config["segments"].append(segment_record)
    run.write_config(config)

    metadata = {"env_options": env_options, "max_episode_steps": max_episode_steps, "num_envs": args.envs}

    def save(path: str, timestep: int, **extra) -> None:
        network, scaler = deployable(agent)
        save_policy(path, network, env_id, agent_name, scaler,
                    {**metadata, "timestep": timestep, "transitions": _transitions(config, timestep),
                     "mean_return": episodes.mean_return, "extracted": episodes.extracted, **extra})

    def checkpoint(timestep: int) -> None:
        save(os.path.join(run.checkpoints, f"agent_{timestep}.pt"), timestep)
        reward = episodes.mean_return
        if reward is not None and reward > best["reward"]:
            best.update(reward=reward, timestep=timestep)
            save(run.best, timestep, selected=f"best mean return over the last {len(episodes.recent)} episodes")
        _save_torch(run.resume, {"format": RESUME_FORMAT, "timestep": timestep, "agent": _agent_state(agent),
                                 "torch_rng": torch.get_rng_state(), "best_reward": best["reward"],
                                 "best_timestep": best["timestep"],
                                 "recent_returns": [r for r, _ in episodes.recent],
                                 "recent_extracted": [e for _, e in episodes.recent]})

    episodes = Episodes(args.envs, run.episodes, recent)
    stop = _Stop()
    deadline = None if args.time_limit is None else time.monotonic() + 60.0 * args.time_limit
    began = time.monotonic()
    timestep = start
    envs = vector_env(env_id, args.envs, max_episode_steps, env_options)
    error = None
    stop.install()
    interactive = sys.stderr.isatty()
    bar = tqdm(total=args.timesteps, initial=start, unit="step", file=sys.stderr, dynamic_ncols=True,
               mininterval=0.5 if interactive else 30.0, smoothing=0.05)
    print(f"training {agent_name} on {env_id} × {args.envs} from timestep {start} to {args.timesteps}"
          + (f", at most {args.time_limit:g} min" if args.time_limit else "") + f"; writing to {run.path}",
          file=sys.stderr, flush=True)
    try:
        observations, _ = envs.reset(seed=seed)
        observations = torch.as_tensor(observations, dtype=torch.float32)
        while timestep < args.timesteps:
            agent.pre_interaction(timestep=timestep, timesteps=args.timesteps)
            with torch.no_grad():
                actions, _ = agent.act(observations, None, timestep=timestep, timesteps=args.timesteps)
            next_observations, rewards, terminated, truncated, info = envs.step(actions.numpy())
            done = terminated | truncated
            # the transitions' true next observations: before the automatic reset where one ended
            after = next_observations.copy()
            for i in np.flatnonzero(done):
                after[i] = info["final_obs"][i]
            ended = episodes.record(timestep, time.monotonic() - began, rewards, done, info.get("final_info", {}))
            for i in ended:
                agent.track_data("Episode / Extracted (fraction)", float(info["final_info"]["extracted"][i]))
            to_tensor = functools.partial(torch.as_tensor, dtype=torch.float32)
            agent.record_transition(
                observations=observations, states=None, actions=actions,
                rewards=to_tensor(rewards).view(-1, 1), next_observations=to_tensor(after), next_states=None,
                terminated=torch.as_tensor(terminated).view(-1, 1),
                # a step that both extracts and hits the limit is terminal, not to be bootstrapped
                truncated=torch.as_tensor(truncated & ~terminated).view(-1, 1),
                infos=info, timestep=timestep, timesteps=args.timesteps)
            agent.post_interaction(timestep=timestep, timesteps=args.timesteps)
            observations = to_tensor(next_observations)
            timestep += 1
            bar.update(1)
            if timestep % interval == 0:
                checkpoint(timestep)
                bar.write(_status(timestep, episodes, best, began))
            if ended:
                bar.set_postfix_str(_postfix(episodes, deadline), refresh=False)
            if deadline is not None and time.monotonic() >= deadline and stop.reason is None:
                stop.reason = "time limit"
            if stop.reason is not None:
                break
    except KeyboardInterrupt:
        stop.reason = "aborted"
    except Exception as failure:                 # e.g. a worker's environment failed: keep what was learnt
        error = failure
        stop.reason = f"error: {type(failure).__name__}: {failure}"
    finally:
        stop.uninstall()
        bar.close()
        try:
            envs.close(terminate=error is not None or stop.reason == "aborted")
        except Exception:
            pass
    interrupt_handler = signal.signal(signal.SIGINT, signal.SIG_IGN)   # writing the results is not to be interrupted
    try:
        if timestep % interval:
            checkpoint(timestep)
        save(run.last, timestep, stopped_by=stop.reason or "timesteps")
        if best["timestep"] is None and not os.path.isfile(run.best):
            save(run.best, timestep, selected="no episode finished: the last policy")
        episodes.close()
        if hasattr(agent, "writer"):
            agent.write_tracking_data(timestep=timestep, timesteps=args.timesteps)
            agent.writer.close()
        segment_record.update(ended=datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
                              reached_timestep=timestep, wall_seconds=round(time.monotonic() - began, 1),
                              stopped_by=stop.reason or "timesteps", episodes_finished=episodes.finished,
                              best_mean_return=None if best["timestep"] is None else best["reward"],
                              best_timestep=best["timestep"],
                              steps_per_second=round((timestep - start) * args.envs / max(time.monotonic() - began, 1e-9), 2))
        run.write_config(config)
        curves.plot([(agent_name, run.episodes)], run.curve, f"{agent_name.upper()} on {env_id}, {args.envs} "
                    f"env(s): {_transitions(config, timestep)} transitions")
    finally:
        signal.signal(signal.SIGINT, interrupt_handler)
    print(_status(timestep, episodes, best, began) + f"; stopped by {stop.reason or 'timesteps'}", file=sys.stderr)
    print(f"best policy: {run.best}\nlast policy: {run.last}\ncurve: {run.curve}", file=sys.stderr)
    if error is not None:
        print(f"python -m iiwa_envs.train: error: {stop.reason}", file=sys.stderr)
        return 1
    return 130 if stop.reason in ("interrupted", "aborted") else 0


def _transitions(config: Dict, timestep: int) -> int:
    """Environment steps so far, over segments that may have run different numbers of workers."""
    total = 0
    for s in config["segments"]:
        end = min(timestep, s.get("reached_timestep", timestep))
        total += max(0, end - s["from_timestep"]) * s["envs"]
    return total


def _status(timestep: int, episodes: Episodes, best: Dict, began: float) -> str:
    mean = "–" if episodes.mean_return is None else f"{episodes.mean_return:.3f}"
    extracted = "–" if episodes.extracted is None else f"{100 * episodes.extracted:.0f} %"
    best_text = "–" if best["timestep"] is None else f"{best['reward']:.3f} at {best['timestep']}"
    return (f"timestep {timestep}: mean return {mean}, extracted {extracted} (last {len(episodes.recent)} episodes); "
            f"best {best_text}; {episodes.finished} episodes in {time.monotonic() - began:.0f} s")


def _postfix(episodes: Episodes, deadline: Optional[float]) -> str:
    text = f"return {episodes.mean_return:.3f} extracted {100 * episodes.extracted:.0f}%"
    if deadline is not None:
        left = max(0.0, deadline - time.monotonic())
        text += f" | time limit in {int(left // 60)}:{int(left % 60):02d}"
    return text


def _versions() -> Dict:
    import gymnasium
    import skrl
    import torch

    return {"python": platform.python_version(), "torch": torch.__version__, "skrl": skrl.__version__,
            "gymnasium": gymnasium.__version__, "numpy": np.__version__, "machine": platform.machine(),
            "cpus": os.cpu_count()}


if __name__ == "__main__":
    sys.exit(main())
