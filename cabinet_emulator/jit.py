"""Compiled arithmetic for the control tick: numba's ``njit``, cached on disk.

A control tick is a few hundred floating-point operations on 6- and 7-vectors. In numpy every
call costs a few tenths of a microsecond whatever it computes, so the tick's laws and the chain's
kinematics are written as plain loops and compiled (``jit``). Compiling takes seconds, so the
machine code is cached on disk and only the first run after an install (or a change of the
source) compiles.

Where the cache goes: numba's own choice, the ``__pycache__`` beside this package's sources or,
when that is read-only, numba's user-wide cache (``~/.cache/numba``); ``NUMBA_CACHE_DIR`` overrides
both. When neither default is writable (a read-only install and no writable home, as in some
containers), a directory of the temporary folder is used, so that a read-only installation still
caches instead of failing on import.

``NUMBA_DISABLE_JIT=1`` runs the same functions as Python (slowly), for debugging.
"""

from __future__ import annotations

import getpass
import os
import tempfile

import numba
from numba.core import caching

__all__ = ["jit"]


def _numba_finds_a_place() -> bool:
    """Whether numba's default locators (in-tree, then user-wide) can cache a function of this
    package (numba has spelt their names with and without a leading underscore)."""
    for name in ("InTreeCacheLocator", "_InTreeCacheLocator", "UserWideCacheLocator", "_UserWideCacheLocator"):
        locator = getattr(caching, name, None)
        if locator is not None and locator.from_function(_choose_cache_dir, __file__) is not None:
            return True
    return False


def _choose_cache_dir() -> None:
    if numba.config.CACHE_DIR or _numba_finds_a_place():
        return
    user = os.getuid() if hasattr(os, "getuid") else getpass.getuser()
    numba.config.CACHE_DIR = os.path.join(tempfile.gettempdir(), f"libiiwa-numba-{user}")


_choose_cache_dir()


def jit(function):
    """Compile ``function`` in nopython mode with the on-disk cache (IEEE arithmetic, no fastmath:
    the simulation must repeat to the last digit)."""
    return numba.njit(cache=True, nogil=True)(function)
