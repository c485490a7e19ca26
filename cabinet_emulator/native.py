"""MuJoCo's step for compiled code: its C function, called from a numba loop over control ticks,
and live views of the mjData fields such a loop must read between steps.

A control tick in Python pays about a microsecond for every crossing into compiled code or
MuJoCo, a dozen times a tick; a loop over ticks in compiled code pays none of it. MuJoCo's Python
bindings cannot be called from there, so the loop calls ``mj_step`` in the library the bindings
loaded (``MjModel._address`` and ``MjData._address`` are the C structs), and reads the counts of
contacts and constraint rows and the simulated time from mjData through numpy views at their
offsets in the struct.

Those offsets come from MuJoCo's own description of its structs (``mujoco.introspect``), laid out
by ctypes, and are checked against the bindings' values before they are used (``Counters.check``):
should a MuJoCo release lay mjData out otherwise than its description says, the check fails and
the emulator runs its ticks in Python, as with ``NUMBA_DISABLE_JIT=1``.
"""

from __future__ import annotations

import ctypes
import glob
import logging
import os
from typing import Optional

import mujoco
import numba
import numpy as np
from llvmlite import ir
from numba import types
from numba.extending import intrinsic

__all__ = ["Counters", "counters", "step_function", "mj_step"]

_log = logging.getLogger("cabinet_emulator.native")

_SCALARS = {
    "int": ctypes.c_int, "mjtNum": ctypes.c_double, "mjtByte": ctypes.c_ubyte, "mjtBool": ctypes.c_ubyte,
    "mjtSize": ctypes.c_uint64, "size_t": ctypes.c_size_t, "uintptr_t": ctypes.c_size_t,
}
# mjData's fields from its start to these (in this order in every MuJoCo 3.x and 4.x so far).
_COUNTS = ("ncon", "ne", "nf", "nl", "nefc")


def _ctype(node, structs):
    from mujoco.introspect import ast_nodes

    if isinstance(node, ast_nodes.ArrayType):
        inner = _ctype(node.inner_type, structs)
        for extent in reversed(node.extents):
            inner = inner * extent
        return inner
    if isinstance(node, ast_nodes.PointerType):
        return ctypes.c_void_p
    name = node.name
    if name in _SCALARS:
        return _SCALARS[name]
    if name in structs.STRUCTS:
        return _struct(name, structs)
    raise KeyError(name)


def _struct(name: str, structs, until: Optional[str] = None):
    fields = []
    for field in structs.STRUCTS[name].fields:
        fields.append((field.name, _ctype(field.type, structs)))
        if field.name == until:
            break
    return type(name, (ctypes.Structure,), {"_fields_": fields})


def _offsets() -> Optional[dict]:
    """Byte offsets of the counts and of ``time`` in mjData, from MuJoCo's description of it."""
    try:
        from mujoco.introspect import structs

        layout = _struct("mjData", structs, until="time")
        offsets = {name: getattr(layout, name).offset for name in _COUNTS + ("time",)}
    except (ImportError, KeyError, AttributeError) as error:
        _log.info("mjData's layout is not described (%s): control ticks run in Python", error)
        return None
    start = offsets["ncon"]
    if [offsets[name] for name in _COUNTS] != [start + 4 * i for i in range(len(_COUNTS))]:
        return None
    return offsets


_OFFSETS = _offsets()


class Counters:
    """Live views of one MjData's contact and constraint-row counts (``counts``: ncon, ne, nf, nl,
    nefc as int32) and of its simulated time (``time``, one float64), valid for the MjData's
    lifetime (the struct does not move)."""

    def __init__(self, data: mujoco.MjData, offsets: dict) -> None:
        self._data = data      # keeps the struct alive as long as the views
        address = data._address
        self.counts = np.ctypeslib.as_array((ctypes.c_int32 * len(_COUNTS)).from_address(address + offsets["ncon"]))
        self.time = np.ctypeslib.as_array((ctypes.c_double * 1).from_address(address + offsets["time"]))

    def check(self) -> bool:
        """Whether the views read what the bindings read."""
        d = self._data
        return self.counts.tolist() == [d.ncon, d.ne, d.nf, d.nl, d.nefc] and float(self.time[0]) == d.time


