"""What the thesis' design can tell apart from noise: the statistics behind issue 17 (numpy only).

1. The null distribution of the "up to" reductions. The design compares 270 parameterisations,
   30 per place (overlay and axis or plane), each the mean of a few runs, with one baseline of a
   few runs, and reports per place the best of its 30. When overlays do nothing, that best is
   still a reduction, and a large one if runs vary: `null_sweeps` simulates such sweeps
   (log-normal runs of a given coefficient of variation, metrics correlated within a run),
   `permutation_null` reshuffles a real sweep's runs within each seed (the exact null of "the
   overlay changes nothing" for that sweep, pairing kept).
2. The runs needed to detect a real effect with a controlled false-discovery rate: each
   parameterisation is tested against the baseline (two-sided t-test on log values: unpaired, or
   paired by seed), the 270 p-values go through Benjamini-Hochberg, and `power` is the share of
   truly affected parameterisations found, by simulation.

The t distribution comes from the regularized incomplete beta function (continued fraction), so
that nothing beyond numpy is needed.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from typing import Optional, Sequence

import numpy as np

__all__ = ["betainc", "t_two_sided_p", "t_critical", "benjamini_hochberg", "benjamini_hochberg_t", "lognormal", "NullSweeps", "null_sweeps",
           "permutation_null", "t_statistics", "power", "runs_needed", "interpolate_crossing",
           "compare"]

_TINY = 1e-300


def _continued_fraction(a: float, b: float, x: np.ndarray) -> np.ndarray:
    """Lentz's evaluation of the continued fraction of I_x(a, b) (converges for x < (a+1)/(a+b+2))."""
    c = np.ones_like(x)
    d = 1.0 - (a + b) * x / (a + 1.0)
    d = 1.0 / np.where(np.abs(d) < _TINY, _TINY, d)
    h = d.copy()
    for m in range(1, 400):
        for numerator in (m * (b - m) * x / ((a + 2 * m - 1) * (a + 2 * m)),
                          -(a + m) * (a + b + m) * x / ((a + 2 * m) * (a + 2 * m + 1))):
            d = 1.0 + numerator * d
            d = 1.0 / np.where(np.abs(d) < _TINY, _TINY, d)
            c = 1.0 + numerator / c
            c = np.where(np.abs(c) < _TINY, _TINY, c)
            step = c * d
            h *= step
        if np.all(np.abs(step - 1.0) < 1e-15):
            break
    return h


def betainc(a: float, b: float, x) -> np.ndarray:
    """The regularized incomplete beta function I_x(a, b), a, b > 0, x in [0, 1]."""
    x = np.asarray(x, dtype=np.float64)
    out = np.where(x >= 1.0, 1.0, 0.0)
    inner = (x > 0.0) & (x < 1.0)
    xs = x[inner]
    front = np.exp(math.lgamma(a + b) - math.lgamma(a) - math.lgamma(b) + a * np.log(xs) + b * np.log1p(-xs))
    direct = xs < (a + 1.0) / (a + b + 2.0)
    value = np.empty_like(xs)
    value[direct] = front[direct] * _continued_fraction(a, b, xs[direct]) / a
    value[~direct] = 1.0 - front[~direct] * _continued_fraction(b, a, 1.0 - xs[~direct]) / b
    out[inner] = value
    return out


def t_two_sided_p(t, df: float) -> np.ndarray:
    """P(|T| ≥ |t|) for Student's t with ``df`` degrees of freedom."""
    t = np.asarray(t, dtype=np.float64)
    return betainc(df / 2.0, 0.5, df / (df + t * t))


def t_critical(alpha, df: float) -> np.ndarray:
    """|t| at which the two-sided p-value of Student's t equals ``alpha`` in (0, 1): Newton's method
    on log p, whose slope is −2·density/p (a few steps from t = 1), to 1e-12 relative."""
    alpha = np.asarray(alpha, dtype=np.float64)
    log_alpha = np.log(alpha)
    scale = math.lgamma((df + 1) / 2) - math.lgamma(df / 2) - 0.5 * math.log(df * math.pi)
    t = np.ones_like(alpha)
    for _ in range(200):
        p = t_two_sided_p(t, df)
        density = np.exp(scale - (df + 1) / 2 * np.log1p(t * t / df))
        step = (np.log(p) - log_alpha) / (2.0 * density / p)
        t = np.maximum(t + step, t / 4.0)          # never past zero: log p is steep near large t
        if np.all(np.abs(step) < 1e-12 * t):
            break
    return t


