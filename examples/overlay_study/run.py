"""One run of the study: an in-process emulator, driven through LibIiwa as a user's script would.

The task (overlay-study.md): pull the flange-held peg 30 cm along +Y out of the 0.25 mm slot. Every
1/15 s the script reads the state and commands the TCP to the current TCP position plus
[U(−1, 1) cm, +1 cm, U(−1, 1) cm] (base frame), keeping the start orientation, until the TCP has
travelled 30 cm along Y (done) or ``max_time`` simulated seconds have passed (jammed).

How the script drives the robot, and why:
* Tool 0 is the peg (TCP at its centre), so the commanded and measured poses are the peg's.
* Servo interface with LIN motion type: one Cartesian servo motion that every new target re-aims
  without stopping. In the standard interface each 15 Hz command would be a new motion, and the
  overlay pattern restarts with every motion (protocol.md §4.5): a 2.5 Hz sine would never get past
  a sixth of its period. A servo motion is one motion, so the pattern runs on across targets, as an
  overlay on a continuous extraction must.
* Servo limits: the default Cartesian acceleration and jerk (1 m/s², 1 m/s³) cannot follow 1 cm
  steps at 15 Hz; the servo, not the contact, would then set the pace (≈ 16 s for 30 cm even in a
  frictionless slot). 10 m/s² and 1000 m/s³ let the frictionless task finish in ≈ 2.1 s, the
  nominal 30 steps × 1/15 s, so the time a run takes beyond that is the contact's doing.
* Cartesian impedance 3500 N/m on X, Y, Z (the thesis); rotational 200 Nm/rad, the API's and the
  controller's default, since the thesis states only one stiffness value.
* "Damping 250": KUKA's damping is a Lehr ratio in [0.1, 1], so 250 cannot be one. Read as a
  viscous coefficient of 250 N·s/m, it is a Lehr ratio ζ = D / (2·√(K·Λ)) with Λ the arm's
  operational-space inertia at the TCP: at the start pose that is ζ ≈ 0.60 / 0.84 / 0.78 on X / Y /
  Z, valid values close to the 0.7 default, so the reading is consistent. They are computed from
  the arm's model (as a user would from the published one) and sent with 222; rotational 0.7.
* Mode 44 with the overlay factory (240–243), then stiffness (221) and damping (222), since a
  factory starts from a fresh parameter set; mode 43 for the baseline.
* Spiral total time 10 s: the envelope rises over the first half and falls over the second, so
  the amplitude peaks at 5 s, within the 2 s (free) to 20 s (jam bound) range a run can take, and
  is at least half the nominal amplitude from 2.5 s to 7.5 s. It does not follow --max-time, so
  the bound does not change the treatment.

Metrics come from the 15 Hz state samples, one per step, read right after the step's 1/15 s: the
magnitude of the flange force estimate (state slots 28–30), as the thesis' script saw it.
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import json
import math
import time
from dataclasses import dataclass
from typing import Optional

import numpy as np

from .contact import jsonable, resolve
from .parameters import RunSpec, rng_for
from .variability import PRESETS, draw, run_index

__all__ = ["Setup", "run_one", "damping_ratios"]

PLANES = {"XY": 0, "XZ": 1, "YZ": 2}
AXES = {"X": 0, "Y": 1, "Z": 2}
TIMESTEP = 1e-3          # s, the emulator's control tick
EXCHANGE_TIMEOUT = 120.0  # wall s per exchange: only there so a bug fails instead of hanging


@dataclass(frozen=True)
class Setup:
    """Everything besides the RunSpec that decides a run's numbers (all of it is fingerprinted)."""

    contact: str = "rigid"                 # a name of contact.CONTACT_MODELS
    sensor_filter: float = 0.0             # s, first-order filter on the force estimate (0: raw)
    max_time: float = 20.0                 # s simulated; a run still short of the distance is jammed
    distance: float = 0.30                 # m along +Y
    step: float = 0.01                     # m along Y per command
    noise: float = 0.01                    # m, half-width of the uniform X/Z noise per command
    rate: float = 15.0                     # Hz, commands and samples
    force_threshold: float = 30.0          # N
    stiffness: float = 3500.0              # N/m, X, Y, Z
    rotational_stiffness: float = 200.0    # Nm/rad, A, B, C
    damping_coefficient: Optional[float] = 250.0  # N·s/m, the thesis' "damping 250", converted to Lehr
                                                  # ratios; None: translational_damping instead
    translational_damping: float = 0.7     # Lehr ratio, only without a damping coefficient
    rotational_damping: float = 0.7        # Lehr ratio
    cartesian_velocity: float = 1.0        # m/s (default)
    cartesian_acceleration: float = 10.0   # m/s²
    cartesian_jerk: float = 1000.0         # m/s³
    spiral_total_time: float = 10.0        # s
    variability: str = "none"              # a name of variability.PRESETS: run-to-run draws (unpaired runs)

    def __post_init__(self):
        if self.variability not in PRESETS:
            raise ValueError(f"unknown variability preset {self.variability!r}; known: {', '.join(PRESETS)}")

    def fingerprint(self) -> dict:
        scene, emulator, effective = resolve(self.contact, self.sensor_filter)
        return {"setup": dataclasses.asdict(self), "scene": effective, "emulator": emulator,
                "damping_ratios": list(self.translational_damping_ratios),
                "variability": PRESETS[self.variability].as_dict()}

    @property
    def translational_damping_ratios(self) -> tuple:
        if self.damping_coefficient is None:
            return (self.translational_damping,) * 3
        return damping_ratios(self.contact, self.stiffness, self.damping_coefficient)

    @functools.cached_property
    def id(self) -> str:
        """A short hash of the fingerprint: records of different setups never mix in one file."""
        text = json.dumps(self.fingerprint(), sort_keys=True)
        return hashlib.sha1(text.encode()).hexdigest()[:12]


