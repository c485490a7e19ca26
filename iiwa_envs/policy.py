"""A trained extraction policy as a file: what training writes, what evaluation and deployment read.

    policy = load_policy("runs/hinted/checkpoints/best_agent.pt")
    policy.begin(env)                       # checks the observation size against env's
    action = policy.act(observation)        # deterministic: the network's mean action, in [-1, 1]

A checkpoint describes its own network (sizes, activation) and carries its weights and the
observation scaling it was trained with, so acting with it needs torch and this module only — not
skrl, not the emulator: what a PC next to a real cabinet has. It is read with
``torch.load(weights_only=True)``, which unpickles tensors and plain containers only, never code.
"""

from __future__ import annotations

import io
import math
import os
from typing import Dict, Optional, Sequence

import numpy as np
import torch
from torch import nn

__all__ = ["FORMAT", "PolicyNetwork", "Policy", "save_policy", "load_policy", "PolicyFileError"]

FORMAT = "libiiwa-extraction-policy/1"


class PolicyFileError(ValueError):
    """A file that is not a policy checkpoint this version reads, or one that does not fit."""


class PolicyNetwork(nn.Module):
    """The thesis' policy: ``hidden`` fully connected ELU layers, a linear output squashed by tanh
    into the action box (table 6.2: 2 × 64 ELU)."""

    def __init__(self, observation_size: int, action_size: int, hidden: Sequence[int] = (64, 64)) -> None:
        super().__init__()
        self.observation_size, self.action_size, self.hidden = int(observation_size), int(action_size), tuple(hidden)
        layers, width = [], self.observation_size
        for size in self.hidden:
            layers += [nn.Linear(width, int(size)), nn.ELU()]
            width = int(size)
        layers += [nn.Linear(width, self.action_size), nn.Tanh()]
        self.layers = nn.Sequential(*layers)

    def forward(self, observation: torch.Tensor) -> torch.Tensor:
        return self.layers(observation)


class Scaler:
    """Standardised observations, as skrl's running standard scaler gives them to the network:
    (x − mean) / sqrt(variance + epsilon), clipped to ±clip."""

    def __init__(self, mean, variance, epsilon: float = 1e-8, clip: float = 5.0) -> None:
        self.mean = torch.as_tensor(mean, dtype=torch.float32)
        self.variance = torch.as_tensor(variance, dtype=torch.float32)
        self.epsilon, self.clip = float(epsilon), float(clip)

    def __call__(self, observation: torch.Tensor) -> torch.Tensor:
        scaled = (observation - self.mean) / torch.sqrt(self.variance + self.epsilon)
        return torch.clamp(scaled, -self.clip, self.clip)

    def record(self) -> Dict:
        return {"mean": self.mean, "variance": self.variance, "epsilon": self.epsilon, "clip": self.clip}


class Policy:
    """A loaded policy with the rollout interface: ``begin(env)`` at every reset, ``act(obs)``."""

    def __init__(self, network: PolicyNetwork, scaler: Optional[Scaler] = None, env_id: Optional[str] = None,
                 agent: str = "ppo", name: str = "policy", metadata: Optional[Dict] = None) -> None:
        self.network, self.scaler = network.eval(), scaler
        self.env_id, self.agent, self.name = env_id, agent, name
        self.metadata = dict(metadata or {})

    @property
    def observation_size(self) -> int:
        return self.network.observation_size

    def begin(self, env) -> None:
        size = int(np.prod(env.observation_space.shape))
        if size != self.observation_size:
            raise PolicyFileError(f"{self.name} was trained on {self.observation_size}-D observations "
                                  f"({self.env_id}); this environment gives {size}-D ones")

    @torch.no_grad()
    def act(self, observation) -> np.ndarray:
        x = torch.as_tensor(np.asarray(observation, dtype=np.float32)).reshape(-1, self.observation_size)
        if self.scaler is not None:
            x = self.scaler(x)
        action = self.network(x).numpy().astype(np.float32)
        return action[0] if np.ndim(observation) == 1 else action


def save_policy(path: str, network: PolicyNetwork, env_id: Optional[str] = None, agent: str = "ppo",
                scaler: Optional[Scaler] = None, metadata: Optional[Dict] = None) -> None:
    """Write atomically (a half-written file never replaces a good one)."""
    record = {"format": FORMAT, "env_id": env_id, "agent": agent,
              "observation_size": network.observation_size, "action_size": network.action_size,
              "hidden": list(network.hidden), "activation": "elu", "output": "tanh",
              "network": network.state_dict(), "scaler": None if scaler is None else scaler.record(),
              "metadata": dict(metadata or {})}
    temporary = f"{path}.part"
    torch.save(record, temporary)
    os.replace(temporary, path)


def load_policy(path: str, checkpoint: Optional[bytes] = None) -> Policy:
    """The policy in the file at ``path``, or in ``checkpoint``, a file's bytes (what a cluster's
    worker receives; ``path`` then only names it in messages)."""
    if checkpoint is None and not os.path.isfile(path):
        raise FileNotFoundError(f"no policy checkpoint at {path!r}")
    try:
        record = torch.load(path if checkpoint is None else io.BytesIO(checkpoint), map_location="cpu",
                            weights_only=True)
    except Exception as error:  # a file of another kind: torch says why in its own words
        raise PolicyFileError(f"{path!r} is not a policy checkpoint: {type(error).__name__}: "
                              f"{str(error).splitlines()[0] if str(error) else ''}") from None
    if not isinstance(record, dict) or record.get("format") != FORMAT:
        found = record.get("format") if isinstance(record, dict) else type(record).__name__
        raise PolicyFileError(f"{path!r} is not a {FORMAT} checkpoint (found {found!r}); "
                              "train with python -m iiwa_envs.train, which writes them")
    network = PolicyNetwork(record["observation_size"], record["action_size"], record["hidden"])
    try:
        network.load_state_dict(record["network"])
    except RuntimeError as error:
        raise PolicyFileError(f"{path!r}: its weights do not fit its own description: {error}") from None
    scaler = None
    if record.get("scaler") is not None:
        s = record["scaler"]
        scaler = Scaler(s["mean"], s["variance"], s["epsilon"], s["clip"])
        if scaler.mean.numel() != network.observation_size or not math.isfinite(float(scaler.variance.sum())):
            raise PolicyFileError(f"{path!r}: its observation scaling does not fit its network")
    return Policy(network, scaler, record.get("env_id"), record.get("agent", "ppo"),
                  name=os.path.basename(path), metadata=record.get("metadata"))
