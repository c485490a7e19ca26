"""The emulator's command semantics, end to end: frames over loopback TCP to a real Emulator.

Frames go out through `RawPeer` (the same Codec as the client, but no client-side validation) so
that the cabinet's own checks are what is tested: every code of protocol.md §4 with valid values
(status 1, value stored or effect visible), invalid/NaN/inf/out-of-range values (status 0, the
documented error code, old values kept), which commands stop a running motion, the sticky last
error, odd command codes, tools and stop conditions.

Time is the manual clock's: nothing here depends on the speed of the machine. Tolerances:
* 1e-3 rad on joint targets: the position controller tracks to ~1e-4 rad during a full-speed PTP
  and settles to < 1e-6 rad at rest; 1e-3 rad leaves a wide margin for either.
* 1e-3 mm on reported TCP positions: float32 frames carry ~7 significant digits (3e-5 mm at 0.6 m).
"""

from __future__ import annotations

import functools
import math

import numpy as np
import pytest

from cabinet_emulator.cabinet import Cabinet
from libiiwa.protocol import Error
from libiiwa.state import RobotState
from libiiwa.transforms import abc_to_matrix

from emulator_fixtures import (  # noqa: F401  (fixtures are used by name)
    RawPeer, emulator, make_emulator, raw, record, rotation_angle, run_until_idle,
    settings_snapshot, wait_for_session_end,
)

pytestmark = pytest.mark.timeout(120)

N = math.nan
INF = math.inf
NO_ERROR, VALUE, JOINT, CONFIG = (Error.NO_ERROR, Error.VALUE_ERROR, Error.INVALID_JOINT_ERROR,
                                  Error.INVALID_CONFIGURATION_ERROR)

# A long joint motion to interrupt: J1 turns 2 rad at full speed (~1.7 s), so a command after 0.4 s
# meets the arm cruising at J1's maximum velocity.
LONG_MOVE = np.array([2.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0])
INTERRUPT_AT = 0.4   # s after the start


def home_of(emulator) -> np.ndarray:
    return emulator.cabinet.home.copy()


# ------------------------------------------------------------------------------ session, polls

def test_a_fresh_session_has_the_documented_defaults(emulator, raw):
    state = raw.poll()
    assert not state.command_status                        # a poll always answers status 0
    assert state.last_error == NO_ERROR
    assert state.is_ready_to_move and not state.has_active_motion and not state.has_fired_condition
    assert np.allclose(state.joint_position, home_of(emulator), atol=1e-6)
    assert settings_snapshot(emulator.cabinet) == settings_snapshot_of_defaults()


def settings_snapshot_of_defaults():
    """What a freshly started cabinet application holds."""
    fresh = Cabinet()
    try:
        return settings_snapshot(fresh)
    finally:
        fresh.close()


def test_poll_answers_status_0_and_changes_nothing(emulator, raw):
    raw.send(201, 0.5)
    before = settings_snapshot(emulator.cabinet)
    for frame in ([0], [0, 1, 2, 3, 4, 5, 6, 7], [N, 101], [INF, 101]):
        state = RobotState.from_frame(raw.frame(frame))
        assert not state.command_status and state.last_error == NO_ERROR
    assert settings_snapshot(emulator.cabinet) == before


# --------------------------------------------------------------------------------- valid values

def _s(emulator):
    return emulator.cabinet.settings


def _overlay(emulator):
    return emulator.cabinet.settings.overlay


def _impedance(emulator):
    return emulator.cabinet.settings.cartesian_impedance


def _eq(value, expected):
    return np.array_equal(np.asarray(value, dtype=float), np.asarray(expected, dtype=float))


