"""Gymnasium environments of the thesis' learned extraction task, over the libiiwa client.

``libiiwa/Extraction-v0`` (chapter 6) and ``libiiwa/HintedExtraction-v0`` (chapter 7): pull a cube
held 20 cm from the flange out of a slotted base that may face any way. The robot moves only through
LibIiwa, as the thesis' real-robot runs did: Cartesian impedance, the servo interface with LIN
motions, each step's target the current TCP position plus the action, an optional Lissajous force
overlay in the TCP plane across the slot, and a force stop. So the class that trains on the
in-process emulator is the class that runs on the daemon or a real cabinet; only the cell differs
(see iiwa_envs.cells).

MDP (iiwa_envs.task): observation ``[p_t − p_{t−15}, p_t − p_{t−1}, F]`` (m, m, N; the force the
environment exerts on the robot, in the base frame) plus the hint; action ``[Δx, Δy, Δz] ∈ [−1, 1]³``
in cm, base frame, at 15 Hz; reward ``‖p_t − p_0‖`` (the norm of the accumulated displacement), and
in the hinted task ``w_task·r_task + w_hint·r_hint``. ``terminated``: the cube is clear of the
slot, the force stop fired, or the motion failed (``info["stop"]`` says which); ``truncated``: the
step limit, which is Gymnasium's TimeLimit (15 steps as registered, as in the thesis' training;
``gymnasium.make(id, max_episode_steps=100)`` for its evaluation).

The force stop: KUKA attaches force conditions to standard motions only, never to a servo motion,
so the environment watches the flange force itself, ``monitor_rate`` times a second, and stops the
arm when any flange axis reaches ``force_limit`` (60 N per axis, the thesis' safety stop).
"""

from __future__ import annotations

import math
from typing import Optional

import gymnasium
import numpy as np
from gymnasium import spaces

from libiiwa import (
    CartesianPlane, CommandRejected, ControlInterface, ControlMode, Error, ExecutionType, LibIiwa, MotionType,
)
from libiiwa.transforms import abc_to_matrix

from .cells import RobotCell, SimulatedCell, TaskFrame
from .scenario import Scenario, Variability
from .task import ACTION_SCALE, WINDOW, Track, hint_reward, perturbed_hint

__all__ = ["ExtractionEnv", "HintedExtractionEnv"]

SCENARIO_OPTIONS = ("gap", "friction", "polar", "azimuth", "roll")
OBSERVED_FORCE = 5000.0   # N, the observation space's bound on each force component
# The servo's limits: the defaults (1 m/s², 1 m/s³) cannot follow 1 cm steps at 15 Hz, and the
# servo, not the contact, would set the pace; these let a free cube move a full step per step.
SERVO_VELOCITY, SERVO_ACCELERATION, SERVO_JERK = 1.0, 10.0, 1000.0   # m/s, m/s², m/s³