@functools.lru_cache(maxsize=None)
def damping_ratios(contact: str, stiffness: float, coefficient: float) -> tuple:
    """Translational Lehr ratios that make the controller's damping 2·ζ·√(K·Λ) equal ``coefficient``
    [N·s/m] at the start pose, clamped to KUKA's [0.1, 1] and rounded to 3 decimals."""
    from cabinet_emulator.model import HOME, RobotModel
    from cabinet_emulator.scenes import peg_tool

    scene, _, _ = resolve(contact)
    model = RobotModel("iiwa14")
    model.set_tool(peg_tool(**scene))
    jacobian, mass = model.jacobian(HOME), model.mass_matrix(HOME)
    inertia = np.linalg.inv(jacobian @ np.linalg.solve(mass, jacobian.T))   # base frame
    _, rotation = model.tcp_pose(HOME)
    inertia_tcp = np.diagonal(rotation.T @ inertia[:3, :3] @ rotation)        # TCP-frame X, Y, Z
    ratios = coefficient / (2.0 * np.sqrt(stiffness * inertia_tcp))
    return tuple(round(float(r), 3) for r in np.clip(ratios, 0.1, 1.0))


def _configure(iiwa, spec: RunSpec, setup: Setup) -> None:
    from libiiwa import ControlInterface, ControlMode, MotionType

    s = setup
    iiwa.set_tool(0)
    iiwa.set_control_interface(ControlInterface.SERVO)
    iiwa.set_motion_type(MotionType.LIN)
    iiwa.set_desired_cartesian_velocity(s.cartesian_velocity)
    iiwa.set_desired_cartesian_acceleration(s.cartesian_acceleration)
    iiwa.set_desired_cartesian_jerk(s.cartesian_jerk)
    if spec.pattern == "sine":
        iiwa.overlay_sine_pattern(AXES[spec.place], spec.frequency, spec.amplitude, s.stiffness)
    elif spec.pattern == "lissajous":
        iiwa.overlay_lissajous_pattern(PLANES[spec.place], spec.frequency, spec.amplitude, s.stiffness)
    elif spec.pattern == "spiral":
        iiwa.overlay_spiral_pattern(PLANES[spec.place], spec.frequency, spec.amplitude, s.stiffness,
                                    s.spiral_total_time)
    elif not spec.is_baseline:
        raise ValueError(f"unknown overlay pattern {spec.pattern!r}")
    iiwa.set_cartesian_stiffness((s.stiffness,) * 3, (s.rotational_stiffness,) * 3)
    iiwa.set_cartesian_damping(s.translational_damping_ratios, (s.rotational_damping,) * 3)
    iiwa.set_control_mode(ControlMode.CARTESIAN_IMPEDANCE if spec.is_baseline
                          else ControlMode.CARTESIAN_SINE_IMPEDANCE)


