"""Fuzzing the emulated cabinet: any 8 values, any bytes, in both precisions.

Design decision 2: the emulator never crashes or hangs on any input. Each test drives an in-process
``Emulator`` (manual clock, so the simulation is deterministic and only moves when the test says)
over loopback TCP with frames no client would send, pipelined in batches over one connection, and
checks after every batch:

* every complete frame is answered by exactly one state frame of the right size, in order;
* every value of every state frame is finite, status and flags are 0/1 and the last error is one of
  −10…−16; the reported joint positions and velocities are within the model's limits;
* the plant, checked after *every control tick* (also those a synchronous motion runs inside its
  reply): joint positions within the limits, velocities within v_max, motor torques within
  tau_max, no NaN or inf anywhere in the MuJoCo state;
* the cabinet never hit an unexpected exception (it refuses those as "internal error", which keeps
  the daemon up but is a bug);
* the server thread is alive afterwards and a normal ``LibIiwa`` is served: a poll and a PTP that
  reaches its target.

Bounding the run time. With the manual clock a synchronous motion simulates itself to its end
inside the reply, so a frame "joint velocity 1e-4" followed by "synchronous" and a far PTP would be
hours of simulated time in one frame (correct behaviour: the real cabinet would take that long
too). The generators therefore (1) draw motion targets mostly near the home pose and (2) raise
*valid* velocity/acceleration/jerk limits below a floor to that floor (``bound_slow_limits``);
invalid values (≤ 0, NaN, inf, > 1) are sent unchanged. Very slow valid limits are covered on their
own in ``test_a_valid_but_very_slow_velocity_is_refused_cleanly``.

The frame generator and the state checks are reused by test_security.py and benchmarks/soak.py.
"""

from __future__ import annotations

import logging
import math
import socket
import time
from typing import List, Optional

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from cabinet_emulator.emulator import Emulator
from emulator_fixtures import RawPeer, wait_until
from cabinet_emulator.model import HOME
from libiiwa import LibIiwa
from libiiwa.link import read_exactly
from libiiwa.protocol import COMMAND_LENGTH, STATE_LENGTH, Codec, Command, Error, StateIndex

# Absurd arguments (1e300 mm, signalling-NaN garbage) make numpy warn about overflow inside the
# emulator before it refuses them; the refusal, not the warning, is what these tests check.
pytestmark = [pytest.mark.timeout(120), pytest.mark.filterwarnings("ignore::RuntimeWarning")]

HOST = "127.0.0.1"
WAIT = 60.0                       # s, wall-clock bound of one batch (only there so a hang fails)
CODES = sorted({int(c) for c in Command if c != Command.EMPTY})
ERRORS = np.arange(-16, -9)       # −16 … −10
HOME_Q = np.array(HOME, dtype=np.float64)
HOME_TCP_MM = np.array([556.41, 0.0, 397.73])   # the TCP (flange) at HOME, base frame
HOME_ABC = np.array([-math.pi, 0.0, -math.pi])

# Slack of the kinematic checks. Position: the position controller tracks a full-speed PTP to
# ~1e-4 rad and a target may lie exactly on a limit, so the arm may pass it by that much.
# Velocity: the reference never exceeds v_max; tracking adds well under 1 %. float32 frames add
# a relative rounding of 6e-8.
POSITION_MARGIN = 1e-3            # rad
VELOCITY_MARGIN = 0.02            # fraction of v_max

# Valid limits below these are raised to them (see the module docstring).
SLOW_FLOOR = {201: 0.3, 202: 0.3, 203: 0.3, 204: 100.0, 205: 100.0, 206: 100.0}

