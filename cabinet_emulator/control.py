"""Torque laws of the emulated cabinet: each turns a reference and the measured state into joint torques.

A controller is a small object with ``torque(reference, q, qd) -> τ`` and ``reset(q)``; the arm calls
it once per control tick, so new laws (joint impedance, Cartesian impedance, overlays) slot in beside
the position controller without touching the arm.
"""

from __future__ import annotations

import numpy as np

__all__ = ["PositionController"]


class PositionController:
    """Stiff joint-space tracking, as KUKA's position controller behaves: computed torque.

    τ = RNEA(q, q̇, q̈_ref + Kp·e + Kd·ė) with Kp = ω², Kd = 2ω (critically damped error dynamics).
    Pinocchio is the controller's own model of the arm, as the real cabinet has one; the plant is
    MuJoCo, so model and plant agree but are separate code paths.
    """

    def __init__(self, model, bandwidth: float = 200.0) -> None:
        # ω·dt must stay well below ~0.8 at 1 ms for the discrete loop to be stable; 200 rad/s
        # tracks a PTP to ~1e-4 rad with a wide margin.
        self.model = model
        self.kp = bandwidth * bandwidth
        self.kd = 2.0 * bandwidth

    def reset(self, q) -> None:
        pass

    def torque(self, reference, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        error = reference.q - q
        error_rate = reference.qd - qd
        return self.model.rnea(q, qd, reference.qdd + self.kp * error + self.kd * error_rate)
