"""Preference functions p_k (docs/model.md §2): values at hand-known points, ranges, ids."""

from __future__ import annotations

import math

import numpy as np
import pytest

from agent._preferences import PREFERENCES, abs_cos, abs_sin, neg_sin, preference_values, sin

POINTS = (-10.0, -5.0, 0.0, 5.0, 10.0)
R = 5 * math.sqrt(2)  # 10·sin(π/4): the value at x = ±5 of the absolute forms
H = R / 2  # 5·sin(π/4)

EXPECTED = {
    # x = -10, -5, 0, 5, 10
    "abs_sin": (abs_sin, (10.0, R, 0.0, R, 10.0)),
    "abs_cos": (abs_cos, (0.0, R, 10.0, R, 0.0)),
    "sin": (sin, (0.0, 5 - H, 5.0, 5 + H, 10.0)),
    "neg_sin": (neg_sin, (10.0, 5 + H, 5.0, 5 - H, 0.0)),
}
FUNCTIONS = [EXPECTED[name][0] for name in PREFERENCES]


@pytest.mark.parametrize("name", list(EXPECTED))
@pytest.mark.parametrize("x_index", range(len(POINTS)), ids=[f"x={x:g}" for x in POINTS])
def test_value_at_hand_known_point(name, x_index):
    function, values = EXPECTED[name]
    assert float(function(np.float64(POINTS[x_index]))) == pytest.approx(values[x_index], abs=1e-12)


@pytest.mark.parametrize("name", list(EXPECTED))
def test_range_is_zero_to_ten_over_a_dense_grid(name):
    function = EXPECTED[name][0]
    y = function(np.linspace(-10, 10, 100_001))
    assert y.min() >= 0.0
    assert y.max() <= 10.0
    # both ends of the range are reached (0 = worst, 10 = best)
    assert y.min() == pytest.approx(0.0, abs=1e-12)
    assert y.max() == pytest.approx(10.0, abs=1e-12)


def test_neg_sin_is_the_mirror_of_sin():
    x = np.linspace(-10, 10, 2001)
    np.testing.assert_allclose(neg_sin(x), 10 - sin(x), rtol=0, atol=1e-12)
    np.testing.assert_allclose(neg_sin(x), sin(-x), rtol=0, atol=1e-12)


def test_shapes_of_liking():
    """abs_sin likes extremes, abs_cos values near 0, sin high values, neg_sin low values."""
    assert abs_sin(np.float64(-9.0)) > abs_sin(np.float64(1.0))
    assert abs_cos(np.float64(1.0)) > abs_cos(np.float64(-9.0))
    x = np.linspace(-10, 10, 201)
    assert (np.diff(sin(x)) > 0).all()
    assert (np.diff(neg_sin(x)) < 0).all()


def test_names_follow_the_ids():
    assert PREFERENCES == ("abs_sin", "abs_cos", "sin", "neg_sin")


def test_preference_values_applies_each_layer_by_its_id():
    rng = np.random.default_rng(7)
    grid = rng.uniform(-10, 10, size=(3, 4, 6))
    pref_ids = np.array([3, 0, 2, 1, 0, 3])
    out = preference_values(grid, pref_ids)
    assert out.shape == grid.shape and out.dtype == np.float64
    for k, pid in enumerate(pref_ids):
        np.testing.assert_array_equal(out[..., k], FUNCTIONS[pid](grid[..., k]))


def test_preference_values_at_known_points():
    grid = np.array([[[-10.0, 0.0, 10.0, 10.0]]])  # one cell, four magnitudes
    out = preference_values(grid, np.array([0, 1, 2, 3]))
    np.testing.assert_allclose(out[0, 0], [10.0, 10.0, 10.0, 0.0], rtol=0, atol=1e-12)
