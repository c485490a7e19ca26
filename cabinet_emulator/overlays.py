"""Force patterns of the Cartesian sine impedance controller: a force per DOF, added at the TCP.

For each DOF i (X, Y, Z in N; A, B, C in Nm), at time t since the pattern started:

    F_i(t) = clamp(bias_i + e(t) · amplitude_i · sin(2π · frequency_i · t + phase_i), ±force_limit_i)

while t < total_time, else 0. The envelope e(t) rises linearly over rise_time, holds for
hold_time, falls linearly over fall_time and is 0 after that. KUKA does not publish the exact
waveform; this is the model protocol.md documents (sine, phase in degrees, bias not enveloped).
"""

from __future__ import annotations

import math

import numpy as np

from .settings import OverlaySettings

__all__ = ["ForcePattern"]


class ForcePattern:
    """The force signal of one overlay parameter set; ``force(t)`` is cheap (called every tick)."""

    def __init__(self, settings: OverlaySettings) -> None:
        s = settings
        self.amplitude = np.array(s.amplitude, dtype=np.float64)
        self.omega = 2.0 * math.pi * np.array(s.frequency, dtype=np.float64)
        self.phase = np.radians(np.array(s.phase, dtype=np.float64))
        self.bias = np.array(s.bias, dtype=np.float64)
        self.force_limit = np.array(s.force_limit, dtype=np.float64)
        self.total_time = float(s.total_time)
        self.rise_time, self.hold_time, self.fall_time = float(s.rise_time), float(s.hold_time), float(s.fall_time)
        self.oscillates = bool(np.any(self.amplitude > 0))
        # Python floats: force() runs every tick and a pattern drives one or two DOFs, where scalar
        # math beats numpy. The bias is constant, so it is clamped once.
        self._active = [(int(i), float(self.amplitude[i]), float(self.omega[i]), float(self.phase[i]),
                         float(self.force_limit[i])) for i in np.flatnonzero(self.amplitude > 0)]
        self._bias = self.bias.tolist()
        self._clamped_bias = np.minimum(np.maximum(self.bias, -self.force_limit), self.force_limit)
        self.silent = not self.oscillates and not np.any(self.bias != 0)

    def envelope(self, t: float) -> float:
        if t < 0 or t >= self.total_time:
            return 0.0
        if t < self.rise_time:
            return t / self.rise_time
        t -= self.rise_time
        if t < self.hold_time:
            return 1.0
        t -= self.hold_time
        if t < self.fall_time:
            return 1.0 - t / self.fall_time
        return 0.0

    def finished(self, t: float) -> bool:
        return t >= self.total_time or t >= self.rise_time + self.hold_time + self.fall_time

    def force(self, t: float) -> np.ndarray:
        if self.silent or t < 0 or t >= self.total_time:
            return np.zeros(6)
        if not self.oscillates:
            return self._clamped_bias.copy()
        force = self._clamped_bias.tolist()
        e = self.envelope(t)
        for i, amplitude, omega, phase, limit in self._active:
            value = self._bias[i] + e * amplitude * math.sin(omega * t + phase)
            force[i] = min(max(value, -limit), limit)
        return np.array(force)
