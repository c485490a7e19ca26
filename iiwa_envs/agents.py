"""skrl agents for the extraction task: the thesis' networks and hyper-parameters (table 6.2).

    agent = make_agent("ppo", observation_space, action_space, num_envs=4)
    network, scaler = deployable(agent)      # what iiwa_envs.policy.save_policy writes

The policy's mean is an ``iiwa_envs.policy.PolicyNetwork`` (2 × 64 ELU, tanh output), so what
training learns is saved as is and acted with torch alone; a state-independent log standard
deviation next to it makes the policy stochastic while training. PPO's value network and SAC's
critics are the same 2 × 64 ELU layers with a linear output.
"""

from __future__ import annotations

import copy
import dataclasses
from typing import Dict, Sequence, Tuple

import torch
from torch import nn

from skrl.agents.torch.ppo import PPO, PPO_CFG
from skrl.agents.torch.sac import SAC, SAC_CFG
from skrl.memories.torch import RandomMemory
from skrl.models.torch import DeterministicMixin, GaussianMixin, Model
from skrl.resources.preprocessors.torch import RunningStandardScaler

from .policy import PolicyNetwork, Scaler

__all__ = ["AGENTS", "DEFAULTS", "make_agent", "deployable", "resolved_config"]

AGENTS = ("ppo", "sac")

#: What each agent runs with unless the command line says otherwise. The thesis' table 6.2 gives
#: the networks, Adam at 5e-4, γ 0.99 and PPO's rollouts, epochs, mini-batches and clip; the rest
#: is skrl's defaults, except the running standard scalers of observations (and PPO's values),
#: which the thesis' author's skrl examples use and without which a force in newtons would swamp
#: displacements in metres in the first layer.
DEFAULTS: Dict[str, Dict] = {
    "ppo": {"hidden": [64, 64], "learning_rate": 5e-4, "rollouts": 16, "learning_epochs": 8, "mini_batches": 8,
            "discount_factor": 0.99, "gae_lambda": 0.95, "ratio_clip": 0.2, "value_clip": 0.2,
            "grad_norm_clip": 0.5, "entropy_loss_scale": 0.0, "value_loss_scale": 2.5, "initial_log_std": 0.0,
            # the 15-step limit cuts episodes that would go on: bootstrap there (see train.py)
            "time_limit_bootstrap": True},
    "sac": {"hidden": [64, 64], "learning_rate": 5e-4, "discount_factor": 0.99, "batch_size": 64,
            "memory_size": 100_000, "polyak": 0.005, "learning_starts": 100, "gradient_steps": 1,
            "initial_entropy_value": 0.2, "learn_entropy": True, "initial_log_std": 0.0},
}
_MODEL_KEYS = ("hidden", "initial_log_std", "memory_size")


class _Policy(GaussianMixin, Model):
    """A Gaussian policy whose mean is a PolicyNetwork."""

    def __init__(self, observation_space, action_space, hidden: Sequence[int], initial_log_std: float,
                 clip_actions: bool) -> None:
        Model.__init__(self, observation_space=observation_space, action_space=action_space, device="cpu")
        GaussianMixin.__init__(self, clip_actions=clip_actions, clip_log_std=True, min_log_std=-20.0,
                               max_log_std=2.0, reduction="sum")
        self.net = PolicyNetwork(self.num_observations, self.num_actions, hidden)
        self.log_std_parameter = nn.Parameter(torch.full((self.num_actions,), float(initial_log_std)))

    def compute(self, inputs, role=""):
        return self.net(inputs["observations"]), {"log_std": self.log_std_parameter}


def _layers(inputs: int, hidden: Sequence[int]) -> nn.Sequential:
    layers, width = [], inputs
    for size in hidden:
        layers += [nn.Linear(width, int(size)), nn.ELU()]
        width = int(size)
    return nn.Sequential(*layers, nn.Linear(width, 1))


class _Value(DeterministicMixin, Model):
    """PPO's state value V(o)."""

    def __init__(self, observation_space, action_space, hidden: Sequence[int]) -> None:
        Model.__init__(self, observation_space=observation_space, action_space=action_space, device="cpu")
        DeterministicMixin.__init__(self, clip_actions=False)
        self.net = _layers(self.num_observations, hidden)

    def compute(self, inputs, role=""):
        return self.net(inputs["observations"]), {}


class _Critic(DeterministicMixin, Model):
    """SAC's action value Q(o, a)."""

    def __init__(self, observation_space, action_space, hidden: Sequence[int]) -> None:
        Model.__init__(self, observation_space=observation_space, action_space=action_space, device="cpu")
        DeterministicMixin.__init__(self, clip_actions=False)
        self.net = _layers(self.num_observations + self.num_actions, hidden)

    def compute(self, inputs, role=""):
        return self.net(torch.cat([inputs["observations"], inputs["taken_actions"]], dim=-1)), {}