def _schedule(rate: float, steps: int):
    """Ticks to advance per step, so that step k ends at round(k / rate / dt) ticks: exactly the
    rate on average (1/15 s is 66.67 ticks: 67, 67, 66, ...), never drifting."""
    ends = [int(round(k / rate / TIMESTEP)) for k in range(steps + 1)]
    return [b - a for a, b in zip(ends, ends[1:])]


def run_one(spec: RunSpec, setup: Setup = Setup()) -> dict:
    """Run ``spec`` under ``setup`` and return its record (JSON-ready; wall time kept apart)."""
    from cabinet_emulator.emulator import Emulator
    from cabinet_emulator.scenes import peg_tool
    from libiiwa import CommandRejected, Error

    wall_start = time.perf_counter()
    scene, emulator_options, effective = resolve(setup.contact, setup.sensor_filter)
    preset = PRESETS[setup.variability]
    varied = draw(preset, run_index(spec) if not preset.is_none else 0, effective)
    rng = rng_for(spec.seed)
    forces, y_travel = [], []
    failed: Optional[str] = None
    ticks = 0
    # The tool is the nominal peg: how the part really sits (varied.scene) is unknown to the controller.
    with Emulator(scene="slot", clock="manual", tools=[("peg", peg_tool(**scene))],
                  scene_options={**scene, **varied.scene}, **emulator_options) as emulator:
        iiwa = emulator.client(timeout=EXCHANGE_TIMEOUT)
        _configure(iiwa, spec, setup)
        state = iiwa.state()
        start, orientation = np.array(state.tcp_position), np.array(state.tcp_orientation)
        for step_ticks in _schedule(setup.rate, int(math.ceil(setup.max_time * setup.rate - 1e-9))):
            dx, dz = rng.uniform(-setup.noise, setup.noise, size=2)
            target = np.asarray(state.tcp_position) + [dx, setup.step, dz]
            try:
                iiwa.command_cartesian_pose(target, orientation)
            except CommandRejected as refusal:
                failed = f"target refused: {refusal}"
                break
            ticks += emulator.advance(step_ticks * TIMESTEP)
            state = iiwa.state()
            forces.append(varied.sample_force(state.flange_force))
            y_travel.append(float(state.tcp_position[1] - start[1]))
            if state.last_error != Error.NO_ERROR:
                failed = f"motion failed: {state.last_error.name if hasattr(state.last_error, 'name') else state.last_error}"
                break
            if y_travel[-1] >= setup.distance:
                break
    metrics = _metrics(forces, y_travel, ticks * TIMESTEP, setup, failed)
    record = {"key": spec.key, "setup": setup.id, "spec": spec.as_dict(), "metrics": metrics,
              "wall_s": round(time.perf_counter() - wall_start, 3)}
    if not preset.is_none:
        record["draw"] = {**jsonable(varied.scene), "force_bias": varied.force_bias.tolist()}
    return record


def _metrics(forces, y_travel, sim_time: float, setup: Setup, failed: Optional[str]) -> dict:
    forces = np.array(forces)
    above = forces[forces > setup.force_threshold]
    done = bool(y_travel) and y_travel[-1] >= setup.distance and failed is None
    if done:
        # The crossing of the distance, interpolated between the last two samples (finer than
        # the 1/15 s step; a run that needs n steps takes between (n−1)/15 and n/15 s).
        period = 1.0 / setup.rate
        before = y_travel[-2] if len(y_travel) > 1 else 0.0
        fraction = (setup.distance - before) / (y_travel[-1] - before)
        completion = (len(y_travel) - 1) * period + fraction * period
    else:
        completion = sim_time
    return {
        "done": done,
        "jammed": not done and failed is None,
        "failed": failed,
        "steps": len(forces),
        "time_s": float(completion),
        "sim_s": float(sim_time),
        "travel_m": float(y_travel[-1]) if y_travel else 0.0,
        "samples": int(forces.size),
        "above": int(above.size),
        "mean_above": float(above.mean()) if above.size else None,
        "std_above": float(above.std()) if above.size else None,
        "sum_above": float(above.sum()),
        "sumsq_above": float(np.square(above).sum()),
        "max_force": float(forces.max()) if forces.size else None,
        "mean_force": float(forces.mean()) if forces.size else None,
    }
