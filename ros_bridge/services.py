"""The bridge's services: name → (ROS type, handler), without ROS.

A handler takes the ``Bridge`` and the request as a dict (the .srv request fields) and returns the
client's boolean, a response dict, or raises; ``Bridge.call_service`` turns that into the response
(``success`` / ``message`` for every setter: a refusal or an invalid request gives success=False with
the validation or refusal text, and no exception escapes). Units are SI as in the client (m, rad,
m/s, s); the client converts to the wire's mm and degrees.

The original node's services keep their names and request shapes; the ones it lacked (tools,
circular motion, motion commands with a reply, every overlay setting 229–243) are added.
"""

from __future__ import annotations

import dataclasses
from typing import Callable, Dict, Mapping

from libiiwa.errors import InvalidArgument
from libiiwa.protocol import CommunicationMode, ControlInterface, ControlMode, ExecutionType, MotionType

from .messages import cartesian_command, joint_command

__all__ = ["Service", "SERVICES", "PACKAGE", "STRING_CHOICES"]

PACKAGE = "libiiwa_msgs"


@dataclasses.dataclass(frozen=True)
class Service:
    type: str                 # "libiiwa_msgs/srv/SetNumber", "std_srvs/srv/Empty", ...
    handler: Callable         # (bridge, request dict) → bool | dict
    blocked_by_goal: bool = False  # it moves or stops the arm, or changes what a goal set: refused while one runs

    @property
    def response_kind(self) -> str:
        """"status" (success, message), "data" (GetBool), "error_code" (GetError) or "empty"."""
        return {"GetBool": "data", "GetError": "error_code", "Empty": "empty"}.get(self.type.rsplit("/", 1)[-1], "status")


def _ours(name: str) -> str:
    return f"{PACKAGE}/srv/{name}"


def _xyz(point: Mapping) -> list:
    return [point["x"], point["y"], point["z"]]


def _six(request: Mapping):
    return [request["x"], request["y"], request["z"]], [request["a"], request["b"], request["c"]]


# -- handler makers --------------------------------------------------------------------------------

def _number(method: str):
    return lambda bridge, request: getattr(bridge.client, method)(request["data"])


def _xyzabc(method: str):
    return lambda bridge, request: getattr(bridge.client, method)(*_six(request))


def _array(method: str):
    return lambda bridge, request: getattr(bridge.client, method)(list(request["data"]))


STRING_CHOICES = {
    "control_interface": {"standard": ControlInterface.STANDARD, "servo": ControlInterface.SERVO,
                          "fri": ControlInterface.FRI},
    "motion_type": {"ptp": MotionType.PTP, "lin": MotionType.LIN, "lin_rel": MotionType.LIN_REL,
                    "circ": MotionType.CIRC},
    "control_mode": {"position": ControlMode.POSITION, "joint_impedance": ControlMode.JOINT_IMPEDANCE,
                     "cartesian_impedance": ControlMode.CARTESIAN_IMPEDANCE,
                     "cartesian_sine_impedance": ControlMode.CARTESIAN_SINE_IMPEDANCE},
    "execution_type": {"asynchronous": ExecutionType.ASYNCHRONOUS, "synchronous": ExecutionType.SYNCHRONOUS},
    "communication_mode": {"on-demand": CommunicationMode.ON_DEMAND, "on_demand": CommunicationMode.ON_DEMAND,
                           "periodical": CommunicationMode.PERIODICAL},
}


def choice(setting: str, value) -> int:
    """The enum member a SetString ``data`` names (case-insensitive); InvalidArgument otherwise."""
    choices = STRING_CHOICES[setting]
    key = str(value).strip().lower()
    if key not in choices:
        raise InvalidArgument(f"Unknown {setting.replace('_', ' ')} {value!r}: use one of {sorted(choices)}")
    return choices[key]


def _string(setting: str):
    # The bridge records the interface and execution type it set (it restores them after a goal).
    return lambda bridge, request: getattr(bridge, f"set_{setting}")(choice(setting, request["data"]))


def _force_condition(bridge, request) -> bool:
    data = list(request["data"])
    if len(data) == 3:
        return bridge.client.set_force_condition(data)
    if len(data) == 6:
        return bridge.client.set_force_condition(data[:3], data[3:])
    raise InvalidArgument(f"data must hold 3 thresholds [N], optionally followed by 3 tolerances [N]; "
                          f"got {len(data)} values")


def _joint_torque_condition(bridge, request) -> bool:
    data = list(request["data"])
    if len(data) != 14:
        raise InvalidArgument(f"data must hold 7 lower then 7 upper limits [Nm] (14 values), got {len(data)}")
    return bridge.client.set_joint_torque_condition(data[:7], data[7:])


def _state_flag(flag: str):
    return lambda bridge, request: {"data": bool(getattr(bridge.client.state(), flag))}


def _last_error(bridge, request) -> dict:
    # A fresh poll of the cabinet's sticky code; nothing is cleared (the original cleared its copy).
    return {"error_code": int(bridge.client.state().last_error)}


def _joint_limit(kind: str):
    # The bridge records them: velocity and acceleration also cap trajectories, and a goal restores them.
    return lambda bridge, request: bridge.set_joint_limit(kind, request["data"])