F32_MAX = float(np.finfo(np.float32).max)
SPECIAL = np.array([
    math.nan, math.inf, -math.inf, 0.0, -0.0, 1.0, -1.0, 0.5, -0.5, 0.4999999, 1e-30, -1e-30,
    F32_MAX, -F32_MAX, 3.5e38, -3.5e38, 1e300, -1e300, 1.7976931348623157e308,
    5e-324, -5e-324, 2.2250738585072014e-308, 1e-310, 1.4e-45, -1.4e-45, 1.1754943508222875e-38,
    2 ** 31, -(2 ** 31), 2 ** 63, 1e15, 123456789.0,
])
VALID_ENUMS = {301: [11, 12], 302: [31, 32, 33], 303: [21, 22, 23, 24], 304: [41, 42, 43, 44], 305: [51, 51, 51, 52]}
# Roughly the valid ranges of the parameters 221–243 (protocol.md §4.4), per argument slot 1–7.
PARAMETER_RANGES = {code: (np.array(low, dtype=float), np.array(high, dtype=float)) for code, low, high in [
    (221, [0] * 7, [5000] * 3 + [300] * 3 + [200]),
    (222, [0.1] * 6 + [0.3], [1] * 7),
    (223, [-50] * 6 + [0], [50] * 6 + [0]),
    (224, [0] * 6 + [-1], [500] * 6 + [1]),
    (225, [0] * 7, [2000] * 3 + [5] * 3 + [0]),
    (226, [0] * 7, [500] * 3 + [2] * 3 + [0]),
    (227, [0] * 7, [5000] * 7),
    (228, [0] * 7, [1] * 7),
    (229, [0] * 7, [50] * 6 + [0]),
    (230, [0] * 7, [15] * 6 + [0]),
    (231, [0] * 7, [360] * 6 + [0]),
    (232, [-20] * 6 + [0], [20] * 6 + [0]),
    (233, [0] * 7, [100] * 6 + [0]),
    (234, [0] * 7, [100] * 3 + [1] * 3 + [0]),
    (235, [0] * 7, [10] + [0] * 6), (236, [0] * 7, [5] + [0] * 6), (237, [0] * 7, [10] + [0] * 6),
    (238, [0] * 7, [5] + [0] * 6), (239, [-1] + [0] * 6, [1] + [0] * 6),
    (240, [-0.4, -20, 0, 0, 0, 0, 0], [5.4, 20, 300, 0, 0, 0, 0]),
    (241, [-0.4, 0, 0, 0, 0, 0, 0], [5.4, 15, 50, 300, 0, 0, 0]),
    (242, [-0.4, 0, 0, 0, 0, 0, 0], [2.4, 15, 50, 5000, 0, 0, 0]),
    (243, [-0.4, 0, 0, 0, 0, 0, 0], [2.4, 15, 50, 5000, 10, 0, 0]),
]}
ENUM_VALUES = np.array([0, 6, 7, 11, 12, 13, 20, 21, 22, 23, 24, 25, 30, 31, 32, 33, 34, 40, 41, 42,
                        43, 44, 45, 50, 51, 52, 53], dtype=np.float64)


# --------------------------------------------------------------------------------- generation

def bound_slow_limits(frame: np.ndarray) -> np.ndarray:
    """Raise a valid but very slow motion limit (201–206) to SLOW_FLOOR; see the module docstring."""
    code = frame[0]
    if math.isfinite(code) and code > 0:
        floor = SLOW_FLOOR.get(int(math.floor(code + 0.5)))
        if floor is not None:
            # What the cabinet will see after float32 rounding, when that is the precision.
            value = frame[1]
            if 0.0 < value < floor:
                frame[1] = floor
    return frame


