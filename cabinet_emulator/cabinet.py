"""The Sunrise application's state machine: settings, validation, error codes, command dispatch and
the state frame. No sockets here: ``handle(command) -> state`` takes and returns the 8 and 38 values.

Where the original application crashes, hangs or silently mangles a value, this one refuses the
command (status 0 and an error code) and keeps serving; protocol.md lists every such deviation.
"""

from __future__ import annotations

import logging
import math
import threading
import time
from typing import Callable, Dict, Optional, Sequence

import numpy as np

from libiiwa.protocol import (
    STATE_LENGTH, Command, CommunicationMode, ControlInterface, ControlMode, Error, ExecutionType,
    MotionType, StateIndex, command_frame, snap_to_limits,
)
from libiiwa.transforms import abc_to_matrix, matrix_to_abc

from .arm import Arm
from .clock import make_clock
from .conditions import Conditions
from .control import CartesianImpedanceController, JointImpedanceController, PositionController
from .model import HOME as DEFAULT_HOME, RobotModel
from .overlays import ForcePattern
from .parameters import parameter_handlers
from .motion import CartesianLimits, JointLimits, MotionError, lin_rel_goal
from .settings import Settings
from .refusals import Refused, check_finite, check_index, check_range, round_half_up
from .world import World

__all__ = ["Cabinet", "Refused", "DEFAULT_HOME"]

log = logging.getLogger("cabinet_emulator.cabinet")

# Commands that stop and reset any running motion before anything else, valid or not (as the original).
STOPPING = frozenset({Command.STOP, Command.SET_FORCE_CONDITION, Command.SET_JOINT_TORQUE_CONDITION,
                      Command.SET_COMMUNICATION_MODE, Command.SET_CONTROL_INTERFACE,
                      Command.SET_MOTION_TYPE, Command.SET_CONTROL_MODE, Command.SET_EXECUTION_TYPE,
                      Command.SET_TOOL})

# A synchronous motion that has not ended this long after its planned duration counts as failed.
SYNC_MARGIN = 30.0  # s of simulated time

# Stiffness and damping reach a running servo motion live in the Cartesian modes (as the original
# pushes them to its SmartServo runtime); every other parameter waits for the next motion.
LIVE_PARAMETERS = frozenset({Command.SET_CARTESIAN_STIFFNESS, Command.SET_CARTESIAN_DAMPING})
CARTESIAN_MODES = frozenset({ControlMode.CARTESIAN_IMPEDANCE, ControlMode.CARTESIAN_SINE_IMPEDANCE})