@functools.lru_cache(maxsize=256)
def _bh_critical(m: int, q: float, df: float) -> np.ndarray:
    return t_critical(q * np.arange(1, m + 1) / m, df)


def benjamini_hochberg_t(t, df: float, q: float = 0.05) -> np.ndarray:
    """benjamini_hochberg of the two-sided t-tests ``t`` (last axis), without a p-value each: the
    k-th largest |t| is compared with the critical value of level q·k/m, computed once."""
    t = np.abs(np.asarray(t, dtype=np.float64))
    m = t.shape[-1]
    critical = _bh_critical(m, float(q), float(df))
    order = np.argsort(-t, axis=-1)
    ranked = np.take_along_axis(t, order, axis=-1)
    beyond = ranked >= critical
    count = np.where(beyond.any(axis=-1), m - np.argmax(beyond[..., ::-1], axis=-1), 0)
    mask_sorted = np.arange(m) < count[..., None]
    mask = np.empty_like(mask_sorted)
    np.put_along_axis(mask, order, mask_sorted, axis=-1)
    return mask


def benjamini_hochberg(p, q: float = 0.05) -> np.ndarray:
    """Discoveries (a boolean mask like ``p``) of the Benjamini-Hochberg step-up procedure at
    false-discovery rate ``q``, along the last axis: reject the k smallest p-values, k the largest
    rank with p_(k) ≤ q·k/m."""
    p = np.asarray(p, dtype=np.float64)
    m = p.shape[-1]
    order = np.argsort(p, axis=-1)
    ranked = np.take_along_axis(p, order, axis=-1)
    below = ranked <= q * np.arange(1, m + 1) / m
    count = np.where(below.any(axis=-1), m - np.argmax(below[..., ::-1], axis=-1), 0)
    mask_sorted = np.arange(m) < count[..., None]
    mask = np.empty_like(mask_sorted)
    np.put_along_axis(mask, order, mask_sorted, axis=-1)
    return mask


def lognormal(z: np.ndarray, cv: float) -> np.ndarray:
    """Log-normal values of mean 1 and coefficient of variation ``cv`` from standard normal ``z``."""
    sigma = math.sqrt(math.log1p(cv * cv))
    return np.exp(sigma * z - sigma * sigma / 2.0)


@dataclass
class NullSweeps:
    """Simulated sweeps without any overlay effect, for one or more metrics.

    best[metric, sweep, place]: the lowest change [%] of a place's parameterisations against the
    baseline; below[metric, sweep]: the share of all parameterisations below the baseline;
    worst[metric, sweep]: the largest change of any parameterisation (an increase)."""

    best: np.ndarray
    below: np.ndarray
    worst: np.ndarray

    def ranked(self) -> np.ndarray:
        """best sorted per sweep: [..., 0] is the best place's value, [..., 1] the second's, ..."""
        return np.sort(self.best, axis=-1)

    def top_places(self, k: int = 3) -> np.ndarray:
        """The indices of the k best places per metric and sweep, best first."""
        return np.argsort(self.best, axis=-1)[..., :k]

    def agreement(self, k: int = 3) -> dict:
        """How often every metric has the same k best places: as a set, and in the same order."""
        top = self.top_places(k)
        same_order = np.all(top == top[:1], axis=(0, 2))
        same_set = np.all(np.sort(top, axis=-1) == np.sort(top[:1], axis=-1), axis=(0, 2))
        return {"set": float(same_set.mean()), "order": float(same_order.mean())}


def null_sweeps(rng: np.random.Generator, cv: Sequence[float], sweeps: int, runs: int = 5,
                baseline_runs: int = 5, places: int = 9, per_place: int = 30,
                correlation: Optional[np.ndarray] = None, z: Optional[np.ndarray] = None) -> NullSweeps:
    """Sweeps in which no overlay does anything: every run of every parameterisation and of the
    baseline is log-normal with mean 1 and the metric's ``cv``, unpaired; a run's metrics are
    correlated by ``correlation`` (on the log scale). ``z`` (metrics, sweeps, 1 + places·per_place,
    max(runs, baseline_runs)) standard normals may be passed to reuse them across CVs."""
    cv = np.atleast_1d(np.asarray(cv, dtype=np.float64))
    metrics, cells = cv.size, 1 + places * per_place
    depth = max(runs, baseline_runs)
    if z is None:
        z = rng.standard_normal((metrics, sweeps, cells, depth))
        if correlation is not None and metrics > 1:
            z = np.einsum("ij,j...->i...", np.linalg.cholesky(np.asarray(correlation, dtype=np.float64)), z)
    best = np.empty((metrics, sweeps, places))
    below = np.empty((metrics, sweeps))
    worst = np.empty((metrics, sweeps))
    for i, c in enumerate(cv):
        values = lognormal(z[i], float(c))
        baseline = values[:, 0, :baseline_runs].mean(axis=-1)
        cell = values[:, 1:, :runs].mean(axis=-1)
        change = (cell / baseline[:, None] - 1.0) * 100.0
        best[i] = change.reshape(sweeps, places, per_place).min(axis=-1)
        below[i] = (change < 0).mean(axis=-1)
        worst[i] = change.max(axis=-1)
    return NullSweeps(best, below, worst)


