"""JointSpline: joint_trajectory_controller's interpolation (linear, cubic Hermite, quintic)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ros_bridge.interpolation import JointSpline

values = st.floats(-2.0, 2.0, allow_nan=False)


@st.composite
def knots(draw, degree):
    count = draw(st.integers(2, 5))
    gaps = draw(st.lists(st.floats(0.05, 2.0), min_size=count - 1, max_size=count - 1))
    times = draw(st.floats(-1.0, 1.0)) + np.concatenate([[0.0], np.cumsum(gaps)])
    rows = lambda: np.array(draw(st.lists(st.lists(values, min_size=2, max_size=2), min_size=count, max_size=count)))
    q = rows()
    v = rows() if degree >= 3 else None
    a = rows() * 5 if degree == 5 else None
    return times, q, v, a


@pytest.mark.parametrize("degree", [1, 3, 5])
@settings(max_examples=60, deadline=None)
@given(data=st.data())
def test_the_spline_passes_its_knots_with_the_given_derivatives_and_is_smooth_between(degree, data):
    times, q, v, a = data.draw(knots(degree))
    spline = JointSpline(times, q, v, a)
    assert spline.degree == degree
    inner = times[1:-1]
    sampled = spline.sample(times[:-1])          # the last knot is "after the end": at rest
    assert sampled[0] == pytest.approx(q[:-1], abs=1e-9)
    if v is not None:
        assert sampled[1] == pytest.approx(v[:-1], abs=1e-7)
    if a is not None:
        assert sampled[2] == pytest.approx(a[:-1], abs=1e-5)
    # continuity across inner knots: position always, velocity from cubic on, acceleration quintic
    eps = 1e-7
    before, after = spline.sample(inner - eps), spline.sample(inner + eps)
    for order in range(3 if degree == 5 else 2 if degree == 3 else 1):
        assert before[order] == pytest.approx(after[order], abs=1e-4 * (1 + 1e3 * order))
    # the derivatives are those of the position (Horner's derivatives, checked by differences)
    t = times[0] + (times[-1] - times[0]) * np.linspace(0.05, 0.95, 7)
    h = 1e-6
    q_plus, q_minus = spline.sample(t + h)[0], spline.sample(t - h)[0]
    on_knot = np.abs(t[:, None] - times[None, :]).min(axis=1) < 10 * h
    numeric = (q_plus - q_minus) / (2 * h)
    assert spline.sample(t)[1][~on_knot] == pytest.approx(numeric[~on_knot], rel=1e-4, abs=1e-4)


def test_linear_holds_constant_velocity_and_the_ends_hold_still():
    spline = JointSpline([0.0, 2.0, 3.0], [[0.0], [1.0], [0.0]])
    q, qd, qdd = spline.sample(np.array([-1.0, 0.5, 1.5, 2.5, 4.0]))
    assert q[:, 0] == pytest.approx([0.0, 0.25, 0.75, 0.5, 0.0])
    assert qd[:, 0] == pytest.approx([0.0, 0.5, 0.5, -1.0, 0.0]) and not qdd.any()


def test_a_rest_to_rest_cubic_has_the_textbook_peaks():
    d, T = 0.6, 2.0
    spline = JointSpline([0.0, T], [[0.0], [d]], [[0.0], [0.0]])
    peak_v, peak_a, when = spline.extremes()
    assert peak_v[0] == pytest.approx(1.5 * d / T, rel=1e-6) and when[0, 0] == pytest.approx(T / 2)
    assert peak_a[0] == pytest.approx(6 * d / T ** 2, rel=1e-3)
    assert spline.sample(T / 2)[0][0] == pytest.approx(d / 2)


def test_a_cubic_can_swing_beyond_its_knots_and_the_range_says_so():
    spline = JointSpline([0.0, 1.0], [[0.0], [0.0]], [[2.0], [2.0]])   # out and back through 0
    low, high = spline.position_range()
    assert high[0] > 0.1 and low[0] < -0.1                             # both knots are at 0


def test_malformed_knots_are_refused():
    with pytest.raises(ValueError, match="strictly"):
        JointSpline([0.0, 0.0], [[0.0], [1.0]])
    with pytest.raises(ValueError, match="need velocities"):
        JointSpline([0.0, 1.0], [[0.0], [1.0]], None, [[0.0], [0.0]])
    with pytest.raises(ValueError, match="2 times for 3 knots"):
        JointSpline([0.0, 1.0], [[0.0], [1.0], [2.0]])
