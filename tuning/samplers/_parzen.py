"""Optuna's Parzen-estimator numerics (TPE's sampling and log-density), value for value, faster.

Optuna's TPE draws its candidates from the "below" mixture and scores them by the log-density of
both mixtures (`optuna.samplers._tpe.probability_distributions`, `_truncnorm`). Two parts of that
dominate its ask on a long study, and both are rewritten here to give the same floats:

- `log_ndtr` (log of the normal CDF) runs a Python function per element in Optuna; here it is
  the same `math.erf`/`math.erfc`/`math.log` calls and the same arithmetic mapped over the array
  (`np.frompyfunc`), so every value is the one Optuna computes. Sampling (the inverse CDF's Newton
  steps) spends most of its time there.
- the Gaussian mass of a kernel that straddles 0 uses Optuna's erf, which for 2,000 values or
  more evaluates FreeBSD's polynomials with a NumPy pass per bin and coefficient; here one
  compiled pass computes the same products and sums, NumPy the same exponentials.
- the kernels' widths: Optuna sorts each parameter's observations and then argsorts the sort
  order to undo it; here the widths are put back by index (the same permutation, one sort less).
- `log_pdf` of the continuous parameters runs each of Optuna's element-wise steps as its own pass
  over a (candidates × trials × parameters) array and selects the result with `np.select`; here
  the same operations, in the same order, run in place on one C-ordered array, so the sum over
  parameters adds the same numbers in NumPy's same order.

`tests/tuning/test_parzen.py` compares every function with Optuna's, bit for bit.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numba import njit
from optuna.distributions import FloatDistribution, IntDistribution

from tuning.samplers._tpe_gate import optuna_distributions as _dists
from tuning.samplers._tpe_gate import optuna_erf as _optuna_erf
from tuning.samplers._tpe_gate import optuna_parzen_estimator as _pe
from tuning.samplers._tpe_gate import optuna_truncnorm as _truncnorm

_math_erf = np.frompyfunc(math.erf, 1, 1)
_erfc = np.frompyfunc(math.erfc, 1, 1)
_log = np.frompyfunc(math.log, 1, 1)
_SQRT2 = 2**0.5
_HALF_SQRT2 = 1 / 2**0.5  # Optuna's branch points (its `1 / 2**0.5`)


def _floats(objects: Any) -> np.ndarray:
    """A `np.frompyfunc` result (an object array) as floats."""
    return np.asarray(objects).astype(float)


def _ndtr_mid(x: np.ndarray) -> np.ndarray:
    """Optuna's `_ndtr_single` at `x = a / 2**0.5`, for an array."""
    y = np.empty_like(x)
    left = x < -_HALF_SQRT2
    central = ~left & (x < _HALF_SQRT2)
    right = ~(left | central)
    y[left] = 0.5 * _floats(_erfc(-x[left]))
    y[central] = 0.5 + 0.5 * _floats(_math_erf(x[central]))
    y[right] = 1.0 - 0.5 * _floats(_erfc(x[right]))
    return y


def log_ndtr(a: np.ndarray) -> np.ndarray:
    """Optuna's `_truncnorm._log_ndtr`: log Φ(a), element for element the same floats."""
    a = np.asarray(a, dtype=float)
    out = np.empty_like(a)
    upper = a > 6
    middle = (a > -20) & ~upper
    if upper.any():  # -Φ(-a): Optuna's `-_ndtr_single(-a)`
        out[upper] = -(0.5 * _floats(_erfc(-(-a[upper] / _SQRT2))))
    if middle.any():
        out[middle] = _floats(_log(_ndtr_mid(a[middle] / _SQRT2)))
    if (lower := ~(upper | middle)).any():  # the asymptotic series (and NaN): rare, Optuna's own
        out[lower] = [_truncnorm._log_ndtr_single(float(v)) for v in a[lower]]
    return out


_ERF_COEFFICIENTS = tuple(np.asarray(p.coef, dtype=float) for p in (
    _optuna_erf.pp, _optuna_erf.qq, _optuna_erf.pa, _optuna_erf.qa, _optuna_erf.ra,
    _optuna_erf.sa, _optuna_erf.rb, _optuna_erf.sb))
_ERF_TINY, _ERF_SMALL, _ERF_ONE, _ERF_MEDIUM = 2**-28, 0.84375, 1.25, 1 / 0.35  # Optuna's bins
_ERX, _ONE_PLUS_EFX = _optuna_erf.erx, 1 + _optuna_erf.efx