class Cabinet:
    """The emulated cabinet application on a simulated arm.

    ``clock`` is "realtime", "fast" or "manual" (then ``advance(seconds)`` moves time on).
    ``tools`` maps the tool list of the real application: a sequence of (name, 4×4 flange→TCP
    transform in metres); 400 with index i attaches tools[i]. ``sensor_filter`` is the time
    constant [s] of a first-order low-pass on the external torque estimate (0: raw, every tick).
    """

    def __init__(self, robot: str = "iiwa14", scene: str = "table", clock: str = "manual",
                 timestep: float = 1e-3, tools: Sequence = (), home: Optional[Sequence[float]] = None,
                 scene_options: Optional[dict] = None, sensor_filter: float = 0.0) -> None:
        self.lock = threading.RLock()
        self.model = RobotModel(robot)
        self.world = World(self.model, scene=scene, timestep=timestep, sensor_filter=sensor_filter,
                           **(scene_options or {}))
        self.home = np.array(DEFAULT_HOME if home is None else home, dtype=np.float64)
        self.world.reset(self.home)
        self.arm = Arm(self.model, self.world)
        self.arm.on_motion_error = self._motion_failed
        self.arm.on_motion_start = self._restart_controller
        self.arm.on_motion_end = self._motion_ended
        self.conditions = Conditions()
        self.arm.monitors.append(self.conditions)
        self.tools = [(str(name), np.asarray(transform, dtype=np.float64)) for name, transform in tools]
        self.settings = Settings()
        self.clock = make_clock(clock, self.arm.tick, timestep, self.lock, self.arm.run_ticks)
        self._handlers: Dict[int, Callable[[np.ndarray], Optional[float]]] = self._dispatch_table()
        self.last_refusal = ""
        self._owed: Optional[float] = None   # a synchronous motion's reply waits: its time limit [s]
        self._measured = np.zeros(STATE_LENGTH)
        self._measured_key = None
        # The motion limits last made, with the settings they were made from (_joint_limits).
        self._joint_limits_made: tuple = (None, None)
        self._cartesian_limits_made: tuple = (None, None)

    # -- life cycle -----------------------------------------------------------------------------

    def start(self) -> None:
        """Simulated time starts now (it moves when whoever serves the cabinet calls keep_time())."""
        if self.clock.name == "realtime":
            # Real time leaves the server idle most of each tick: the state is computed after the
            # ticks, so that a poll only copies it instead of waiting for the computation.
            self.clock.after_ticks = self._measurements
        self.clock.start()

    def close(self) -> None:
        pass

    def advance(self, seconds: float) -> int:
        """Manual clock only: simulate ``seconds`` more."""
        if not hasattr(self.clock, "advance"):
            raise RuntimeError(f"advance() needs the manual clock, this cabinet runs the {self.clock.name} clock")
        return self.clock.advance(seconds)

    def new_session(self) -> None:
        """A new peer: the application starts afresh (defaults, no conditions, no tool, no motion);
        the arm stays where it is."""
        with self.lock:
            self._owed = None
            self.arm.stop()
            self.arm.broken = False
            self.settings = Settings()
            self.conditions.reset()
            self.model.set_tool(None)
            self._apply_control_mode()

    def place_arm(self, q) -> None:
        """Put the arm at rest at q, simulated time back at 0, and start the session afresh: how a
        simulation host resets between episodes (a real arm gets anywhere only by motions).
        Episodes that start alike then run alike, to the last digit, whatever ran before."""
        q = np.array(q, dtype=np.float64).reshape(-1)
        if q.shape != (7,) or not np.isfinite(q).all():
            raise ValueError(f"q must be 7 finite joint positions (rad), got {q.tolist()}")
        if not self.model.within_limits(q):
            raise ValueError(f"q {np.round(q, 4).tolist()} is outside the joint limits")
        with self.lock:
            self.arm.place(q)
            self._measured_key = None      # time restarts: the cached state of t = 0 is stale
            self.new_session()

    def warm_up(self, ticks: int = 3) -> None:
        """Run each kind of motion (PTP, LIN, joint and Cartesian servo) under each control mode
        for a few ticks, then put the arm back where it stood (``place_arm``: time 0, a fresh
        session). The first tick of a kind loads its compiled code from numba's cache (5-25 ms)
        and a first Cartesian motion its planning code: a daemon pays that before it serves, not
        in a client's first servo cycle (the 1 kHz stream's first cycles were 26 ms late).
        Not while a clock runs or a peer is served."""
        home = self.world.q.copy()
        frame, c = command_frame, Command
        with self.lock:
            tcp = self.handle(frame(c.EMPTY))[StateIndex.CARTESIAN_POSITION.start:StateIndex.CARTESIAN_ORIENTATION.stop]
            for interface in (ControlInterface.STANDARD, ControlInterface.SERVO):
                for mode in (ControlMode.POSITION, ControlMode.JOINT_IMPEDANCE, ControlMode.CARTESIAN_IMPEDANCE,
                             ControlMode.CARTESIAN_SINE_IMPEDANCE):
                    self.handle(frame(c.SET_CONTROL_INTERFACE, interface))
                    self.handle(frame(c.SET_CONTROL_MODE, mode))
                    for step in (1, 2):
                        self.handle(frame(c.SET_MOTION_TYPE, MotionType.PTP))
                        self.handle(frame(c.JOINT_POSITION, *(home + 0.002 * step)))
                        self._warm_ticks(ticks)
                        self.handle(frame(c.SET_MOTION_TYPE, MotionType.LIN))
                        self.handle(frame(c.CARTESIAN_POSE, tcp[0] + step, *tcp[1:]))
                        self._warm_ticks(ticks)
        self.place_arm(home)

    def _warm_ticks(self, count: int) -> None:
        for _ in range(count):
            self.arm.tick()
        self.arm.run_ticks(count)     # the compiled loops, where the motion allows them

    def peer_lost(self) -> None:
        """The peer vanished: stop the arm, as the real application ends (and brakes) then; a
        synchronous motion it was waiting for has failed."""
        with self.lock:
            if self._owed is not None:
                self._synchronous_failed("synchronous motion did not end (peer gone or motion stuck)")
            self.arm.stop()

    # -- time -----------------------------------------------------------------------------------

    def keep_time(self) -> Optional[float]:
        """Run the control ticks that are due now (the clock decides which); returns how long [s]
        the caller may wait before calling again, None for "until a command or advance()"."""
        return self.clock.run(None if self._owed is None else self._motion_over)

    def _motion_over(self) -> bool:
        limit = self._owed      # None: the reply went out meanwhile (another thread keeps time too)
        return limit is None or not self.arm.motion_active or self.world.time > limit

    # -- the protocol ---------------------------------------------------------------------------

    def handle(self, command: np.ndarray) -> np.ndarray:
        """Process one 8-value command and return the 38-value state after it.

        A synchronous motion answers when it has ended: on the manual clock it simulates itself to
        its end in this call; on the others this call keeps time until then."""
        reply = self.begin(command)
        while reply is None:
            wait = self.keep_time()
            reply = self.owed_reply()
            if reply is None and wait:
                time.sleep(wait)
        return reply

    def begin(self, command: np.ndarray) -> Optional[np.ndarray]:
        """Process one command for a server that keeps time itself: the state frame that answers
        it, or None when the answer waits for a synchronous motion (then owed_reply() gives it,
        once keep_time() has run the motion to its end)."""
        command = np.asarray(command, dtype=np.float64)
        with self.lock:
            status, wait = self._process(command)
            if wait is None:
                return self.state_frame(status)
            self._owed = self.world.time + wait + SYNC_MARGIN
            return None

    def owed_reply(self) -> Optional[np.ndarray]:
        """The state frame a synchronous motion owes, once it has ended (or overrun its time
        limit, which stops it); None while it runs or when nothing is owed."""
        if self._owed is None:
            return None
        with self.lock:
            if not self._motion_over():
                return None
            self._owed = None
            if self.arm.motion_active:
                self._synchronous_failed("synchronous motion did not end in time")
                return self.state_frame(False)
            if not self.arm.failed:
                return self.state_frame(True)   # completed, or broken by a stop condition (KUKA returns normally then)
            self.settings.last_error = Error.SYNCHRONOUS_MOTION_ERROR
            return self.state_frame(False)

    def _synchronous_failed(self, reason: str) -> None:
        self._owed = None
        self.arm.stop()
        self.settings.last_error = Error.SYNCHRONOUS_MOTION_ERROR
        self.last_refusal = reason

    def _process(self, command: np.ndarray):
        code = command[0]
        if math.isnan(code) or code == 0:
            return False, None            # a poll (or a code that is no number) answers status 0
        if code < 0:
            # The original application ends on a negative code; refuse it and keep serving instead.
            return self._refuse(Refused(Error.VALUE_ERROR, f"negative command code {code}")), None
        rounded = round_half_up(code) if math.isfinite(code) else None
        handler = self._handlers.get(rounded)
        if handler is None:
            log.warning("unknown command code %s", code)
            self.last_refusal = f"unknown command code {code}"
            return False, None            # as the original: status 0, last error unchanged
        if rounded in STOPPING:
            self.arm.stop()
            self.arm.broken = False
            self._end_overlay()
        try:
            wait = handler(command[1:])
            if rounded in LIVE_PARAMETERS and self.arm.servo_active and \
                    self.settings.control_mode in CARTESIAN_MODES:
                self._update_controller(keep_pattern=True)
        except Refused as refusal:
            return self._refuse(refusal), None
        except Exception as error:  # a bug must never take the daemon down
            log.exception("command %d failed unexpectedly", rounded)
            return self._refuse(Refused(Error.VALUE_ERROR, f"internal error: {error}")), None
        return True, wait

    def _refuse(self, refusal: Refused) -> bool:
        log.info("refused: %s", refusal)
        self.last_refusal = str(refusal)
        if refusal.error is not None:
            self.settings.last_error = refusal.error
        return False

    def _motion_failed(self, message: str) -> None:
        self.settings.last_error = Error.ASYNCHRONOUS_MOTION_ERROR
        self.last_refusal = message
        self._end_overlay()

    def _end_overlay(self) -> None:
        """A stopped or aborted motion takes its overlay with it (stay-active or not): stop means stop."""
        self.arm.controller.pattern_start = None

    def state_frame(self, status: bool) -> np.ndarray:
        arm = self.arm
        frame = self._measurements().copy()
        i = StateIndex
        frame[i.STATUS] = 1.0 if status else 0.0
        frame[i.LAST_ERROR] = int(self.settings.last_error)
        frame[i.HAS_FIRED_CONDITION] = 1.0 if arm.broken else 0.0
        frame[i.IS_READY_TO_MOVE] = 1.0
        frame[i.HAS_ACTIVE_MOTION] = 1.0 if arm.motion_active else 0.0
        return frame

    def _measurements(self) -> np.ndarray:
        """Slots 1–33 (joints, TCP, flange wrench), computed once per control tick: they only change
        when the simulation steps (or the tool changes), and polls may come faster than ticks."""
        key = (self.world.time, self.settings.tool)
        if self._measured_key != key:
            world, frame, i = self.world, self._measured, StateIndex
            frame[i.JOINT_POSITION] = world.q
            frame[i.JOINT_VELOCITY] = world.qd
            frame[i.JOINT_TORQUE] = world.external_torque()
            position, rotation = self.arm.tcp_pose()
            frame[i.CARTESIAN_POSITION] = position * 1000.0
            frame[i.CARTESIAN_ORIENTATION] = matrix_to_abc(rotation)
            frame[i.CARTESIAN_FORCE.start:i.CARTESIAN_TORQUE.stop] = world.flange_wrench()
            self._measured_key = key
        return self._measured

    # -- dispatch -------------------------------------------------------------------------------

    def _dispatch_table(self):
        c = Command
        table = {
            c.STOP: lambda a: None,
            c.JOINT_POSITION: self._joint_position,
            c.CARTESIAN_POSE: self._cartesian_pose,
            c.CIRCULAR_MOTION: self._circular_motion,
            c.SET_DESIRED_JOINT_VELOCITY_REL: self._setter("joint_velocity_rel", 0.0, 1.0, low_open=True),
            c.SET_DESIRED_JOINT_ACCELERATION_REL: self._setter("joint_acceleration_rel", 0.0, 1.0, low_open=True),
            c.SET_DESIRED_JOINT_JERK_REL: self._setter("joint_jerk_rel", 0.0, 1.0, low_open=True),
            c.SET_DESIRED_CARTESIAN_VELOCITY: self._setter("cartesian_velocity", 0.0, low_open=True),
            c.SET_DESIRED_CARTESIAN_ACCELERATION: self._setter("cartesian_acceleration", 0.0, low_open=True),
            c.SET_DESIRED_CARTESIAN_JERK: self._setter("cartesian_jerk", 0.0, low_open=True),
            c.SET_FORCE_CONDITION: self._force_condition,
            c.SET_JOINT_TORQUE_CONDITION: self._joint_torque_condition,
            c.SET_COMMUNICATION_MODE: self._communication_mode,
            c.SET_CONTROL_INTERFACE: self._control_interface,
            c.SET_MOTION_TYPE: self._enum_setter("motion_type", MotionType),
            c.SET_CONTROL_MODE: self._control_mode,
            c.SET_EXECUTION_TYPE: self._enum_setter("execution_type", ExecutionType),
            c.SET_TOOL: self._tool,
        }
        table.update(parameter_handlers(lambda: self.settings))
        return {int(code): handler for code, handler in table.items()}

    # -- settings -------------------------------------------------------------------------------

    def _setter(self, name: str, low: float, high: float = math.inf, low_open: bool = False):
        def handler(args):
            value = float(check_range(args[0], name.replace("_", " "), low, high, low_open)[0])
            setattr(self.settings, name, value)
        return handler

    def _enum_setter(self, name: str, enumeration):
        def handler(args):
            setattr(self.settings, name, self._member(args[0], enumeration))
        return handler

    @staticmethod
    def _member(value: float, enumeration, refused=()):
        try:
            if not math.isfinite(value) or value != round(value):
                raise ValueError
            member = enumeration(int(value))
        except ValueError:
            raise Refused(Error.VALUE_ERROR, f"{value} is not a {enumeration.__name__}") from None
        if member in refused:
            raise Refused(Error.VALUE_ERROR, f"{member.name} is not available")
        return member

    def _communication_mode(self, args):
        # Periodical mode deadlocks the original link; refuse it rather than hang.
        self.settings.communication_mode = self._member(
            args[0], CommunicationMode, refused=(CommunicationMode.PERIODICAL,))

    def _control_interface(self, args):
        self.settings.control_interface = self._member(args[0], ControlInterface, refused=(ControlInterface.FRI,))

    def _control_mode(self, args):
        self.settings.control_mode = self._member(args[0], ControlMode)
        self._apply_control_mode()

    # -- control modes --------------------------------------------------------------------------

    def _controller(self, mode: ControlMode):
        s = self.settings
        if mode == ControlMode.JOINT_IMPEDANCE:
            return JointImpedanceController(self.model, s.joint_stiffness, s.joint_damping)
        if mode == ControlMode.CARTESIAN_IMPEDANCE:
            return CartesianImpedanceController(self.model, s.cartesian_impedance)
        if mode == ControlMode.CARTESIAN_SINE_IMPEDANCE:
            return CartesianImpedanceController(self.model, s.overlay, ForcePattern(s.overlay))
        return PositionController(self.model)

    def _apply_control_mode(self) -> None:
        """A new mode holds the arm where it is; the hold is itself an overlaid motion."""
        self.arm.rebase()
        self._restart_controller()

    def _restart_controller(self) -> None:
        """The mode's law with the current parameters (changes made while idle apply from the next
        motion on, as the original reuses its mode objects); in the sine mode its pattern starts now."""
        self._update_controller(keep_pattern=False)
        if self.arm.controller.pattern is not None:
            self.arm.controller.pattern_start = self.world.time

    def _update_controller(self, keep_pattern: bool) -> None:
        previous = self.arm.controller
        controller = self._controller(self.settings.control_mode)
        if keep_pattern and controller.pattern is not None:
            controller.pattern_start = previous.pattern_start
        self.arm.set_controller(controller)

    def _motion_ended(self) -> None:
        if not self.settings.overlay.stay_active_until_pattern_finished:
            self._end_overlay()

    def _tool(self, args):
        value = args[0]
        if not math.isfinite(value):
            raise Refused(Error.VALUE_ERROR, f"tool index {value} is not a number")
        index = round_half_up(value)
        names = [name for name, _ in self.tools] or [""]   # an empty list reads as one unnamed tool
        if index >= len(names):
            raise Refused(Error.VALUE_ERROR, f"tool index {index} not in 0..{len(names) - 1}")
        self.settings.tool = -1
        self.model.set_tool(None)          # the attached tool goes first, even if the attach fails
        if index < 0:
            return None
        if not self.tools:
            raise Refused(Error.INVALID_CONFIGURATION_ERROR, "no tools are configured on this cabinet")
        self.model.set_tool(self.tools[index][1])
        self.settings.tool = index
        return None

    # -- conditions -----------------------------------------------------------------------------

    def _force_condition(self, args):
        refused = None
        for axis in range(3):
            threshold, tolerance = args[axis], args[axis + 3]
            self.conditions.disable_force(axis)
            if math.isnan(threshold) or math.isnan(tolerance):
                continue
            if not (math.isfinite(threshold) and threshold >= 0 and math.isfinite(tolerance) and tolerance > 0):
                refused = Refused(Error.VALUE_ERROR, f"force condition {'XYZ'[axis]}: threshold {threshold} "
                                                     f"must be ≥ 0 and tolerance {tolerance} > 0")
                continue  # the other axes are still set, as in the original
            self.conditions.set_force(axis, threshold, tolerance)
        if refused is not None:
            raise refused

    def _joint_torque_condition(self, args):
        joint = check_index(args[0], 7, "joint", Error.INVALID_JOINT_ERROR)
        lower, upper = args[1], args[2]
        self.conditions.disable_torque(joint)
        if math.isnan(lower) or math.isnan(upper):
            return None
        if not lower < upper:
            raise Refused(Error.VALUE_ERROR, f"joint torque condition A{joint + 1}: lower {lower} must be below upper {upper}")
        self.conditions.set_torque(joint, lower, upper)
        return None

    # -- motions --------------------------------------------------------------------------------

    def _joint_limits(self) -> JointLimits:
        # Made again only when the settings they come from change: checking them took two thirds
        # of a joint servo command (150 of 230 µs), which a servo stream sends a thousand times a second.
        s = self.settings
        key = (s.joint_velocity_rel, s.joint_acceleration_rel, s.joint_jerk_rel)
        if self._joint_limits_made[0] != key:
            self._joint_limits_made = key, JointLimits.from_model(self.model, *key)
        return self._joint_limits_made[1]

    def _cartesian_limits(self) -> CartesianLimits:
        s = self.settings
        key = (s.cartesian_velocity, s.cartesian_acceleration, s.cartesian_jerk)
        if self._cartesian_limits_made[0] != key:
            self._cartesian_limits_made = key, CartesianLimits(
                s.cartesian_velocity / 1000.0, s.cartesian_acceleration / 1000.0,
                (s.cartesian_jerk or 10.0 * s.cartesian_acceleration) / 1000.0)
        return self._cartesian_limits_made[1]

    def _servo(self) -> bool:
        servo = self.settings.control_interface == ControlInterface.SERVO
        if servo and self.settings.execution_type == ExecutionType.SYNCHRONOUS:
            raise Refused(Error.INVALID_CONFIGURATION_ERROR, "the servo interface runs asynchronously only")
        return servo

    def _run(self, start: Callable[[], None]) -> Optional[float]:
        """Start a standard motion; synchronous execution returns its duration to wait for."""
        try:
            start()
        except MotionError as error:
            raise Refused(Error.VALUE_ERROR, f"motion refused: {error}") from None
        if self.settings.execution_type == ExecutionType.SYNCHRONOUS:
            return self.arm.motion_duration
        return None

    def _joint_position(self, args):
        servo = self._servo()
        target = np.array(args[:7])
        if np.isinf(target).any():
            raise Refused(Error.VALUE_ERROR, f"joint target must be finite or NaN, got {target.tolist()}")
        keep = np.isnan(target)
        target[keep] = self.arm.q[keep]
        target, outside = snap_to_limits(target, self.model.q_min, self.model.q_max)
        if outside.any():
            joints = [int(j) + 1 for j in np.flatnonzero(outside)]
            raise Refused(Error.VALUE_ERROR, f"joint target outside the limits on A{joints}")
        if servo:
            return self._servo_move(lambda: self.arm.servo_joint(target, self._joint_limits()))
        return self._run(lambda: self.arm.move_ptp(target, self._joint_limits()))

    def _servo_move(self, start: Callable[[], None]) -> None:
        try:
            start()
        except MotionError as error:
            raise Refused(Error.VALUE_ERROR, f"servo target refused: {error}") from None
        return None

    def _cartesian_target(self, args):
        values = np.array(args[:6])
        if np.isinf(values).any():
            raise Refused(Error.VALUE_ERROR, f"Cartesian target must be finite or NaN, got {values.tolist()}")
        position, rotation = self.arm.tcp_pose()
        if self.settings.motion_type == MotionType.LIN_REL:
            offsets = values.copy()
            offsets[:3] /= 1000.0
            return lin_rel_goal(position, rotation, offsets)
        target = np.concatenate([position * 1000.0, matrix_to_abc(rotation)])
        keep = np.isnan(values)
        target[~keep] = values[~keep]
        return target[:3] / 1000.0, abc_to_matrix(target[3:])

    def _cartesian_pose(self, args):
        servo = self._servo()
        motion_type = self.settings.motion_type
        if motion_type == MotionType.CIRC:
            raise Refused(Error.INVALID_CONFIGURATION_ERROR, "motion type CIRC needs command 104")
        position, rotation = self._cartesian_target(args)
        if servo:
            if motion_type == MotionType.PTP:
                return self._servo_move(lambda: self.arm.servo_joint(self._ik(position, rotation), self._joint_limits()))
            return self._servo_move(lambda: self.arm.servo_cartesian(position, rotation, self._cartesian_limits()))
        if motion_type == MotionType.PTP:
            q_goal = self._ik(position, rotation)
            return self._run(lambda: self.arm.move_ptp(q_goal, self._joint_limits()))
        return self._run(lambda: self.arm.move_lin(position, rotation, self._cartesian_limits(), self._joint_limits()))

    def _ik(self, position, rotation) -> np.ndarray:
        # Seeded from where the arm is first (the nearest solution keeps the motion short), then
        # from the home pose and the joint-range centre, since IK from a far seed can stall on a limit.
        for seed in (self.arm.reference.q, self.home, np.zeros(7)):
            q = self.model.ik(position, rotation, seed)
            if q is not None:
                return q
        raise Refused(Error.VALUE_ERROR, f"no joint solution reaches TCP {np.round(position * 1000, 2).tolist()} mm")

    def _circular_motion(self, args):
        if self.settings.control_interface == ControlInterface.SERVO:
            raise Refused(Error.INVALID_CONFIGURATION_ERROR, "circular motion needs the standard interface")
        points = check_finite(np.array(args[:6]), "auxiliary and end points") / 1000.0
        return self._run(lambda: self.arm.move_circ(points[:3], points[3:], self._cartesian_limits(),
                                                    self._joint_limits()))
