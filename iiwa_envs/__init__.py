"""Gymnasium environments for the thesis' learned extraction task, over the libiiwa client.

    import gymnasium, iiwa_envs
    env = gymnasium.make("libiiwa/HintedExtraction-v0")          # an in-process emulator
    obs, info = env.reset(seed=0)

Importing this package registers ``libiiwa/Extraction-v0`` and ``libiiwa/HintedExtraction-v0``
(``gymnasium.make("iiwa_envs:libiiwa/Extraction-v0")`` imports it for you). See README.md here.
"""

import os
import sys

# MuJoCo picks its GL when first imported: without a display, EGL renders offscreen (rendering.py;
# cabinet_emulator does the same, for whichever of the two comes first).
if sys.platform.startswith("linux") and not os.environ.get("DISPLAY"):
    os.environ.setdefault("MUJOCO_GL", "egl")

from gymnasium.envs.registration import register  # noqa: E402

from .cells import ResetFailed, TaskFrame  # noqa: E402
from .scenario import FRICTIONS, GAPS, Scenario, Uniform, Variability  # noqa: E402

__all__ = ["ResetFailed", "TaskFrame", "Scenario", "Uniform", "Variability", "Unreachable", "GAPS", "FRICTIONS",
           "ENV_IDS"]



def __getattr__(name: str):
    # The simulated cell's exception lives with the emulator, which a real cell does not need.
    if name == "Unreachable":
        from cabinet_emulator.seating import Unreachable

        return Unreachable
    raise AttributeError(f"module 'iiwa_envs' has no attribute {name!r}")


#: Training episodes last 15 steps (1 s at 15 Hz), as the thesis trained; evaluate with
#: gymnasium.make(id, max_episode_steps=100).
ENV_IDS = ("libiiwa/Extraction-v0", "libiiwa/HintedExtraction-v0")
register(id=ENV_IDS[0], entry_point="iiwa_envs.extraction:ExtractionEnv", max_episode_steps=15)
register(id=ENV_IDS[1], entry_point="iiwa_envs.extraction:HintedExtractionEnv", max_episode_steps=15)