def erf(x: np.ndarray) -> np.ndarray:
    """Optuna's `_erf.erf`: `math.erf` for fewer than 2,000 values, else its polynomials."""
    if x.size < 2000:
        return _floats(_math_erf(x)).reshape(x.shape)
    flat = x.ravel()
    out, exponent, tail = _erf_polynomials(np.abs(flat), *_ERF_COEFFICIENTS)
    return _erf_signed(flat, out, np.exp(exponent), tail).reshape(x.shape)  # NumPy's exp


@njit(cache=True)
def _horner(c, x):  # type: ignore[no-untyped-def]
    """NumPy's `polyval(x, c)`: c[-1] + x*0, then c[i] + r*x down to c[0]."""
    r = c[-1]
    for i in range(len(c) - 2, -1, -1):
        r = c[i] + r * x
    return r


@njit(cache=True)
def _erf_polynomials(a, pp, qq, pa, qa, ra, sa, rb, sb):  # type: ignore[no-untyped-def]
    """Optuna's `_erf_right_non_big` for a ≥ 0 (and its 1 at 6 or more, NaN for NaN); for the
    two tail bins the exponent whose exp it needs, flagged in `tail`."""
    out = np.empty_like(a)
    exponent = np.zeros_like(a)
    tail = np.zeros(a.shape, dtype=np.bool_)
    for i in range(len(a)):
        x = a[i]
        if np.isnan(x):
            out[i] = np.nan
        elif x >= 6:
            out[i] = 1.0
        elif x < _ERF_TINY:
            out[i] = _ONE_PLUS_EFX * x
        elif x < _ERF_SMALL:
            z = x * x
            out[i] = x * (1 + _horner(pp, z) / _horner(qq, z))
        elif x < _ERF_ONE:
            s = x - 1
            out[i] = _ERX + _horner(pa, s) / _horner(qa, s)
        else:
            z = x * x
            s = 1 / z
            if x < _ERF_MEDIUM:
                r = _horner(ra, s) / _horner(sa, s)
            else:
                r = _horner(rb, s) / _horner(sb, s)
            exponent[i] = -z - 0.5625 + r
            tail[i] = True
    return out, exponent, tail


@njit(cache=True)
def _erf_signed(x, out, exp, tail):  # type: ignore[no-untyped-def]
    """Optuna's tail bins `1 - exp / a` and its `np.sign(x) * out`."""
    result = np.empty_like(x)
    for i in range(len(x)):
        v = 1 - exp[i] / abs(x[i]) if tail[i] else out[i]
        sign = 1.0 if x[i] > 0 else (-1.0 if x[i] < 0 else (0.0 if x[i] == 0 else x[i]))
        result[i] = sign * v
    return result


def _ndtr(a: np.ndarray) -> np.ndarray:
    """Optuna's `_truncnorm._ndtr` on `erf`."""
    return 0.5 + 0.5 * erf(a / 2**0.5)


