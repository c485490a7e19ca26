"""Stop conditions: a force condition per flange axis and a torque range per joint, OR-combined.

They watch the same signals the state frame reports (the flange force estimate and the external
joint torques), so a condition that fires agrees with what the user reads back.
"""

from __future__ import annotations

import numpy as np

__all__ = ["Conditions"]


class Conditions:
    def __init__(self) -> None:
        self.reset()

    def reset(self) -> None:
        self.force_enabled = np.zeros(3, dtype=bool)
        self.force_threshold = np.full(3, 1e6)      # N, along flange X, Y, Z
        self.force_tolerance = np.full(3, 10.0)     # N
        self.torque_enabled = np.zeros(7, dtype=bool)
        self.torque_lower = np.full(7, -1e6)        # Nm
        self.torque_upper = np.full(7, 1e6)
        self.fired_by = ""                          # which condition fired last, for logs
        self.any_enabled = False   # kept by the setters: it is asked every control tick

    @property
    def idle(self) -> bool:
        """No condition is set: as a motion's monitor (``__call__``) it cannot fire."""
        return not self.any_enabled

    def __call__(self, arm) -> bool:
        """The arm's monitor of a standard motion: whether an enabled condition holds now."""
        return self.any_enabled and self.check(arm.world)

    def _changed(self) -> None:
        self.any_enabled = bool(self.force_enabled.any() or self.torque_enabled.any())

    def set_force(self, axis: int, threshold: float, tolerance: float) -> None:
        self.force_enabled[axis] = True
        self.force_threshold[axis] = threshold
        self.force_tolerance[axis] = tolerance
        self._changed()

    def disable_force(self, axis: int) -> None:
        self.force_enabled[axis] = False
        self._changed()

    def set_torque(self, joint: int, lower: float, upper: float) -> None:
        self.torque_enabled[joint] = True
        self.torque_lower[joint] = lower
        self.torque_upper[joint] = upper
        self._changed()

    def disable_torque(self, joint: int) -> None:
        self.torque_enabled[joint] = False
        self._changed()

    def check(self, world) -> bool:
        """True when any enabled condition is met (a normal force ≥ its threshold in magnitude, or
        an external joint torque outside its range)."""
        if self.torque_enabled.any():
            tau = world.external_torque()
            outside = self.torque_enabled & ((tau < self.torque_lower) | (tau > self.torque_upper))
            if outside.any():
                joint = int(np.flatnonzero(outside)[0])
                self.fired_by = f"joint torque A{joint + 1} = {tau[joint]:.2f} Nm"
                return True
        if self.force_enabled.any():
            force = world.flange_wrench()[:3]
            over = self.force_enabled & (np.abs(force) >= self.force_threshold)
            if over.any():
                axis = int(np.flatnonzero(over)[0])
                self.fired_by = f"force {'XYZ'[axis]} = {force[axis]:.2f} N"
                return True
        return False