def resolved_config(name: str, overrides: Dict) -> Dict:
    """The agent's settings: its defaults with ``overrides`` (unknown names refused)."""
    if name not in DEFAULTS:
        raise ValueError(f"unknown agent {name!r}; choose one of {list(AGENTS)}")
    unknown = sorted(set(overrides) - set(DEFAULTS[name]))
    if unknown:
        raise ValueError(f"{name} has no setting(s) {unknown}; it takes {sorted(DEFAULTS[name])}")
    config = copy.deepcopy(DEFAULTS[name])
    config.update(overrides)
    config["hidden"] = [int(h) for h in config["hidden"]]
    if not config["hidden"] or min(config["hidden"]) < 1:
        raise ValueError(f"hidden layer sizes must be ≥ 1, got {config['hidden']}")
    return config


def make_agent(name: str, observation_space, action_space, num_envs: int, config: Dict, directory: str,
               write_interval: int):
    """An skrl agent (not yet ``init``-ed) with the settings ``config`` (see resolved_config).

    skrl's own checkpoints are off (``train`` writes its own: self-describing policies and resume
    states); its TensorBoard writer logs to ``directory`` every ``write_interval`` timesteps."""
    settings = {k: v for k, v in config.items() if k not in _MODEL_KEYS}
    hidden, log_std = config["hidden"], config["initial_log_std"]
    experiment = {"directory": directory, "experiment_name": "tensorboard", "write_interval": write_interval,
                  "checkpoint_interval": 0}
    scaler = {"size": observation_space, "device": "cpu"}
    if name == "ppo":
        models = {"policy": _Policy(observation_space, action_space, hidden, log_std, clip_actions=False),
                  "value": _Value(observation_space, action_space, hidden)}
        cfg = PPO_CFG(**settings, observation_preprocessor=RunningStandardScaler,
                      observation_preprocessor_kwargs=scaler, value_preprocessor=RunningStandardScaler,
                      value_preprocessor_kwargs={"size": 1, "device": "cpu"}, experiment=experiment)
        memory = RandomMemory(memory_size=config["rollouts"], num_envs=num_envs, device="cpu")
        agent_class = PPO
    elif name == "sac":
        models = {"policy": _Policy(observation_space, action_space, hidden, log_std, clip_actions=True)}
        for role in ("critic_1", "critic_2", "target_critic_1", "target_critic_2"):
            models[role] = _Critic(observation_space, action_space, hidden)
        cfg = SAC_CFG(**settings, observation_preprocessor=RunningStandardScaler,
                      observation_preprocessor_kwargs=scaler, experiment=experiment)
        memory = RandomMemory(memory_size=max(1, int(config["memory_size"]) // num_envs), num_envs=num_envs,
                              device="cpu")
        agent_class = SAC
    else:
        raise ValueError(f"unknown agent {name!r}; choose one of {list(AGENTS)}")
    agent = agent_class(models=models, memory=memory, observation_space=observation_space,
                        action_space=action_space, device="cpu", cfg=cfg)
    if name == "sac":        # the targets start as copies of the critics, as SAC's derivation has it
        agent.target_critic_1.update_parameters(agent.critic_1, polyak=1.0)
        agent.target_critic_2.update_parameters(agent.critic_2, polyak=1.0)
    return agent


def deployable(agent) -> Tuple[PolicyNetwork, Scaler]:
    """The agent's policy as iiwa_envs.policy has it: a copy of the mean network and the observation
    scaling. skrl's scaler divides by ``sqrt(variance) + epsilon``, Scaler by ``sqrt(variance +
    epsilon)``: storing ``(sqrt(variance) + epsilon)²`` with epsilon 0 gives skrl's numbers exactly."""
    network = copy.deepcopy(agent.policy.net).eval()
    preprocessor = agent._observation_preprocessor
    if isinstance(preprocessor, RunningStandardScaler):
        std = torch.sqrt(preprocessor.running_variance.double()) + preprocessor.epsilon
        scaler = Scaler(preprocessor.running_mean.float(), (std ** 2).float(), 0.0, preprocessor.clip_threshold)
    else:
        scaler = None
    return network, scaler


def describe(agent) -> Dict:
    """The skrl configuration the agent runs with, as plain values (for config.json)."""
    def plain(value):
        if isinstance(value, type):
            return f"{value.__module__}.{value.__qualname__}"
        if isinstance(value, dict):
            return {k: plain(v) for k, v in value.items()}
        if isinstance(value, (list, tuple)):
            return [plain(v) for v in value]
        if isinstance(value, (str, int, float, bool)) or value is None:
            return value
        return repr(value)

    return plain(dataclasses.asdict(agent.cfg))
