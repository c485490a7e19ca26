"""The impedance and overlay parameter commands (221–243): validate, then store.

As in the original application there are two Cartesian parameter sets: the plain Cartesian
impedance controller's and the sine (overlay) controller's. 221, 222 and 224–226 write both, 223
only the plain one, 229–239 only the sine one, and a factory (240–243) replaces the sine set with a
fresh one. Unlike the original, a value out of range refuses the whole command (−11) and keeps the
old values, instead of being skipped or replaced by a stand-in.
"""

from __future__ import annotations

import math
from typing import Callable, Dict

import numpy as np

from libiiwa.protocol import CartesianDOF, CartesianPlane, Command

from .refusals import check_finite, check_index, check_range
from .settings import OverlaySettings, Settings

__all__ = ["parameter_handlers", "PLANE_AXES"]

#: DOF indices (X=0 … C=5) of each plane's first and second axis.
PLANE_AXES = {CartesianPlane.XY: (0, 1), CartesianPlane.XZ: (0, 2), CartesianPlane.YZ: (1, 2)}

# Lissajous: the second axis at 0.4 × the frequency and 90° ahead; spiral: the same 90°.
LISSAJOUS_FREQUENCY_RATIO = 0.4
SECOND_AXIS_PHASE = 90.0  # degrees


def _six(args, what: str, low: float = -math.inf, high: float = math.inf) -> np.ndarray:
    values = np.array(args[:6])
    return check_range(values, what, low, high) if math.isfinite(low) else check_finite(values, what)


def _dof_stiffness(dof: int, stiffness: float) -> float:
    high = 5000.0 if dof <= CartesianDOF.Z else 300.0
    return float(check_range(stiffness, "stiffness", 0.0, high)[0])


