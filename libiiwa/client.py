"""LibIiwa: the workstation-side client of the libiiwa cabinet protocol.

Every public method of the original Python API exists here with the same name, arguments, defaults
and units (metres and radians at the API; the wire carries mm), so existing scripts run unchanged.
What changed is how failures surface: bad arguments raise InvalidArgument before anything is sent,
a broken link raises a LinkError, and a command the cabinet refuses raises CommandRejected unless
the client was made with ``strict=False``, which returns the original's booleans instead.
"""

from __future__ import annotations

import math
import threading
import time
from typing import Iterable, Optional

import numpy as np

from . import arguments as check
from .errors import CommandRejected, InvalidArgument, LinkClosed
from .link import Link
from .protocol import (
    DEFAULT_PORT, STATE_LENGTH, CartesianDOF, CartesianPlane, Codec, Command, CommunicationMode,
    ControlInterface, ControlMode, Error, ExecutionType, MotionType, POLL, StateIndex, command_frame,
)
from .state import RobotState
from .transforms import abc_to_quaternion, quaternion_to_abc

__all__ = ["LibIiwa", "utils"]

NAN3 = [math.nan] * 3


class utils:
    """Rotation helpers of the original API (no scipy needed)."""

    @staticmethod
    def to_quat(orientation, format: str = "xyzw", degrees: bool = False) -> np.ndarray:
        """Quaternion of KUKA angles [A, B, C]."""
        return abc_to_quaternion(orientation, format, degrees)

    @staticmethod
    def from_quat(quaternion, format: str = "xyzw", degrees: bool = False) -> np.ndarray:
        """KUKA angles [A, B, C] of a quaternion."""
        return quaternion_to_abc(quaternion, format, degrees)


