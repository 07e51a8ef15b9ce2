"""The few statistics the race and the held-out test rest on, over SciPy."""

from __future__ import annotations

import dataclasses
import functools
import math
from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike
from scipy import stats


def rate_bounds(deaths: int, runs: int, confidence: float) -> tuple[float, float]:
    """One-sided Clopper–Pearson bounds (lower, upper) of a death rate, each at `confidence`.

    Each is one end of the exact two-sided interval at level 2·confidence − 1, so that each end
    alone is a one-sided bound at `confidence` (with none observed the lower bound is 0).
    """
    return _rate_bounds(int(deaths), int(runs), float(confidence))


@functools.lru_cache(maxsize=4096)
def _rate_bounds(deaths: int, runs: int, confidence: float) -> tuple[float, float]:
    """`rate_bounds`, remembered: SciPy takes ~5 ms a call, and the search makes one a trial."""
    if runs < 1:
        return 0.0, 1.0
    ci = stats.binomtest(deaths, runs).proportion_ci(
        confidence_level=2 * confidence - 1, method="exact")
    return float(ci.low), float(ci.high)


def rate_interval(deaths: int, runs: int, confidence: float = 0.95) -> tuple[float, float]:
    """Two-sided exact (Clopper–Pearson) interval of a death rate."""
    ci = stats.binomtest(deaths, runs).proportion_ci(confidence_level=confidence,
                                                               method="exact")
    return float(ci.low), float(ci.high)


def over_limit_p(deaths: int, runs: int, limit: float) -> float:
    """One-sided exact p-value of "the death rate is above `limit`" (H0: rate ≤ limit)."""
    if runs < 1 or limit >= 1:
        return 1.0
    if limit <= 0:
        return 0.0 if deaths > 0 else 1.0
    return float(stats.binomtest(int(deaths), int(runs), limit, alternative="greater").pvalue)


@dataclasses.dataclass(frozen=True)
class Paired:
    """A paired comparison a − b over n units (draws): mean, standard error, t, its interval and
    the two-sided p-value of "no difference"."""

    mean: float
    se: float
    n: int
    low: float
    high: float
    p: float = 1.0

    @property
    def t(self) -> float:
        """mean / se; 0 when there is no difference at all, ±inf when it never varies."""
        if self.se > 0:
            return self.mean / self.se
        return 0.0 if self.mean == 0 else math.copysign(math.inf, self.mean)

    def p_greater(self) -> float:
        """One-sided p-value of "a − b > 0"."""
        if self.n < 2:
            return 1.0
        if self.se == 0:
            return 0.0 if self.mean > 0 else 1.0
        return float(stats.t.sf(self.t, self.n - 1))


def paired(a: ArrayLike, b: ArrayLike, confidence: float = 0.95) -> Paired:
    """Paired t comparison of a − b (two-sided `confidence` interval, as scipy's ttest_rel)."""
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    diff = a - b
    n = len(diff)
    mean = float(diff.mean()) if n else 0.0
    if n < 2:
        return Paired(mean, math.inf, n, -math.inf, math.inf)
    se = float(diff.std(ddof=1) / math.sqrt(n))
    if se == 0:  # scipy gives NaN here; a difference that never varies is certain
        return Paired(mean, 0.0, n, mean, mean, 0.0 if mean else 1.0)
    test = stats.ttest_rel(a, b)
    ci = test.confidence_interval(confidence_level=confidence)
    return Paired(mean, se, n, float(ci.low), float(ci.high), float(test.pvalue))


def mean_bounds(values: ArrayLike, confidence: float) -> tuple[float, float]:
    """One-sided t bounds (lower, upper) of a mean, each at `confidence`."""
    x = np.asarray(values, dtype=float)
    if len(x) < 2:
        return -math.inf, math.inf
    se = float(x.std(ddof=1) / math.sqrt(len(x)))
    half = float(stats.t.ppf(confidence, len(x) - 1)) * se
    return float(x.mean()) - half, float(x.mean()) + half


def holm(pvalues: Sequence[float], alpha: float) -> list[bool]:
    """Holm's step-down procedure: which hypotheses are rejected at family-wise level `alpha`."""
    order = sorted(range(len(pvalues)), key=lambda i: pvalues[i])
    rejected = [False] * len(pvalues)
    for rank, i in enumerate(order):
        if pvalues[i] > alpha / (len(pvalues) - rank):
            break
        rejected[i] = True
    return rejected


def holm_adjusted(pvalues: Sequence[float]) -> list[float]:
    """Holm's adjusted p-values: hypothesis i is rejected by `holm(pvalues, α)` iff adjusted ≤ α."""
    order = sorted(range(len(pvalues)), key=lambda i: pvalues[i])
    adjusted = [1.0] * len(pvalues)
    running = 0.0
    for rank, i in enumerate(order):
        running = max(running, min(1.0, (len(pvalues) - rank) * pvalues[i]))
        adjusted[i] = running
    return adjusted