# (code, arguments, check(emulator) → bool). Values are chosen to survive float32 exactly.
VALID = [
    # 101 moves nothing and stores nothing, and ignores its arguments (braking: the stop tests).
    (101, [], lambda e: not e.arm.motion_active and settings_snapshot(e.cabinet) == settings_snapshot_of_defaults()),
    (101, [N, INF, -1], lambda e: not e.arm.motion_active
     and settings_snapshot(e.cabinet) == settings_snapshot_of_defaults()),
    (201, [0.5], lambda e: _s(e).joint_velocity_rel == 0.5),
    (201, [1.0], lambda e: _s(e).joint_velocity_rel == 1.0),
    (201, [0.0009765625], lambda e: _s(e).joint_velocity_rel == 0.0009765625),
    (202, [0.25], lambda e: _s(e).joint_acceleration_rel == 0.25),
    (203, [0.125], lambda e: _s(e).joint_jerk_rel == 0.125),
    (204, [250.0], lambda e: _s(e).cartesian_velocity == 250.0),
    (205, [500.0], lambda e: _s(e).cartesian_acceleration == 500.0),
    (206, [2000.0], lambda e: _s(e).cartesian_jerk == 2000.0),
    (211, [10, N, N, 5, 5, 5], lambda e: _eq(e.cabinet.conditions.force_enabled, [1, 0, 0])
     and e.cabinet.conditions.force_threshold[0] == 10 and e.cabinet.conditions.force_tolerance[0] == 5),
    (211, [0, 1, 2, 1, 1, N], lambda e: _eq(e.cabinet.conditions.force_enabled, [1, 1, 0])),
    (212, [3, -5, 5], lambda e: e.cabinet.conditions.torque_enabled[3]
     and e.cabinet.conditions.torque_lower[3] == -5 and e.cabinet.conditions.torque_upper[3] == 5),
    (212, [3, N, 5], lambda e: not e.cabinet.conditions.torque_enabled.any()),
    (212, [6, -INF, 1], lambda e: e.cabinet.conditions.torque_enabled[6]),
    (221, [5000, 0, 100, 300, 0, 10, 0], lambda e: all(
        _eq(p.stiffness, [5000, 0, 100, 300, 0, 10]) and p.null_space_stiffness == 0
        for p in (_impedance(e), _overlay(e)))),
    (222, [0.125, 1, 0.5, 0.25, 0.375, 0.75, 0.5], lambda e: all(
        _eq(p.damping, [0.125, 1, 0.5, 0.25, 0.375, 0.75]) and p.null_space_damping == 0.5
        for p in (_impedance(e), _overlay(e)))),
    (223, [-5, 0, 5, 1, -1, 0], lambda e: _eq(_impedance(e).additional_control_force, [-5, 0, 5, 1, -1, 0])
     and _eq(_overlay(e).additional_control_force, [0] * 6)),     # the plain Cartesian mode only
    (224, [10, 20, 30, 1, 2, 3, 1], lambda e: all(
        _eq(p.max_control_force, [10, 20, 30, 1, 2, 3]) and p.stop_on_max_control_force
        for p in (_impedance(e), _overlay(e)))),
    (224, [0, 0, 0, 0, 0, 0, 0], lambda e: not _impedance(e).stop_on_max_control_force),
    (225, [100, 200, 300, 1, 2, 0], lambda e: all(
        _eq(p.max_cartesian_velocity, [100, 200, 300, 1, 2, 0]) for p in (_impedance(e), _overlay(e)))),
    (226, [5, 0, 1, 0.5, 0.25, 0], lambda e: all(
        _eq(p.max_path_deviation, [5, 0, 1, 0.5, 0.25, 0]) for p in (_impedance(e), _overlay(e)))),
    (227, [100, 200, 300, 400, 500, 600, 0], lambda e: _eq(_s(e).joint_stiffness,
                                                          [100, 200, 300, 400, 500, 600, 0])),
    (228, [0, 0.125, 0.25, 0.5, 0.75, 1, 0.5], lambda e: _eq(_s(e).joint_damping,
                                                            [0, 0.125, 0.25, 0.5, 0.75, 1, 0.5])),
    (229, [1, 2, 3, 0, 0.5, 0], lambda e: _eq(_overlay(e).amplitude, [1, 2, 3, 0, 0.5, 0])
     and _eq(_impedance(e).stiffness, [2000] * 3 + [200] * 3)),
    (230, [0, 15, 1, 2, 3, 4], lambda e: _eq(_overlay(e).frequency, [0, 15, 1, 2, 3, 4])),
    (231, [0, 90, 360, 720, 0, 45], lambda e: _eq(_overlay(e).phase, [0, 90, 360, 720, 0, 45])),
    (232, [-3, 3, 0, 1, -1, 0], lambda e: _eq(_overlay(e).bias, [-3, 3, 0, 1, -1, 0])),
    (233, [10, 0, 5, 1, 1, 1], lambda e: _eq(_overlay(e).force_limit, [10, 0, 5, 1, 1, 1])),
    (234, [50, 0, 5, 0.5, 1, 1], lambda e: _eq(_overlay(e).position_limit, [50, 0, 5, 0.5, 1, 1])),
    (235, [2.5], lambda e: _overlay(e).total_time == 2.5),
    (236, [0.5], lambda e: _overlay(e).rise_time == 0.5),
    (237, [0], lambda e: _overlay(e).hold_time == 0),
    (238, [1.5], lambda e: _overlay(e).fall_time == 1.5),
    (239, [1], lambda e: _overlay(e).stay_active_until_pattern_finished is True),
    (239, [-1], lambda e: _overlay(e).stay_active_until_pattern_finished is False),
    (240, [2, -15, 1000], lambda e: _overlay(e).pattern == "force" and _overlay(e).stiffness[2] == 1000
     and _overlay(e).bias[2] == -15),
    (240, [5, 1, 300], lambda e: _overlay(e).stiffness[5] == 300),
    (241, [1, 2, 5, 800], lambda e: _overlay(e).pattern == "sine" and _overlay(e).frequency[1] == 2
     and _overlay(e).amplitude[1] == 5 and _overlay(e).stiffness[1] == 800),
    (242, [1, 2, 5, 4000], lambda e: _overlay(e).pattern == "lissajous"          # XZ: X then Z
     and _eq(_overlay(e).frequency, [2, 0, 0.8, 0, 0, 0]) and _eq(_overlay(e).phase, [0, 0, 90, 0, 0, 0])
     and _eq(_overlay(e).amplitude, [5, 0, 5, 0, 0, 0]) and _overlay(e).stiffness[0] == 4000
     and _overlay(e).stiffness[2] == 4000),
    (243, [2, 1, 3, 500, 8], lambda e: _overlay(e).pattern == "spiral"           # YZ: Y then Z
     and _eq(_overlay(e).frequency, [0, 1, 1, 0, 0, 0]) and _eq(_overlay(e).phase, [0, 0, 90, 0, 0, 0])
     and (_overlay(e).total_time, _overlay(e).rise_time, _overlay(e).hold_time, _overlay(e).fall_time)
     == (8, 4, 0, 4)),
    (301, [11], lambda e: _s(e).communication_mode == 11),
    (302, [32], lambda e: _s(e).control_interface == 32),
    (302, [31], lambda e: _s(e).control_interface == 31),
    (303, [22], lambda e: _s(e).motion_type == 22),
    (303, [23], lambda e: _s(e).motion_type == 23),
    (303, [24], lambda e: _s(e).motion_type == 24),
    (303, [21], lambda e: _s(e).motion_type == 21),
    (304, [41], lambda e: _s(e).control_mode == 41),
    (305, [52], lambda e: _s(e).execution_type == 52),
    (305, [51], lambda e: _s(e).execution_type == 51),
    (400, [-1], lambda e: _s(e).tool == -1),
]


