"""Argument checks shared by the client's methods.

Each check raises InvalidArgument naming the argument and its valid range, before anything is sent,
and never uses ``assert`` (which ``python -O`` removes).
"""

from __future__ import annotations

import enum
import math
from typing import Optional, Type

import numpy as np

from .errors import InvalidArgument
from .protocol import snap_to_limits

#: Joint position limits of the LBR iiwa 7 R800 and 14 R820 (identical for both) [rad].
JOINT_LIMITS = np.radians([170.0, 120.0, 170.0, 120.0, 170.0, 120.0, 175.0])


def vector(values, length: int, name: str, *, allow_nan: bool = False) -> np.ndarray:
    try:
        array = np.array(values, dtype=np.float64).reshape(-1)
    except (TypeError, ValueError):
        raise InvalidArgument(f"{name} must be {length} numbers, got {values!r}") from None
    if array.size != length:
        raise InvalidArgument(f"{name} must have {length} values, got {array.size}")
    bad = np.isinf(array) if allow_nan else ~np.isfinite(array)
    if bad.any():
        what = "finite or NaN" if allow_nan else "finite"
        raise InvalidArgument(f"{name} must be {what}, got {array.tolist()}")
    return array


def scalar(value, name: str) -> float:
    try:
        number = float(value)
    except (TypeError, ValueError):
        raise InvalidArgument(f"{name} must be a number, got {value!r}") from None
    if not math.isfinite(number):
        raise InvalidArgument(f"{name} must be finite, got {number}")
    return number


def in_range(values, name: str, low: float = -math.inf, high: float = math.inf, *,
             low_open: bool = False, unit: str = "", skip_nan: bool = False) -> None:
    """Check low ≤ v ≤ high (low < v with low_open) for every value (NaN allowed with skip_nan)."""
    array = np.atleast_1d(np.asarray(values, dtype=np.float64))
    checked = array[~np.isnan(array)] if skip_nan else array
    ok = (checked > low if low_open else checked >= low) & (checked <= high)
    if not ok.all() or (not skip_nan and np.isnan(array).any()):
        left = "(" if low_open else "["
        right = "]" if math.isfinite(high) else ")"
        hi = "inf" if not math.isfinite(high) else f"{high:g}"
        suffix = f" {unit}" if unit else ""
        shown = array.tolist() if array.size > 1 else float(array[0])
        raise InvalidArgument(f"{name} must be in {left}{low:g}, {hi}{right}{suffix}, got {shown}")


def member(value, enumeration: Type[enum.IntEnum], name: str,
           refused: Optional[dict] = None) -> enum.IntEnum:
    """The enum member for ``value`` (a member of it or its integer code).

    A member of another enumeration, a string or a non-integral number is refused rather than
    truncated (21.7 is not MOTION_TYPE_PTP, CartesianPlane.XZ is not CartesianDOF.Y)."""
    try:
        if isinstance(value, enum.Enum) and not isinstance(value, enumeration):
            raise TypeError("a member of another enumeration")
        if isinstance(value, (str, bytes)) or float(value) != int(value):
            raise ValueError("not an integer code")
        item = enumeration(int(value))
    except (TypeError, ValueError, OverflowError):
        names = ", ".join(f"{m.name}={m.value}" for m in _canonical(enumeration))
        raise InvalidArgument(f"{name} must be one of {names}; got {value!r}") from None
    if refused and item in refused:
        raise InvalidArgument(f"{name} {item.name} is not available: {refused[item]}")
    return item


def integer(value, name: str, low: int, high: int) -> int:
    number = scalar(value, name)
    if number != round(number) or not low <= number <= high:
        raise InvalidArgument(f"{name} must be an integer in [{low}, {high}], got {value!r}")
    return int(number)


def joint_positions(position, name: str = "position") -> np.ndarray:
    """Seven joint angles in rad, NaN meaning "keep", each within the iiwa joint limits (a value
    beyond a limit by float32 rounding, e.g. a float32 array at ±175°, is sent as the limit)."""
    q, outside = snap_to_limits(vector(position, 7, name, allow_nan=True), -JOINT_LIMITS, JOINT_LIMITS)
    if outside.any():
        joints = ", ".join(f"A{i + 1}={q[i]:.4f} (limit ±{JOINT_LIMITS[i]:.4f})" for i in np.flatnonzero(outside))
        raise InvalidArgument(f"{name} outside the joint limits [rad]: {joints}")
    return q


def _canonical(enumeration):
    seen = set()
    for member_ in enumeration.__members__.values():
        if member_.value not in seen:
            seen.add(member_.value)
            yield member_
