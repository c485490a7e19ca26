"""What the cabinet application remembers between commands, with the original's start-up defaults.

Values are kept in the wire's units (mm, mm/s, rad, degrees for phase); the cabinet converts them to
SI when it plans a motion. A new peer session starts from these defaults, as the real application
does when it is started again.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Optional

import numpy as np

from libiiwa.protocol import (
    CommunicationMode, ControlInterface, ControlMode, Error, ExecutionType, MotionType,
)

__all__ = ["ImpedanceSettings", "OverlaySettings", "Settings"]

# The original's stand-ins for "no limit" / "no envelope" (1e6 for limits, 1e9 s for times).
NO_LIMIT = 1e6
FOREVER = 1e9


def _full(value: float, n: int = 6):
    return field(default_factory=lambda: np.full(n, float(value)))


@dataclass
class ImpedanceSettings:
    """A Cartesian impedance controller's parameters, per DOF X, Y, Z, A, B, C."""

    stiffness: np.ndarray = field(default_factory=lambda: np.array([2000.0] * 3 + [200.0] * 3))  # N/m, Nm/rad
    null_space_stiffness: float = 100.0           # Nm/rad
    damping: np.ndarray = _full(0.7)              # Lehr ratio
    null_space_damping: float = 0.7
    additional_control_force: np.ndarray = _full(0.0)   # N, Nm (the plain Cartesian mode only)
    max_control_force: np.ndarray = _full(NO_LIMIT)     # N, Nm
    stop_on_max_control_force: bool = False
    max_cartesian_velocity: np.ndarray = _full(NO_LIMIT)  # mm/s, rad/s
    max_path_deviation: np.ndarray = _full(NO_LIMIT)      # mm, rad

    def copy(self):
        return dataclasses.replace(self, **{f.name: np.array(getattr(self, f.name))
                                            for f in dataclasses.fields(self)
                                            if isinstance(getattr(self, f.name), np.ndarray)})


@dataclass
class OverlaySettings(ImpedanceSettings):
    """The Cartesian sine impedance controller: impedance plus the overlaid force pattern."""

    amplitude: np.ndarray = _full(0.0)        # N, Nm
    frequency: np.ndarray = _full(0.0)        # Hz
    phase: np.ndarray = _full(0.0)            # degrees
    bias: np.ndarray = _full(0.0)             # N, Nm
    force_limit: np.ndarray = _full(NO_LIMIT)     # N, Nm
    position_limit: np.ndarray = _full(NO_LIMIT)  # mm, rad
    total_time: float = FOREVER               # s
    rise_time: float = 0.0
    hold_time: float = FOREVER
    fall_time: float = 0.0
    stay_active_until_pattern_finished: bool = False
    pattern: str = "none"                     # which factory made it: none, force, sine, lissajous, spiral


@dataclass
class Settings:
    motion_type: MotionType = MotionType.PTP
    control_interface: ControlInterface = ControlInterface.STANDARD
    control_mode: ControlMode = ControlMode.POSITION
    execution_type: ExecutionType = ExecutionType.ASYNCHRONOUS
    communication_mode: CommunicationMode = CommunicationMode.ON_DEMAND
    joint_velocity_rel: float = 1.0
    joint_acceleration_rel: float = 1.0
    joint_jerk_rel: float = 1.0
    cartesian_velocity: float = 1000.0       # mm/s
    cartesian_acceleration: float = 1000.0   # mm/s²
    # The original stores 1000 mm/s³ and never applies it, so KUKA's own (far higher) jerk limit
    # governs unchanged scripts; None stands for that: 10 × the acceleration per second.
    cartesian_jerk: Optional[float] = None   # mm/s³
    tool: int = -1                           # index into the configured tools; −1 = none
    last_error: Error = Error.NO_ERROR
    cartesian_impedance: ImpedanceSettings = field(default_factory=ImpedanceSettings)
    overlay: OverlaySettings = field(default_factory=OverlaySettings)
    joint_stiffness: np.ndarray = _full(2000.0, 7)   # Nm/rad
    joint_damping: np.ndarray = _full(0.7, 7)        # Lehr ratio