@pytest.mark.parametrize("code, args, check", VALID, ids=[f"{c}-{i}" for i, (c, _, _) in enumerate(VALID)])
def test_valid_values_are_accepted_and_stored(emulator, raw, code, args, check):
    state = raw.send(code, *args)
    assert state.command_status, emulator.cabinet.last_refusal
    assert state.last_error == NO_ERROR
    assert check(emulator)


# ------------------------------------------------------------------------------- invalid values

# A valid, non-default value sent first, so that "old values kept" means the primed value.
PRIME = {
    201: [0.5], 202: [0.5], 203: [0.5], 204: [300], 205: [400], 206: [500],
    221: [1000, 1000, 1000, 100, 100, 100, 50], 222: [0.5] * 6 + [0.5], 223: [1, 2, 3, 0, 0, 0],
    224: [100] * 6 + [1], 225: [100] * 6, 226: [10] * 6, 227: [500] * 7, 228: [0.5] * 7,
    229: [1] * 6, 230: [2] * 6, 231: [30] * 6, 232: [1] * 6, 233: [50] * 6, 234: [20] * 6,
    235: [5], 236: [1], 237: [2], 238: [1], 239: [1],
    240: [0, 10, 1000], 241: [1, 1, 1, 1000], 242: [0, 1, 1, 1000], 243: [0, 1, 1, 1000, 4],
    301: [11], 302: [32], 303: [22], 304: [41], 305: [52], 400: [-1],
}

# (code, arguments, error). The whole command is refused and nothing changes.
INVALID = [
    *[(code, [v], VALUE) for code in (201, 202, 203) for v in (0.0, -0.5, 1.0001, N, INF)],
    *[(code, [v], VALUE) for code in (204, 205, 206) for v in (0.0, -1.0, N, INF, -INF)],
    (221, [5001, 0, 0, 0, 0, 0, 0], VALUE), (221, [0, 0, 0, 301, 0, 0, 0], VALUE),
    (221, [0, -1, 0, 0, 0, 0, 0], VALUE), (221, [0, 0, 0, 0, 0, 0, -1], VALUE),
    (221, [0, 0, N, 0, 0, 0, 0], VALUE), (221, [0, 0, 0, 0, 0, 0, INF], VALUE),
    (222, [0.05, 1, 1, 1, 1, 1, 1], VALUE), (222, [1, 1, 1, 1.1, 1, 1, 1], VALUE),
    (222, [1, 1, 1, 1, 1, 1, 0.25], VALUE), (222, [1, 1, 1, 1, 1, N, 1], VALUE),
    (223, [0, 0, N, 0, 0, 0], VALUE), (223, [INF, 0, 0, 0, 0, 0], VALUE),
    (224, [0, 0, 0, -1, 0, 0, 0], VALUE), (224, [0, 0, 0, 0, 0, N, 1], VALUE),
    (225, [-1, 0, 0, 0, 0, 0], VALUE), (225, [0, 0, 0, 0, N, 0], VALUE),
    (226, [0, 0, -0.5, 0, 0, 0], VALUE), (226, [N, 0, 0, 0, 0, 0], VALUE),
    (227, [1, 1, 1, 1, 1, 1, -1], VALUE), (227, [1, N, 1, 1, 1, 1, 1], VALUE),
    (227, [1, 1, 1, INF, 1, 1, 1], VALUE),
    (228, [1.1, 0, 0, 0, 0, 0, 0], VALUE), (228, [0, 0, 0, -0.125, 0, 0, 0], VALUE),
    (228, [0, 0, 0, 0, 0, 0, N], VALUE),
    (229, [-1, 0, 0, 0, 0, 0], VALUE), (229, [0, 0, 0, 0, 0, N], VALUE),
    (230, [15.5, 0, 0, 0, 0, 0], VALUE), (230, [0, -1, 0, 0, 0, 0], VALUE), (230, [0, 0, N, 0, 0, 0], VALUE),
    (231, [0, 0, 0, -10, 0, 0], VALUE), (231, [N, 0, 0, 0, 0, 0], VALUE),
    (232, [0, 0, 0, 0, N, 0], VALUE), (232, [0, -INF, 0, 0, 0, 0], VALUE),
    (233, [0, 0, -1, 0, 0, 0], VALUE), (233, [0, 0, 0, N, 0, 0], VALUE),
    (234, [-1, 0, 0, 0, 0, 0], VALUE), (234, [0, 0, 0, 0, 0, N], VALUE),
    *[(code, [v], VALUE) for code in (235, 236, 237, 238) for v in (-1.0, N, INF)],
    (239, [N], VALUE), (239, [INF], VALUE),
    (240, [6, 0, 100], VALUE), (240, [-1, 0, 100], VALUE), (240, [N, 0, 100], VALUE),
    (240, [0, N, 100], VALUE), (240, [0, 0, 5001], VALUE), (240, [3, 0, 301], VALUE),
    (240, [1, 0, -1], VALUE), (240, [8, 0, 100], VALUE),               # 6–8 = TRANSL, ROT, ALL
    (241, [7, 1, 1, 100], VALUE), (241, [0, 16, 1, 100], VALUE), (241, [0, -1, 1, 100], VALUE),
    (241, [0, 1, -1, 100], VALUE), (241, [4, 1, 1, 400], VALUE), (241, [0, 1, N, 100], VALUE),
    (242, [3, 1, 1, 100], VALUE), (242, [-1, 1, 1, 100], VALUE), (242, [0, N, 1, 100], VALUE),
    (242, [0, 1, 1, 5001], VALUE), (242, [0, 1, -1, 100], VALUE),
    (243, [3, 1, 1, 100, 5], VALUE), (243, [0, 1, 1, 100, 0], VALUE), (243, [0, 1, 1, 100, -1], VALUE),
    (243, [0, 1, 1, 100, N], VALUE), (243, [0, 15.5, 1, 100, 5], VALUE),
    (301, [12], VALUE), (301, [13], VALUE), (301, [N], VALUE), (301, [11.5], VALUE),
    (302, [33], VALUE), (302, [30], VALUE), (302, [N], VALUE), (302, [31.5], VALUE),
    (303, [20], VALUE), (303, [25], VALUE), (303, [N], VALUE), (303, [21.25], VALUE),
    (304, [40], VALUE), (304, [45], VALUE), (304, [N], VALUE), (304, [INF], VALUE),
    (305, [50], VALUE), (305, [53], VALUE), (305, [N], VALUE),
    (400, [1], VALUE), (400, [0], CONFIG), (400, [N], VALUE), (400, [INF], VALUE),
    (212, [7, -1, 1], JOINT), (212, [-1, -1, 1], JOINT), (212, [N, -1, 1], JOINT),
    (212, [INF, -1, 1], JOINT), (212, [6.5, -1, 1], JOINT),
]


