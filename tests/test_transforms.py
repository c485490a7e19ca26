"""KUKA A/B/C angles, rotation matrices and quaternions (R = Rz(A) Ry(B) Rx(C))."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from libiiwa import RobotState, utils
from libiiwa.transforms import (
    abc_to_matrix, abc_to_quaternion, matrix_to_abc, matrix_to_quaternion, quaternion_to_abc,
    quaternion_to_matrix, rotation_angle,
)

H = math.sqrt(0.5)


def rz(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def ry(b):
    c, s = math.cos(b), math.sin(b)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def rx(c_):
    c, s = math.cos(c_), math.sin(c_)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def same_rotation_quaternion(q1, q2, tol=1e-9):
    """q and −q are the same rotation."""
    q1, q2 = np.asarray(q1), np.asarray(q2)
    return np.allclose(q1, q2, atol=tol) or np.allclose(q1, -q2, atol=tol)


def wrapped(angle_deg):
    """Angle in (−180, 180]."""
    a = (angle_deg + 180.0) % 360.0 - 180.0
    return 180.0 if math.isclose(a, -180.0, abs_tol=1e-9) else a


ANGLE = st.floats(-math.pi, math.pi, allow_nan=False)
# keep B away from ±90° (gimbal lock, where only A∓C is defined)
PITCH = st.floats(-math.pi / 2 + 1e-3, math.pi / 2 - 1e-3, allow_nan=False)
UNIT = st.floats(-1.0, 1.0, allow_nan=False)


# -- the reference's worked examples ----------------------------------------------------------------

def test_to_quat_of_a_quarter_turn_about_z():
    assert np.allclose(utils.to_quat([math.pi / 2, 0, 0]), [0, 0, H, H])
    assert np.allclose(utils.to_quat([90, 0, 0], degrees=True), [0, 0, H, H])
    assert np.allclose(utils.to_quat([math.pi / 2, 0, 0], format="wxyz"), [H, 0, 0, H])


def test_half_turn_about_y_example():
    # (x, y, z, w) = (0, 1, 0, 0) is (±180°, 0°, 180°)
    a, b, c = utils.from_quat([0, 1, 0, 0], degrees=True)
    assert abs(a) == pytest.approx(180.0) and b == pytest.approx(0.0, abs=1e-9) and abs(c) == pytest.approx(180.0)
    assert same_rotation_quaternion(utils.to_quat([180, 0, 180], degrees=True), [0, 1, 0, 0])
    assert same_rotation_quaternion(utils.to_quat([-180, 0, 180], degrees=True), [0, 1, 0, 0])


def test_abc_90_0_180_is_quaternion_h_h_0_0():
    assert same_rotation_quaternion(utils.to_quat([90, 0, 180], degrees=True), [H, H, 0, 0])
    a, b, c = utils.from_quat([H, H, 0, 0], degrees=True)
    assert (a, wrapped(b), abs(c)) == (pytest.approx(90.0), pytest.approx(0.0, abs=1e-9), pytest.approx(180.0))
    # the ROS docs' claim (0, −0.7071, 0.7071, 0) = (90°, 0°, 180°) is wrong: that one is (180°, 0°, −90°)
    a, b, c = utils.from_quat([0, -H, H, 0], degrees=True)
    assert (abs(a), b, c) == (pytest.approx(180.0), pytest.approx(0.0, abs=1e-9), pytest.approx(-90.0))
    assert not same_rotation_quaternion(utils.to_quat([90, 0, 180], degrees=True), [0, -H, H, 0])


def test_identity():
    assert np.allclose(abc_to_matrix([0, 0, 0]), np.eye(3))
    assert np.allclose(utils.to_quat([0, 0, 0]), [0, 0, 0, 1])
    assert np.allclose(utils.from_quat([0, 0, 0, 1]), [0, 0, 0])
    assert np.allclose(utils.from_quat([1, 0, 0, 0], format="wxyz"), [0, 0, 0])


# -- against an independent construction -------------------------------------------------------------

@settings(max_examples=200, deadline=None)
@given(ANGLE, ANGLE, ANGLE)
def test_abc_to_matrix_is_rz_ry_rx(a, b, c):
    expected = rz(a) @ ry(b) @ rx(c)
    r = abc_to_matrix([a, b, c])
    assert np.allclose(r, expected, atol=1e-12)
    assert np.allclose(r @ r.T, np.eye(3), atol=1e-12) and np.linalg.det(r) == pytest.approx(1.0)


def test_single_axis_rotations():
    t = 0.7
    assert np.allclose(abc_to_matrix([t, 0, 0]), rz(t))
    assert np.allclose(abc_to_matrix([0, t, 0]), ry(t))
    assert np.allclose(abc_to_matrix([0, 0, t]), rx(t))


@settings(max_examples=200, deadline=None)
@given(ANGLE, ANGLE, ANGLE)
def test_quaternion_matches_the_matrix(a, b, c):
    q = utils.to_quat([a, b, c])
    assert np.linalg.norm(q) == pytest.approx(1.0) and q[3] >= 0
    x, y, z, w = q
    # rotation of a quaternion, written out independently of the library
    expected = np.array([
        [w * w + x * x - y * y - z * z, 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), w * w - x * x + y * y - z * z, 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), w * w - x * x - y * y + z * z],
    ])
    assert np.allclose(expected, rz(a) @ ry(b) @ rx(c), atol=1e-9)


# -- round trips -------------------------------------------------------------------------------------

@settings(max_examples=200, deadline=None)
@given(ANGLE, PITCH, ANGLE)
def test_abc_matrix_abc_round_trip(a, b, c):
    back = matrix_to_abc(abc_to_matrix([a, b, c]))
    assert np.allclose(abc_to_matrix(back), abc_to_matrix([a, b, c]), atol=1e-9)
    assert -math.pi / 2 <= back[1] <= math.pi / 2
    # away from ±π wrap-around the angles themselves come back
    if max(abs(a), abs(c)) < math.pi - 1e-6:
        assert np.allclose(back, [a, b, c], atol=1e-7)


@pytest.mark.parametrize("fmt", ["xyzw", "wxyz"])
@settings(max_examples=150, deadline=None)
@given(a=ANGLE, b=PITCH, c=ANGLE)
def test_abc_quaternion_abc_round_trip(fmt, a, b, c):
    q = utils.to_quat([a, b, c], format=fmt)
    back = utils.from_quat(q, format=fmt)
    assert rotation_angle(abc_to_matrix(back), abc_to_matrix([a, b, c])) < 1e-6


@pytest.mark.parametrize("fmt", ["xyzw", "wxyz"])
@settings(max_examples=150, deadline=None)
@given(a=st.floats(-180, 180), b=st.floats(-89, 89), c=st.floats(-180, 180))
def test_round_trip_in_degrees(fmt, a, b, c):
    back = utils.from_quat(utils.to_quat([a, b, c], format=fmt, degrees=True), format=fmt, degrees=True)
    assert rotation_angle(abc_to_matrix(np.radians(back)), abc_to_matrix(np.radians([a, b, c]))) < 1e-6


@settings(max_examples=200, deadline=None)
@given(st.lists(UNIT, min_size=4, max_size=4).filter(lambda v: np.linalg.norm(v) > 1e-3))
def test_quaternion_abc_quaternion_round_trip(values):
    q = np.asarray(values) / np.linalg.norm(values)
    back = utils.to_quat(utils.from_quat(q))
    assert same_rotation_quaternion(back, q, tol=1e-7)
    assert np.allclose(quaternion_to_matrix(q), quaternion_to_matrix(back), atol=1e-9)


@settings(max_examples=100, deadline=None)
@given(ANGLE, ANGLE, ANGLE)
def test_wxyz_is_xyzw_reordered(a, b, c):
    xyzw = utils.to_quat([a, b, c])
    wxyz = utils.to_quat([a, b, c], format="wxyz")
    assert np.array_equal(wxyz, xyzw[[3, 0, 1, 2]])
    assert np.allclose(utils.from_quat(wxyz, format="wxyz"), utils.from_quat(xyzw), atol=1e-12)
    assert np.allclose(matrix_to_quaternion(abc_to_matrix([a, b, c]), "wxyz"), wxyz)


def test_quaternion_is_normalised_first():
    assert np.allclose(quaternion_to_matrix([0, 0, 2, 2]), rz(math.pi / 2))
    assert np.allclose(quaternion_to_abc([0, 0, 5, 5]), [math.pi / 2, 0, 0])


def test_gimbal_lock_still_gives_the_rotation():
    r = abc_to_matrix([0.3, math.pi / 2, 0.1])
    assert np.allclose(abc_to_matrix(matrix_to_abc(r)), r, atol=1e-9)
    r = abc_to_matrix([0.3, -math.pi / 2, 0.1])
    assert np.allclose(abc_to_matrix(matrix_to_abc(r)), r, atol=1e-9)


@pytest.mark.parametrize("sign", [1, -1])
@pytest.mark.parametrize("offset", [1e-11, 1e-10, 1e-9, 1e-8, 1e-7, 1e-5])
def test_near_gimbal_lock_the_angles_stay_consistent(sign, offset):
    """Just off B = ±90°, A and C are individually ill-conditioned; computed independently they
    each pick up a rounding error of about eps/cos(B), which the rebuilt rotation shows (an earlier
    version lost up to 3e-5 here). A matrix with rounding noise (via a quaternion) exposes it."""
    for a, c in [(0.3, 0.1), (2.0, -1.0), (-3.0, 2.5), (1.0, 1.0)]:
        r = quaternion_to_matrix(abc_to_quaternion([a, sign * (math.pi / 2 - offset), c]))
        assert np.abs(abc_to_matrix(matrix_to_abc(r)) - r).max() < 1e-13


def test_rotation_angle():
    assert rotation_angle(np.eye(3), rz(0.5)) == pytest.approx(0.5)
    assert rotation_angle(rx(0.2), rx(0.2)) == pytest.approx(0.0, abs=1e-7)


def test_state_quaternion_helpers_agree():
    frame = np.zeros(38)
    frame[25:28] = [0.4, -0.2, 1.1]
    state = RobotState.from_frame(frame)
    assert np.allclose(state.tcp_rotation, abc_to_matrix(state.tcp_orientation))
    assert np.allclose(state.tcp_quaternion(), abc_to_quaternion(state.tcp_orientation))
    assert np.allclose(state.tcp_quaternion("wxyz"), abc_to_quaternion(state.tcp_orientation, "wxyz"))


# -- bad input ---------------------------------------------------------------------------------------

@pytest.mark.parametrize("call", [
    lambda: utils.to_quat([0, 0, 0], format="zyxw"),
    lambda: utils.from_quat([0, 0, 0, 1], format="abcd"),
    lambda: matrix_to_quaternion(np.eye(3), format="XYZW"),
    lambda: quaternion_to_matrix([0, 0, 0, 1], format=""),
], ids=["to_quat", "from_quat", "matrix_to_quaternion", "quaternion_to_matrix"])
def test_bad_format_raises(call):
    with pytest.raises(ValueError, match="format"):
        call()


@pytest.mark.parametrize("call, what", [
    (lambda: utils.to_quat([0, 0]), "orientation"),
    (lambda: utils.to_quat([0, 0, 0, 0]), "orientation"),
    (lambda: utils.from_quat([0, 0, 1]), "quaternion"),
    (lambda: utils.from_quat([0, 0, 0, 1, 0]), "quaternion"),
    (lambda: abc_to_matrix([1.0]), "orientation"),
    (lambda: matrix_to_abc(np.eye(4)), "3×3"),
    (lambda: utils.from_quat([0, 0, 0, 0]), "non-zero"),
    (lambda: utils.from_quat([math.nan, 0, 0, 1]), "finite"),
])
def test_wrong_length_or_degenerate_input_raises(call, what):
    with pytest.raises(ValueError, match=what):
        call()
