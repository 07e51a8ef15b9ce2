"""`tuning.samplers._parzen` must give Optuna's Parzen-estimator floats exactly, on every path."""

from __future__ import annotations

import numpy as np
import pytest
from optuna.distributions import CategoricalDistribution, FloatDistribution, IntDistribution
from optuna.samplers._tpe import _erf, _truncnorm
from optuna.samplers._tpe.parzen_estimator import _ParzenEstimator, _ParzenEstimatorParameters
from optuna.samplers._tpe.probability_distributions import (
    _BatchedTruncNormDistributions,
    _MixtureOfProductDistribution,
)
from optuna.samplers._tpe.sampler import default_weights

from tuning.samplers import _parzen

SPECIAL = [-np.inf, np.inf, np.nan, 0.0, -0.0, 6.0, -6.0, 20.0, -20.0, np.nextafter(6, 7),
           np.nextafter(-20, -21), -1 / 2**0.5 * 2**0.5, 2**0.5, -40.0, 40.0, 1e-300, -1e-300]


def test_log_ndtr_is_optunas():
    a = np.concatenate([np.random.default_rng(0).normal(0, 12, 50_000), SPECIAL])
    np.testing.assert_array_equal(_parzen.log_ndtr(a), _truncnorm._log_ndtr(a))


@pytest.mark.parametrize("size", [1999, 2000, 60_000])
def test_erf_is_optunas_on_both_paths(size):
    edges = np.array([2**-28, 0.84375, 1.25, 1 / 0.35, 6.0])  # its bins' bounds, and beside them
    around = np.concatenate([edges, np.nextafter(edges, 0), np.nextafter(edges, 7)])
    x = np.random.default_rng(size).normal(0, 2.5, size)
    x[:len(SPECIAL) + 2 * around.size] = np.concatenate([SPECIAL, around, -around])
    for shaped in (x, x.reshape(-1, 2) if size % 2 == 0 else x[None, :]):
        np.testing.assert_array_equal(_parzen.erf(shaped), _erf.erf(shaped))


def test_log_gauss_mass_is_optunas_in_every_case():
    rng = np.random.default_rng(1)
    a = rng.normal(0, 8, 20_000)
    b = a + rng.exponential(3, a.size)
    b[::97] = a[::97]  # an empty interval
    assert (b <= 0).any() and (a > 0).any()
    assert ((a <= 0) & (b > 0)).sum() >= 2000  # enough for the polynomial path of Optuna's erf
    np.testing.assert_array_equal(_parzen.log_gauss_mass(a, b), _truncnorm._log_gauss_mass(a, b))


def test_ppf_is_optunas():
    rng = np.random.default_rng(2)
    a = rng.normal(0, 5, 5_000)
    b = a + rng.exponential(2, a.size)
    q = rng.uniform(size=a.size)
    q[:3] = [0.0, 1.0, 0.5]
    np.testing.assert_array_equal(_parzen.ppf(q, a, b), _truncnorm.ppf(q, a, b))


SPACE = {"x": FloatDistribution(-3, 3), "lr": FloatDistribution(1e-4, 1.0, log=True),
         "k": IntDistribution(1, 9, step=2), "n": IntDistribution(1, 64, log=True),
         "q": FloatDistribution(0, 1, step=0.1), "c": CategoricalDistribution(["a", "b", "c"]),
         "y": FloatDistribution(0, 10), "z": FloatDistribution(-1, 1)}


def _estimator(n: int, seed: int, multivariate: bool, cls: type = _ParzenEstimator,
               endpoints: bool = False, clip: bool = True) -> _ParzenEstimator:
    """Optuna's estimator (or `cls`) over `n` random observations of every kind of parameter,
    many of them tied."""
    rng = np.random.default_rng(seed)
    obs = {"x": rng.uniform(-3, 3, n), "lr": np.exp(rng.uniform(np.log(1e-4), 0, n)),
           "k": rng.choice([1, 3, 5, 7, 9], n).astype(float),
           "n": rng.integers(1, 65, n).astype(float), "q": rng.integers(0, 11, n) / 10,
           "c": rng.integers(0, 3, n), "y": rng.uniform(0, 10, n), "z": rng.choice([-1, 1.0], n)}
    params = _ParzenEstimatorParameters(prior_weight=1.0, consider_magic_clip=clip,
                                        consider_endpoints=endpoints, weights=default_weights,
                                        multivariate=multivariate)
    return cls(obs, SPACE, params)