@pytest.mark.parametrize("code, args, error", INVALID,
                         ids=[f"{c}-{'_'.join(map(str, a))}" for c, a, _ in INVALID])
def test_invalid_values_are_refused_and_old_values_kept(emulator, raw, code, args, error):
    if code in PRIME:
        assert raw.send(code, *PRIME[code]).command_status
    before = settings_snapshot(emulator.cabinet)
    state = raw.send(code, *args)
    assert not state.command_status
    assert state.last_error == error, emulator.cabinet.last_refusal
    assert settings_snapshot(emulator.cabinet) == before


def test_force_condition_sets_the_valid_axes_even_when_one_is_refused(emulator, raw):
    state = raw.send(211, -1, 5, N, 5, 5, 5)    # X: negative threshold; Y valid; Z disabled
    assert not state.command_status and state.last_error == VALUE
    conditions = emulator.cabinet.conditions
    assert list(conditions.force_enabled) == [False, True, False]
    assert conditions.force_threshold[1] == 5
    state = raw.send(211, 5, 5, 5, 0, 5, 5)     # X: tolerance 0 → refused; Y, Z set
    assert not state.command_status and state.last_error == VALUE
    assert list(conditions.force_enabled) == [False, True, True]


def test_joint_torque_condition_needs_lower_below_upper(emulator, raw):
    assert raw.send(212, 2, -3, 3).command_status
    for lower, upper in ((3, 3), (4, 3), (-INF, -INF)):
        state = raw.send(212, 2, lower, upper)
        assert not state.command_status and state.last_error == VALUE
        # As the original: the joint's condition is disabled before the bounds are checked.
        assert not emulator.cabinet.conditions.torque_enabled[2]


def test_joint_torque_condition_index_is_rounded(emulator, raw):
    assert raw.send(212, 2.6, -1, 1).command_status
    assert list(np.flatnonzero(emulator.cabinet.conditions.torque_enabled)) == [3]


def test_overlay_factory_starts_from_a_fresh_parameter_set(emulator, raw):
    for code, args in ((221, [1000, 1000, 1000, 100, 100, 100, 10]), (229, [7] * 6), (235, [3])):
        assert raw.send(code, *args).command_status
    assert raw.send(241, 0, 1, 2, 800).command_status
    overlay, plain = _overlay(emulator), _impedance(emulator)
    assert _eq(overlay.amplitude, [2, 0, 0, 0, 0, 0])
    assert _eq(overlay.stiffness, [800, 2000, 2000, 200, 200, 200])
    assert overlay.total_time == 1e9
    assert _eq(plain.stiffness, [1000, 1000, 1000, 100, 100, 100])   # the plain set is untouched


def test_refused_factory_keeps_the_previous_overlay(emulator, raw):
    assert raw.send(241, 0, 1, 2, 800).command_status
    before = settings_snapshot(emulator.cabinet)
    assert not raw.send(243, 0, 1, 2, 800, 0).command_status      # total time 0 refused last
    assert settings_snapshot(emulator.cabinet) == before


def test_compliance_modes_are_accepted_now_that_they_are_emulated(emulator, raw):
    """304 with 42–44: accepted since the impedance controllers landed (protocol.md's Deviations
    row "304 with 42–44 before the compliance controllers land → −16" no longer applies)."""
    for mode in (42, 43, 44, 41):
        state = raw.send(304, mode)
        assert state.command_status and state.last_error == NO_ERROR, emulator.cabinet.last_refusal
        assert emulator.cabinet.settings.control_mode == mode


def test_cartesian_pose_under_motion_type_circ_is_refused_with_16(emulator, raw):
    assert raw.send(303, 24).command_status
    p = raw.poll().tcp_position * 1000
    state = raw.send(103, p[0] + 10, p[1], p[2], N, N, N)
    assert not state.command_status and state.last_error == CONFIG


