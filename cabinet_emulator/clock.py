"""The three clocks that decide when the arm ticks.

* ``realtime``: a thread keeps simulated time on the wall clock (the daemon's default).
* ``fast``: a thread ticks as fast as the CPU allows.
* ``manual``: nothing ticks until the host calls ``advance(seconds)`` (tests, studies, learning),
  except that a synchronous motion simulates itself to its end, since its reply waits for it.

Every tick happens under the cabinet's lock, the same one command handling takes, so a command
never sees the arm half-way through a control cycle.
"""

from __future__ import annotations

import logging
import math
import threading
import time
from typing import Callable, Optional

__all__ = ["Clock", "ManualClock", "ThreadedClock", "make_clock", "CLOCKS"]

log = logging.getLogger("cabinet_emulator.clock")

CLOCKS = ("realtime", "fast", "manual")


class Clock:
    """Base: owns the tick function and the lock; subclasses decide when ticks happen."""

    name = "clock"

    def __init__(self, tick: Callable[[], None], dt: float, lock: threading.RLock) -> None:
        self.tick = tick
        self.dt = dt
        self.lock = lock

    def start(self) -> None:
        pass

    def stop(self) -> None:
        pass

    def wait_for(self, done: Callable[[], bool], limit: float,
                 abort: Optional[Callable[[], bool]] = None) -> bool:
        """Block until ``done()`` (checked under the lock); False if ``limit`` simulated seconds
        passed or ``abort()`` became true first."""
        raise NotImplementedError


class ManualClock(Clock):
    name = "manual"

    def advance(self, seconds: float) -> int:
        """Run ``seconds`` of simulated time (rounded to whole ticks); returns the ticks run."""
        if not (math.isfinite(seconds) and seconds >= 0):
            raise ValueError(f"seconds must be finite and ≥ 0, got {seconds!r}")
        ticks = int(round(seconds / self.dt))
        with self.lock:
            for _ in range(ticks):
                self.tick()
        return ticks

    def wait_for(self, done, limit, abort=None) -> bool:
        ticks_left = int(math.ceil(limit / self.dt))
        while ticks_left > 0:
            with self.lock:
                # Check often enough to end a motion within one tick of its end.
                for _ in range(min(ticks_left, 10)):
                    if done():
                        return True
                    self.tick()
                    ticks_left -= 1
            if abort is not None and abort():
                return False
        with self.lock:
            return done()


class ThreadedClock(Clock):
    """A simulation thread; ``realtime`` paces it to the wall clock, otherwise it runs flat out."""

    def __init__(self, tick, dt, lock, realtime: bool = True) -> None:
        super().__init__(tick, dt, lock)
        self.realtime = realtime
        self.name = "realtime" if realtime else "fast"
        self._running = threading.Event()
        self._thread: Optional[threading.Thread] = None
        self.ticks = 0
        self.overruns = 0        # realtime: times the simulation fell behind and skipped ahead
        #: Called under the lock after each batch of ticks (the cabinet precomputes its state there).
        self.after_ticks = None

    def start(self) -> None:
        if self._thread is not None:
            return
        self._running.set()
        self._thread = threading.Thread(target=self._run, name=f"sim-{self.name}", daemon=True)
        self._thread.start()

    def stop(self) -> None:
        self._running.clear()
        if self._thread is not None:
            self._thread.join(timeout=5.0)
            self._thread = None

    def _run(self) -> None:
        dt, lock, tick = self.dt, self.lock, self.tick
        origin = time.perf_counter()
        done_ticks = 0
        while self._running.is_set():
            if self.realtime:
                due = int((time.perf_counter() - origin) / dt) - done_ticks
                if due <= 0:
                    time.sleep(dt * 0.5)
                    continue
                if due > 200:  # more than 0.2 s behind: skip ahead rather than race to catch up
                    self.overruns += 1
                    done_ticks += due - 1
                    due = 1
            else:
                due = 10
            with lock:
                for _ in range(due):
                    tick()
                if self.after_ticks is not None:
                    self.after_ticks()
            done_ticks += due
            self.ticks += due
            if not self.realtime:
                time.sleep(0)  # let command handling take the lock between batches

    def wait_for(self, done, limit, abort=None) -> bool:
        start = self.ticks
        while True:
            with self.lock:
                if done():
                    return True
            if abort is not None and abort():
                return False
            if (self.ticks - start) * self.dt > limit or not self._running.is_set():
                return False
            time.sleep(0.0005)


def make_clock(name: str, tick, dt: float, lock) -> Clock:
    if name == "manual":
        return ManualClock(tick, dt, lock)
    if name in ("realtime", "fast"):
        return ThreadedClock(tick, dt, lock, realtime=(name == "realtime"))
    raise ValueError(f"clock must be one of {CLOCKS}, got {name!r}")
