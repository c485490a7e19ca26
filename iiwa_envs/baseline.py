"""The thesis' scripted baseline: full-length steps along the way out.

Without hints it moves along the true opening direction (which a script on a real cell knows from
its task frame); with hints it moves along the hint, sense and all, since that is what it is told.
A full-length step is the direction scaled until its largest component is 1: the longest step the
action box allows in that direction.
"""

from __future__ import annotations

import numpy as np

__all__ = ["Baseline", "full_length_step"]


def full_length_step(direction) -> np.ndarray:
    u = np.asarray(direction, dtype=np.float64)
    return (u / np.abs(u).max()).astype(np.float32)


class Baseline:
    """A policy: ``begin(env)`` at every reset, then ``act(observation) -> action``."""

    name = "baseline"

    def begin(self, env) -> None:
        env = env.unwrapped
        self._action = full_length_step(env.hint if env.hinted else env.frame.opening_direction)

    def act(self, observation) -> np.ndarray:
        return self._action.copy()
