"""The extraction MDP's arithmetic (iiwa_envs.task, scenario draws, the baseline) on known numbers."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from iiwa_envs.baseline import full_length_step
from iiwa_envs.scenario import FRICTIONS, GAPS, Scenario, Uniform, Variability
from iiwa_envs.task import Track, from_spherical, hint_reward, perturbed_hint, spherical

vectors = st.lists(st.floats(-1.0, 1.0), min_size=3, max_size=3).map(np.array)


@given(st.lists(vectors, min_size=1, max_size=40), vectors, st.integers(1, 20))
def test_track_window_step_and_task_reward(moves, force, window):
    start = np.array([0.6, -0.1, 0.5])
    track = Track(start, window)
    positions = [start]
    for move in moves:
        positions.append(positions[-1] + 0.01 * move)
        track.append(positions[-1])
    observation = track.observation(force)
    t = len(positions) - 1
    np.testing.assert_allclose(observation[0:3], positions[t] - positions[max(t - window, 0)], atol=1e-12)
    np.testing.assert_allclose(observation[3:6], positions[t] - positions[t - 1], atol=1e-12)
    np.testing.assert_array_equal(observation[6:9], force)
    # ‖Σ (p_i − p_{i−1})‖: the sum of the steps, not of their lengths
    assert track.task_reward == pytest.approx(np.linalg.norm(np.sum(0.01 * np.array(moves), axis=0)), abs=1e-12)


def test_task_reward_pays_for_consistency_not_for_wandering():
    there_and_back = Track(np.zeros(3))
    for step in ([0.01, 0, 0], [-0.01, 0, 0]) * 5:
        there_and_back.append(there_and_back.position + step)
    straight = Track(np.zeros(3))
    for _ in range(10):
        straight.append(straight.position + [0.0, 0.0, 0.01])
    assert there_and_back.task_reward == pytest.approx(0.0, abs=1e-15)
    assert straight.task_reward == pytest.approx(0.10)


def test_observation_at_the_start_is_zero_motion():
    observation = Track([0.1, 0.2, 0.3]).observation([1.0, 2.0, 3.0])
    np.testing.assert_array_equal(observation, [0, 0, 0, 0, 0, 0, 1, 2, 3])


def test_hint_reward_known_values():
    hint = np.array([0.0, 0.0, 1.0])
    assert hint_reward([0, 0, 1], hint) == pytest.approx(1.0)            # full step along the hint
    assert hint_reward([0, 0, 0.5], hint) == pytest.approx(0.5)          # half a step: half the pay
    assert hint_reward([0, 0, -1], hint) == pytest.approx(math.exp(-5))  # against it: ρ = 1
    assert hint_reward([1, 0, 0], hint) == pytest.approx(math.exp(-5 * 0.5 * math.sqrt(2)))  # across: ρ = √2/2
    assert hint_reward([0, 0, 3], hint * 7) == pytest.approx(1.0)        # lengths: clipped / normalised
    assert hint_reward([0, 0, 0], hint) == 0.0


@given(vectors.filter(lambda v: np.linalg.norm(v) > 1e-3), vectors.filter(lambda v: np.linalg.norm(v) > 1e-3))
def test_hint_reward_is_bounded_and_best_along_the_hint(action, hint):
    value = hint_reward(action, hint)
    assert 0.0 <= value <= min(np.linalg.norm(action), 1.0) + 1e-12
    along = hint / np.linalg.norm(hint) * min(np.linalg.norm(action), 1.0)
    assert hint_reward(along, hint) >= value - 1e-12


@given(st.floats(0.0, 180.0), st.floats(-179.0, 179.0))
def test_spherical_angles_round_trip(polar, azimuth):
    direction = from_spherical(polar, azimuth)
    assert np.linalg.norm(direction) == pytest.approx(1.0)
    back = from_spherical(*spherical(direction))
    np.testing.assert_allclose(back, direction, atol=1e-7)   # acos near a pole: ~sqrt(eps)


@settings(max_examples=50)
@given(st.floats(5.0, 175.0), st.floats(-170.0, 170.0), st.floats(0.0, 30.0), st.integers(0, 2**31))
def test_perturbed_hint_moves_each_angle_by_at_most_the_bound(polar, azimuth, bound, seed):
    truth = from_spherical(polar, azimuth)
    hint = perturbed_hint(truth, bound, np.random.default_rng(seed))
    assert np.linalg.norm(hint) == pytest.approx(1.0)
    # the hint's axis differs from the truth by at most the two angles combined
    angle = math.degrees(math.acos(min(1.0, abs(float(hint @ truth)))))
    assert angle <= math.hypot(bound, bound) + 1e-4   # degrees; acos near 1 resolves ~1e-6


def test_perturbed_hint_senses_are_random_and_zero_bound_is_the_axis():
    rng = np.random.default_rng(0)
    truth = from_spherical(60.0, 20.0)
    hints = np.array([perturbed_hint(truth, 0.0, rng) for _ in range(200)])
    cosines = hints @ truth
    np.testing.assert_allclose(np.abs(cosines), 1.0, atol=1e-12)
    assert 70 < (cosines > 0).sum() < 130
    with pytest.raises(ValueError):
        perturbed_hint(truth, -1.0, rng)


def test_variability_draws_from_the_thesis_sets_reproducibly():
    variability = Variability()
    draws = [variability.sample(np.random.default_rng(4)) for _ in range(2)]
    assert draws[0] == draws[1]
    many = [variability.sample(np.random.default_rng(seed)) for seed in range(400)]
    assert {s.gap for s in many} == set(GAPS) and {s.friction for s in many} == set(FRICTIONS)
    assert all(0 <= s.polar <= 180 and -90 <= s.azimuth <= 90 for s in many)
    fixed = variability.sample(np.random.default_rng(4), friction=0.3, polar=10.0)
    assert fixed.friction == 0.3 and fixed.polar == 10.0 and fixed.gap == draws[0].gap


def test_variability_ranges_and_bad_specs():
    variability = Variability(gaps=Uniform(0.1e-3, 0.2e-3), frictions=(0.4,))
    draws = [variability.sample(np.random.default_rng(seed)) for seed in range(50)]
    assert all(0.1e-3 <= s.gap <= 0.2e-3 for s in draws) and len({s.gap for s in draws}) == 50
    assert {s.friction for s in draws} == {0.4}
    with pytest.raises(ValueError):
        Uniform(1.0, 0.0)
    with pytest.raises(ValueError):
        Variability(frictions=())
    with pytest.raises(ValueError):
        Scenario(gap=-1e-3, friction=0.1, polar=0.0, azimuth=0.0)
    with pytest.raises(ValueError):
        Scenario(gap=1e-3, friction=math.nan, polar=0.0, azimuth=0.0)


@given(vectors.filter(lambda v: np.abs(v).max() > 1e-6))
def test_full_length_step_is_the_longest_step_in_the_box_along_the_direction(direction):
    step = full_length_step(direction)
    assert np.abs(step).max() == pytest.approx(1.0)
    assert float(step @ direction) == pytest.approx(np.linalg.norm(step) * np.linalg.norm(direction), rel=1e-5)