class ExtractionEnv(gymnasium.Env):
    """The extraction task (thesis chapter 6) on a simulated cell, or on a real one.

    Simulated (the default): an in-process emulator; every reset draws a scenario from
    ``variability`` (gap, friction, opening direction) or takes the parameters given in
    ``reset(options=...)``; an orientation the arm cannot reach is drawn again (up to
    ``max_resamples`` times), or raises ``iiwa_envs.Unreachable`` when the options fixed it.
    ``scene`` overrides the slotted base's geometry (cabinet_emulator.slotted_base.EXTRACTION_DEFAULTS);
    ``transport`` is how the client reaches the emulator ("inline", the default, or "tcp").

    Real: ``iiwa`` (a connected LibIiwa, to the daemon or a cabinet) and ``task_frame`` (the seated
    cube's TCP pose, a TaskFrame or x, y, z [m], A, B, C [rad] with ``travel`` [m], how far the cube
    moves until it is clear); randomisation is off and a reset returns the cube to its seat with
    safe motions (RobotCell).
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 15}
    hinted = False

    def __init__(self, *, iiwa: Optional[LibIiwa] = None, task_frame=None, travel: Optional[float] = None,
                 scene: Optional[dict] = None, variability: Optional[Variability] = None, tool: Optional[int] = 0,
                 stiffness: float = 3500.0, rotational_stiffness: float = 200.0, damping: float = 0.7,
                 force_limit: float = 60.0, overlay: bool = True, overlay_amplitude: float = 3.0,
                 overlay_frequency: float = 7.5, rate: float = 15.0, monitor_rate: float = 100.0,
                 window: int = WINDOW, sensor_filter: float = 0.01, robot: str = "iiwa14",
                 max_resamples: int = 100, transport: str = "inline", render_mode: Optional[str] = None) -> None:
        super().__init__()
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be one of {self.metadata['render_modes']} or None, got {render_mode!r}")
        for name, value, high in (("stiffness", stiffness, 5000.0), ("rotational_stiffness", rotational_stiffness, 300.0)):
            if not (math.isfinite(value) and 0 < value <= high):
                raise ValueError(f"{name} must be in (0, {high:g}] (the cabinet's range), got {value!r}")
        if not 0.1 <= damping <= 1.0:
            raise ValueError(f"damping must be a Lehr ratio in [0.1, 1], got {damping!r}")
        if not (math.isfinite(force_limit) and force_limit > 0):
            raise ValueError(f"force_limit must be > 0 N, got {force_limit!r}")
        if not (math.isfinite(overlay_amplitude) and overlay_amplitude >= 0 and 0 <= overlay_frequency <= 15):
            raise ValueError("the overlay needs an amplitude ≥ 0 N and a frequency in [0, 15] Hz")
        self.render_mode = render_mode
        self.stiffness, self.rotational_stiffness, self.damping = float(stiffness), float(rotational_stiffness), float(damping)
        self.force_limit = float(force_limit)
        self.overlay = bool(overlay) and overlay_amplitude > 0
        self.overlay_amplitude, self.overlay_frequency = float(overlay_amplitude), float(overlay_frequency)
        self.window = int(window)
        self.max_resamples = int(max_resamples)
        self.variability = variability if variability is not None else Variability()
        if iiwa is None:
            if task_frame is not None:
                raise ValueError("a task_frame describes a real cell: give the connected iiwa with it")
            self.cell = SimulatedCell(scene, robot=robot, sensor_filter=sensor_filter, rate=rate,
                                      monitor_rate=monitor_rate, transport=transport)
        else:
            if render_mode is not None:
                raise ValueError("rendering needs the simulated cell (no iiwa given)")
            if task_frame is None:
                raise ValueError("a real cell needs the task_frame: the seated cube's TCP pose")
            if not isinstance(task_frame, TaskFrame):
                if travel is None:
                    raise ValueError("give travel [m], how far the cube moves out of its seat until it is clear")
                task_frame = TaskFrame.from_pose(task_frame, travel)
            self.cell = RobotCell(iiwa, task_frame, tool=tool, rate=rate, monitor_rate=monitor_rate,
                                  force_limit=force_limit)
        self.iiwa = self.cell.iiwa
        # Bounds with a physical reason: TCP positions lie within the arm's reach (1.3 m with the
        # holder), so differences stay within ±3 m; the filtered force estimate within ±5 kN; the
        # hint is a unit vector.
        high = np.array([3.0] * 6 + [OBSERVED_FORCE] * 3 + ([1.0] * 3 if self.hinted else []), dtype=np.float32)
        self.observation_space = spaces.Box(-high, high, dtype=np.float32)
        self.action_space = spaces.Box(-1.0, 1.0, shape=(3,), dtype=np.float32)
        self.frame: Optional[TaskFrame] = None
        self.scenario: Optional[Scenario] = None
        self.hint: Optional[np.ndarray] = None
        self._track: Optional[Track] = None

    # -- episode ------------------------------------------------------------------------------

    def reset(self, *, seed: Optional[int] = None, options: Optional[dict] = None):
        super().reset(seed=seed)
        options = dict(options or {})
        known = SCENARIO_OPTIONS + (("hint",) if self.hinted else ())
        unknown = sorted(set(options) - set(known))
        if unknown:
            raise ValueError(f"unknown reset option(s) {unknown}; this environment takes {list(known)}")
        self.frame = self._track = None
        resampled = 0
        if self.cell.simulated:
            from cabinet_emulator.seating import Unreachable

            fixed = {k: float(options[k]) for k in SCENARIO_OPTIONS if k in options and options[k] is not None}
            orientation_fixed = "polar" in fixed and "azimuth" in fixed
            while True:
                self.scenario = self.variability.sample(self.np_random, **fixed)
                try:
                    self.frame = self.cell.prepare(self.scenario)
                    break
                except Unreachable:
                    if orientation_fixed or resampled >= self.max_resamples:
                        raise
                    resampled += 1
        else:
            extra = sorted(set(options) & set(SCENARIO_OPTIONS))
            if extra:
                raise ValueError(f"a real cell's set-up is what it is: {extra} cannot be chosen at reset")
            self.scenario = None
            self.frame = self.cell.prepare()
        self.hint = self._episode_hint(options.get("hint"))
        self._configure()
        self.cell.clock.begin()
        state = self.iiwa.state()
        self._error_at_start = state.last_error
        self._servo_started = False
        self._track = Track(state.tcp_position, self.window)
        info = self._info(state, np.zeros(3))
        info["resampled"] = resampled
        return self._observation(state), info

    def _configure(self) -> None:
        """The episode's control set-up, command by command through the client (each of these
        stops the arm, which stands in its seat)."""
        iiwa = self.iiwa
        if self.cell.tool is not None:
            iiwa.set_tool(self.cell.tool)
        iiwa.set_execution_type(ExecutionType.ASYNCHRONOUS)
        iiwa.set_control_interface(ControlInterface.SERVO)
        iiwa.set_motion_type(MotionType.LIN)
        iiwa.set_desired_cartesian_velocity(SERVO_VELOCITY)
        iiwa.set_desired_cartesian_acceleration(SERVO_ACCELERATION)
        iiwa.set_desired_cartesian_jerk(SERVO_JERK)
        if self.overlay:
            iiwa.overlay_lissajous_pattern(self._overlay_plane(), self.overlay_frequency, self.overlay_amplitude,
                                           self.stiffness)
        iiwa.set_cartesian_stiffness((self.stiffness,) * 3, (self.rotational_stiffness,) * 3)
        iiwa.set_cartesian_damping((self.damping,) * 3, (self.damping,) * 3)
        iiwa.set_control_mode(ControlMode.CARTESIAN_SINE_IMPEDANCE if self.overlay else ControlMode.CARTESIAN_IMPEDANCE)

    def _overlay_plane(self) -> CartesianPlane:
        """The TCP-frame plane across the slot (the thesis' plane perpendicular to the action, which
        runs along the slot): the one whose normal is the TCP axis closest to the slot's axis."""
        normal = int(np.argmax(np.abs(self.frame.rotation.T @ self.frame.opening_direction)))
        return (CartesianPlane.YZ, CartesianPlane.XZ, CartesianPlane.XY)[normal]

    def _episode_hint(self, given) -> Optional[np.ndarray]:
        if not self.hinted:
            return None
        if given is not None:
            hint = np.asarray(given, dtype=np.float64).reshape(-1)
            if hint.shape != (3,) or not np.isfinite(hint).all() or not np.linalg.norm(hint) > 0:
                raise ValueError(f"a hint is a non-zero 3-vector (base frame), got {np.asarray(given).tolist()}")
            return hint / np.linalg.norm(hint)
        if not self.cell.simulated:
            raise ValueError("on a real cell the hint comes from the operator: reset(options={'hint': [x, y, z]})")
        return perturbed_hint(self.frame.opening_direction, self.hint_angle, self.np_random)

    def step(self, action):
        if self._track is None:
            raise RuntimeError("call reset() before step(), and again after a reset failed")
        a = np.asarray(action, dtype=np.float64)
        if a.shape != (3,):
            raise ValueError(f"an action is 3 values [Δx, Δy, Δz] in cm, got shape {a.shape}")
        if not np.isfinite(a).all():
            raise ValueError(f"an action must be finite, got {a.tolist()}")
        clipped = np.clip(a, -1.0, 1.0)
        target = self._track.position + ACTION_SCALE * clipped
        refused = None
        try:
            self.iiwa.command_cartesian_pose(target, self.frame.orientation)
            self._servo_started = True
        except CommandRejected as refusal:
            refused = str(refusal)         # e.g. out of reach: the arm holds and the episode goes on
        peak = np.zeros(3)
        limit = self.force_limit

        def monitor(state) -> bool:
            force = np.abs(np.asarray(state.flange_force))
            np.maximum(peak, force, out=peak)
            return bool((force >= limit).any())

        state = self.cell.clock.wait_step(self.iiwa, monitor)
        force_stop = bool((peak >= limit).any())
        if force_stop:
            self.iiwa.command_stop()
        self._track.append(state.tcp_position)
        failure = self._motion_failure(state, force_stop)
        info = self._info(state, peak)
        info.update(force_stop=force_stop, motion_error=failure, action_clipped=bool((clipped != a).any()),
                    target_refused=refused)
        info["stop"] = "extracted" if info["extracted"] else "force" if force_stop else "motion_error" if failure else None
        terminated = info["stop"] is not None
        return self._observation(state), self._reward(clipped), terminated, False, info

    def _motion_failure(self, state, force_stop: bool) -> Optional[str]:
        """A motion error the cabinet reported during the step (a safety stop, a failed servo)."""
        if state.last_error != self._error_at_start and state.last_error != Error.NO_ERROR:
            error = state.last_error
            self._error_at_start = error
            return getattr(error, "name", str(error))
        if self._servo_started and not force_stop and not state.has_active_motion:
            return "the servo motion ended"
        return None

    def _reward(self, action) -> float:
        return self._track.task_reward

    def _observation(self, state) -> np.ndarray:
        force = abc_to_matrix(np.asarray(state.tcp_orientation)) @ np.asarray(state.flange_force)
        parts = [self._track.observation(force)]
        if self.hinted:
            parts.append(self.hint)
        return np.concatenate(parts).astype(np.float32)

    def _info(self, state, peak) -> dict:
        along, off_axis = self.frame.locate(state.tcp_position)
        info = {"progress": along / self.frame.travel, "extracted": along >= self.frame.travel,
                "off_axis_m": off_axis, "peak_force": peak.astype(float).tolist(), "force_stop": False}
        info.update(self.scenario.as_dict() if self.scenario is not None
                    else dict.fromkeys(("gap", "friction", "polar", "azimuth", "roll")))
        if self.cell.simulated and self.cell.seat is not None:
            info["roll"] = self.cell.seat.roll
        if self.hinted:
            info["hint"] = self.hint.tolist()
        return info

    # -- the rest of the Env API ----------------------------------------------------------------

    def render(self):
        if self.render_mode == "rgb_array":
            return self.cell.render()
        return None

    def close(self) -> None:
        cell, self.cell = getattr(self, "cell", None), None
        if cell is None:
            return
        if not cell.simulated:
            try:
                cell.iiwa.command_stop()       # the link is the user's: leave it open, the arm still
            except Exception:
                pass
        cell.close()


class HintedExtractionEnv(ExtractionEnv):
    """The extraction task with an operator's hint (thesis chapter 7): the observation carries a
    unit vector along the way out (in simulation: the true direction with each spherical angle
    moved by up to ``hint_angle`` degrees and a random sense), and the reward adds
    ``w_hint · clip(‖a‖, 0, 1) · exp(−5 ρ)``, ``ρ = ½‖ĥ − â‖``, to ``w_task · r_task``."""

    hinted = True

    def __init__(self, *, hint_angle: float = 15.0, task_weight: float = 1.0, hint_weight: float = 0.1,
                 **options) -> None:
        if not (math.isfinite(hint_angle) and 0 <= hint_angle <= 180):
            raise ValueError(f"hint_angle must be in [0, 180]°, got {hint_angle!r}")
        for name, value in (("task_weight", task_weight), ("hint_weight", hint_weight)):
            if not math.isfinite(value):
                raise ValueError(f"{name} must be finite, got {value!r}")
        self.hint_angle, self.task_weight, self.hint_weight = float(hint_angle), float(task_weight), float(hint_weight)
        super().__init__(**options)

    def _reward(self, action) -> float:
        return self.task_weight * self._track.task_reward + self.hint_weight * hint_reward(action, self.hint)