class FrameGenerator:
    """Random command frames, seeded: real codes with near-home, boundary and absurd arguments,
    and codes no client sends (negative, NaN, ±inf, fractional, huge, unknown)."""

    def __init__(self, seed: int) -> None:
        self.rng = np.random.default_rng(seed)

    def value(self, size: int = 1) -> np.ndarray:
        """Any argument: special values, small, log-uniform magnitudes from 1e-320 to 1e308."""
        rng = self.rng
        kind = rng.integers(0, 5, size)
        out = np.empty(size)
        out[kind == 0] = rng.choice(SPECIAL, int((kind == 0).sum()))
        out[kind == 1] = rng.uniform(-10.0, 10.0, int((kind == 1).sum()))
        n = int((kind == 2).sum())
        out[kind == 2] = rng.choice([-1.0, 1.0], n) * 10.0 ** rng.uniform(-320.0, 308.0, n)
        out[kind == 3] = rng.choice(ENUM_VALUES, int((kind == 3).sum())) + \
            rng.choice([0.0, 0.0, 0.49, -0.49, 0.5, -0.5], int((kind == 3).sum()))
        out[kind == 4] = rng.uniform(0.0, rng.choice([1.0, 15.0, 300.0, 5000.0]), int((kind == 4).sum()))
        return out

    def code(self) -> float:
        rng = self.rng
        r = rng.random()
        if r < 0.72:
            return float(rng.choice(CODES))
        if r < 0.80:
            return float(rng.choice(CODES)) + float(rng.choice([0.49, -0.49, 0.5, -0.5, 1e-6, -0.5000001]))
        if r < 0.84:
            return 0.0
        return float(rng.choice([
            math.nan, math.inf, -math.inf, -1.0, -101.0, -1e30, 1e30, 1e38, F32_MAX, 0.4, -0.4,
            float(rng.integers(1, 1000)), float(rng.uniform(-500, 500)), -0.0, 5e-324, 1e300,
        ]))

    def frame(self) -> np.ndarray:
        rng = self.rng
        frame = np.zeros(COMMAND_LENGTH)
        code = frame[0] = self.code()
        args = self.value(7)
        rounded = int(math.floor(code + 0.5)) if math.isfinite(code) else None
        near = rng.random() < 0.7
        if rounded == 102 and near:
            keep = rng.random(7) < 0.15
            args = HOME_Q + rng.uniform(-0.4, 0.4, 7)
            args[keep] = math.nan
            if rng.random() < 0.1:
                args[rng.integers(7)] = self.value()[0]
        elif rounded == 103 and near:
            if rng.random() < 0.5:                            # absolute, near the home TCP
                args[:3] = HOME_TCP_MM + rng.uniform(-80.0, 80.0, 3)
                args[3:6] = HOME_ABC + rng.uniform(-0.2, 0.2, 3)
            else:                                             # small offsets (LIN_REL)
                args[:3] = rng.uniform(-40.0, 40.0, 3)
                args[3:6] = rng.uniform(-0.1, 0.1, 3)
            args[rng.random(7) < 0.15] = math.nan
        elif rounded == 104 and near:
            args[:3] = HOME_TCP_MM + rng.uniform(-60.0, 60.0, 3)
            args[3:6] = HOME_TCP_MM + rng.uniform(-60.0, 60.0, 3)
        elif rounded in (201, 202, 203) and near:
            args[0] = rng.uniform(0.0, 1.2)
        elif rounded in (204, 205, 206) and near:
            args[0] = rng.uniform(-100.0, 3000.0)
        elif rounded == 211 and near:
            args[:3] = rng.uniform(-5.0, 60.0, 3)
            args[3:6] = rng.uniform(-1.0, 20.0, 3)
        elif rounded == 212 and near:
            args[0] = float(rng.integers(-1, 8))
            args[1:3] = np.sort(rng.uniform(-60.0, 60.0, 2))[::rng.choice([1, -1])]
        elif rounded in (301, 302, 303, 304, 305) and near:
            valid = VALID_ENUMS[rounded]
            args[0] = float(rng.choice(valid if rng.random() < 0.7 else ENUM_VALUES))
        elif rounded == 400 and near:
            args[0] = float(rng.integers(-3, 3)) + float(rng.choice([0.0, 0.5, -0.5]))
        elif rounded in PARAMETER_RANGES and near:
            low, high = PARAMETER_RANGES[rounded]
            args = rng.uniform(low, high)
            if rng.random() < 0.2:                            # one value out of its range
                args[rng.integers(7)] = self.value()[0]
        frame[1:] = args
        return bound_slow_limits(frame)

    def frames(self, count: int) -> np.ndarray:
        return np.array([self.frame() for _ in range(count)])


# ------------------------------------------------------------------------------- hypothesis

ANY_FLOAT = st.floats(allow_nan=True, allow_infinity=True)
SUBNORMAL = st.floats(min_value=-1e-307, max_value=1e-307, allow_subnormal=True)
FLOAT32 = st.floats(width=32, allow_nan=True, allow_infinity=True, allow_subnormal=True)
ARGUMENT = st.one_of(ANY_FLOAT, SUBNORMAL, FLOAT32, st.sampled_from(SPECIAL.tolist()),
                     st.floats(-10.0, 10.0), st.sampled_from(ENUM_VALUES.tolist()))
