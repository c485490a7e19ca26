"""How the cabinet refuses a command, and the argument checks that lead to it."""

from __future__ import annotations

import math
from typing import Optional

import numpy as np

from libiiwa.protocol import Error

__all__ = ["Refused", "check_finite", "check_range", "check_index", "round_half_up"]


class Refused(Exception):
    """A command is refused: status 0 with ``error`` (None keeps the sticky code, as the original
    does for some refusals)."""

    def __init__(self, error: Optional[Error], reason: str) -> None:
        super().__init__(reason)
        self.error = error


def check_finite(values, what: str) -> np.ndarray:
    array = np.atleast_1d(np.asarray(values, dtype=np.float64))
    if not np.isfinite(array).all():
        raise Refused(Error.VALUE_ERROR, f"{what} must be finite, got {array.tolist()}")
    return array


def check_range(values, what: str, low: float, high: float = math.inf, low_open: bool = False) -> np.ndarray:
    """Every value finite and in [low, high] (or (low, high]); NaN never passes."""
    array = np.atleast_1d(np.asarray(values, dtype=np.float64))
    ok = np.isfinite(array) & ((array > low) if low_open else (array >= low)) & (array <= high)
    if not ok.all():
        bracket = "(" if low_open else "["
        raise Refused(Error.VALUE_ERROR, f"{what} must be in {bracket}{low:g}, {high:g}], got {array.tolist()}")
    return array


def round_half_up(value: float) -> int:
    """Java's Math.round, as the original rounds codes and indices: ties go towards +∞ (Python's
    round() would send 102.5 to 102 and 6.5 to 6, the original to 103 and 7). Finite values only."""
    return int(math.floor(value + 0.5))


def check_index(value: float, count: int, what: str, error: Error = Error.VALUE_ERROR) -> int:
    """A rounded index in 0..count-1 (the original rounds the value it receives)."""
    if not math.isfinite(value) or not 0 <= round_half_up(value) < count:
        raise Refused(error, f"{what} index {value} not in 0..{count - 1}")
    return round_half_up(value)
