"""The study's statistics (examples/overlay_study/inference.py) on synthetic data with known answers:
Student's t from closed forms, Benjamini-Hochberg on worked examples and its false-discovery rate
on null data, best-of-k of normal means against the order statistics of the normal distribution,
the share of parameterisations below a shared baseline (uniform, as a beta-binomial), agreement of
rankings between independent metrics, power against a planted effect.

Monte-Carlo checks use fixed seeds and tolerances of 4 standard errors of the simulated quantity.
"""

from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from examples.overlay_study.inference import (  # noqa: E402
    benjamini_hochberg, benjamini_hochberg_t, betainc, interpolate_crossing, null_sweeps, permutation_null, power,
    compare, runs_needed, t_critical, t_statistics, t_two_sided_p)

pytestmark = pytest.mark.timeout(240)


def _phi(x):
    return math.exp(-x * x / 2) / math.sqrt(2 * math.pi)


def _Phi(x):
    return 0.5 * (1 + math.erf(x / math.sqrt(2)))


def _max_of_normals(k: int):
    """Mean and variance of the largest of k standard normals, by quadrature of k·φ·Φ^(k−1)."""
    x = np.linspace(-8, 8, 16001)
    density = np.array([k * _phi(v) * _Phi(v) ** (k - 1) for v in x])
    dx = x[1] - x[0]
    mean = float((x * density).sum() * dx)
    return mean, float(((x - mean) ** 2 * density).sum() * dx)


def _rng(n=0):
    return np.random.default_rng(np.random.SeedSequence(2024, spawn_key=(n,)))


# ------------------------------------------------------------------------------ t and beta

def test_the_incomplete_beta_function_meets_its_closed_forms():
    x = np.linspace(0.0, 1.0, 41)
    assert np.allclose(betainc(1.0, 1.0, x), x, atol=1e-13)
    assert np.allclose(betainc(3.0, 1.0, x), x ** 3, atol=1e-13)
    assert np.allclose(betainc(1.0, 4.0, x), 1 - (1 - x) ** 4, atol=1e-13)
    assert np.allclose(betainc(2.5, 0.5, x), 1 - betainc(0.5, 2.5, 1 - x), atol=1e-13)


def test_students_t_meets_its_closed_forms_and_tables():
    t = np.array([0.0, 0.3, 1.0, 2.0, 6.3138, 40.0])
    assert np.allclose(t_two_sided_p(t, 1), 1 - 2 / np.pi * np.arctan(t), atol=1e-12)       # Cauchy
    assert np.allclose(t_two_sided_p(t, 2), 1 - t / np.sqrt(2 + t * t), atol=1e-12)
    # Table quantiles: t(0.975; 5) = 2.570582, t(0.995; 10) = 3.169273, z(0.975) = 1.959964.
    assert t_two_sided_p(2.570582, 5) == pytest.approx(0.05, abs=1e-6)
    assert t_two_sided_p(-3.169273, 10) == pytest.approx(0.01, abs=1e-6)
    assert t_two_sided_p(1.959964, 1e7) == pytest.approx(0.05, abs=1e-6)


def test_critical_values_invert_the_p_value():
    alpha = np.array([0.05, 0.01, 1e-4, 1.85e-4])
    for df in (1, 4, 8, 38, 1000):
        assert np.allclose(t_two_sided_p(t_critical(alpha, df), df), alpha, rtol=1e-8)
    assert t_critical(0.05, 5) == pytest.approx(2.570582, abs=1e-6)


# ----------------------------------------------------------------------- Benjamini-Hochberg