CODE = st.one_of(
    st.sampled_from(CODES), st.sampled_from(CODES), st.sampled_from(CODES),
    st.builds(lambda c, d: c + d, st.sampled_from(CODES), st.sampled_from([0.5, -0.5, 0.49, -0.49, 1e-9])),
    st.integers(-2 ** 40, 2 ** 40).map(float), ANY_FLOAT, st.just(0.0),
)


def _near_home_motion(code: int):
    """Motion commands whose targets are near the home pose (so they are mostly valid and short)."""
    if code == 102:
        joints = st.lists(st.one_of(st.floats(-0.4, 0.4), st.just(math.nan), ARGUMENT), min_size=7, max_size=7)
        return joints.map(lambda a: [102.0] + [h + v for h, v in zip(HOME_Q, a)])
    if code == 103:
        absolute = st.tuples(*[st.floats(-60.0, 60.0)] * 3, *[st.floats(-0.2, 0.2)] * 3).map(
            lambda a: [103.0] + list(HOME_TCP_MM + a[:3]) + list(HOME_ABC + a[3:]) + [0.0])
        offsets = st.tuples(*[st.one_of(st.floats(-40.0, 40.0), st.just(math.nan))] * 3,
                            *[st.one_of(st.floats(-0.1, 0.1), st.just(math.nan))] * 3).map(
            lambda a: [103.0, *a, 0.0])
        return st.one_of(absolute, offsets)
    points = st.tuples(*[st.floats(-60.0, 60.0)] * 6).map(
        lambda a: [104.0] + list(HOME_TCP_MM + a[:3]) + list(HOME_TCP_MM + a[3:]) + [0.0])
    return points


FRAME = st.one_of(
    st.tuples(CODE, *[ARGUMENT] * 7).map(list),
    st.tuples(CODE, *[ARGUMENT] * 7).map(list),
    st.sampled_from([102, 103, 104]).flatmap(_near_home_motion),
    st.tuples(st.sampled_from([301.0, 302.0, 303.0, 304.0, 305.0]), st.sampled_from(ENUM_VALUES.tolist())).map(
        lambda a: [*a] + [0.0] * 6),
).map(lambda f: bound_slow_limits(np.array(f, dtype=np.float64)))


# ---------------------------------------------------------------------------------- checking

def check_states(states: np.ndarray, q_min, q_max, v_max, where: str = "") -> None:
    """Every invariant of a batch of decoded state frames (rows of 38 values)."""
    assert states.ndim == 2 and states.shape[1] == STATE_LENGTH
    if not len(states):
        return
    bad = ~np.isfinite(states)
    if bad.any():
        rows, slots = np.nonzero(bad)
        raise AssertionError(f"{where}: non-finite state values at frame/slot {list(zip(rows, slots))[:10]}")
    for slot in (StateIndex.STATUS, StateIndex.HAS_FIRED_CONDITION, StateIndex.IS_READY_TO_MOVE,
                 StateIndex.HAS_ACTIVE_MOTION):
        values = states[:, slot]
        assert np.isin(values, (0.0, 1.0)).all(), f"{where}: slot {slot} not 0/1: {np.unique(values)}"
    errors = states[:, StateIndex.LAST_ERROR]
    assert np.isin(errors, ERRORS).all(), f"{where}: last error outside −16…−10: {np.unique(errors)}"
    q = states[:, StateIndex.JOINT_POSITION]
    over = np.maximum(q - q_max, q_min - q).max()
    assert over <= POSITION_MARGIN, f"{where}: a reported joint position is {over:.4g} rad beyond its limit"
    ratio = (np.abs(states[:, StateIndex.JOINT_VELOCITY]) / v_max).max()
    assert ratio <= 1 + VELOCITY_MARGIN, f"{where}: a reported joint velocity is {ratio:.4g} × v_max"