# ------------------------------------------------------------------------------ the last error

def test_last_error_is_sticky(emulator, raw):
    assert raw.poll().last_error == NO_ERROR
    assert raw.send(201, 0).last_error == VALUE
    state = raw.send(201, 0.5)
    assert state.command_status and state.last_error == VALUE           # success does not clear it
    state = raw.send(999)
    assert not state.command_status and state.last_error == VALUE       # unknown: unchanged
    assert raw.send(212, 9, 0, 1).last_error == JOINT
    assert raw.send(400, 0).last_error == CONFIG
    for code, args in ((101, []), (303, [22]), (0, [])):
        assert raw.send(code, *args).last_error == CONFIG


def test_a_new_session_starts_at_no_error_with_default_settings(emulator):
    first = RawPeer(emulator.address)
    for code, args in ((201, [0.3]), (303, [22]), (305, [52]), (212, [1, -2, 2]), (201, [7])):
        first.send(code, *args)
    assert first.poll().last_error == VALUE
    first.close()
    wait_for_session_end(emulator)
    second = RawPeer(emulator.address)
    try:
        state = second.poll()
        assert state.last_error == NO_ERROR and not state.command_status
        assert settings_snapshot(emulator.cabinet) == settings_snapshot_of_defaults()
        assert emulator.server.sessions == 2
    finally:
        second.close()


# ---------------------------------------------------------------------------------- odd codes

@pytest.mark.parametrize("code", [1, 100, 105, 200, 207, 210, 213, 220, 244, 300, 306, 401, 999,
                                  1e30, 3e38])
def test_unknown_codes_answer_status_0_and_keep_the_error(emulator, raw, code):
    assert raw.poll().last_error == NO_ERROR
    state = raw.send(code, 0.5, 1, 2)
    assert not state.command_status and state.last_error == NO_ERROR
    raw.send(201, 0)                                          # now −11
    state = raw.send(code, 0.5, 1, 2)
    assert not state.command_status and state.last_error == VALUE
    assert emulator.cabinet.settings.joint_velocity_rel == 1.0


def test_huge_code_in_double_precision_is_unknown(make_emulator):
    emulator = make_emulator(double_precision=True)
    peer = RawPeer(emulator.address, double_precision=True)
    try:
        state = peer.send(1e300, 1)
        assert not state.command_status and state.last_error == NO_ERROR
        assert peer.send(201, 0.5).command_status
    finally:
        peer.close()


@pytest.mark.parametrize("code", [-1, -101, -0.4, -1e30])
def test_negative_code_is_refused_with_11_and_the_server_keeps_serving(emulator, raw, code):
    state = raw.send(code, 1, 2, 3)
    assert not state.command_status and state.last_error == VALUE
    assert raw.send(201, 0.5).command_status                    # same session, still served
    assert raw.poll().joint_position.shape == (7,)
    assert emulator.server.sessions == 1


def test_fractional_code_is_rounded(emulator, raw):
    assert raw.send(201.4, 0.5).command_status
    assert emulator.cabinet.settings.joint_velocity_rel == 0.5
    assert raw.send(201.6, 0.25).command_status                 # 202
    assert emulator.cabinet.settings.joint_acceleration_rel == 0.25


def test_fractional_101_stops_a_motion(emulator, raw):
    target = home_of(emulator) + LONG_MOVE
    assert raw.send(102, *target).command_status
    emulator.advance(INTERRUPT_AT)
    assert raw.frame([101.4, N, N])[0] == 1.0
    run_until_idle(emulator, raw.poll)
    assert abs(raw.poll().joint_position[0] - target[0]) > 0.5


def test_half_codes_round_half_up_as_the_original(emulator, raw):
    """The original rounds with Java's Math.round (ties towards +∞): 102.5 is 103, a Cartesian
    pose, not a joint position (which these mm values would make out of range)."""
    p = raw.poll()
    goal_mm = p.tcp_position * 1000 + [0, 20, 0]
    state = raw.send(102.5, *goal_mm, *p.tcp_orientation)
    assert state.command_status, emulator.cabinet.last_refusal
    run_until_idle(emulator, raw.poll)
    assert np.allclose(raw.poll().tcp_position * 1000, goal_mm, atol=1.0)


# ----------------------------------------------------------------------- stopping or not stopping

@functools.lru_cache(maxsize=None)
def undisturbed_end() -> float:
    """Simulated time at which LONG_MOVE ends when nothing interrupts it (deterministic)."""
    from cabinet_emulator.emulator import Emulator
    with Emulator() as emulator:
        peer = RawPeer(emulator.address)
        try:
            peer.send(102, *(home_of(emulator) + LONG_MOVE))
            emulator.advance(INTERRUPT_AT)
            return INTERRUPT_AT + run_until_idle(emulator, peer.poll, 0.001)
        finally:
            peer.close()


STOPPING = [
    (101, []), (101, [N]),
    (211, [N, N, N, 10, 10, 10]), (211, [-1, N, N, 10, 10, 10]),
    (212, [0, N, N]), (212, [9, -1, 1]), (212, [0, 2, 1]),
    (301, [11]), (301, [12]), (301, [N]),
    (302, [31]), (302, [33]),
    (303, [21]), (303, [0]),
    (304, [41]), (304, [45]), (304, [42]),
    (305, [51]), (305, [7]),
    (400, [-1]), (400, [0]), (400, [3]),
]