@pytest.mark.parametrize("p, expected", [
    ([0.01, 0.04, 0.03, 0.005], [True, True, True, True]),     # p_(4) = 0.04 ≤ 0.05
    ([0.01, 0.02, 0.2, 0.5], [True, True, False, False]),      # 0.02 ≤ 0.025, 0.2 > 0.0375
    ([0.03, 0.012, 0.2, 0.5], [False, True, False, False]),    # only 0.012 ≤ 0.0125
    ([0.04, 0.03, 0.9, 0.02], [False, False, False, False]),   # step-up finds no rank
    ([0.2, 0.001, 0.049, 0.026], [False, True, False, False]),  # 0.026 > 0.025: rank 1 only
])
def test_benjamini_hochberg_on_worked_examples(p, expected):
    ranked = sorted(p)
    k = max([i + 1 for i, v in enumerate(ranked) if v <= 0.05 * (i + 1) / len(p)], default=0)
    assert [v <= ranked[k - 1] if k else False for v in p] == expected       # the definition, by hand
    assert benjamini_hochberg(np.array(p), 0.05).tolist() == expected


@pytest.mark.parametrize("df", [4, 8, 60])
def test_benjamini_hochberg_on_t_statistics_is_benjamini_hochberg_on_their_p_values(df):
    rng = _rng(df)
    t = rng.standard_t(df, size=(300, 270)) + np.where(np.arange(270) < 30, 4.0, 0.0)
    assert np.array_equal(benjamini_hochberg_t(t, df), benjamini_hochberg(t_two_sided_p(t, df)))


def test_benjamini_hochberg_controls_the_false_discovery_rate_on_null_data():
    # Independent uniform p-values, all null: FDR = P(any discovery) = q for BH.
    p = _rng(1).uniform(size=(20000, 270))
    any_found = benjamini_hochberg(p, 0.05).any(axis=-1).mean()
    assert any_found == pytest.approx(0.05, abs=4 * math.sqrt(0.05 * 0.95 / 20000))


@pytest.mark.parametrize("paired", [False, True])
def test_the_study_design_keeps_the_false_discovery_rate_with_its_shared_baseline(paired):
    # 270 two-sided tests against one baseline are positively dependent; BH still holds the rate.
    result = power(_rng(2), effect=0.0, cv=0.3, runs=5, paired=paired, affected=0, sweeps=4000)
    assert result["any_false"] <= 0.05 + 4 * math.sqrt(0.05 * 0.95 / 4000)
    planted = power(_rng(3), effect=0.3, cv=0.3, runs=8, paired=paired, affected=30, sweeps=1000)
    assert planted["fdr"] <= 0.05 * 240 / 270 + 4 * 0.2 / math.sqrt(1000)


# -------------------------------------------------------------------- best of k, selection

def test_the_best_of_30_of_normal_means_has_the_order_statistics_of_the_normal():
    # A CV of 0.2 % makes the log-normal runs normal to 1e-3 relative, and the ratio to the
    # baseline a difference: best = min_j(m_j) − m_b with m ~ N(0, cv²/5), in %.
    cv, sweeps = 0.002, 6000
    sim = null_sweeps(_rng(4), [cv], sweeps)
    mean, var = _max_of_normals(30)
    scale = cv / math.sqrt(5) * 100
    expected_mean = -mean * scale
    expected_sd = math.sqrt(var + 1.0) * scale
    best = sim.best[0].ravel()
    # Places of one sweep share the baseline: the sweep's mean is the independent unit.
    per_sweep = sim.best[0].mean(axis=-1)
    assert best.mean() == pytest.approx(expected_mean, abs=4 * per_sweep.std() / math.sqrt(sweeps))
    assert best.std() == pytest.approx(expected_sd, rel=0.03)
    assert mean == pytest.approx(2.0427, abs=1e-3)         # the tabulated expected maximum of 30 normals


def test_the_share_below_a_shared_baseline_is_uniform():
    # Given the baseline, each of 270 equally noisy cells lies below it with probability Φ(Z):
    # the count below is beta-binomial(270, 1, 1), uniform on 0..270. So "practically every
    # parameterisation below the baseline" (≥ 95 %, 257 of 270 or more) happens 14/271 of the time.
    sweeps = 10000
    share = null_sweeps(_rng(5), [0.002], sweeps).below[0]
    assert share.mean() == pytest.approx(0.5, abs=4 * math.sqrt(1 / 12 / sweeps))
    expected = 14 / 271
    assert (share * 270 >= 256.5).mean() == pytest.approx(expected, abs=4 * math.sqrt(expected * (1 - expected) / sweeps))