class PlantWatch:
    """Checks the simulated plant after every control tick (manual clock: wraps the clock's tick,
    which synchronous motions inside a reply use too). Records the worst excursion seen."""

    def __init__(self, emulator: Emulator) -> None:
        self.emulator = emulator
        model = emulator.model
        self.q_min, self.q_max, self.v_max, self.tau_max = model.q_min, model.q_max, model.v_max, model.tau_max
        self.position_excess = 0.0       # rad beyond a joint limit
        self.velocity_ratio = 0.0        # |q̇| / v_max
        self.torque_ratio = 0.0          # |τ| / tau_max
        self.non_finite: Optional[str] = None
        self.ticks = 0
        self.saturated_ticks = 0         # ticks the plant's last-resort speed saturation held a joint at v_max
        self.worst_position_at = self.worst_velocity_at = None
        clock = emulator.cabinet.clock
        self._tick = clock.tick
        clock.tick = self._checked_tick

    def _checked_tick(self) -> None:
        self._tick()
        self.ticks += 1
        world = self.emulator.world
        data = world.mj_data
        if self.non_finite is None:
            for name in ("qpos", "qvel", "qacc", "ctrl", "actuator_force"):
                if not np.isfinite(getattr(data, name)).all():
                    self.non_finite = f"{name} at t = {world.time:.3f} s"
        q, qd = world.q, world.qd
        excess = float(np.maximum(q - self.q_max, self.q_min - q).max())
        if excess > self.position_excess:
            self.position_excess, self.worst_position_at = excess, (world.time, q)
        ratio = float((np.abs(qd) / self.v_max).max())
        if ratio >= 1.0 - 1e-12:
            self.saturated_ticks += 1
        if ratio > self.velocity_ratio:
            self.velocity_ratio, self.worst_velocity_at = ratio, (world.time, qd)
        self.torque_ratio = max(self.torque_ratio, float((np.abs(world.applied_torque) / self.tau_max).max()))

    def check(self, where: str = "") -> None:
        assert self.non_finite is None, f"{where}: NaN/inf in the simulation: {self.non_finite}"
        assert self.torque_ratio <= 1.0 + 1e-9, f"{where}: motor torque {self.torque_ratio:.4g} × tau_max"
        assert self.position_excess <= POSITION_MARGIN, \
            f"{where}: the plant went {self.position_excess:.4g} rad beyond a joint limit at {self.worst_position_at}"
        assert self.velocity_ratio <= 1.0 + VELOCITY_MARGIN, \
            f"{where}: the plant reached {self.velocity_ratio:.4g} × v_max at {self.worst_velocity_at}"


class UnexpectedErrors(logging.Handler):
    """Collects the cabinet's log.exception records ("command … failed unexpectedly")."""

    def __init__(self) -> None:
        super().__init__(logging.ERROR)
        self.records: List[str] = []

    def emit(self, record: logging.LogRecord) -> None:
        self.records.append(record.getMessage() + (f": {record.exc_info[1]!r}" if record.exc_info else ""))

    def __enter__(self):
        logging.getLogger("cabinet_emulator").addHandler(self)
        return self

    def __exit__(self, *exc) -> None:
        logging.getLogger("cabinet_emulator").removeHandler(self)


class FuzzPeer(RawPeer):
    """A raw TCP peer that pipelines whole batches of frames (or any bytes) and reads the replies."""

    def __init__(self, address, double_precision: bool = False) -> None:
        super().__init__(address, double_precision)
        self.sent_bytes = 0
        self.replies = 0

    def encode(self, frames: np.ndarray) -> bytes:
        return b"".join(self.codec.encode_command(f) for f in frames)

    def send_bytes(self, data: bytes, chunks: Optional[List[int]] = None) -> None:
        if chunks is None:
            self.sock.sendall(data)
        else:
            offset = 0
            for size in chunks:
                self.sock.sendall(data[offset:offset + size])
                offset += size
            self.sock.sendall(data[offset:])
        self.sent_bytes += len(data)

    def read_due(self) -> np.ndarray:
        """Read the replies to every complete frame sent so far; returns them decoded."""
        due = self.sent_bytes // self.codec.command_size - self.replies
        size = self.codec.state_size
        raw = read_exactly(self.sock, due * size, time.monotonic() + WAIT) if due else b""
        self.replies += due
        return np.array([self.codec.decode_state(raw[i * size:(i + 1) * size]) for i in range(due)]).reshape(
            due, STATE_LENGTH)

    def exchange(self, frames: np.ndarray) -> np.ndarray:
        self.send_bytes(self.encode(frames))
        return self.read_due()

    def nothing_more(self, wait: float = 0.05) -> bool:
        """No extra reply is pending (the server answered exactly one frame per frame)."""
        self.sock.settimeout(wait)
        try:
            return self.sock.recv(1, socket.MSG_PEEK) == b""   # closed is fine too
        except socket.timeout:
            return True
        finally:
            self.sock.settimeout(WAIT)