@pytest.mark.parametrize("code, args", STOPPING, ids=[f"{c}-{'_'.join(map(str, a))}" for c, a in STOPPING])
def test_stopping_commands_stop_a_running_motion_even_when_refused(emulator, raw, code, args):
    target = home_of(emulator) + LONG_MOVE
    assert raw.send(102, *target).command_status
    emulator.advance(INTERRUPT_AT)
    assert raw.poll().joint_velocity[0] > 1.0            # cruising
    raw.send(code, *args)
    braking = run_until_idle(emulator, raw.poll, 0.01)
    # Braking from 1.48 rad/s at 8.57 rad/s² (jerk-limited) takes ~0.3 s, far less than the
    # ~1.3 s the motion had left.
    assert braking < 0.5
    # Settled: at once under position control; 304 42–44 switch to a compliant mode, whose
    # spring-damper needs a few tenths of a second longer to come to rest.
    emulator.advance(1.0)
    state = raw.poll()
    assert abs(state.joint_position[0] - target[0]) > 0.5
    assert np.abs(state.joint_velocity).max() < 1e-3
    assert not state.has_active_motion


NOT_STOPPING = [
    (0, []), (999, [1]), (N, []),
    (201, [0.1]), (201, [0]), (202, [0.1]), (202, [N]), (203, [0.1]), (203, [2]),
    (204, [10]), (204, [-1]), (205, [10]), (205, [0]), (206, [10]), (206, [N]),
    (221, [1000, 1000, 1000, 100, 100, 100, 10]), (221, [N] * 7),
    (222, [0.5] * 7), (222, [2] * 7), (223, [1] * 6), (223, [N] * 6),
    (224, [1] * 7), (224, [-1] * 7), (225, [1] * 6), (225, [N] * 6), (226, [1] * 6), (226, [-1] * 6),
    (227, [1] * 7), (227, [-1] * 7), (228, [0.5] * 7), (228, [2] * 7),
    (229, [1] * 6), (229, [-1] * 6), (230, [1] * 6), (230, [99] * 6), (231, [10] * 6), (231, [-1] * 6),
    (232, [1] * 6), (232, [N] * 6), (233, [1] * 6), (233, [-1] * 6), (234, [1] * 6), (234, [N] * 6),
    (235, [1]), (235, [-1]), (236, [1]), (236, [N]), (237, [1]), (237, [-1]), (238, [1]), (238, [N]),
    (239, [1]), (239, [N]),
    (240, [0, 5, 100]), (240, [9, 5, 100]), (241, [0, 1, 1, 100]), (241, [0, 99, 1, 100]),
    (242, [0, 1, 1, 100]), (242, [5, 1, 1, 100]), (243, [0, 1, 1, 100, 2]), (243, [0, 1, 1, 100, 0]),
    # motion commands that are refused leave the running motion alone
    (102, [9, 0, 0, 0, 0, 0, 0]), (102, [INF, 0, 0, 0, 0, 0, 0]),
    (103, [5000, 0, 0, N, N, N]), (103, [INF, N, N, N, N, N]),
    (104, [N, 0, 0, 0, 0, 0]), (104, [500, 0, 400, 500, 0, 400]),
]


@pytest.mark.parametrize("code, args", NOT_STOPPING,
                         ids=[f"{c}-{'_'.join(map(str, a))}" for c, a in NOT_STOPPING])
def test_other_commands_leave_a_running_motion_alone(emulator, raw, code, args):
    target = home_of(emulator) + LONG_MOVE
    assert raw.send(102, *target).command_status
    emulator.advance(INTERRUPT_AT)
    raw.send(code, *args)
    # The motion neither stopped nor changed its plan: still running shortly before its
    # undisturbed end, over within a tick after it, at its target.
    end = undisturbed_end()
    emulator.advance(end - INTERRUPT_AT - 0.01)
    assert raw.poll().has_active_motion
    end_here = emulator.world.time + run_until_idle(emulator, raw.poll, 0.001)
    assert end_here == pytest.approx(end, abs=1.5e-3)
    emulator.advance(0.1)
    assert np.abs(raw.poll().joint_position - target).max() < 1e-3


# --------------------------------------------------------------------- motion limits take effect

def timed_ptp(emulator, raw, target):
    """Start a PTP to ``target`` and trace it until it ends; (duration s, trace)."""
    assert raw.send(102, *target).command_status, emulator.cabinet.last_refusal
    trace = record(emulator, 5.0, until_idle=True)
    assert not trace.active[-1], "the motion did not end within 5 s"
    return trace.time[-1] - trace.time[0], trace


def test_joint_velocity_scales_the_ptp(emulator, raw):
    home = home_of(emulator)
    target = home + [1.5, 0, 0, 0, 0, 0, 0]
    full, full_trace = timed_ptp(emulator, raw, target)
    assert raw.send(201, 0.5).command_status
    half, half_trace = timed_ptp(emulator, raw, home)
    v_max = emulator.model.v_max[0]
    # Peak J1 speed is the scaled maximum (within the controller's velocity tracking, ~0.5 %).
    assert np.abs(full_trace.qd[:, 0]).max() == pytest.approx(v_max, rel=0.01)
    assert np.abs(half_trace.qd[:, 0]).max() == pytest.approx(0.5 * v_max, rel=0.01)
    # The cruise takes twice as long; acceleration phases get shorter, so the ratio is below 2:
    # (1.5/0.742 + 0.742/8.57 + 0.1) / (1.5/1.484 + 1.484/8.57 + 0.1) = 1.73.
    print(f"\nPTP J1 1.5 rad: {full:.3f} s at 201 = 1.0, {half:.3f} s at 201 = 0.5, ratio {half / full:.3f}")
    assert 1.65 < half / full <= 2.0


