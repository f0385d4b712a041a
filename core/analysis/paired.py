"""Statistics over paired seeds: how far one arm moved from another, and how sure we are.

Two arms run with the same seed share the initial policy and the task draws, so each seed
gives one difference d_i. Over n seeds this module gives their mean, the two-sided paired t
test's interval and p, the exact sign-flip p (every assignment of signs to the d_i), the
percentile bootstrap interval (too narrow at small n), the t test's power against a true
difference, and the smallest difference found with 80 % power at the d_i's sd. Every sd is
the sample sd (n - 1).
"""

from __future__ import annotations

import itertools
import statistics
from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np
from scipy import optimize, stats


@dataclass(frozen=True)
class Interval:
    mean: float
    low: float
    high: float
    n: int  # paired seeds


def paired_bootstrap(
    differences: list[float], resamples: int = 10_000, level: float = 0.95, seed: int = 0
) -> Interval | None:
    """Mean of per-seed differences and its percentile bootstrap interval (seeds resampled)."""
    if not differences:
        return None
    d = np.asarray(differences, dtype=float)
    picks = np.random.default_rng(seed).integers(0, len(d), size=(resamples, len(d)))
    means = d[picks].mean(axis=1)
    tail = (1 - level) / 2
    low, high = np.quantile(means, [tail, 1 - tail])
    return Interval(float(d.mean()), float(low), float(high), len(d))


ALPHA, POWER = 0.05, 0.8


def paired_t(differences: list[float], level: float = 0.95) -> tuple[float, float, float]:
    """(low, high, two-sided p) of the paired t test on the per-seed differences (n >= 2)."""
    d = np.asarray(differences, dtype=float)
    n, sd = len(d), float(d.std(ddof=1))
    if sd == 0.0:  # every seed moved by the same amount: no spread to test against
        return float(d.mean()), float(d.mean()), 0.0 if d.mean() != 0 else 1.0
    half = float(stats.t.ppf((1 + level) / 2, n - 1)) * sd / np.sqrt(n)
    t = float(d.mean()) / (sd / np.sqrt(n))
    return float(d.mean()) - half, float(d.mean()) + half, float(2 * stats.t.sf(abs(t), n - 1))


def sign_flip_p(differences: list[float], exact_up_to: int = 18, draws: int = 2**18) -> float:
    """Two-sided p of the sign-flip (permutation) test: the share of sign assignments whose
    mean is at least as far from 0 as the observed one. Exact, over all 2^n, up to n = 18;
    beyond, from `draws` random assignments (seeded). Its smallest value is 2 / 2^n."""
    d = np.asarray(differences, dtype=float)
    if len(d) <= exact_up_to:
        signs = np.array(list(itertools.product((1.0, -1.0), repeat=len(d))))
    else:
        signs = np.random.default_rng(0).choice((1.0, -1.0), size=(draws, len(d)))
    means = np.abs(signs @ d) / len(d)
    return float(np.mean(means >= abs(d.mean()) - 1e-12))


def t_power(n: int, effect: float, sd: float, alpha: float = ALPHA) -> float:
    """Power of the two-sided paired t test with n seeds against a true mean difference."""
    df, nc = n - 1, abs(effect) / (sd / np.sqrt(n))
    critical = stats.t.ppf(1 - alpha / 2, df)
    power = float(stats.nct.sf(critical, df, nc) + stats.nct.cdf(-critical, df, nc))
    return 1.0 if np.isnan(power) else power  # scipy's nct fails far in the tail, where ~1


def detectable_effect(n: int, sd: float, power: float = POWER, alpha: float = ALPHA) -> float:
    """The smallest mean difference the paired t test finds with `power` at n seeds and sd."""
    high = sd / np.sqrt(n)  # one standard error; doubled until the power is reached
    while t_power(n, high, sd, alpha) < power:
        high *= 2
    return float(optimize.brentq(lambda e: t_power(n, e, sd, alpha) - power, 0.0, high))


def seeds_for(effect: float, sd: float, power: float = POWER, alpha: float = ALPHA) -> int:
    """The fewest paired seeds that find `effect` with `power` (paired t, two-sided)."""
    n = 2
    while t_power(n, effect, sd, alpha) < power:
        n += 1
    return n


@dataclass(frozen=True)
class Paired:
    """An arm against the baseline over paired seeds: everything the verdict rests on."""

    n: int
    mean: float
    sd: float | None  # sample sd of the per-seed differences; None at n = 1
    t_low: float | None
    t_high: float | None
    t_p: float | None
    sign_flip_p: float
    bootstrap: Interval
    detectable: float | None  # the effect found with 80 % power at this n and sd


def compare_paired(differences: list[float]) -> Paired | None:
    if not differences:
        return None
    bootstrap = paired_bootstrap(differences)
    assert bootstrap is not None
    n = len(differences)
    if n < 2:
        return Paired(n, differences[0], None, None, None, None, 1.0, bootstrap, None)
    low, high, p = paired_t(differences)
    sd = statistics.stdev(differences)
    detectable = detectable_effect(n, sd) if sd > 0 else None
    return Paired(
        n,
        statistics.fmean(differences),
        sd,
        low,
        high,
        p,
        sign_flip_p(differences),
        bootstrap,
        detectable,
    )


def mean_or_none(values: list[float]) -> float | None:
    return statistics.fmean(values) if values else None


def sd_or_none(values: list[float]) -> float | None:
    """The sample sd (n - 1); None for fewer than two values."""
    return statistics.stdev(values) if len(values) > 1 else None


@dataclass(frozen=True)
class Spread:
    """Values' count, mean and sample sd (sd None below two values, mean below one)."""

    n: int
    mean: float | None
    sd: float | None


def spread(values: Iterable[float | None]) -> Spread:
    """Over the values present: a missing one (None, a run without it) is not counted."""
    present = [v for v in values if v is not None]
    return Spread(len(present), mean_or_none(present), sd_or_none(present))