def assert_still_serves(emulator: Emulator) -> None:
    """After the fuzzing peer left: the server is alive and a normal client polls and moves."""
    server = emulator.server
    wait_until(lambda: server._peer is None, "the fuzzing session to end")
    assert server._thread.is_alive(), "the server's accept thread died"
    with LibIiwa.connect(*emulator.address, double_precision=emulator.double_precision, timeout=WAIT) as iiwa:
        state = iiwa.state()
        assert state.last_error == Error.NO_ERROR            # a fresh session
        target = np.clip(state.joint_position, emulator.model.q_min + 0.3, emulator.model.q_max - 0.3)
        target = target + np.array([0.2, -0.1, 0.1, 0.1, -0.1, 0.1, 0.2])
        assert iiwa.command_joint_position(target)
        deadline = emulator.world.time + 30.0
        while iiwa.state().has_active_motion:
            assert emulator.world.time < deadline, "the PTP after fuzzing never ended"
            emulator.advance(0.05)
        assert np.allclose(iiwa.state().joint_position, target, atol=1e-3)


def fuzz_batches(emulator: Emulator, peer: FuzzPeer, batches, watch: PlantWatch, advance=(0.002, 5)) -> int:
    """Send each batch, check its replies, then advance the simulation in small steps, checking the
    plant between them. Returns the number of frames answered."""
    model = emulator.model
    answered = 0
    step, steps = advance
    for index, batch in enumerate(batches):
        states = peer.exchange(batch)
        assert len(states) == len(batch)
        where = f"batch {index} (codes {[round(float(c), 2) for c in batch[:, 0]]})"
        check_states(states, model.q_min, model.q_max, model.v_max, where)
        watch.check(where)
        for _ in range(steps):
            emulator.advance(step)
        watch.check(where + " after advancing")
        answered += len(batch)
    assert peer.nothing_more(), "an extra reply arrived"
    return answered


# ------------------------------------------------------------------------------------- tests