class LibIiwa:
    """One connection to a KUKA Sunrise cabinet running the libiiwa application, or to the emulator.

    Roles:
      * ``role="listen"`` (the default, as in the original): bind ``ip:port`` and block until the
        cabinet connects. The default address 0.0.0.0 accepts a cabinet on any interface, which
        also means anyone who can reach this port can pose as the cabinet; pass ``ip`` of the
        robot network's interface and/or ``allowed_peers`` (addresses or networks) to narrow it.
      * ``role="connect"``: dial a listening emulator daemon (``ip`` then defaults to 127.0.0.1).
        ``LibIiwa.connect(host, port)`` and ``LibIiwa.listen(ip, port)`` say the same thing.

    ``timeout`` bounds every exchange (None waits for ever, as a synchronous motion may need);
    a timeout raises LinkTimeout and closes the link. ``strict`` (also a plain attribute, so it can
    be changed on a live connection) picks between CommandRejected and the original's False.
    """

    def __init__(self, ip: Optional[str] = None, port: int = DEFAULT_PORT, double_precision: bool = False,
                 run_without_communication: bool = False, *, role: str = "listen",
                 timeout: Optional[float] = None, accept_timeout: Optional[float] = None,
                 connect_timeout: Optional[float] = 10.0, allowed_peers: Optional[Iterable[str]] = None,
                 strict: bool = True, link=None) -> None:
        if role not in ("listen", "connect"):
            raise InvalidArgument(f"role must be 'listen' or 'connect', got {role!r}")
        self.codec = Codec(double_precision) if link is None else link.codec
        self.strict = bool(strict)
        self.role = role
        self._lock = threading.RLock()   # one whole method at a time: some send several frames
        self._state = RobotState.initial()
        self._last_error = Error.NO_ERROR
        self._cabinet_error = Error.NO_ERROR   # the cabinet's sticky code as of the last reply (−10 at start)
        self._running = True
        self.last_round_trip = math.nan  # seconds, of the most recent exchange
        self._link: Optional[Link] = None
        self._fake = bool(run_without_communication)
        if self._fake:
            return
        if link is not None:          # an open link of the caller's (LibIiwa.over)
            self._link = link
            return
        if role == "listen":
            self._link = Link.listen(ip or "0.0.0.0", port, self.codec, allowed_peers=allowed_peers,
                                     accept_timeout=accept_timeout, timeout=timeout)
        else:
            self._link = Link.connect(ip or "127.0.0.1", port, self.codec,
                                      connect_timeout=connect_timeout, timeout=timeout)

    @classmethod
    def connect(cls, host: str = "127.0.0.1", port: int = DEFAULT_PORT, **options) -> "LibIiwa":
        """Connect to a listening cabinet emulator daemon."""
        return cls(host, port, role="connect", **options)

    @classmethod
    def over(cls, link, **options) -> "LibIiwa":
        """A client on an open link: a ``libiiwa.link.Link`` or ``CallLink`` (an in-process peer,
        as ``cabinet_emulator.Emulator.client(inline=True)`` makes); its codec sets the precision."""
        return cls(role="connect", link=link, **options)

    @classmethod
    def listen(cls, ip: str = "0.0.0.0", port: int = DEFAULT_PORT, **options) -> "LibIiwa":
        """Wait for the cabinet application to connect (what the real cabinet needs)."""
        return cls(ip, port, role="listen", **options)

    def __enter__(self) -> "LibIiwa":
        return self

    def __exit__(self, *exc) -> None:
        self.shutdown()

    def __repr__(self) -> str:
        where = "no communication" if self._fake else (self._link.peer if self._link else None)
        return f"<LibIiwa {self.role} peer={where} {self.codec}>"

    # -- transport ------------------------------------------------------------------------------

    @property
    def reply_spin(self) -> float:
        """How long [s] an exchange looks for its reply before it sleeps on the socket (default
        libiiwa.link.REPLY_SPIN on a machine with two CPUs or more, else 0; it stops looking for a while
        when its looks keep finding nothing: libiiwa.link.Looking); 0 turns it off, as for
        a cabinet emulator in this very process. Always 0 without a socket."""
        return getattr(self._link, "reply_spin", 0.0)

    @reply_spin.setter
    def reply_spin(self, seconds: float) -> None:
        seconds = float(seconds)
        if not (math.isfinite(seconds) and 0.0 <= seconds <= 0.01):
            raise InvalidArgument(f"reply_spin must be in [0, 0.01] s, got {seconds!r}")
        if hasattr(self._link, "reply_spin"):
            self._link.reply_spin = seconds

    def _exchange(self, frame: np.ndarray) -> RobotState:
        with self._lock:
            start = time.perf_counter()
            if self._fake:
                reply = np.zeros(STATE_LENGTH)
                reply[StateIndex.STATUS] = 1.0
                reply[StateIndex.LAST_ERROR] = Error.NO_ERROR
            else:
                if self._link is None:
                    raise LinkClosed("the client has been shut down")
                reply = self._link.exchange(frame)
            self.last_round_trip = time.perf_counter() - start
            self._state = RobotState._owning(reply)   # the decoded array is ours alone
            self._last_error = self._cabinet_error = self._state.last_error
            return self._state

    def _send(self, code: Command, *args: float) -> bool:
        """One command: True if the cabinet accepted it; refused → CommandRejected or False."""
        with self._lock:
            before = self._cabinet_error
            state = self._exchange(command_frame(code, *args))
            if state.command_status:
                return True
            if self.strict:
                raise CommandRejected(code, state.last_error, state.last_error != before)
            return False

    def shutdown(self) -> None:
        """Close the connection (the cabinet application ends its session when it sees that)."""
        link, self._link = self._link, None
        if link is not None:
            link.close()

    close = shutdown

    def stop(self) -> None:
        """As in the original API this only marks the client stopped; use command_stop() to stop the robot."""
        self._running = False

    # -- state ----------------------------------------------------------------------------------

    def state(self, refresh: bool = True) -> RobotState:
        """The robot state; with refresh, polled from the cabinet now (a poll never raises for status 0)."""
        if refresh:
            return self._exchange(POLL)
        return self._state

    def get_state(self, refresh: bool = False) -> dict:
        """The original API's state dictionary (Cartesian position in metres)."""
        return self.state(refresh).as_dict()

    def get_last_error(self, clear_after_read: bool = True) -> Error:
        """The cabinet's last error. Clearing only resets this copy: the cabinet's code is sticky
        and comes back with the next reply."""
        error = self._last_error
        if clear_after_read:
            self._last_error = Error.NO_ERROR
        return error

    def wait_motion_done(self, timeout: Optional[float] = None, poll_interval: float = 0.005) -> bool:
        """Poll until the cabinet reports no active motion; False if ``timeout`` [s] passed first.

        In the servo interface the cabinet keeps its servo motion active while holding position,
        so this is for the standard interface.
        """
        deadline = None if timeout is None else time.monotonic() + timeout
        while True:
            if not self.state(refresh=True).has_active_motion:
                return True
            if deadline is not None and time.monotonic() >= deadline:
                return False
            time.sleep(poll_interval)

    # -- motion commands -------------------------------------------------------------------------

    def command_stop(self) -> bool:
        """Stop any motion (and forget the fired-condition report)."""
        return self._send(Command.STOP)

    def command_joint_position(self, position, degrees: bool = False) -> bool:
        """Move to joint positions [rad, or degrees]; NaN keeps a joint where it is."""
        q = check.vector(position, 7, "position", allow_nan=True)
        if degrees:
            q = np.radians(q)
        return self._send(Command.JOINT_POSITION, *check.joint_positions(q))

    def command_cartesian_pose(self, position, orientation=NAN3, millimeters: bool = False,
                               degrees: bool = False) -> bool:
        """Move the TCP to a pose in the base frame: position [m, or mm], A/B/C [rad, or degrees].

        NaN keeps that component; the motion type (303) picks PTP, LIN or LIN_REL (offsets)."""
        p = check.vector(position, 3, "position", allow_nan=True)
        abc = check.vector(orientation, 3, "orientation", allow_nan=True)
        if not millimeters:
            p = p * 1000.0
        if degrees:
            abc = np.radians(abc)
        return self._send(Command.CARTESIAN_POSE, *p, *abc)

    def command_circular_motion(self, auxiliary_position, end_position, millimeters: bool = False) -> bool:
        """Arc from the current TCP position through an auxiliary point to an end point [m, or mm],
        both in the base frame; the TCP keeps its orientation."""
        aux = check.vector(auxiliary_position, 3, "auxiliary_position")
        end = check.vector(end_position, 3, "end_position")
        scale = 1.0 if millimeters else 1000.0
        return self._send(Command.CIRCULAR_MOTION, *(aux * scale), *(end * scale))

    def set_tool(self, index: int) -> bool:
        """Attach the cabinet's tool number ``index`` (its configured list); −1 detaches."""
        return self._send(Command.SET_TOOL, check.integer(index, "index", -1, 2**31 - 1))

    # -- motion limits ---------------------------------------------------------------------------

    def _relative(self, code: Command, value, name: str) -> bool:
        v = check.scalar(value, name)
        check.in_range(v, name, 0.0, 1.0, low_open=True)
        return self._send(code, v)

    def set_desired_joint_velocity_rel(self, value: float) -> bool:
        """Joint velocity as a fraction (0, 1] of each axis' maximum."""
        return self._relative(Command.SET_DESIRED_JOINT_VELOCITY_REL, value, "joint velocity value")

    def set_desired_joint_acceleration_rel(self, value: float) -> bool:
        """Joint acceleration as a fraction (0, 1] of each axis' maximum."""
        return self._relative(Command.SET_DESIRED_JOINT_ACCELERATION_REL, value, "joint acceleration value")

    def set_desired_joint_jerk_rel(self, value: float) -> bool:
        """Joint jerk as a fraction (0, 1] of each axis' maximum."""
        return self._relative(Command.SET_DESIRED_JOINT_JERK_REL, value, "joint jerk value")

    def _cartesian_limit(self, code: Command, value, unit: str) -> bool:
        name = f"Cartesian {code.name.rsplit('_', 1)[-1].lower()} value"
        v = check.scalar(value, name)
        check.in_range(v, name, 0.0, low_open=True, unit=unit)
        return self._send(code, v * 1000.0)

    def set_desired_cartesian_velocity(self, value: float) -> bool:
        """TCP velocity of LIN and CIRC motions [m/s]."""
        return self._cartesian_limit(Command.SET_DESIRED_CARTESIAN_VELOCITY, value, "m/s")

    def set_desired_cartesian_acceleration(self, value: float) -> bool:
        """TCP acceleration of LIN and CIRC motions [m/s²]."""
        return self._cartesian_limit(Command.SET_DESIRED_CARTESIAN_ACCELERATION, value, "m/s²")

    def set_desired_cartesian_jerk(self, value: float) -> bool:
        """TCP jerk of LIN and CIRC motions [m/s³]."""
        return self._cartesian_limit(Command.SET_DESIRED_CARTESIAN_JERK, value, "m/s³")

    # -- conditions ------------------------------------------------------------------------------

    def reset_conditions(self) -> bool:
        """Disable every force and joint-torque condition (8 frames, each of which stops the robot)."""
        with self._lock:
            if not self.set_force_condition(NAN3):
                return False
            return self.set_joint_torque_condition([math.nan] * 7, [math.nan] * 7)

    def set_force_condition(self, threshold, tolerance=(10.0, 10.0, 10.0)) -> bool:
        """Break standard motions when the flange force along X, Y or Z exceeds ``threshold`` [N];
        NaN disables an axis. Stops the robot."""
        thr = check.vector(threshold, 3, "threshold", allow_nan=True)
        tol = check.vector(tolerance, 3, "tolerance", allow_nan=True)
        check.in_range(thr, "threshold", 0.0, unit="N", skip_nan=True)
        check.in_range(tol, "tolerance", 0.0, low_open=True, unit="N", skip_nan=True)
        return self._send(Command.SET_FORCE_CONDITION, *thr, *tol)

    def set_joint_torque_condition(self, lower_limits, upper_limits) -> bool:
        """Break standard motions when a joint's external torque leaves (lower, upper) [Nm];
        NaN disables that joint. Sends one frame per joint, each of which stops the robot."""
        lower = check.vector(lower_limits, 7, "lower_limits", allow_nan=True)
        upper = check.vector(upper_limits, 7, "upper_limits", allow_nan=True)
        both = ~np.isnan(lower) & ~np.isnan(upper)
        if (lower[both] >= upper[both]).any():
            joints = [int(i) + 1 for i in np.flatnonzero(both & (lower >= upper))]
            raise InvalidArgument(f"lower_limits must be below upper_limits, not for joints {joints}")
        with self._lock:
            for joint in range(7):
                if not self._send(Command.SET_JOINT_TORQUE_CONDITION, joint, lower[joint], upper[joint]):
                    return False
            return True

    # -- Cartesian impedance ------------------------------------------------------------------------

    def set_cartesian_stiffness(self, translational=(2000.0,) * 3, rotational=(200.0,) * 3,
                                null_space: float = 100.0) -> bool:
        """Spring stiffness at the TCP: translational [0, 5000] N/m, rotational [0, 300] Nm/rad,
        null space ≥ 0 Nm/rad."""
        t = check.vector(translational, 3, "translational")
        r = check.vector(rotational, 3, "rotational")
        n = check.scalar(null_space, "null_space")
        check.in_range(t, "translational", 0.0, 5000.0, unit="N/m")
        check.in_range(r, "rotational", 0.0, 300.0, unit="Nm/rad")
        check.in_range(n, "null_space", 0.0, unit="Nm/rad")
        return self._send(Command.SET_CARTESIAN_STIFFNESS, *t, *r, n)

    def set_cartesian_damping(self, translational=(0.7,) * 3, rotational=(0.7,) * 3,
                              null_space: float = 0.7) -> bool:
        """Damping ratios (Lehr): translational and rotational [0.1, 1], null space [0.3, 1]."""
        t = check.vector(translational, 3, "translational")
        r = check.vector(rotational, 3, "rotational")
        n = check.scalar(null_space, "null_space")
        check.in_range(t, "translational", 0.1, 1.0)
        check.in_range(r, "rotational", 0.1, 1.0)
        check.in_range(n, "null_space", 0.3, 1.0)
        return self._send(Command.SET_CARTESIAN_DAMPING, *t, *r, n)

    def set_cartesian_additional_control_force(self, translational=(0.0,) * 3, rotational=(0.0,) * 3) -> bool:
        """A constant extra force [N] and torque [Nm] the impedance controller applies at the TCP."""
        t = check.vector(translational, 3, "translational")
        r = check.vector(rotational, 3, "rotational")
        return self._send(Command.SET_CARTESIAN_ADDITIONAL_CONTROL_FORCE, *t, *r)

    def set_cartesian_max_control_force(self, translational=(1e6,) * 3, rotational=(1e6,) * 3,
                                        add_stop_condition: bool = False) -> bool:
        """Cap on the controller's force [N] and torque [Nm]; optionally abort the motion past it."""
        t = check.vector(translational, 3, "translational")
        r = check.vector(rotational, 3, "rotational")
        check.in_range(t, "translational", 0.0, unit="N")
        check.in_range(r, "rotational", 0.0, unit="Nm")
        return self._send(Command.SET_CARTESIAN_MAX_CONTROL_FORCE, *t, *r, 1.0 if add_stop_condition else 0.0)

    def set_cartesian_max_velocity(self, translational=(1e6,) * 3, rotational=(1e6,) * 3) -> bool:
        """Abort the motion when the TCP moves faster than this [m/s, rad/s]."""
        t = check.vector(translational, 3, "translational")
        r = check.vector(rotational, 3, "rotational")
        check.in_range(t, "translational", 0.0, unit="m/s")
        check.in_range(r, "rotational", 0.0, unit="rad/s")
        return self._send(Command.SET_CARTESIAN_MAX_CARTESIAN_VELOCITY, *(t * 1000.0), *r)

    def set_cartesian_max_path_deviation(self, translational=(1e6,) * 3, rotational=(1e6,) * 3,
                                         millimeters: bool = False, degrees: bool = False) -> bool:
        """Abort the motion when the TCP strays farther than this from its path [m or mm, rad or degrees]."""
        t, r = self._lengths_and_angles(translational, rotational, millimeters, degrees)
        return self._send(Command.SET_CARTESIAN_MAX_PATH_DEVIATION, *t, *r)

    def _lengths_and_angles(self, translational, rotational, millimeters, degrees):
        t = check.vector(translational, 3, "translational")
        r = check.vector(rotational, 3, "rotational")
        check.in_range(t, "translational", 0.0)
        check.in_range(r, "rotational", 0.0)
        return (t if millimeters else t * 1000.0), (np.radians(r) if degrees else r)

    # -- force overlays (Cartesian sine impedance) ---------------------------------------------------

    def _per_dof(self, code: Command, translational, rotational, low: float = -math.inf,
                 high: float = math.inf, unit: str = "") -> bool:
        t = check.vector(translational, 3, "translational")
        r = check.vector(rotational, 3, "rotational")
        check.in_range(t, "translational", low, high, unit=unit)
        check.in_range(r, "rotational", low, high, unit=unit)
        return self._send(code, *t, *r)

    def set_cartesian_amplitude(self, translational=(0.0,) * 3, rotational=(0.0,) * 3) -> bool:
        """Overlay amplitude per DOF [N, Nm], ≥ 0."""
        return self._per_dof(Command.SET_CARTESIAN_AMPLITUDE, translational, rotational, 0.0)

    def set_cartesian_frequency(self, translational=(0.0,) * 3, rotational=(0.0,) * 3) -> bool:
        """Overlay frequency per DOF [Hz], in [0, 15]."""
        return self._per_dof(Command.SET_CARTESIAN_FREQUENCY, translational, rotational, 0.0, 15.0, "Hz")

    def set_cartesian_phase(self, translational=(0.0,) * 3, rotational=(0.0,) * 3, degrees: bool = False) -> bool:
        """Overlay phase per DOF [rad, or degrees], ≥ 0; the wire carries degrees.

        Unlike the original API, both the translational and the rotational part are converted."""
        t = check.vector(translational, 3, "translational")
        r = check.vector(rotational, 3, "rotational")
        check.in_range(t, "translational", 0.0)
        check.in_range(r, "rotational", 0.0)
        if not degrees:
            t, r = np.degrees(t), np.degrees(r)
        return self._send(Command.SET_CARTESIAN_PHASE, *t, *r)

    def set_cartesian_bias(self, translational=(0.0,) * 3, rotational=(0.0,) * 3) -> bool:
        """Constant force [N, Nm] added to the oscillation, any sign."""
        return self._per_dof(Command.SET_CARTESIAN_BIAS, translational, rotational)

    def set_cartesian_force_limit(self, translational=(1e6,) * 3, rotational=(1e6,) * 3) -> bool:
        """Clamp on the overlaid force per DOF [N, Nm], ≥ 0."""
        return self._per_dof(Command.SET_CARTESIAN_FORCE_LIMIT, translational, rotational, 0.0)

    def set_cartesian_position_limit(self, translational=(1e6,) * 3, rotational=(1e6,) * 3,
                                     millimeters: bool = False, degrees: bool = False) -> bool:
        """Largest deflection the overlay may cause [m or mm, rad or degrees], ≥ 0."""
        t, r = self._lengths_and_angles(translational, rotational, millimeters, degrees)
        return self._send(Command.SET_CARTESIAN_POSITION_LIMIT, *t, *r)

    def _duration(self, code: Command, value) -> bool:
        v = check.scalar(value, "value")
        check.in_range(v, "value", 0.0, unit="s")
        return self._send(code, v)

    def set_cartesian_total_time(self, value: float) -> bool:
        """Overall duration of the overlay [s]."""
        return self._duration(Command.SET_CARTESIAN_TOTAL_TIME, value)

    def set_cartesian_rise_time(self, value: float) -> bool:
        """Time for the overlay amplitude to ramp up [s]."""
        return self._duration(Command.SET_CARTESIAN_RISE_TIME, value)

    def set_cartesian_hold_time(self, value: float) -> bool:
        """Time the overlay amplitude is held [s]."""
        return self._duration(Command.SET_CARTESIAN_HOLD_TIME, value)

    def set_cartesian_fall_time(self, value: float) -> bool:
        """Time for the overlay amplitude to ramp down [s]."""
        return self._duration(Command.SET_CARTESIAN_FALL_TIME, value)

    def set_cartesian_stay_active_until_pattern_finished(self, active: bool) -> bool:
        """Keep the overlay running after the motion ends until its pattern is finished."""
        return self._send(Command.SET_CARTESIAN_STAY_ACTIVE_UNTIL_PATTERN_FINISHED, 1.0 if active else 0.0)

    def _stiffness_for(self, dof: CartesianDOF, stiffness) -> float:
        k = check.scalar(stiffness, "stiffness")
        if dof <= CartesianDOF.Z:
            check.in_range(k, "stiffness", 0.0, 5000.0, unit="N/m")
        else:
            check.in_range(k, "stiffness", 0.0, 300.0, unit="Nm/rad")
        return k

    def _pattern(self, frequency, amplitude) -> tuple:
        f = check.scalar(frequency, "frequency")
        a = check.scalar(amplitude, "amplitude")
        check.in_range(f, "frequency", 0.0, 15.0, unit="Hz")
        check.in_range(a, "amplitude", 0.0)
        return f, a

    def overlay_desired_force(self, dof: CartesianDOF, force: float, stiffness: float) -> bool:
        """A constant force [N or Nm, any sign] on one DOF, with that DOF's stiffness; starts from
        fresh overlay settings (configure amplitudes, limits, times afterwards)."""
        d = check.member(dof, CartesianDOF, "dof")
        f = check.scalar(force, "force")
        return self._send(Command.OVERLAY_DESIRED_FORCE, d, f, self._stiffness_for(d, stiffness))

    def overlay_sine_pattern(self, dof: CartesianDOF, frequency: float, amplitude: float, stiffness: float) -> bool:
        """A sine force [Hz, N or Nm] on one DOF; starts from fresh overlay settings."""
        d = check.member(dof, CartesianDOF, "dof")
        f, a = self._pattern(frequency, amplitude)
        return self._send(Command.OVERLAY_SINE_PATTERN, d, f, a, self._stiffness_for(d, stiffness))

    def overlay_lissajous_pattern(self, plane: CartesianPlane, frequency: float, amplitude: float,
                                  stiffness: float) -> bool:
        """A Lissajous force in a plane: the second axis at 0.4 × frequency, 90° ahead."""
        p = check.member(plane, CartesianPlane, "plane")
        f, a = self._pattern(frequency, amplitude)
        return self._send(Command.OVERLAY_LISSAJOUS_PATTERN, p, f, a, self._stiffness_for(CartesianDOF.X, stiffness))

    def overlay_spiral_pattern(self, plane: CartesianPlane, frequency: float, amplitude: float,
                               stiffness: float, total_time: float) -> bool:
        """A rotating force in a plane whose amplitude rises and falls within ``total_time`` [s]."""
        p = check.member(plane, CartesianPlane, "plane")
        f, a = self._pattern(frequency, amplitude)
        k = self._stiffness_for(CartesianDOF.X, stiffness)
        t = check.scalar(total_time, "total_time")
        check.in_range(t, "total_time", 0.0, low_open=True, unit="s")
        return self._send(Command.OVERLAY_SPIRAL_PATTERN, p, f, a, k, t)

    # -- joint impedance ----------------------------------------------------------------------------

    def set_joint_stiffness(self, stiffness) -> bool:
        """Joint impedance stiffness per joint [Nm/rad], ≥ 0."""
        k = check.vector(stiffness, 7, "stiffness")
        check.in_range(k, "stiffness", 0.0, unit="Nm/rad")
        return self._send(Command.SET_JOINT_STIFFNESS, *k)

    def set_joint_damping(self, damping) -> bool:
        """Joint impedance damping ratio per joint, in [0, 1]."""
        d = check.vector(damping, 7, "damping")
        check.in_range(d, "damping", 0.0, 1.0)
        return self._send(Command.SET_JOINT_DAMPING, *d)

    # -- configuration (each of these stops the robot first) -------------------------------------------

    def set_control_interface(self, control_interface: ControlInterface) -> bool:
        """STANDARD (one motion per command) or SERVO (every target re-targets a running motion)."""
        item = check.member(control_interface, ControlInterface, "control_interface",
                            {ControlInterface.FRI: "the cabinet application does not implement FRI"})
        return self._send(Command.SET_CONTROL_INTERFACE, item)

    def set_motion_type(self, motion_type: MotionType) -> bool:
        """How command_cartesian_pose moves: PTP, LIN or LIN_REL (CIRC is command_circular_motion)."""
        return self._send(Command.SET_MOTION_TYPE, check.member(motion_type, MotionType, "motion_type"))

    def set_control_mode(self, control_mode: ControlMode) -> bool:
        """POSITION, JOINT_IMPEDANCE, CARTESIAN_IMPEDANCE or CARTESIAN_SINE_IMPEDANCE."""
        return self._send(Command.SET_CONTROL_MODE, check.member(control_mode, ControlMode, "control_mode"))

    def set_execution_type(self, execution_type: ExecutionType) -> bool:
        """ASYNCHRONOUS (reply at once) or SYNCHRONOUS (reply when the motion has ended)."""
        return self._send(Command.SET_EXECUTION_TYPE, check.member(execution_type, ExecutionType, "execution_type"))

    def set_communication_mode(self, communication_mode: CommunicationMode) -> bool:
        """Only ON_DEMAND exists: the original cabinet deadlocks the link on PERIODICAL."""
        item = check.member(communication_mode, CommunicationMode, "communication_mode",
                            {CommunicationMode.PERIODICAL: "the cabinet never implemented it and hangs the link"})
        return self._send(Command.SET_COMMUNICATION_MODE, item)