def log_gauss_mass(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Optuna's `_truncnorm._log_gauss_mass`: log of the standard normal mass in [a, b]."""
    case_left = b <= 0
    case_right = a > 0
    case_central = ~(case_left | case_right)

    def mass_left(a: np.ndarray, b: np.ndarray) -> np.ndarray:
        return _truncnorm._log_diff(log_ndtr(b), log_ndtr(a))

    out = np.full_like(a, fill_value=np.nan, dtype=np.complex128)
    if (a_left := a[case_left]).size:
        out[case_left] = mass_left(a_left, b[case_left])
    if (a_right := a[case_right]).size:
        out[case_right] = mass_left(-b[case_right], -a_right)
    if (a_central := a[case_central]).size:
        out[case_central] = np.log1p(-_ndtr(a_central) - _ndtr(-b[case_central]))
    return np.real(out)


def _ndtri_exp(y: np.ndarray) -> np.ndarray:
    """Optuna's `_truncnorm._ndtri_exp` (x with log Φ(x) = y, by Newton) on `log_ndtr`."""
    flipped = y > -1e-2
    z = y.copy()
    z[flipped] = np.log(-np.expm1(y[flipped]))
    x = np.empty_like(y)
    if (small := np.nonzero(z < -5))[0].size:
        x[small] = -np.sqrt(-2.0 * (z[small] + _truncnorm._norm_pdf_logC))
    if (moderate := np.nonzero(z >= -5))[0].size:
        x[moderate] = -_truncnorm._ndtri_exp_approx_C * np.log(np.expm1(-z[moderate]))
    for _ in range(100):
        log_ndtr_x = log_ndtr(x)
        log_norm_pdf_x = -0.5 * x**2 - _truncnorm._norm_pdf_logC
        dx = (log_ndtr_x - z) * np.exp(log_ndtr_x - log_norm_pdf_x)
        x -= dx
        if np.all(np.abs(dx) < 1e-8 * np.abs(x)):
            break
    x[flipped] *= -1
    return x


def ppf(q: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Optuna's `_truncnorm.ppf`: the quantile q of the standard normal truncated to [a, b]."""
    q, a, b = np.atleast_1d(q, a, b)
    q, a, b = np.broadcast_arrays(q, a, b)
    case_left = a < 0
    case_right = ~case_left
    log_mass = log_gauss_mass(a, b)
    out = np.empty_like(q)
    if (q_left := q[case_left]).size:
        log_phi = _truncnorm._log_sum(log_ndtr(a[case_left]), np.log(q_left) + log_mass[case_left])
        out[case_left] = _ndtri_exp(log_phi)
    if (q_right := q[case_right]).size:
        log_phi = _truncnorm._log_sum(log_ndtr(-b[case_right]),
                                      np.log1p(-q_right) + log_mass[case_right])
        out[case_right] = -_ndtri_exp(log_phi)
    out[q == 0] = a[q == 0]
    out[q == 1] = b[q == 1]
    out[a == b] = math.nan
    return out


def sample(mixture: _dists._MixtureOfProductDistribution, rng: np.random.RandomState,
           batch_size: int) -> np.ndarray:
    """Optuna's `_MixtureOfProductDistribution.sample`: the same draws from `rng`."""
    active = rng.choice(len(mixture.weights), p=mixture.weights, size=batch_size)
    ret = np.empty((batch_size, len(mixture.distributions)), dtype=float)
    numerical, numerical_inds, disc, disc_inds, log_inds = [], [], [], [], []
    for i, d in enumerate(mixture.distributions):
        if isinstance(d, _dists._BatchedCategoricalDistributions):
            active_weights = d.weights[active, :]
            rnd_quantile = rng.rand(batch_size)
            cum_probs = np.cumsum(active_weights, axis=-1)
            assert np.isclose(cum_probs[:, -1], 1).all()
            cum_probs[:, -1] = 1
            ret[:, i] = np.sum(cum_probs < rnd_quantile[:, np.newaxis], axis=-1)
            continue
        numerical.append(d)
        numerical_inds.append(i)
        if d.step != 0.0:
            disc_inds.append(i)
            disc.append(d)
        if d.is_log:
            log_inds.append(i)
    if numerical:
        mus = np.asarray([d.mu[active] for d in numerical])
        sigmas = np.asarray([d.sigma[active] for d in numerical])
        lows = np.asarray([d.adapted_low for d in numerical])
        highs = np.asarray([d.adapted_high for d in numerical])
        a = (lows[:, np.newaxis] - mus) / sigmas
        b = (highs[:, np.newaxis] - mus) / sigmas
        # Optuna's `_truncnorm.rvs`
        quantiles = rng.uniform(low=0, high=1, size=np.broadcast(a, b, mus, sigmas).shape)
        ret[:, numerical_inds] = (ppf(quantiles, a, b) * sigmas + mus).T
        ret[:, log_inds] = np.exp(ret[:, log_inds])
        step = np.asarray([d.step for d in disc])
        low = np.asarray([d.low for d in disc])
        high = np.asarray([d.high for d in disc])
        ret[:, disc_inds] = np.clip(low + np.round((ret[:, disc_inds] - low) / step) * step,
                                    low, high)
    return ret


COMPILED_FROM = 50_000  # candidates × components × dims from which `_summed_log_pdfs` pays off
_PAIRWISE_BLOCK = 128  # NumPy's PW_BLOCKSIZE: rows up to this long are summed in one block


def _continuous_log_pdf(x: np.ndarray, mus: np.ndarray, sigmas: np.ndarray, lows: np.ndarray,
                        highs: np.ndarray) -> np.ndarray:
    """Optuna's `_truncnorm.logpdf(x[:, None, :], ...).sum(axis=-1)` for (candidates × dims) `x`
    and (components × dims) parameters: its steps in its order."""
    a = (lows - mus) / sigmas
    b = (highs - mus) / sigmas
    log_mass = log_gauss_mass(a, b)
    if x.size * len(mus) >= COMPILED_FROM and x.shape[1] <= _PAIRWISE_BLOCK:
        c = np.ascontiguousarray
        return _summed_log_pdfs(c(x), c(mus), c(sigmas), c(a), c(b), c(log_mass),
                                c(np.log(sigmas)), _truncnorm._norm_pdf_logC)
    z = np.subtract(x[:, np.newaxis, :], mus, order="C")  # C order: NumPy's summation order
    z /= sigmas
    out = np.square(z)  # Optuna's `-(x**2) / 2.0 - logC - log_mass - log(scale)`
    np.negative(out, out=out)
    out /= 2.0
    out -= _truncnorm._norm_pdf_logC
    out -= log_mass
    out -= np.log(sigmas)
    outside = z < a
    outside |= z > b
    if outside.any():
        out[outside] = -np.inf
    if (degenerate := a == b).any():
        out[:, degenerate] = np.nan
    return out.sum(axis=-1)


@njit(cache=True)
def _summed_log_pdfs(x, mus, sigmas, a, b, log_mass, log_sigmas, log_c):  # type: ignore[no-untyped-def]
    """The NumPy path above in one pass: each value by the same operations, each row summed in
    NumPy's order for a contiguous row of at most `_PAIRWISE_BLOCK` (eight running sums)."""
    n_x, n_dims = x.shape
    out = np.empty((n_x, mus.shape[0]))
    row = np.empty(n_dims)
    for i in range(n_x):
        for k in range(mus.shape[0]):
            for d in range(n_dims):
                z = (x[i, d] - mus[k, d]) / sigmas[k, d]
                if a[k, d] == b[k, d]:
                    row[d] = np.nan
                elif z < a[k, d] or z > b[k, d]:
                    row[d] = -np.inf
                else:
                    row[d] = -(z * z) / 2.0 - log_c - log_mass[k, d] - log_sigmas[k, d]
            out[i, k] = 0.0 + _pairwise_sum(row)  # a reduction starts from add's identity, 0
    return out


@njit(cache=True)
def _pairwise_sum(row):  # type: ignore[no-untyped-def]
    """NumPy's `pairwise_sum` for a contiguous row of at most 128 (`loops_utils.h.src`)."""
    n = len(row)
    if n < 8:
        res = -0.0
        for i in range(n):
            res += row[i]
        return res
    r0, r1, r2, r3, r4, r5, r6, r7 = row[0], row[1], row[2], row[3], row[4], row[5], row[6], row[7]
    i = 8
    while i < n - n % 8:
        r0 += row[i]
        r1 += row[i + 1]
        r2 += row[i + 2]
        r3 += row[i + 3]
        r4 += row[i + 4]
        r5 += row[i + 5]
        r6 += row[i + 6]
        r7 += row[i + 7]
        i += 8
    res = ((r0 + r1) + (r2 + r3)) + ((r4 + r5) + (r6 + r7))
    while i < n:
        res += row[i]
        i += 1
    return res


def _log_gauss_mass_unique(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    a_uniq, b_uniq, inv = _dists._unique_inverse_2d(a.ravel(), b.ravel())
    return log_gauss_mass(a_uniq, b_uniq)[inv].reshape(a.shape)


def log_pdf(mixture: _dists._MixtureOfProductDistribution, x: np.ndarray) -> np.ndarray:
    """Optuna's `_MixtureOfProductDistribution.log_pdf`: the mixture's log-density at each row
    of `x` (candidates × parameters, in the estimator's internal representation)."""
    weighted = np.zeros((len(x), len(mixture.weights)), dtype=np.float64)
    cont = []
    for i, d in enumerate(mixture.distributions):
        if isinstance(d, _dists._BatchedCategoricalDistributions):
            xi = x[:, i, np.newaxis, np.newaxis].astype(np.int64)
            weighted += np.log(np.take_along_axis(d.weights[np.newaxis], xi, axis=-1))[..., 0]
            continue
        if (step := d.step) == 0.0:
            cont.append((i, d))
            continue
        xi_uniq, xi_inv = np.unique(x[:, i], return_inverse=True)
        mu_uniq, sigma_uniq, mu_sigma_inv = _dists._unique_inverse_2d(d.mu, d.sigma)
        left = np.log(xi_uniq - step / 2) if d.is_log else (xi_uniq - step / 2)
        right = np.log(xi_uniq + step / 2) if d.is_log else (xi_uniq + step / 2)
        weighted += _log_gauss_mass_unique((left[:, np.newaxis] - mu_uniq) / sigma_uniq,
                                           (right[:, np.newaxis] - mu_uniq) / sigma_uniq,
                                           )[np.ix_(xi_inv, mu_sigma_inv)]
        weighted -= log_gauss_mass((d.adapted_low - mu_uniq) / sigma_uniq,
                                   (d.adapted_high - mu_uniq) / sigma_uniq)[mu_sigma_inv]
    if cont:
        weighted += _continuous_log_pdf(
            np.asarray([np.log(x[:, i]) if d.is_log else x[:, i] for i, d in cont]).T,
            np.asarray([d.mu for _, d in cont]).T, np.asarray([d.sigma for _, d in cont]).T,
            np.asarray([d.adapted_low for _, d in cont]),
            np.asarray([d.adapted_high for _, d in cont]))
    weighted += np.log(mixture.weights[np.newaxis])
    max_ = weighted.max(axis=1)
    max_[np.isneginf(max_)] = 0  # avoids (-inf) - (-inf) where the density is zero
    with np.errstate(divide="ignore"):
        return np.log(np.exp(weighted - max_[:, None]).sum(axis=1)) + max_


class ParzenEstimator(_pe._ParzenEstimator):
    """Optuna's `_ParzenEstimator`, its numerical kernels' widths unsorted by index."""

    def _calculate_numerical_distributions(
            self, observations: np.ndarray, search_space: FloatDistribution | IntDistribution,
            parameters: _pe._ParzenEstimatorParameters) -> _dists._BatchedDistributions:
        # Optuna's (5.x), with `compute_sigmas` as `_sigmas`.
        low, high = search_space.low, search_space.high
        if search_space.step is not None:
            low -= search_space.step / 2
            high += search_space.step / 2
        if search_space.log:
            observations = np.log(observations)
            low, high = np.log(low), np.log(high)
        mus = np.concatenate([observations, [0.5 * (low + high)]])
        sigmas = np.concatenate([_sigmas(observations, low, high, parameters), [high - low]])
        if search_space.step is None:
            continuous = (_dists._BatchedTruncLogNormDistributions if search_space.log
                          else _dists._BatchedTruncNormDistributions)
            return continuous(mus, sigmas, search_space.low, search_space.high)
        discrete = (_dists._BatchedDiscreteTruncLogNormDistributions if search_space.log
                    else _dists._BatchedDiscreteTruncNormDistributions)
        return discrete(mus, sigmas, search_space.low, search_space.high, search_space.step)


def _sigmas(mus: np.ndarray, low: float, high: float,
            parameters: _pe._ParzenEstimatorParameters) -> np.ndarray:
    """Optuna's `compute_sigmas`: each kernel's width, the larger gap to its sorted neighbours
    (the range's ends included), clipped."""
    sorted_indices = np.argsort(mus)  # Optuna's sort: ties keep its order
    with_ends = np.empty(len(mus) + 2, dtype=float)
    with_ends[0] = low
    with_ends[1:-1] = mus[sorted_indices]
    with_ends[-1] = high
    sorted_sigmas = np.maximum(with_ends[1:-1] - with_ends[0:-2], with_ends[2:] - with_ends[1:-1])
    if not parameters.consider_endpoints and with_ends.shape[0] >= 4:
        sorted_sigmas[0] = with_ends[2] - with_ends[1]
        sorted_sigmas[-1] = with_ends[-2] - with_ends[-3]
    sigmas = np.empty_like(sorted_sigmas)
    sigmas[sorted_indices] = sorted_sigmas  # Optuna: sorted_sigmas[np.argsort(sorted_indices)]
    maxsigma = high - low
    if parameters.consider_magic_clip:
        n_kernels = len(mus) + 1  # Optuna's: +1 for the prior
        minsigma = (high - low) / min(100.0, (1.0 + n_kernels))
    else:
        minsigma = _pe.EPS
    return np.asarray(np.clip(sigmas, minsigma, maxsigma))