def test_independent_metrics_agree_on_the_three_best_places_by_chance_only():
    # Two independent metrics, 9 places: the same 3 best as a set with probability 1/C(9,3),
    # in the same order 1/(9·8·7).
    sweeps = 8000
    independent = null_sweeps(_rng(6), [0.2, 0.2], sweeps, correlation=np.eye(2)).agreement()
    for key, p in (("set", 1 / 84), ("order", 1 / 504)):
        assert independent[key] == pytest.approx(p, abs=4 * math.sqrt(p * (1 - p) / sweeps))
    locked = null_sweeps(_rng(7), [0.2, 0.2, 0.2], 200, correlation=np.ones((3, 3)) + 1e-12 * np.eye(3)).agreement()
    assert locked == {"set": 1.0, "order": 1.0}


def test_a_permutation_null_of_iid_runs_is_the_simulated_null():
    # Runs that are iid log-normal (no seed effect, no overlay effect): reshuffling them within
    # seeds gives the same distribution of best-of-30 as simulating new sweeps.
    rng = _rng(8)
    cv = 0.3
    runs = np.exp(rng.standard_normal((5, 271)) * math.sqrt(math.log1p(cv * cv)))
    shuffled = permutation_null(runs, _rng(9), 4000).best[0]
    simulated = null_sweeps(_rng(10), [cv], 4000).best[0]
    assert np.median(shuffled) == pytest.approx(np.median(simulated), abs=2.5)     # % (one sample of 1355 runs)
    # A seed effect is removed by pairing: runs equal within each seed give no change at all.
    seeds_only = np.repeat(rng.uniform(50, 150, size=(5, 1)), 271, axis=1)
    assert np.all(permutation_null(seeds_only, _rng(11), 50).best == 0.0)
    with pytest.raises(ValueError, match="whole design"):
        permutation_null(runs[:, :100], rng, 10)


# ------------------------------------------------------------------------------------ power

def _brute_force_t(rng, effect, cv, runs, paired, tests, sweeps):
    """The same tests from every run's log value (what t_statistics shortcuts)."""
    sigma, shift = math.sqrt(math.log1p(cv * cv)), np.where(np.arange(tests) < 1, math.log1p(-effect), 0.0)
    base = rng.standard_normal((sweeps, 1, runs))
    own = rng.standard_normal((sweeps, tests, runs))
    if paired:
        d = (own - base) * sigma / math.sqrt(2) + shift[None, :, None]
        return d.mean(-1) / (d.std(-1, ddof=1) / math.sqrt(runs))
    own, base = own * sigma + shift[None, :, None], base * sigma
    pooled = (own.var(-1, ddof=1) + base.var(-1, ddof=1)) / 2
    return (own.mean(-1) - base.mean(-1)) / np.sqrt(pooled * 2 / runs)


@pytest.mark.parametrize("paired", [False, True])
@pytest.mark.parametrize("runs", [2, 4])
def test_the_t_statistics_drawn_from_sufficient_statistics_are_those_of_the_runs(paired, runs):
    sweeps = 40000
    quick, df = t_statistics(_rng(20), 0.3, 0.3, runs, paired, tests=3, sweeps=sweeps)
    slow = _brute_force_t(_rng(21), 0.3, 0.3, runs, paired, tests=3, sweeps=sweeps)
    assert df == (runs - 1 if paired else 2 * runs - 2)
    for column in (0, 1):                    # the affected test and an unaffected one
        for level in (0.1, 0.5, 0.9):
            # The shortcut's share below the runs' quantile (heavy tails: compare probabilities).
            share = (quick[:, column] <= np.quantile(slow[:, column], level)).mean()
            assert share == pytest.approx(level, abs=4 * math.sqrt(2 * level * (1 - level) / sweeps))
    # The shared baseline correlates two tests of a sweep the same way.
    def correlation(t):
        clipped = np.clip(t[:, 1:], -5, 5)      # heavy tails at 1 degree of freedom
        return np.corrcoef(clipped[:, 0], clipped[:, 1])[0, 1]
    assert correlation(quick) == pytest.approx(correlation(slow), abs=0.03)