def permutation_null(values: np.ndarray, rng: np.random.Generator, sweeps: int, places: int = 9,
                     per_place: int = 30, weights: Optional[np.ndarray] = None) -> NullSweeps:
    """The null of "the overlay changes nothing" for a real sweep: within each seed, its runs'
    labels (baseline and every parameterisation) are shuffled, pairing by seed kept.

    ``values[seed, cell]`` holds each run's value, cell 0 the baseline and cells 1.. the
    parameterisations, place after place. A cell's value is the mean over seeds, or, with
    ``weights`` (e.g. the samples above the threshold, values then being their sums), the pooled
    ratio sum(values) / sum(weights)."""
    values = np.asarray(values, dtype=np.float64)
    seeds, cells = values.shape
    if cells != 1 + places * per_place:
        raise ValueError(f"a permutation null needs the whole design: {1 + places * per_place} cells, got {cells}")
    total = np.zeros((sweeps, cells))
    weight = np.zeros((sweeps, cells))
    for seed in range(seeds):
        order = rng.permuted(np.tile(np.arange(cells), (sweeps, 1)), axis=1)
        total += values[seed][order]
        weight += (weights[seed][order] if weights is not None else 1.0)
    cell = total / weight
    change = (cell[:, 1:] / cell[:, :1] - 1.0) * 100.0
    best = change.reshape(sweeps, places, per_place).min(axis=-1)
    return NullSweeps(best[None], (change < 0).mean(axis=-1)[None], change.max(axis=-1)[None])


def t_statistics(rng: np.random.Generator, effect: float, cv: float, runs: int, paired: bool, tests: int = 270,
                 affected: int = 1, sweeps: int = 400, baseline_runs: Optional[int] = None):
    """(t[sweep, test], degrees of freedom) of the tests of a sweep (see ``power``), drawn from
    their sufficient statistics: exact for normal log values, and as cheap for 1000 runs as for 5.

    A cell's mean and its sum of squared deviations are independent, N(µ, σ²/n) and σ²·χ²(n − 1).
    Paired, the log ratio of seed k is (e_jk − e_bk)·σ/√2 + shift: its mean is (ē_j − ē_b)·σ/√2 +
    shift, and its sum of squares (σ²/2)·|u_j − u_b|² with u the centred residual vectors (n − 1
    dimensions); u_b is shared by all tests of a sweep, and |u_j − u_b|² = (w − |u_b|)² + χ²(n − 2),
    w ~ N(0, 1) the component of u_j along u_b."""
    if runs < 2:
        raise ValueError("a t-test needs at least 2 runs per parameterisation")
    shift = np.zeros(tests)
    shift[:affected] = math.log1p(-effect)
    sigma = math.sqrt(math.log1p(cv * cv))

    def chi2(df, size):
        return rng.chisquare(df, size) if df > 0 else np.zeros(size)

    if paired:
        base_mean = rng.standard_normal((sweeps, 1)) / math.sqrt(runs)
        base_length = np.sqrt(chi2(runs - 1, (sweeps, 1)))
        own_mean = rng.standard_normal((sweeps, tests)) / math.sqrt(runs)
        along = rng.standard_normal((sweeps, tests))
        squares = (along - base_length) ** 2 + chi2(runs - 2, (sweeps, tests))
        mean = (own_mean - base_mean) * (sigma / math.sqrt(2.0)) + shift[None, :]
        spread = np.sqrt(squares * sigma ** 2 / 2.0 / (runs - 1))
        return mean / (spread / math.sqrt(runs)), runs - 1
    nb = baseline_runs or runs
    base_mean = rng.standard_normal((sweeps, 1)) * (sigma / math.sqrt(nb))
    base_squares = chi2(nb - 1, (sweeps, 1)) * sigma ** 2
    own_mean = rng.standard_normal((sweeps, tests)) * (sigma / math.sqrt(runs)) + shift[None, :]
    own_squares = chi2(runs - 1, (sweeps, tests)) * sigma ** 2
    df = runs + nb - 2
    pooled = (own_squares + base_squares) / df
    return (own_mean - base_mean) / np.sqrt(pooled * (1.0 / runs + 1.0 / nb)), df


