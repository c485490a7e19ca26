"""The libiiwa cabinet emulator: a simulated KUKA Sunrise cabinet running the libiiwa application.

It answers the libiiwa wire protocol (see protocol.md) on a physically simulated LBR iiwa: MuJoCo
integrates the arm under the controller's joint torques, Pinocchio is the controller's model of it,
Ruckig generates the trajectories. Run it as a daemon (``iiwa-emulator``) or in-process (Emulator).
"""

from .emulator import Emulator

__all__ = ["Emulator"]