@pytest.mark.parametrize("paired", [False, True])
def test_power_against_a_planted_effect_matches_the_normal_approximation(paired):
    # One test, many runs: the t-test is a z-test, power = Φ(|δ|/se − z(0.975)) (+ the far tail).
    runs, cv, effect, sweeps = 120, 0.2, 0.05, 4000
    sigma, delta = math.sqrt(math.log1p(cv * cv)), abs(math.log1p(-effect))
    se = sigma * (math.sqrt(1 / runs) if paired else math.sqrt(2 / runs))
    expected = _Phi(delta / se - 1.959964) + _Phi(-delta / se - 1.959964)
    result = power(_rng(12), effect, cv, runs, paired, tests=1, affected=1, sweeps=sweeps)
    assert result["power"] == pytest.approx(expected, abs=4 * math.sqrt(expected * (1 - expected) / sweeps) + 0.01)


def test_more_runs_and_larger_effects_are_found_more_often():
    low = power(_rng(13), 0.3, 0.3, 5, False, sweeps=300)["power"]
    more_runs = power(_rng(13), 0.3, 0.3, 20, False, sweeps=300)["power"]
    larger = power(_rng(13), 0.5, 0.3, 5, False, sweeps=300)["power"]
    assert low < more_runs and low < larger


def test_runs_needed_for_one_effect_among_270_is_close_to_the_bonferroni_formula():
    # One true effect among 270: BH's threshold is then ≈ q/m, so n ≈ 2·(z(1 − q/2m) + z(0.8))²·σ²/δ².
    cv, effect = 0.1, 0.1                 # n ≈ 38
    sigma, delta = math.sqrt(math.log1p(cv * cv)), abs(math.log1p(-effect))
    z_test, z_power = 3.7387, 0.8416      # z(1 − 0.05/540), z(0.8)
    formula = 2 * (z_test + z_power) ** 2 * sigma ** 2 / delta ** 2
    needed = runs_needed(effect, cv, paired=False, sweeps=300)
    assert needed == pytest.approx(formula, rel=0.15)
    assert runs_needed(0.3, cv, paired=False, sweeps=300) < needed


def test_interpolate_crossing():
    assert interpolate_crossing([0.1, 0.2, 0.3], [-5.0, -15.0, -25.0], -20.0) == pytest.approx(0.25)
    assert interpolate_crossing([0.1, 0.2], [-5.0, -15.0], -30.0) is None


def test_a_comparison_reports_the_ratio_of_geometric_means_with_its_t_interval():
    baseline = np.array([100.0, 120.0, 80.0, 110.0])
    exact = compare(baseline, baseline * 0.8, paired=True)           # every pair exactly −20 %
    assert exact["change"] == pytest.approx(-20.0) and exact["low"] == pytest.approx(-20.0)
    assert exact["p"] < 1e-12            # (the log ratios agree to rounding only)
    treated = np.array([90.0, 70.0, 95.0, 85.0, 60.0])
    result = compare(baseline, treated, paired=False)
    a, b = np.log(baseline), np.log(treated)
    pooled = (3 * a.var(ddof=1) + 4 * b.var(ddof=1)) / 7
    se = math.sqrt(pooled * (1 / 4 + 1 / 5))
    difference = b.mean() - a.mean()
    assert result["change"] == pytest.approx((math.exp(difference) - 1) * 100)
    # t(0.975; 7) = 2.364624 (table)
    assert result["low"] == pytest.approx((math.exp(difference - 2.364624 * se) - 1) * 100, abs=1e-4)
    assert result["high"] == pytest.approx((math.exp(difference + 2.364624 * se) - 1) * 100, abs=1e-4)
    assert result["df"] == 7 and result["p"] == pytest.approx(float(t_two_sided_p(difference / se, 7)))
    with pytest.raises(ValueError, match="one treated run per baseline run"):
        compare(baseline, treated, paired=True)
