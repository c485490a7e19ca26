"""Helpers for the end-to-end tests of the cabinet emulator (import them explicitly).

Every test talks to a real `Emulator` over loopback TCP with the manual clock, so simulated time
only moves when the test calls ``advance``: results do not depend on the machine's speed. Wall-clock
time appears only as generous bounds on waits that must not hang (``WAIT``), never in an assertion.

* fixtures ``emulator`` / ``make_emulator``, ``iiwa`` (a strict `LibIiwa`) and ``raw`` (a `RawPeer`);
* `RawPeer` sends frames the client refuses to build (NaN, negative, fractional, huge codes,
  out-of-range values, FRI, periodical) through the same `Codec` as the client;
* `record` steps the simulation one control tick at a time and returns a `Trace` of what the
  plant did, read directly from the emulator between ticks;
* `run_until_idle` advances until the cabinet reports no active motion, polling over TCP.
"""

from __future__ import annotations

import math
import socket
import time
from dataclasses import dataclass
from typing import Callable, List, Optional

import numpy as np
import pytest

from cabinet_emulator.emulator import Emulator
from libiiwa.link import read_exactly
from libiiwa.protocol import COMMAND_LENGTH, Codec
from libiiwa.state import RobotState
from libiiwa.transforms import abc_to_matrix

__all__ = [
    "WAIT", "DT", "RawPeer", "Trace", "record", "run_until_idle", "wait_until",
    "wait_for_session_end", "rotation_angle", "settings_snapshot",
    "emulator", "make_emulator", "iiwa", "raw",
]

#: Wall-clock bound of one exchange or wait (s): only there so that a bug fails instead of hanging.
WAIT = 20.0
#: The emulator's control tick (s).
DT = 1e-3


# ------------------------------------------------------------------------------------ raw frames

class RawPeer:
    """A plain TCP peer of the emulator: any 8 values in, the 38 decoded values out."""

    def __init__(self, address, double_precision: bool = False) -> None:
        self.codec = Codec(double_precision)
        self.sock = socket.create_connection(address, timeout=WAIT)
        self.sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)

    def frame(self, values) -> np.ndarray:
        """Send ``values`` (padded with zeros to 8) as one command frame; the raw state frame."""
        values = [float(v) for v in values]
        values += [0.0] * (COMMAND_LENGTH - len(values))
        self.sock.sendall(self.codec.encode_command(values))
        reply = read_exactly(self.sock, self.codec.state_size, time.monotonic() + WAIT)
        return self.codec.decode_state(reply)

    def send(self, code, *args) -> RobotState:
        return RobotState.from_frame(self.frame([code, *args]))

    def poll(self) -> RobotState:
        return self.send(0)

    def close(self) -> None:
        try:
            self.sock.shutdown(socket.SHUT_RDWR)
        except OSError:
            pass
        self.sock.close()


# ------------------------------------------------------------------------------------- fixtures

@pytest.fixture
def make_emulator():
    """``make_emulator(**options)`` → a started Emulator (manual clock), closed after the test."""
    made: List[Emulator] = []

    def make(**options) -> Emulator:
        emulator = Emulator(**options).start()
        made.append(emulator)
        return emulator

    yield make
    for emulator in made:
        emulator.close()


@pytest.fixture
def emulator(make_emulator) -> Emulator:
    return make_emulator()


@pytest.fixture
def iiwa(emulator):
    """A strict LibIiwa connected to ``emulator`` (refusals raise CommandRejected)."""
    return emulator.client(timeout=WAIT)


@pytest.fixture
def raw(emulator):
    peer = RawPeer(emulator.address, emulator.double_precision)
    yield peer
    peer.close()


# ------------------------------------------------------------------------------- waiting, time

def wait_until(predicate: Callable[[], bool], what: str, limit: float = WAIT) -> None:
    """Wait (wall clock, bounded) for something another thread does, e.g. the server noticing a
    closed connection. Only a hang fails; how long it took is never checked."""
    deadline = time.monotonic() + limit
    while not predicate():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out waiting for {what}")
        time.sleep(0.001)


def wait_for_session_end(emulator: Emulator) -> None:
    """After a client closed: wait until the server has ended that session (stopped the arm and
    dropped the peer), so the next client is served and no tick runs before the stop."""
    wait_until(lambda: emulator.server._peer is None, "the server to end the session")


def run_until_idle(emulator: Emulator, poll: Callable[[], RobotState], step: float = 0.01,
                   limit: float = 20.0) -> float:
    """Advance in ``step`` s until the cabinet reports no active motion (asked over TCP with
    ``poll``); returns the simulated seconds it took."""
    start = emulator.world.time
    while poll().has_active_motion:
        if emulator.world.time - start > limit:
            raise AssertionError(f"motion still active after {limit} s of simulated time")
        emulator.advance(step)
    return emulator.world.time - start


# ---------------------------------------------------------------------------------------- traces

