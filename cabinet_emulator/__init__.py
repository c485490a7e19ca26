"""The libiiwa cabinet emulator: a simulated KUKA Sunrise cabinet running the libiiwa application.

It answers the libiiwa wire protocol (see protocol.md) on a physically simulated LBR iiwa: MuJoCo
integrates the arm under the controller's joint torques, Pinocchio is the controller's model of it,
Ruckig generates the trajectories. Run it as a daemon (``iiwa-emulator``) or in-process (Emulator).
"""

import os as _os
import sys as _sys

# MuJoCo picks its GL when first imported (here, through the world): without a display, EGL renders
# offscreen (pictures of a scene, iiwa_envs); physics never needs a GL.
if _sys.platform.startswith("linux") and not _os.environ.get("DISPLAY"):
    _os.environ.setdefault("MUJOCO_GL", "egl")

from .emulator import Emulator  # noqa: E402

__all__ = ["Emulator"]