def power(rng: np.random.Generator, effect: float, cv: float, runs: int, paired: bool, tests: int = 270,
          affected: int = 1, q: float = 0.05, sweeps: int = 400, baseline_runs: Optional[int] = None) -> dict:
    """Share of truly affected parameterisations a sweep finds, and the false-discovery proportion.

    ``affected`` of the ``tests`` parameterisations change the metric by the factor (1 − effect);
    each is tested against the baseline by a two-sided t-test on log values and the p-values go
    through Benjamini-Hochberg at ``q``.
    * unpaired: runs independent, log-normal with coefficient of variation ``cv``; pooled-variance
      t-test against ``baseline_runs`` (default ``runs``) baseline runs;
    * paired: the ratio of a run to the baseline run of its seed scatters with CV ``cv`` (one run
      each, so the baseline run of a seed is shared by all parameterisations); t-test of the
      ``runs`` log ratios."""
    t, df = t_statistics(rng, effect, cv, runs, paired, tests, affected, sweeps, baseline_runs)
    found = benjamini_hochberg_t(t, df, q)
    discoveries = found.sum(axis=-1)
    false = found[:, affected:].sum(axis=-1)
    return {"power": float(found[:, :affected].mean()) if affected else 0.0,
            "fdr": float(np.mean(np.where(discoveries > 0, false / np.maximum(discoveries, 1), 0.0))),
            "any_false": float(np.mean(false > 0))}


def runs_needed(effect: float, cv: float, paired: bool, target: float = 0.8, affected: int = 1,
                tests: int = 270, q: float = 0.05, sweeps: int = 400, most: int = 2000,
                seed: int = 0) -> Optional[int]:
    """The fewest runs per parameterisation (baseline: as many) whose power reaches ``target``,
    by bisection over the simulated power (None beyond ``most``)."""
    def enough(n: int) -> bool:
        rng = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(n,)))
        return power(rng, effect, cv, n, paired, tests, affected, q, sweeps)["power"] >= target

    low, high = 1, 2
    while not enough(high):
        low, high = high, high * 2
        if high > most:
            return None
    while high - low > 1:
        middle = (low + high) // 2
        low, high = (low, middle) if enough(middle) else (middle, high)
    return high


def interpolate_crossing(x: Sequence[float], y: Sequence[float], level: float) -> Optional[float]:
    """The first x at which the piecewise-linear y(x) reaches ``level`` (None if it never does)."""
    x, y = np.asarray(x, dtype=np.float64), np.asarray(y, dtype=np.float64) - level
    for i in range(len(x) - 1):
        if y[i] == 0:
            return float(x[i])
        if y[i] * y[i + 1] < 0:
            return float(x[i] + (x[i + 1] - x[i]) * y[i] / (y[i] - y[i + 1]))
    return float(x[-1]) if y[-1] == 0 else None


def compare(baseline, treated, paired: bool, level: float = 0.95) -> dict:
    """The change of ``treated`` against ``baseline`` runs as a ratio of geometric means [%], its
    confidence interval at ``level``, t, degrees of freedom and the two-sided p-value: a t-test
    on log values, of the pairs' log ratios (paired, same length, pair i = seed i) or of the two
    samples with a pooled variance."""
    a, b = np.log(np.asarray(baseline, dtype=np.float64)), np.log(np.asarray(treated, dtype=np.float64))
    if paired:
        if a.shape != b.shape:
            raise ValueError("paired comparisons need one treated run per baseline run")
        d = b - a
        difference, se, df = d.mean(), d.std(ddof=1) / math.sqrt(d.size), d.size - 1
    else:
        df = a.size + b.size - 2
        pooled = ((a.size - 1) * a.var(ddof=1) + (b.size - 1) * b.var(ddof=1)) / df
        difference, se = b.mean() - a.mean(), math.sqrt(pooled * (1 / a.size + 1 / b.size))
    t = difference / se if se > 0 else math.copysign(math.inf, difference) if difference else 0.0
    half = float(t_critical(1.0 - level, df)) * se
    return {"change": (math.exp(difference) - 1) * 100, "low": (math.exp(difference - half) - 1) * 100,
            "high": (math.exp(difference + half) - 1) * 100, "t": float(t), "df": int(df),
            "p": float(t_two_sided_p(t, df)), "runs": int(b.size)}