@dataclass
class Trace:
    """What the simulated arm did over n control ticks, read from the emulator between ticks.

    ``q``, ``qd``, ``tcp_position`` (m), ``tcp_rotation`` have n + 1 rows: the plant state before
    the first tick and after each tick, at ``time``. ``ref_q``, ``ref_qd``, ``ref_qdd`` (the joint
    reference the controller followed during tick k, i.e. the reference for time[k]), ``torque``
    (motor torque applied during tick k, after clipping) and ``active`` have n rows.
    """

    time: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    tcp_position: np.ndarray
    tcp_rotation: np.ndarray
    tcp_velocity: np.ndarray
    ref_q: np.ndarray
    ref_qd: np.ndarray
    ref_qdd: np.ndarray
    torque: np.ndarray
    active: np.ndarray

    @property
    def tracking_error(self) -> np.ndarray:
        """|q_ref(t_k) − q(t_k)| per tick and joint: the controller's error against the
        reference of the same instant (arm.reference after a tick is the one for the tick's
        start, so comparing it with the post-tick q would add a lag of one tick, q̇·1 ms)."""
        return np.abs(self.ref_q - self.q[:-1])

    def tcp_speed(self) -> np.ndarray:
        return np.linalg.norm(self.tcp_velocity, axis=1)

    def assert_within_limits(self, model) -> None:
        """Joint positions inside the model's range and no motor torque ever clipped: applied
        torques stay strictly below tau_max, so the controller never asked for more."""
        assert (self.q >= model.q_min).all() and (self.q <= model.q_max).all(), "joint range left"
        peak = np.abs(self.torque).max(axis=0)
        assert (peak < model.tau_max).all(), f"torque limit hit: peak {peak} vs {model.tau_max}"


def record(emulator: Emulator, seconds: float, between: Optional[Callable[[int], None]] = None,
           until_idle: bool = False) -> Trace:
    """Advance ``seconds`` one tick at a time and trace the plant. ``between(k)`` runs before tick
    k (e.g. to send a command over TCP at a chosen instant); ``until_idle`` ends the trace early,
    at the first tick after which no motion is active any more."""
    world, arm, model, lock = emulator.world, emulator.arm, emulator.model, emulator.cabinet.lock
    rows = {name: [] for name in ("time", "q", "qd", "p", "R", "v", "ref_q", "ref_qd", "ref_qdd",
                                  "torque", "active")}

    def sample():
        q, qd = world.q, world.qd
        p, r = model.tcp_pose(q)
        rows["time"].append(world.time)
        rows["q"].append(q)
        rows["qd"].append(qd)
        rows["p"].append(p)
        rows["R"].append(r)
        rows["v"].append(model.jacobian(q)[:3] @ qd)

    ticks = int(round(seconds / DT))
    with lock:
        sample()
    for k in range(ticks):
        if between is not None:
            between(k)
        emulator.advance(DT)
        with lock:
            rows["ref_q"].append(np.array(arm.reference.q))
            rows["ref_qd"].append(np.array(arm.reference.qd))
            rows["ref_qdd"].append(np.array(arm.reference.qdd))
            rows["torque"].append(world.applied_torque)
            rows["active"].append(arm.motion_active)
            sample()
        if until_idle and not rows["active"][-1]:
            break
    a = {name: np.array(values) for name, values in rows.items()}
    return Trace(a["time"], a["q"], a["qd"], a["p"], a["R"], a["v"], a["ref_q"], a["ref_qd"],
                 a["ref_qdd"], a["torque"], a["active"])


# --------------------------------------------------------------------------------------- helpers

def rotation_angle(r_a, r_b) -> float:
    """Angle (rad) of the rotation between two rotation matrices (or A, B, C triples)."""
    r_a = abc_to_matrix(r_a) if np.shape(r_a) == (3,) else np.asarray(r_a)
    r_b = abc_to_matrix(r_b) if np.shape(r_b) == (3,) else np.asarray(r_b)
    cosine = (np.trace(r_a.T @ r_b) - 1.0) / 2.0
    return float(math.acos(min(1.0, max(-1.0, cosine))))


def settings_snapshot(cabinet) -> dict:
    """The cabinet's settings and stop conditions as plain comparable values, without the last
    error (which a refusal is meant to change)."""

    def plain(value):
        if isinstance(value, np.ndarray):
            return tuple(value.tolist())
        if hasattr(value, "__dataclass_fields__"):
            return {name: plain(getattr(value, name)) for name in value.__dataclass_fields__}
        return value

    snapshot = plain(cabinet.settings)
    snapshot.pop("last_error")
    conditions = cabinet.conditions
    snapshot["conditions"] = {name: plain(getattr(conditions, name)) for name in (
        "force_enabled", "force_threshold", "force_tolerance", "torque_enabled", "torque_lower",
        "torque_upper")}
    snapshot["tcp"] = tuple(cabinet.model.T_flange_tcp.ravel().tolist())
    return snapshot