def test_joint_acceleration_and_jerk_slow_a_ptp(emulator, raw):
    home = home_of(emulator)
    out = home + [0.3, 0, 0, 0, 0, 0, 0]      # short: mostly accelerating and decelerating
    base, _ = timed_ptp(emulator, raw, out)
    assert raw.send(202, 0.25).command_status
    slow_accel, trace = timed_ptp(emulator, raw, home)
    a_max = emulator.model.a_max[0]
    assert np.abs(trace.ref_qdd[:, 0]).max() <= 0.25 * a_max * (1 + 1e-9)
    assert np.abs(trace.ref_qdd[:, 0]).max() > 0.24 * a_max
    assert raw.send(202, 1.0).command_status and raw.send(203, 0.1).command_status
    slow_jerk, trace = timed_ptp(emulator, raw, out)
    jerk = np.abs(np.diff(trace.ref_qdd[:, 0])).max() / 1e-3
    assert jerk <= 0.1 * emulator.model.j_max[0] * (1 + 1e-6)
    print(f"\nPTP J1 0.3 rad: {base:.3f} s, {slow_accel:.3f} s at 202 = 0.25, {slow_jerk:.3f} s at 203 = 0.1")
    assert slow_accel > 1.4 * base and slow_jerk > 1.4 * base


def timed_lin(emulator, raw, offset_mm):
    p = raw.poll().tcp_position * 1000
    assert raw.send(103, *(p + offset_mm), N, N, N).command_status, emulator.cabinet.last_refusal
    return run_until_idle(emulator, raw.poll, 0.005)


def test_cartesian_limits_shape_a_lin(emulator, raw):
    """Each of 204–206 made the only binding limit in turn (the others set far higher)."""
    brisk = {204: 1000, 205: 10000, 206: 100000}
    for code, value in brisk.items():
        assert raw.send(code, value).command_status
    assert raw.send(303, 22).command_status
    base = timed_lin(emulator, raw, [0, 100, 0])
    durations = {}
    for code, value in ((204, 100), (205, 250), (206, 250)):
        assert raw.send(code, value).command_status
        durations[code] = timed_lin(emulator, raw, [0, -100 if len(durations) % 2 == 0 else 100, 0])
        assert raw.send(code, brisk[code]).command_status
    print(f"\nLIN 100 mm: {base:.3f} s brisk; {durations[204]:.3f} s at 100 mm/s, "
          f"{durations[205]:.3f} s at 250 mm/s², {durations[206]:.3f} s at 250 mm/s³")
    # Lower bounds from the one binding limit: 0.1 m at 0.1 m/s takes ≥ 1 s; rest to rest at
    # 0.25 m/s² ≥ 2·√(0.1/0.25) = 1.26 s; at 0.25 m/s³ ≥ (32·0.1/0.25)^(1/3) = 2.34 s.
    assert durations[204] >= 1.0 and durations[205] >= 1.26 and durations[206] >= 2.33
    assert base < 0.6


def test_lin_tcp_speed_follows_the_cartesian_velocity(emulator, raw):
    for code, value in ((205, 10000), (206, 100000), (204, 100), (303, 22)):
        assert raw.send(code, value).command_status
    p = raw.poll().tcp_position * 1000
    assert raw.send(103, *(p + [0, 80, 0]), N, N, N).command_status
    trace = record(emulator, 3.0, until_idle=True)
    speed = trace.tcp_speed().max()
    # Cruising at 204's 0.1 m/s; the position controller adds a velocity error of < 1 %.
    assert 0.097 < speed < 0.101


# ------------------------------------------------------------------------------ stop conditions

def push_along_flange_z(emulator, newtons):
    with emulator.cabinet.lock:
        _, rotation = emulator.model.flange_pose(emulator.world.q)
    emulator.push("flange", [*(newtons * rotation[:, 2]), 0, 0, 0])


def test_force_condition_breaks_a_motion(emulator, raw):
    assert raw.send(211, N, N, 10, N, N, 5).command_status
    target = home_of(emulator) + LONG_MOVE
    assert raw.send(102, *target).command_status
    emulator.advance(0.2)
    assert not raw.poll().has_fired_condition
    push_along_flange_z(emulator, 30.0)
    emulator.advance(0.01)
    state = raw.poll()
    assert state.has_fired_condition
    assert state.flange_force[2] == pytest.approx(30.0, abs=0.5)
    run_until_idle(emulator, raw.poll)
    assert abs(raw.poll().joint_position[0] - target[0]) > 0.5
    emulator.clear_pushes()
    emulator.advance(0.01)
    assert raw.poll().has_fired_condition                      # stays set …
    assert raw.send(101).command_status
    assert not raw.poll().has_fired_condition                  # … until a stopping command


def test_joint_torque_condition_breaks_a_motion_and_a_new_motion_clears_the_flag(emulator, raw):
    assert raw.send(212, 3, -2, 2).command_status
    target = home_of(emulator) + LONG_MOVE
    assert raw.send(102, *target).command_status
    emulator.advance(0.2)
    push_along_flange_z(emulator, 30.0)
    emulator.advance(0.01)
    state = raw.poll()
    assert state.has_fired_condition and not (-2 <= state.external_torque[3] <= 2)
    emulator.clear_pushes()
    run_until_idle(emulator, raw.poll)
    assert raw.poll().has_fired_condition
    assert raw.send(102, *home_of(emulator)).command_status
    assert not raw.poll().has_fired_condition
    run_until_idle(emulator, raw.poll)
    assert np.abs(raw.poll().joint_position - home_of(emulator)).max() < 1e-3