def _library_path() -> Optional[str]:
    found = sorted(glob.glob(os.path.join(os.path.dirname(mujoco.__file__), "libmujoco.so*")))
    return found[0] if found else None


def _step_address() -> Optional[int]:
    path = _library_path()
    if path is None or numba.config.DISABLE_JIT:
        return None
    try:
        library = ctypes.CDLL(path)   # the library the bindings loaded: the same one, not a copy
        return ctypes.cast(library.mj_step, ctypes.c_void_p).value
    except (OSError, AttributeError) as error:
        _log.info("MuJoCo's C library is not callable here (%s): control ticks run in Python", error)
        return None


_STEP = _step_address()


def step_function() -> Optional[int]:
    """The address of MuJoCo's ``mj_step``, or None where compiled code cannot call it."""
    return _STEP


# The offsets that have read what the bindings read, in states with contacts and limit rows: the
# layout is the library's, the same for every model, so it is probed once per process.
_VERIFIED: Optional[dict] = None


def counters(model: mujoco.MjModel, data: mujoco.MjData) -> Optional[Counters]:
    """Counters for ``data``, checked against the bindings on ``data`` itself and, the first time
    (per process and offsets), in states of a scratch copy of ``model`` that have contacts and
    constraint rows; None when they do not read what the bindings read."""
    global _VERIFIED
    if _OFFSETS is None or _STEP is None:
        return None
    live = Counters(data, _OFFSETS)
    if _VERIFIED == _OFFSETS:
        return live if live.check() else None
    if not _layout_reads_right(model, live):
        return None
    _VERIFIED = dict(_OFFSETS)
    return live


def _layout_reads_right(model: mujoco.MjModel, live: Counters) -> bool:
    probe = mujoco.MjData(model)
    scratch = Counters(probe, _OFFSETS)
    rng = np.random.default_rng(0)
    low = np.where(model.jnt_limited, model.jnt_range[:, 0], -np.pi)
    high = np.where(model.jnt_limited, model.jnt_range[:, 1], np.pi)
    checks, seen = [live.check()], np.zeros(len(_COUNTS), dtype=bool)
    for _ in range(20):
        # Joint positions up to 20 % beyond the ranges: limits engage, links collide.
        probe.qpos[:] = 0.0
        for j in range(model.njnt):
            if model.jnt_type[j] == mujoco.mjtJoint.mjJNT_HINGE or model.jnt_type[j] == mujoco.mjtJoint.mjJNT_SLIDE:
                span = high[j] - low[j]
                probe.qpos[model.jnt_qposadr[j]] = rng.uniform(low[j] - 0.2 * span, high[j] + 0.2 * span)
        probe.time = float(rng.uniform(0.0, 100.0))
        mujoco.mj_forward(model, probe)
        checks.append(scratch.check())
        seen |= scratch.counts != 0
    # Contacts and limit rows must have been seen, or zeros alone would have been compared.
    if not all(checks) or not (seen[0] and seen[3]):
        _log.warning("mjData's fields are not where MuJoCo %s describes them: control ticks run in Python",
                     mujoco.__version__)
        return False
    return True


@intrinsic
def mj_step(typingctx, function, model, data):
    """``mj_step(model, data)`` through the C function at address ``function`` (``step_function()``),
    the structs at addresses ``model`` and ``data``; compiled code only."""
    signature = types.void(types.uint64, types.uint64, types.uint64)

    def codegen(context, builder, sig, args):
        address, m, d = args
        pointer = ir.IntType(8).as_pointer()
        prototype = ir.FunctionType(ir.VoidType(), [pointer, pointer])
        callee = builder.inttoptr(address, prototype.as_pointer())
        builder.call(callee, [builder.inttoptr(m, pointer), builder.inttoptr(d, pointer)])
        return context.get_dummy_value()

    return signature, codegen
