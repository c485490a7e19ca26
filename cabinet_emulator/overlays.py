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

from .jit import jit
from .settings import OverlaySettings

__all__ = ["ForcePattern"]


class ForcePattern:
    """The force signal of one overlay parameter set; ``force(t)`` is cheap (called every tick,
    and computed inside the compiled Cartesian law from ``parameters``)."""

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
        self.silent = not self.oscillates and not np.any(self.bias != 0)
        # Rows: amplitude, ω, phase, bias, force limit, the bias clamped once (it is constant),
        # then the times and whether the pattern is silent or oscillates.
        self.parameters = np.array([
            self.amplitude, self.omega, self.phase, self.bias, self.force_limit,
            np.minimum(np.maximum(self.bias, -self.force_limit), self.force_limit),
            [self.total_time, self.rise_time, self.hold_time, self.fall_time, float(self.silent),
             float(self.oscillates)]])

    def envelope(self, t: float) -> float:
        return _envelope(self.parameters, t)

    def finished(self, t: float) -> bool:
        return t >= self.total_time or t >= self.rise_time + self.hold_time + self.fall_time

    def force(self, t: float) -> np.ndarray:
        force = np.empty(6)
        pattern_force(self.parameters, float(t), force)
        return force


@jit
def _envelope(parameters, t):
    total, rise, hold, fall = parameters[6, 0], parameters[6, 1], parameters[6, 2], parameters[6, 3]
    if t < 0 or t >= total:
        return 0.0
    if t < rise:
        return t / rise
    t -= rise
    if t < hold:
        return 1.0
    t -= hold
    if t < fall:
        return 1.0 - t / fall
    return 0.0


@jit
def pattern_force(parameters, t, out):
    """The pattern's force at t since it started, into ``out`` (6,)."""
    if parameters[6, 4] != 0.0 or t < 0 or t >= parameters[6, 0]:
        out[:] = 0.0
        return
    if parameters[6, 5] == 0.0:
        out[:] = parameters[5]
        return
    e = _envelope(parameters, t)
    for i in range(6):
        amplitude, limit = parameters[0, i], parameters[4, i]
        if amplitude > 0:
            value = parameters[3, i] + e * amplitude * math.sin(parameters[1, i] * t + parameters[2, i])
            out[i] = min(max(value, -limit), limit)
        else:
            out[i] = parameters[5, i]
