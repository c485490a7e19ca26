"""The three clocks that decide when the arm ticks.

* ``realtime``: simulated time follows the wall clock (the daemon's default).
* ``fast``: ticks as fast as the CPU allows.
* ``manual``: nothing ticks until the host calls ``advance(seconds)`` (tests, studies, learning),
  except that a synchronous motion simulates itself to its end, since its reply waits for it.

No clock has a thread of its own. Whoever serves the cabinet calls ``run()`` whenever it has
nothing else to do (the server between two commands, a caller waiting for a synchronous motion):
the clock runs the ticks that are due and says how long the caller may wait before the next one.
So the daemon is one thread that serves its socket between ticks, and a poll that arrives is
answered by the thread that was waiting for it, without a hand-off between threads.

Every tick happens under the cabinet's lock, the same one command handling takes, so a command
(or a host's ``advance()``, from its own thread) never sees the arm half-way through a control cycle.
"""

from __future__ import annotations

import logging
import math
import threading
import time
from typing import Callable, Optional

__all__ = ["Clock", "ManualClock", "RealtimeClock", "FastClock", "make_clock", "CLOCKS"]

log = logging.getLogger("cabinet_emulator.clock")

CLOCKS = ("realtime", "fast", "manual")

#: The ticks a synchronous motion on the manual clock runs between looks at its peer.
MANUAL_BATCH = 10
#: The fast clock's batch of ticks between looks at the socket [s of wall clock]: a poll waits at
#: most this (and one FAST_CHUNK of ticks) for its answer, and a look costs ~2 µs, ~2 % of a batch.
FAST_BATCH = 1e-4
#: Ticks the fast clock runs between two looks at the wall clock.
FAST_CHUNK = 5
#: Real time more than this many ticks behind skips ahead rather than race to catch up.
MAX_LAG = 200
#: Real time behind catches up this many ticks at a time, looking at the socket in between: a
#: command that arrives meanwhile waits for a few ticks, not for the whole lag.
CATCH_UP_BATCH = 4


class Clock:
    """Base: owns the tick function and the lock; subclasses decide when ticks happen.

    ``tick`` is looked up anew for every batch of ticks (a test may replace it on the instance)."""

    name = "clock"

    def __init__(self, tick: Callable[[], None], dt: float, lock: threading.RLock,
                 ticks: Optional[Callable[[int], None]] = None) -> None:
        self.tick = tick
        self._given_tick = tick
        #: Runs a given number of ticks at once (the arm may run several in one compiled loop);
        #: a batch uses it while ``tick`` is the one given.
        self.run_ticks = ticks
        self.dt = dt
        self.lock = lock
        self.ticks = 0
        #: Called under the lock after each batch of ticks (the cabinet precomputes its state there).
        self.after_ticks: Optional[Callable[[], None]] = None

    def start(self) -> None:
        """Simulated time starts (again) from now."""

    def run(self, waiting: Optional[Callable[[], bool]] = None) -> Optional[float]:
        """Run the ticks that are due now; return how long [s] until more are due, None for "not
        until a command or the host moves time on". ``waiting``, when a synchronous motion's reply
        waits for simulated time, is true once that motion has ended."""
        raise NotImplementedError

    def _batch(self, count: int) -> None:
        with self.lock:
            if self.run_ticks is not None and self.tick is self._given_tick:
                self.run_ticks(count)
            else:
                for _ in range(count):
                    self.tick()
            self.ticks += count
            if self.after_ticks is not None:
                self.after_ticks()


class ManualClock(Clock):
    name = "manual"

    def advance(self, seconds: float) -> int:
        """Run ``seconds`` of simulated time (rounded to whole ticks); returns the ticks run."""
        if not (math.isfinite(seconds) and seconds >= 0):
            raise ValueError(f"seconds must be finite and ≥ 0, got {seconds!r}")
        ticks = int(round(seconds / self.dt))
        self._batch(ticks)
        return ticks

    def run(self, waiting=None):
        if waiting is None:
            return None
        with self.lock:
            # Check before every tick: the reply goes out on the tick the motion ends.
            for _ in range(MANUAL_BATCH):
                if waiting():
                    break
                self.tick()
                self.ticks += 1
        return 0.0


class RealtimeClock(Clock):
    """Ticks when the wall clock says they are due; between them the caller may wait."""

    name = "realtime"

    def __init__(self, tick, dt, lock, ticks=None) -> None:
        super().__init__(tick, dt, lock, ticks)
        self.overruns = 0        # times the simulation fell behind and skipped ahead
        self._origin: Optional[float] = None
        self._done = 0           # ticks since the origin, counting skipped ones

    def start(self) -> None:
        with self.lock:
            self._origin, self._done = time.perf_counter(), 0

    def run(self, waiting=None):
        now, origin = time.perf_counter(), self._origin
        if origin is not None:     # mostly no tick is due yet: say when, without the lock
            left = origin + (self._done + 1) * self.dt - now
            if left > 0:
                return left
        with self.lock:     # callers in two threads (the server, an in-process peer) share the count
            now = time.perf_counter()
            if self._origin is None:
                self._origin = now
            due = int((now - self._origin) / self.dt) - self._done
            if due > 0:
                if due > MAX_LAG:
                    self.overruns += 1
                    self._done += due - 1
                    due = 1
                behind = due > CATCH_UP_BATCH
                count = CATCH_UP_BATCH if behind else due
                for _ in range(count):
                    self.tick()
                self.ticks += count
                self._done += count
                # The state is computed for the polls to come only once time has caught up.
                if not behind and self.after_ticks is not None:
                    self.after_ticks()
                if behind:
                    return 0.0
                now = time.perf_counter()
            return max(0.0, self._origin + (self._done + 1) * self.dt - now)


class FastClock(Clock):
    """Ticks flat out, in batches of about FAST_BATCH of wall clock."""

    name = "fast"

    def run(self, waiting=None):
        clock, tick = time.perf_counter, self.tick
        # A few ticks at a time through the arm's compiled loops where they apply (FAST_CHUNK
        # ticks of a servo in contact take about FAST_BATCH), one at a time where a test replaced tick.
        chunk = FAST_CHUNK if self.run_ticks is not None and tick is self._given_tick else 1
        with self.lock:
            end = clock() + FAST_BATCH
            count = 0
            while True:
                if chunk == 1:
                    tick()
                else:
                    self.run_ticks(chunk)
                count += chunk
                if clock() >= end:
                    break
            self.ticks += count
        return 0.0


def make_clock(name: str, tick, dt: float, lock, ticks=None) -> Clock:
    if name == "manual":
        return ManualClock(tick, dt, lock, ticks)
    if name == "realtime":
        return RealtimeClock(tick, dt, lock, ticks)
    if name == "fast":
        return FastClock(tick, dt, lock, ticks)
    raise ValueError(f"clock must be one of {CLOCKS}, got {name!r}")