def test_disabled_conditions_do_not_break(emulator, raw):
    assert raw.send(211, 10, 10, 10, 5, 5, 5).command_status
    assert raw.send(211, N, N, N, 5, 5, 5).command_status        # all disabled again
    target = home_of(emulator) + [0.3, 0, 0, 0, 0, 0, 0]
    assert raw.send(102, *target).command_status
    push_along_flange_z(emulator, 30.0)
    run_until_idle(emulator, raw.poll)
    assert not raw.poll().has_fired_condition
    assert np.abs(raw.poll().joint_position - target).max() < 1e-3


# ------------------------------------------------------------------------------------------ tools

TOOL_OFFSET = np.array([0.01, -0.02, 0.1])              # m, in the flange frame
TOOL_ROTATION = abc_to_matrix([math.pi / 2, 0.0, 0.3])


def tool_transform():
    transform = np.eye(4)
    transform[:3, :3], transform[:3, 3] = TOOL_ROTATION, TOOL_OFFSET
    return transform


def flange_pose_mm(emulator):
    with emulator.cabinet.lock:
        p, r = emulator.model.flange_pose(emulator.world.q)
    return p * 1000, r


def test_attached_tool_moves_the_reported_tcp(make_emulator):
    emulator = make_emulator(tools=[("probe", tool_transform())])
    peer = RawPeer(emulator.address)
    try:
        flange_p, flange_r = flange_pose_mm(emulator)
        bare = peer.poll()
        assert np.allclose(bare.tcp_position * 1000, flange_p, atol=1e-3)
        state = peer.send(400, 0)
        assert state.command_status and emulator.cabinet.settings.tool == 0
        expected = flange_p + flange_r @ TOOL_OFFSET * 1000
        assert np.allclose(state.tcp_position * 1000, expected, atol=1e-3)
        assert np.linalg.norm(state.tcp_position - bare.tcp_position) == pytest.approx(
            np.linalg.norm(TOOL_OFFSET), abs=1e-6)
        assert rotation_angle(state.tcp_orientation, flange_r @ TOOL_ROTATION) < 1e-5
        # Index beyond the list: refused before anything is detached.
        state = peer.send(400, 1)
        assert not state.command_status and state.last_error == VALUE
        assert np.allclose(state.tcp_position * 1000, expected, atol=1e-3)
        state = peer.send(400, -1)
        assert state.command_status and emulator.cabinet.settings.tool == -1
        assert np.allclose(state.tcp_position * 1000, flange_p, atol=1e-3)
        assert peer.send(400, 0.4).command_status                  # the index is rounded
        assert emulator.cabinet.settings.tool == 0
    finally:
        peer.close()


def test_without_tools_index_0_is_refused_with_16_and_minus_1_detaches(emulator, raw):
    state = raw.send(400, 0)
    assert not state.command_status and state.last_error == CONFIG
    state = raw.send(400, -1)
    assert state.command_status and state.last_error == CONFIG      # sticky
    state = raw.send(400, 1)
    assert not state.command_status and state.last_error == VALUE


def test_cartesian_targets_refer_to_the_tool(make_emulator):
    emulator = make_emulator(tools=[("probe", tool_transform())])
    peer = RawPeer(emulator.address)
    try:
        assert peer.send(400, 0).command_status
        start = peer.poll()
        goal = start.tcp_position * 1000 + [0, 30, -20]
        assert peer.send(103, *goal, *start.tcp_orientation).command_status
        run_until_idle(emulator, peer.poll)
        emulator.advance(0.1)
        end = peer.poll()
        assert np.allclose(end.tcp_position * 1000, goal, atol=1.0)
        assert rotation_angle(end.tcp_orientation, start.tcp_orientation) < 1e-3
    finally:
        peer.close()


def test_flange_wrench_stays_at_the_flange_with_a_tool(make_emulator):
    emulator = make_emulator(tools=[("probe", tool_transform())])
    peer = RawPeer(emulator.address)
    try:
        push_along_flange_z(emulator, -25.0)
        force = np.array([0.0, 8.0, 0.0])
        with emulator.cabinet.lock:
            _, r = emulator.model.flange_pose(emulator.world.q)
        emulator.push("flange", [*(r @ force), 0, 0, 0])
        emulator.advance(0.2)                                       # the arm holds against it
        bare = peer.poll()
        attached = peer.send(400, 0)
        assert attached.command_status
        # A force through the flange origin: measured there, no torque; a TCP-referred wrench
        # would show the 0.1 m lever as a torque of a few Nm.
        for state in (bare, attached):
            assert np.allclose(state.flange_force, [0, 8, -25], atol=0.05)
            assert np.abs(state.flange_torque).max() < 0.05
        assert np.allclose(attached.flange_force, bare.flange_force, atol=1e-3)
    finally:
        peer.close()


def test_a_new_session_detaches_the_tool_but_keeps_the_tool_list(make_emulator):
    emulator = make_emulator(tools=[("probe", tool_transform())])
    first = RawPeer(emulator.address)
    assert first.send(400, 0).command_status
    first.close()
    wait_for_session_end(emulator)
    second = RawPeer(emulator.address)
    try:
        flange_p, _ = flange_pose_mm(emulator)
        assert np.allclose(second.poll().tcp_position * 1000, flange_p, atol=1e-3)
        assert second.send(400, 0).command_status
    finally:
        second.close()