def parameter_handlers(settings: Callable[[], Settings]) -> Dict[int, Callable]:
    """Handlers for 221–243, bound to the cabinet's current settings (``settings()``)."""

    def both(apply):
        s = settings()
        apply(s.cartesian_impedance)
        apply(s.overlay)

    def stiffness(args):
        values = np.concatenate([check_range(args[:3], "translational stiffness", 0.0, 5000.0),
                                 check_range(args[3:6], "rotational stiffness", 0.0, 300.0)])
        null_space = float(check_range(args[6], "null-space stiffness", 0.0)[0])
        both(lambda p: (setattr(p, "stiffness", values.copy()), setattr(p, "null_space_stiffness", null_space)))

    def damping(args):
        values = check_range(args[:6], "damping", 0.1, 1.0)
        null_space = float(check_range(args[6], "null-space damping", 0.3, 1.0)[0])
        both(lambda p: (setattr(p, "damping", values.copy()), setattr(p, "null_space_damping", null_space)))

    def additional_force(args):
        settings().cartesian_impedance.additional_control_force = _six(args, "additional control force")

    def max_control_force(args):
        values = _six(args, "maximum control force", 0.0)
        stop = bool(args[6] > 0)
        both(lambda p: (setattr(p, "max_control_force", values.copy()), setattr(p, "stop_on_max_control_force", stop)))

    def per_dof_both(name, what):
        def handler(args):
            values = _six(args, what, 0.0)
            both(lambda p: setattr(p, name, values.copy()))
        return handler

    def per_dof_overlay(name, what, low=-math.inf, high=math.inf):
        def handler(args):
            setattr(settings().overlay, name, _six(args, what, low, high))
        return handler

    def overlay_time(name):
        def handler(args):
            setattr(settings().overlay, name, float(check_range(args[0], name.replace("_", " "), 0.0)[0]))
        return handler

    def stay_active(args):
        settings().overlay.stay_active_until_pattern_finished = bool(check_finite(args[0], "flag")[0] > 0)

    def joint_stiffness(args):
        settings().joint_stiffness = check_range(args[:7], "joint stiffness", 0.0)

    def joint_damping(args):
        settings().joint_damping = check_range(args[:7], "joint damping", 0.0, 1.0)

    def fresh(pattern: str) -> OverlaySettings:
        # A factory starts from the class defaults; the new set replaces the old one only once the
        # whole command validated.
        return OverlaySettings(pattern=pattern)

    def frequency_amplitude(args):
        return (float(check_range(args[1], "frequency", 0.0, 15.0)[0]),
                float(check_range(args[2], "amplitude", 0.0)[0]))

    def desired_force(args):
        dof = check_index(args[0], 6, "Cartesian DOF")
        force = float(check_finite(args[1], "force")[0])
        overlay = fresh("force")
        overlay.stiffness[dof] = _dof_stiffness(dof, args[2])
        overlay.bias[dof] = force
        settings().overlay = overlay

    def sine_pattern(args):
        dof = check_index(args[0], 6, "Cartesian DOF")
        frequency, amplitude = frequency_amplitude(args)
        overlay = fresh("sine")
        overlay.stiffness[dof] = _dof_stiffness(dof, args[3])
        overlay.frequency[dof], overlay.amplitude[dof] = frequency, amplitude
        settings().overlay = overlay

    def plane_pattern(pattern: str, frequency_ratio: float, args) -> OverlaySettings:
        first, second = PLANE_AXES[CartesianPlane(check_index(args[0], 3, "Cartesian plane"))]
        frequency, amplitude = frequency_amplitude(args)
        k = float(check_range(args[3], "stiffness", 0.0, 5000.0)[0])
        overlay = fresh(pattern)
        overlay.stiffness[[first, second]] = k
        overlay.amplitude[[first, second]] = amplitude
        overlay.frequency[first], overlay.frequency[second] = frequency, frequency * frequency_ratio
        overlay.phase[second] = SECOND_AXIS_PHASE
        return overlay

    def lissajous(args):
        settings().overlay = plane_pattern("lissajous", LISSAJOUS_FREQUENCY_RATIO, args)

    def spiral(args):
        overlay = plane_pattern("spiral", 1.0, args)
        total = float(check_range(args[4], "total time", 0.0, low_open=True)[0])
        # The amplitude rises over the first half of the total time and falls over the second.
        overlay.total_time, overlay.rise_time, overlay.hold_time, overlay.fall_time = total, total / 2, 0.0, total / 2
        settings().overlay = overlay

    c = Command
    return {
        c.SET_CARTESIAN_STIFFNESS: stiffness,
        c.SET_CARTESIAN_DAMPING: damping,
        c.SET_CARTESIAN_ADDITIONAL_CONTROL_FORCE: additional_force,
        c.SET_CARTESIAN_MAX_CONTROL_FORCE: max_control_force,
        c.SET_CARTESIAN_MAX_CARTESIAN_VELOCITY: per_dof_both("max_cartesian_velocity", "maximum Cartesian velocity"),
        c.SET_CARTESIAN_MAX_PATH_DEVIATION: per_dof_both("max_path_deviation", "maximum path deviation"),
        c.SET_JOINT_STIFFNESS: joint_stiffness,
        c.SET_JOINT_DAMPING: joint_damping,
        c.SET_CARTESIAN_AMPLITUDE: per_dof_overlay("amplitude", "amplitude", 0.0),
        c.SET_CARTESIAN_FREQUENCY: per_dof_overlay("frequency", "frequency", 0.0, 15.0),
        c.SET_CARTESIAN_PHASE: per_dof_overlay("phase", "phase", 0.0),
        c.SET_CARTESIAN_BIAS: per_dof_overlay("bias", "bias"),
        c.SET_CARTESIAN_FORCE_LIMIT: per_dof_overlay("force_limit", "force limit", 0.0),
        c.SET_CARTESIAN_POSITION_LIMIT: per_dof_overlay("position_limit", "position limit", 0.0),
        c.SET_CARTESIAN_TOTAL_TIME: overlay_time("total_time"),
        c.SET_CARTESIAN_RISE_TIME: overlay_time("rise_time"),
        c.SET_CARTESIAN_HOLD_TIME: overlay_time("hold_time"),
        c.SET_CARTESIAN_FALL_TIME: overlay_time("fall_time"),
        c.SET_CARTESIAN_STAY_ACTIVE_UNTIL_PATTERN_FINISHED: stay_active,
        c.OVERLAY_DESIRED_FORCE: desired_force,
        c.OVERLAY_SINE_PATTERN: sine_pattern,
        c.OVERLAY_LISSAJOUS_PATTERN: lissajous,
        c.OVERLAY_SPIRAL_PATTERN: spiral,
    }
