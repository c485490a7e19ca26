"""An exchange interrupted by a real signal: every command still gets its own reply.

A script presses Ctrl-C during a synchronous motion (the reply not read yet), catches the
KeyboardInterrupt and goes on. The reply the cabinet still owes must not be taken for the next
command's. Here a real SIGINT is delivered to the main thread while it waits: the emulator's
control tick (manual clock) blocks on a gate once the synchronous PTP has started, so the motion is
in progress and the reply cannot come before the signal, whatever the machine's speed; it sends
the signal itself (pthread_kill to the main thread) and then waits for the test to open the gate.
Which reply belongs to which command is told from its content, never from timing.
"""

from __future__ import annotations

import signal
import threading

import numpy as np
import pytest

from cabinet_emulator.emulator import Emulator
from libiiwa import CommandRejected, Error, ExecutionType, LinkClosed, LinkTimeout

pytestmark = [pytest.mark.timeout(60),
              pytest.mark.skipif(not hasattr(signal, "pthread_kill"), reason="needs POSIX signals")]

WAIT = 20.0   # s, wall clock: only so that a bug fails instead of hanging


class GatedTicks:
    """Hold the emulator's ticks at the first one of a running motion: SIGINT the main thread,
    then wait for ``open()``."""

    def __init__(self, emulator: Emulator) -> None:
        self.emulator = emulator
        self.reached = threading.Event()
        self._open = threading.Event()
        self._main = threading.main_thread().ident
        clock = emulator.cabinet.clock
        self._tick = clock.tick
        clock.tick = self._gated_tick

    def _gated_tick(self) -> None:
        if not self._open.is_set() and self.emulator.arm.motion_active:
            if not self.reached.is_set():
                self.reached.set()
                signal.pthread_kill(self._main, signal.SIGINT)
            self._open.wait(WAIT)
        self._tick()

    def open(self) -> None:
        self._open.set()


@pytest.fixture
def sigint_raises_keyboard_interrupt():
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    yield
    signal.signal(signal.SIGINT, previous)


def _interrupted_ptp(emulator, iiwa, target):
    """A synchronous PTP to ``target`` interrupted by SIGINT while the arm moves; returns the gate."""
    gate = GatedTicks(emulator)
    assert iiwa.set_execution_type(ExecutionType.SYNCHRONOUS)
    with pytest.raises(KeyboardInterrupt):
        iiwa.command_joint_position(target)
    assert gate.reached.is_set()          # the signal came while the motion was running
    return gate


def _target(emulator):
    target = emulator.cabinet.home.copy()
    target[0] += 0.6                      # J1 0.6 rad: ~0.6 s at full speed
    return target


def test_after_an_interrupted_synchronous_motion_each_command_gets_its_own_reply(sigint_raises_keyboard_interrupt):
    """The case the issue found: set_tool(3) on a cabinet without tools got the PTP's status 1,
    and the next call got set_tool's refusal."""
    with Emulator(scene="none") as emulator:
        iiwa = emulator.client(timeout=WAIT)
        target = _target(emulator)
        gate = _interrupted_ptp(emulator, iiwa, target)
        gate.open()                       # the PTP runs to its end; its reply is still owed
        with pytest.raises(CommandRejected) as refused:
            iiwa.set_tool(3)              # no tools: index 3 is beyond the list
        assert refused.value.command == 400 and refused.value.error == Error.VALUE_ERROR
        assert refused.value.is_new
        state = iiwa.state()              # a poll's own reply: status 0, the arm at the PTP's goal
        assert not state.command_status and state.last_error == Error.VALUE_ERROR
        assert not state.has_active_motion
        np.testing.assert_allclose(state.joint_position, target, atol=1e-3)
        assert iiwa.set_desired_joint_velocity_rel(0.5) is True
        assert emulator.cabinet.settings.joint_velocity_rel == 0.5


def test_a_stop_sent_after_the_interrupt_takes_effect_when_the_synchronous_motion_ends(
        sigint_raises_keyboard_interrupt):
    """As on the Java application, which reads no command during a synchronous motion: the stop
    waits for the motion's reply (read and dropped), so the PTP still reaches its goal."""
    with Emulator(scene="none") as emulator:
        iiwa = emulator.client(timeout=WAIT)
        target = _target(emulator)
        gate = _interrupted_ptp(emulator, iiwa, target)
        opener = threading.Timer(0.05, gate.open)   # whenever it opens, the order is the same
        opener.start()
        try:
            assert iiwa.command_stop() is True
        finally:
            opener.join()
        state = iiwa.state()
        assert not state.has_active_motion
        np.testing.assert_allclose(state.joint_position, target, atol=1e-3)


def test_an_owed_reply_that_does_not_come_in_time_closes_the_link(sigint_raises_keyboard_interrupt):
    with Emulator(scene="none") as emulator:
        iiwa = emulator.client(timeout=0.5)
        gate = _interrupted_ptp(emulator, iiwa, _target(emulator))
        try:
            with pytest.raises(LinkTimeout, match="interrupted exchange"):
                iiwa.set_tool(3)          # the gate stays shut: the PTP's reply cannot come
        finally:
            gate.open()
        with pytest.raises(LinkClosed, match="interrupted exchange"):
            iiwa.state()                  # closed for good, and says why
