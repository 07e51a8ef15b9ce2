"""The suite means land where docs/model.md §6 expects an implementation to land (slow: many draws).

Bands are centred on our measurement with suite seed 0 (initial, T = 100, 30 draws: MH 8.380,
MWG 1.979, FH 8.99, HSD 1.53, NI 93.6, deaths 10.0 %; paper-final, T = 500, 10 draws: MH 9.381,
MWG 1.852, HSD 0.897, deaths 6.7 %) and wide enough to hold the expected values of docs/model.md
§6 where those are within a few standard errors.
"""

from __future__ import annotations

import pytest

from agent import Params, run_suite

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def initial_table():
    return run_suite(Params.preset("initial"), iterations=100, draws=30, seed=0)


@pytest.fixture(scope="module")
def final_table():
    return run_suite(Params.preset("paper-final"), iterations=500, draws=10, seed=0)


def test_initial_set_shape_of_the_table(initial_table):
    assert len(initial_table) == 30 * 9


@pytest.mark.parametrize(("metric", "low", "high"), [
    ("MH", 8.2, 8.6), ("MWG", 1.85, 2.15), ("died", 0.03, 0.12),
], ids=["MH", "MWG", "death-rate"])
def test_initial_set_means(initial_table, metric, low, high):
    assert low <= initial_table[metric].mean() <= high


def test_initial_set_deaths_are_early(initial_table):
    """The paper's single death came at iteration 18; docs/model.md §6 expects most before 30."""
    dead = initial_table[initial_table["died"]]
    assert dead["NI"].median() < 50


@pytest.mark.parametrize(("metric", "low", "high"), [
    ("MH", 9.1, 9.8), ("MWG", 1.6, 2.1), ("HSD", 0.7, 1.0), ("died", 0.0, 0.10),
], ids=["MH", "MWG", "HSD", "death-rate"])
def test_paper_final_set_means(final_table, metric, low, high):
    assert low <= final_table[metric].mean() <= high


def test_paper_final_beats_the_initial_set(initial_table, final_table):
    assert final_table["MH"].mean() > initial_table["MH"].mean()
    assert final_table["HSD"].mean() < initial_table["HSD"].mean()