@pytest.mark.parametrize("double", [False, True], ids=["float32", "float64"])
def test_random_frames_are_all_answered_and_the_emulator_stays_sane(double):
    frames_per_session, sessions = 1000, 3
    with Emulator(double_precision=double) as emulator, UnexpectedErrors() as errors:
        watch = PlantWatch(emulator)
        answered = 0
        for session in range(sessions):
            generator = FrameGenerator(seed=1000 * session + int(double))
            peer = FuzzPeer(emulator.address, double)
            batches = np.array_split(generator.frames(frames_per_session), frames_per_session // 25)
            answered += fuzz_batches(emulator, peer, batches, watch)
            peer.close()
            wait_until(lambda: emulator.server._peer is None, "the session to end")
        assert answered == frames_per_session * sessions
        print(f"random frames: {answered} answered, {watch.ticks} ticks checked")
        assert emulator.server.frames >= answered
        assert watch.ticks > 1000
        assert not errors.records, f"unexpected exceptions in the cabinet: {errors.records[:5]}"
        assert_still_serves(emulator)


HYPOTHESIS_EXAMPLES = 50


@pytest.mark.parametrize("double", [False, True], ids=["float32", "float64"])
def test_hypothesis_frames_are_all_answered(double):
    counted = []
    with Emulator(double_precision=double) as emulator, UnexpectedErrors() as errors:
        watch = PlantWatch(emulator)

        @settings(max_examples=HYPOTHESIS_EXAMPLES, deadline=None, derandomize=True, database=None,
                  suppress_health_check=list(HealthCheck))
        @given(frames=st.lists(FRAME, min_size=30, max_size=60), advance=st.sampled_from([0.0, 0.001, 0.004]))
        def run(frames, advance):
            peer = FuzzPeer(emulator.address, double)
            try:
                batches = [np.array(frames[i:i + 20]) for i in range(0, len(frames), 20)]
                counted.append(fuzz_batches(emulator, peer, batches, watch, advance=(advance, 3)))
            finally:
                peer.close()
                wait_until(lambda: emulator.server._peer is None, "the session to end")

        run()
        assert sum(counted) >= 1500, sum(counted)
        print(f"hypothesis frames: {sum(counted)} answered, {watch.ticks} ticks checked")
        assert not errors.records, f"unexpected exceptions in the cabinet: {errors.records[:5]}"
        assert_still_serves(emulator)


@pytest.mark.parametrize("double", [False, True], ids=["float32", "float64"])
def test_raw_bytes_garbage_and_short_frames(double):
    """Random bytes between frames and writes split anywhere: framing is by count, so garbage only
    shifts the frame boundary. The server must answer every complete frame-size chunk it received,
    in order (checked against a decode of the same bytes), and survive frames cut short."""
    rng = np.random.default_rng(7 + int(double))
    generator = FrameGenerator(seed=77 + int(double))
    codec = Codec(double)
    size = codec.command_size
    total = 0
    with Emulator(double_precision=double) as emulator, UnexpectedErrors() as errors:
        watch = PlantWatch(emulator)
        model = emulator.model
        for session in range(6):
            peer = FuzzPeer(emulator.address, double)
            stream = bytearray()
            for round_ in range(50):
                chunk = bytearray()
                for _ in range(int(rng.integers(5, 30))):
                    r = rng.random()
                    if r < 0.55:
                        chunk += codec.encode_command(generator.frame())
                    elif r < 0.75:
                        chunk += rng.bytes(int(rng.integers(1, 3 * size)))            # misaligns
                    elif r < 0.9:
                        chunk += rng.bytes(size * int(rng.integers(1, 4)))             # keeps alignment
                    else:
                        chunk += codec.encode_command(generator.frame())[: int(rng.integers(1, size))]
                cuts = sorted(rng.integers(0, len(chunk), int(rng.integers(0, 12))).tolist())
                pieces = [b - a for a, b in zip([0] + cuts, cuts)]
                start = peer.sent_bytes
                peer.send_bytes(bytes(chunk), pieces)
                stream += chunk
                states = peer.read_due()
                first = start // size
                # The same frames, decoded here: polls answer 0, negative codes −11.
                commands = np.array([codec.decode_command(bytes(stream[k * size:(k + 1) * size]))
                                     for k in range(first, first + len(states))]).reshape(len(states), 8)
                where = f"session {session} round {round_}"
                check_states(states, model.q_min, model.q_max, model.v_max, where)
                codes = commands[:, 0]
                polls = np.isnan(codes) | (codes == 0)
                assert (states[polls, StateIndex.STATUS] == 0).all(), where
                negative = codes < 0
                assert (states[negative, StateIndex.STATUS] == 0).all(), where
                assert (states[negative, StateIndex.LAST_ERROR] == Error.VALUE_ERROR).all(), where
                watch.check(where)
                emulator.advance(0.005)
            assert peer.nothing_more()
            total += peer.replies
            # End the session with a frame cut short (or a clean boundary) and vanish.
            peer.send_bytes(rng.bytes(int(rng.integers(0, size))))
            peer.close()
            wait_until(lambda: emulator.server._peer is None, "the session to end")
        watch.check("raw bytes")
        assert total >= 5000, total
        print(f"raw bytes: {total} frame-size chunks answered")
        assert not errors.records, f"unexpected exceptions in the cabinet: {errors.records[:5]}"
        assert_still_serves(emulator)


def test_a_valid_but_very_slow_velocity_is_refused_cleanly():
    """Found by fuzzing: with a valid joint velocity of 1e-5 a PTP lasts longer than Ruckig can
    plan (its result code −101, which the Python binding cannot even name, raised as ValueError).
    The cabinet refuses it as a motion it cannot plan (−11), not as an internal error."""
    with Emulator() as emulator, UnexpectedErrors() as errors:
        peer = FuzzPeer(emulator.address)
        frames = np.zeros((3, COMMAND_LENGTH))
        frames[0, :2] = 201, 1e-5
        frames[1, 0], frames[1, 1:] = 102, HOME_Q + 1.0 * (np.arange(7) == 0)   # 19 hours at 1e-5
        states = peer.exchange(frames[:2])
        assert states[0, StateIndex.STATUS] == 1
        assert states[1, StateIndex.STATUS] == 0
        assert states[1, StateIndex.LAST_ERROR] == Error.VALUE_ERROR
        assert "internal error" not in emulator.cabinet.last_refusal, emulator.cabinet.last_refusal
        assert not errors.records, errors.records
        peer.close()