SERVICES: Dict[str, Service] = {
    # motion limits (SetNumber: fractions in (0, 1]; m/s, m/s², m/s³)
    **{f"set_desired_joint_{kind}_rel": Service(_ours("SetNumber"), _joint_limit(kind), True)
       for kind in ("velocity", "acceleration", "jerk")},
    **{name: Service(_ours("SetNumber"), _number(name)) for name in (
        "set_desired_cartesian_velocity", "set_desired_cartesian_acceleration", "set_desired_cartesian_jerk")},
    # Cartesian impedance
    "set_cartesian_stiffness": Service(_ours("SetXYZABCParam"), lambda bridge, r: bridge.client.set_cartesian_stiffness(
        *_six(r), null_space=r["float_param"])),
    "set_cartesian_damping": Service(_ours("SetXYZABCParam"), lambda bridge, r: bridge.client.set_cartesian_damping(
        *_six(r), null_space=r["float_param"])),
    "set_cartesian_max_control_force": Service(_ours("SetXYZABCParam"),
                                               lambda bridge, r: bridge.client.set_cartesian_max_control_force(
                                                   *_six(r), add_stop_condition=bool(r["boolean_param"]))),
    **{name: Service(_ours("SetXYZABC"), _xyzabc(name)) for name in (
        "set_cartesian_additional_control_force", "set_cartesian_max_velocity", "set_cartesian_max_path_deviation",
        # overlay parameters 229–234 (N/Nm, Hz, rad, N/Nm, N/Nm, m/rad)
        "set_cartesian_amplitude", "set_cartesian_frequency", "set_cartesian_phase", "set_cartesian_bias",
        "set_cartesian_force_limit", "set_cartesian_position_limit")},
    # overlay envelope 235–239
    **{name: Service(_ours("SetNumber"), _number(name)) for name in (
        "set_cartesian_total_time", "set_cartesian_rise_time", "set_cartesian_hold_time", "set_cartesian_fall_time")},
    "set_cartesian_stay_active_until_pattern_finished": Service(
        "std_srvs/srv/SetBool", lambda bridge, r: bridge.client.set_cartesian_stay_active_until_pattern_finished(
            bool(r["data"]))),
    # overlay patterns 240–243
    "overlay_desired_force": Service(_ours("OverlayDesiredForce"), lambda bridge, r: bridge.client.overlay_desired_force(
        r["dof"], r["force"], r["stiffness"])),
    "overlay_sine_pattern": Service(_ours("OverlaySinePattern"), lambda bridge, r: bridge.client.overlay_sine_pattern(
        r["dof"], r["frequency"], r["amplitude"], r["stiffness"])),
    "overlay_lissajous_pattern": Service(_ours("OverlayLissajousPattern"),
                                         lambda bridge, r: bridge.client.overlay_lissajous_pattern(
                                             r["plane"], r["frequency"], r["amplitude"], r["stiffness"])),
    "overlay_spiral_pattern": Service(_ours("OverlaySpiralPattern"), lambda bridge, r: bridge.client.overlay_spiral_pattern(
        r["plane"], r["frequency"], r["amplitude"], r["stiffness"], r["total_time"])),
    # joint impedance
    "set_joint_stiffness": Service(_ours("SetArray"), _array("set_joint_stiffness")),
    "set_joint_damping": Service(_ours("SetArray"), _array("set_joint_damping")),
    # conditions (each of these stops the robot on the cabinet)
    "reset_conditions": Service("std_srvs/srv/Empty", lambda bridge, r: bridge.client.reset_conditions(), True),
    "set_force_condition": Service(_ours("SetArray"), _force_condition, True),
    "set_joint_torque_condition": Service(_ours("SetArray"), _joint_torque_condition, True),
    # configuration (each stops the robot)
    **{f"set_{setting}": Service(_ours("SetString"), _string(setting), True) for setting in STRING_CHOICES},
    "set_tool": Service(_ours("SetTool"), lambda bridge, r: bridge.client.set_tool(r["index"]), True),
    # motions with a reply (the command topics cannot say whether the cabinet accepted them)
    "command_joint_position": Service(_ours("CommandJointPosition"), lambda bridge, r: bridge.client.command_joint_position(
        joint_command(r, bridge.joint_names)), True),
    "command_cartesian_pose": Service(_ours("CommandCartesianPose"), lambda bridge, r: bridge.client.command_cartesian_pose(
        *cartesian_command(r["pose"])), True),
    "command_circular_motion": Service(_ours("CommandCircularMotion"),
                                       lambda bridge, r: bridge.client.command_circular_motion(
                                           _xyz(r["auxiliary_position"]), _xyz(r["end_position"])), True),
    "command_stop": Service("std_srvs/srv/Trigger", lambda bridge, r: bridge.stop()),
    # state queries (a fresh poll each)
    "last_error": Service(_ours("GetError"), _last_error),
    **{name: Service(_ours("GetBool"), _state_flag(name)) for name in (
        "has_fired_condition", "is_ready_to_move", "has_active_motion")},
}

#: The .srv files of libiiwa_msgs this table needs.
SRV_TYPES = sorted({s.type.rsplit("/", 1)[-1] for s in SERVICES.values() if s.type.startswith(PACKAGE)})
