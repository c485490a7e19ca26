"""Plain-data ROS messages ⇄ libiiwa values, without ROS.

Every message is a ``dict`` whose keys are exactly the field names of the ROS 2 definition
(``sensor_msgs/msg/JointState`` → ``header``, ``name``, ``position``, ``velocity``, ``effort``), with
plain Python values: ``float`` for float64, ``int`` for integers, ``str``, ``bool``, ``list`` for
sequences, a nested ``dict`` for a nested message. ``ros_bridge.node`` copies them field by field
into rclpy messages, and back.

Published (state):
  * ``joint_state``  sensor_msgs/JointState: position [rad], velocity [rad/s], effort = the
    **external** joint torque [Nm] (what contact adds, not the motor torque), as the original node.
  * ``pose_stamped`` geometry_msgs/PoseStamped: the TCP in the base frame, position [m],
    orientation as a unit quaternion (x, y, z, w) from KUKA's A, B, C. PoseStamped rather than the
    original's bare Pose, so that the pose carries its time and frame.
  * ``wrench_stamped`` geometry_msgs/WrenchStamped: the external force [N] and torque [Nm] at the
    flange, in the flange frame (the cabinet measures at the flange even with a tool attached).

Consumed (commands): ``joint_command`` (sensor_msgs/JointState) and ``cartesian_command``
(geometry_msgs/Pose); both raise ``MessageError`` with a readable reason instead of sending anything.
"""

from __future__ import annotations

import math
from typing import Mapping, Sequence, Tuple, Union

import numpy as np

from libiiwa.state import RobotState
from libiiwa.transforms import quaternion_to_abc

__all__ = [
    "MessageError", "joint_names", "time_msg", "seconds", "header", "joint_state", "pose_stamped", "wrench_stamped",
    "trajectory_point", "joint_command", "cartesian_command",
]

Stamp = Union[float, int, Tuple[int, int], Mapping]


class MessageError(ValueError):
    """A command message that cannot be turned into a command; nothing was sent."""


def joint_names(prefix: str = "", names: Union[str, Sequence[str]] = "") -> list:
    """The 7 joint names in J1..J7 order: ``prefix`` + each of ``names`` (a sequence or a comma-separated
    string; empty: ``iiwa_joint_1`` … ``iiwa_joint_7``), to match the robot description."""
    given = [n.strip() for n in names.split(",")] if isinstance(names, str) else [str(n) for n in names]
    given = [n for n in given if n]
    if not given:
        given = [f"iiwa_joint_{i}" for i in range(1, 8)]
    if len(given) != 7 or len(set(given)) != 7:
        raise ValueError(f"joint_names must be 7 distinct names, got {given}")
    return [f"{prefix}{name}" for name in given]


# -- header and time ---------------------------------------------------------------------------------

def time_msg(stamp: Stamp) -> dict:
    """builtin_interfaces/Time (or Duration) from seconds, a (sec, nanosec) pair or such a dict."""
    if isinstance(stamp, Mapping):
        return {"sec": int(stamp["sec"]), "nanosec": int(stamp["nanosec"])}
    if isinstance(stamp, tuple):
        sec, nanosec = stamp
        return {"sec": int(sec), "nanosec": int(nanosec)}
    total = int(round(float(stamp) * 1e9))
    sec, nanosec = divmod(total, 1_000_000_000)
    return {"sec": int(sec), "nanosec": int(nanosec)}


def seconds(stamp: Stamp) -> float:
    """Seconds of a builtin_interfaces/Time or Duration (dict or (sec, nanosec)), or of a number."""
    if isinstance(stamp, Mapping):
        return int(stamp["sec"]) + int(stamp["nanosec"]) * 1e-9
    if isinstance(stamp, tuple):
        return int(stamp[0]) + int(stamp[1]) * 1e-9
    return float(stamp)


def header(stamp: Stamp, frame_id: str = "") -> dict:
    """std_msgs/Header; the caller supplies the time (the node uses its clock's now)."""
    return {"stamp": time_msg(stamp), "frame_id": str(frame_id)}


def _floats(values) -> list:
    return [float(v) for v in np.asarray(values, dtype=np.float64).reshape(-1)]