@pytest.mark.parametrize("n", [0, 1, 2, 3, 60, 400])
@pytest.mark.parametrize(("endpoints", "clip"), [(False, True), (True, False), (True, True)])
def test_the_estimators_kernels_are_optunas(n, endpoints, clip):
    ours, optunas = (_estimator(n, seed=n, multivariate=True, cls=cls, endpoints=endpoints,
                                clip=clip)._mixture_distribution
                     for cls in (_parzen.ParzenEstimator, _ParzenEstimator))
    np.testing.assert_array_equal(ours.weights, optunas.weights)
    for mine, theirs in zip(ours.distributions, optunas.distributions, strict=True):
        assert type(mine) is type(theirs)
        for field in theirs._fields:
            np.testing.assert_array_equal(getattr(mine, field), getattr(theirs, field))


@pytest.mark.parametrize("compiled_from", [0, 10**12], ids=["compiled", "numpy"])
@pytest.mark.parametrize("n", [0, 1, 7, 60, 400])
@pytest.mark.parametrize("multivariate", [True, False])
def test_sample_and_log_pdf_are_optunas(n, multivariate, compiled_from, monkeypatch):
    monkeypatch.setattr(_parzen, "COMPILED_FROM", compiled_from)
    mixture = _estimator(n, seed=n, multivariate=multivariate)._mixture_distribution
    for seed in range(3):
        ours = _parzen.sample(mixture, np.random.RandomState(seed), 24)
        np.testing.assert_array_equal(ours, mixture.sample(np.random.RandomState(seed), 24))
    x = ours.copy()
    x[0, 0], x[1, 6] = 3.5, -0.5  # outside their ranges: density zero
    np.testing.assert_array_equal(_parzen.log_pdf(mixture, x), mixture.log_pdf(x))


def test_the_compiled_sum_adds_in_numpys_order_for_every_row_length():
    rng = np.random.default_rng(3)
    for dims in range(1, 129):
        x = rng.normal(size=(5, dims))
        mus = rng.normal(size=(40, dims))
        sigmas = rng.uniform(0.01, 2, size=(40, dims))
        lows, highs = np.full(dims, -2.5), np.full(dims, 2.5)
        mixture = _MixtureOfProductDistribution(
            weights=np.full(40, 1 / 40),
            distributions=[_BatchedTruncNormDistributions(mus[:, d], sigmas[:, d], -2.5, 2.5)
                           for d in range(dims)])
        expected = mixture.log_pdf(x)
        ours = _parzen._summed_log_pdfs(
            x, mus, sigmas, (lows - mus) / sigmas, (highs - mus) / sigmas,
            _truncnorm._log_gauss_mass((lows - mus) / sigmas, (highs - mus) / sigmas),
            np.log(sigmas), _truncnorm._norm_pdf_logC)
        numpy = _parzen._continuous_log_pdf(x, mus, sigmas, lows, highs)
        np.testing.assert_array_equal(ours, numpy, err_msg=f"{dims} dims")
        np.testing.assert_array_equal(_parzen.log_pdf(mixture, x), expected)


def test_an_empty_range_has_no_density_on_both_paths(monkeypatch):
    mixture = _MixtureOfProductDistribution(
        weights=np.array([0.5, 0.5]),
        distributions=[_BatchedTruncNormDistributions(np.array([1.0, 1.0]),
                                                      np.array([0.5, 0.5]), 1.0, 1.0)])
    x = np.array([[1.0], [2.0]])
    for compiled_from in (0, 10**12):
        monkeypatch.setattr(_parzen, "COMPILED_FROM", compiled_from)
        np.testing.assert_array_equal(_parzen.log_pdf(mixture, x), mixture.log_pdf(x))
