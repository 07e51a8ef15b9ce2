"""simulate and run_suite (docs/model.md §5, §8): determinism, seeds, the suite's table."""

from __future__ import annotations

import numpy as np
import pytest

from agent import METRICS, SUITE_COLUMNS, Params, Result, make_environment, run_suite, simulate

T = 40
ENVS = ("ES20M5", "ES20M20", "ES100M5")
SEED = 3


def comparable(result: Result) -> dict:
    """Metrics except the wall-clock MTI."""
    return {k: v for k, v in result.metrics().items() if k != "MTI"}


@pytest.fixture(scope="module")
def suite_table():
    return run_suite(Params.preset("initial"), iterations=T, draws=2, seed=SEED, envs=ENVS)


@pytest.mark.parametrize("reference", [False, True], ids=["kernel", "reference"])
def test_same_seed_same_run(reference):
    env = make_environment("ES20M20", seed=0)
    a, b = (simulate(env, Params.preset("paper-final"), seed=11, iterations=150, record=True,
                     reference=reference) for _ in range(2))
    assert comparable(a) == comparable(b)
    for field in ("happiness", "wg", "position", "chosen", "regime"):
        assert np.array_equal(getattr(a.series, field), getattr(b.series, field))


def test_another_agent_seed_another_run():
    env = make_environment("ES100M20", seed=0)
    a, b = (simulate(env, Params.preset("initial"), seed=s, record=True) for s in (11, 12))
    assert not np.array_equal(a.series.chosen, b.series.chosen)
    assert comparable(a) != comparable(b)


def test_result_fields_and_series_shapes():
    env = make_environment("ES20M5", seed=0, draw=1)
    r = simulate(env, Params.preset("initial"), seed=env.agent_seed, iterations=T, record=True)
    assert METRICS == ("MH", "MWG", "FH", "HSD", "NI", "WGFP", "MTI")
    assert list(r.metrics()) == [*METRICS, "died"]
    n = r.NI
    assert r.series.happiness.shape == r.series.wg.shape == r.series.regime.shape == (n,)
    assert r.series.position.shape == r.series.chosen.shape == (n, 2)
    assert r.FH == r.series.happiness[-1] and r.WGFP == r.series.wg[-1]
    assert r.MH == pytest.approx(r.series.happiness.mean(), abs=1e-12)
    assert r.MWG == pytest.approx(r.series.wg.mean(), abs=1e-12)
    assert simulate(env, Params.preset("initial"), seed=1, iterations=T).series is None


def test_iterations_default_to_the_parameters():
    env = make_environment("ES100M5", seed=0)
    r = simulate(env, Params.preset("initial").replace(iterations=25, h0=10.0), seed=1)
    assert r.NI == 25


@pytest.mark.parametrize("iterations", [0, -3, 2.5, True, "10"], ids=repr)
def test_bad_iterations_are_refused(iterations):
    with pytest.raises(ValueError, match="iterations"):
        simulate(make_environment("ES20M5", seed=0), Params(), seed=0, iterations=iterations)


def test_suite_columns_and_row_order(suite_table):
    assert list(suite_table.columns) == ["draw", "env", "MH", "MWG", "FH", "HSD", "NI", "WGFP",
                                         "MTI", "died"]
    assert SUITE_COLUMNS == tuple(suite_table.columns)
    assert list(zip(suite_table["draw"], suite_table["env"], strict=True)) == [
        (d, e) for d in (0, 1) for e in ENVS]


def test_suite_types_and_bounds(suite_table):
    assert suite_table["died"].dtype == bool
    assert np.issubdtype(suite_table["NI"].dtype, np.integer)
    assert (suite_table["NI"] >= 1).all() and (suite_table["NI"] <= T).all()
    survivors = suite_table[~suite_table["died"]]
    assert (survivors["NI"] == T).all()
    assert (suite_table["FH"][suite_table["NI"] < T] < Params().tau_d).all()
    assert (suite_table["MTI"] > 0).all()


@pytest.mark.parametrize("preset", ["initial", "paper-final"])
def test_suite_rows_are_the_runs_with_the_environments_agent_seeds(preset):
    """Common random numbers: each row is simulate(env, params, seed=env.agent_seed), where env
    depends only on (seed, draw, name), so every parameter set sees the same worlds and agents."""
    params = Params.preset(preset)
    table = run_suite(params, iterations=T, draws=2, seed=SEED, envs=ENVS)
    for row in table.to_dict("records"):
        env = make_environment(row["env"], seed=SEED, draw=row["draw"])
        expected = comparable(simulate(env, params, seed=env.agent_seed, iterations=T))
        assert {k: row[k] for k in expected} == expected


def test_suite_is_reproducible(suite_table):
    again = run_suite(Params.preset("initial"), iterations=T, draws=2, seed=SEED, envs=ENVS)
    columns = [c for c in SUITE_COLUMNS if c != "MTI"]
    assert again[columns].equals(suite_table[columns])


def test_suite_first_draw_selects_the_later_draws(suite_table):
    later = run_suite(Params.preset("initial"), iterations=T, draws=1, seed=SEED, envs=ENVS,
                      first_draw=1)
    columns = [c for c in SUITE_COLUMNS if c != "MTI"]
    expected = suite_table[suite_table["draw"] == 1][columns].reset_index(drop=True)
    assert later[columns].equals(expected)


def test_suite_defaults_to_the_nine_environments():
    table = run_suite(Params.preset("initial"), iterations=3, draws=1, seed=SEED)
    assert tuple(table["env"]) == ("ES20M5", "ES20M20", "ES20M100", "ES100M5", "ES100M20",
                                   "ES100M100", "ES200M5", "ES200M20", "ES200M100")


@pytest.mark.parametrize("draws", [0, True, 1.5], ids=repr)
def test_bad_draw_count_is_refused(draws):
    with pytest.raises(ValueError, match="draws"):
        run_suite(Params(), iterations=T, draws=draws)