def _xyz(values) -> dict:
    x, y, z = _floats(values)
    return {"x": x, "y": y, "z": z}


# -- state → messages --------------------------------------------------------------------------------

def joint_state(state: RobotState, stamp: Stamp, names: Sequence[str], frame_id: str = "") -> dict:
    return {
        "header": header(stamp, frame_id),
        "name": list(names),
        "position": _floats(state.joint_position),
        "velocity": _floats(state.joint_velocity),
        "effort": _floats(state.external_torque),
    }


def pose_stamped(state: RobotState, stamp: Stamp, frame_id: str) -> dict:
    x, y, z, w = _floats(state.tcp_quaternion("xyzw"))
    return {
        "header": header(stamp, frame_id),
        "pose": {"position": _xyz(state.tcp_position), "orientation": {"x": x, "y": y, "z": z, "w": w}},
    }


def wrench_stamped(state: RobotState, stamp: Stamp, frame_id: str) -> dict:
    return {
        "header": header(stamp, frame_id),
        "wrench": {"force": _xyz(state.flange_force), "torque": _xyz(state.flange_torque)},
    }


def trajectory_point(positions=(), velocities=(), time_from_start: Stamp = 0.0, accelerations=()) -> dict:
    """trajectory_msgs/JointTrajectoryPoint (effort left empty)."""
    return {
        "positions": _floats(positions),
        "velocities": _floats(velocities),
        "accelerations": _floats(accelerations),
        "effort": [],
        "time_from_start": time_msg(time_from_start),
    }


# -- messages → commands -----------------------------------------------------------------------------

def joint_command(message: Mapping, names: Sequence[str]) -> np.ndarray:
    """Seven joint targets [rad] from a sensor_msgs/JointState; NaN keeps a joint.

    * ``name`` empty: ``position`` holds exactly the 7 joints in J1..J7 order.
    * ``name`` given: ``position`` has one value per name, in any order; joints not named are NaN
      (they keep their position). Unknown or repeated names are refused.
    ``velocity`` and ``effort`` are ignored.
    """
    given = [str(n) for n in message["name"]]
    position = _floats(message["position"])
    if not given:
        if len(position) != 7:
            raise MessageError(f"with an empty name list, position must hold the 7 joints in order, "
                               f"got {len(position)} values")
        return np.array(position)
    if len(given) != len(position):
        raise MessageError(f"name has {len(given)} entries but position has {len(position)}")
    target = np.full(7, math.nan)
    index = {n: i for i, n in enumerate(names)}
    unknown = [n for n in given if n not in index]
    if unknown:
        raise MessageError(f"unknown joint names {unknown}; this robot's joints are {list(names)}")
    repeated = sorted({n for n in given if given.count(n) > 1})
    if repeated:
        raise MessageError(f"joint names repeated: {repeated}")
    for name, value in zip(given, position):
        target[index[name]] = value
    return target


def cartesian_command(message: Mapping) -> Tuple[np.ndarray, np.ndarray]:
    """(position [m], A/B/C [rad]) from a geometry_msgs/Pose; NaN keeps a component.

    Keeping the orientation: a quaternion that is all NaN **or all zero** keeps it (A, B, C sent as
    NaN). A zero quaternion is no rotation at all, so it cannot mean anything else; the identity
    (0, 0, 0, 1) — what a default-constructed ROS 2 Pose holds — is a real orientation and is
    commanded as such (A = B = C = 0). A partly NaN or infinite quaternion is refused; any other is
    normalised.
    """
    p = message["position"]
    position = np.array([float(p["x"]), float(p["y"]), float(p["z"])])
    if np.isinf(position).any():
        raise MessageError(f"position must be finite or NaN, got {position.tolist()} m")
    o = message["orientation"]
    q = np.array([float(o["x"]), float(o["y"]), float(o["z"]), float(o["w"])])
    if np.isnan(q).all() or not q.any():
        return position, np.full(3, math.nan)
    if np.isnan(q).any():
        raise MessageError(f"orientation is partly NaN {q.tolist()}: make all four components NaN "
                           f"(or all zero) to keep the orientation")
    if not np.isfinite(q).all():
        raise MessageError(f"orientation must be finite, got {q.tolist()}")
    return position, quaternion_to_abc(q, "xyzw")
