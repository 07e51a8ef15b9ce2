"""The grid contract of docs/model.md §1: seeds, smoothing, scaling, preference ids, the suite."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.ndimage import gaussian_filter

from agent import SUITE, make_environment
from agent._environment import build_environment, derive_seeds, parse_name
from agent._preferences import preference_values

SEED = 0
SIZES = {name: parse_name(name) for name in SUITE}


def contract_grid(seed: int, draw: int, side: int, magnitudes: int):
    """docs/model.md §1.1-1.4 written out again, independently of agent._environment."""
    env_ss, agent_ss = np.random.SeedSequence([seed, draw, side, magnitudes]).spawn(2)
    env_seed = int(env_ss.generate_state(1, np.uint32)[0])
    agent_seed = int(agent_ss.generate_state(1, np.uint32)[0])
    rng = np.random.default_rng(env_seed)
    raw = rng.standard_normal((side, side, magnitudes))
    grid = np.empty((side, side, magnitudes))
    for k in range(magnitudes):
        x = gaussian_filter(raw[:, :, k], sigma=3, mode="reflect")
        layer = -10 + 2 * 10 * (x - x.min()) / (x.max() - x.min())  # as printed, left to right
        layer[x == x.max()] = 10.0  # "each layer reaches exactly ±10"
        grid[:, :, k] = layer
    pref_ids = rng.integers(0, 4, size=magnitudes)
    return grid, pref_ids, env_seed, agent_seed


@pytest.fixture(params=SUITE)
def env(request):
    return make_environment(request.param, seed=SEED)


def test_suite_is_the_nine_environments_in_the_paper_order():
    assert SUITE == ("ES20M5", "ES20M20", "ES20M100", "ES100M5", "ES100M20", "ES100M100",
                     "ES200M5", "ES200M20", "ES200M100")


def test_shape_dtype_and_preference_ids(env):
    side, m = SIZES[env.name]
    assert env.grid.shape == (side, side, m)
    assert env.grid.dtype == np.float64
    assert env.side == side and env.magnitudes == m
    assert env.pref_ids.shape == (m,)
    assert np.issubdtype(env.pref_ids.dtype, np.integer)
    assert set(np.unique(env.pref_ids)) <= {0, 1, 2, 3}


def test_each_layer_reaches_exactly_minus_and_plus_ten(env):
    assert (env.grid.min(axis=(0, 1)) == -10.0).all()
    assert (env.grid.max(axis=(0, 1)) == 10.0).all()


def test_layers_are_smooth(env):
    """Adjacent cells differ little compared with the range 20 (σ = 3 [A17]).

    At N = 20 the min-max scaling stretches few smoothing blobs over the whole range, so the largest
    step reaches about 4.5 (σ = 1 gives 8 or more, raw noise 15 or more); the mean step is below 1.
    """
    steps = np.concatenate([np.abs(np.diff(env.grid, axis=0)).ravel(),
                            np.abs(np.diff(env.grid, axis=1)).ravel()])
    assert steps.max() < 5.0
    assert steps.mean() < 1.0


def test_satisfaction_is_the_preferences_of_the_grid(env):
    assert env.satisfaction.flags.c_contiguous
    assert env.satisfaction.dtype == np.float64
    np.testing.assert_array_equal(env.satisfaction, preference_values(env.grid, env.pref_ids))
    assert env.satisfaction.min() >= 0.0 and env.satisfaction.max() <= 10.0


def test_seeds_follow_the_seed_sequence(env):
    side, m = SIZES[env.name]
    env_ss, agent_ss = np.random.SeedSequence([SEED, 0, side, m]).spawn(2)
    assert env.env_seed == int(env_ss.generate_state(1, np.uint32)[0])
    assert env.agent_seed == int(agent_ss.generate_state(1, np.uint32)[0])
    assert derive_seeds(SEED, 0, side, m) == (env.env_seed, env.agent_seed)
    assert (env.seed, env.draw) == (SEED, 0)


def test_start_is_the_centre(env):
    side = SIZES[env.name][0]
    assert env.start == (side // 2, side // 2)


def test_arrays_are_read_only(env):
    for array in (env.grid, env.pref_ids, env.satisfaction):
        assert not array.flags.writeable
        with pytest.raises(ValueError):
            array[(0,) * array.ndim] = 1


@pytest.mark.parametrize(("name", "seed", "draw"),
                         [("ES20M5", 0, 0), ("ES20M20", 3, 2), ("ES100M20", 11, 1),
                          ("ES200M100", 2020, 7)],
                         ids=["ES20M5-s0-d0", "ES20M20-s3-d2", "ES100M20-s11-d1",
                              "ES200M100-s2020-d7"])
def test_grid_equals_an_independent_implementation_of_the_contract(name, seed, draw):
    env = make_environment(name, seed=seed, draw=draw)
    grid, pref_ids, env_seed, agent_seed = contract_grid(seed, draw, *parse_name(name))
    assert np.array_equal(env.grid, grid)
    assert np.array_equal(env.pref_ids, pref_ids)
    assert (env.env_seed, env.agent_seed) == (env_seed, agent_seed)


def test_same_seed_and_draw_rebuild_identical_arrays():
    a, b = build_environment("ES20M20", 5, 1), build_environment("ES20M20", 5, 1)  # no cache
    assert a is not b
    for field in ("grid", "pref_ids", "satisfaction"):
        assert np.array_equal(getattr(a, field), getattr(b, field))
    assert (a.env_seed, a.agent_seed) == (b.env_seed, b.agent_seed)


@pytest.mark.parametrize(("other_seed", "other_draw"), [(5, 2), (6, 1)],
                         ids=["other-draw", "other-seed"])
def test_another_draw_or_seed_gives_another_world(other_seed, other_draw):
    a = make_environment("ES20M20", seed=5, draw=1)
    b = make_environment("ES20M20", seed=other_seed, draw=other_draw)
    assert not np.array_equal(a.grid, b.grid)
    assert a.env_seed != b.env_seed and a.agent_seed != b.agent_seed


def test_sizes_of_one_draw_get_their_own_seeds():
    seeds = {derive_seeds(SEED, 0, *SIZES[name]) for name in SUITE}
    assert len(seeds) == len(SUITE)


def test_environments_are_cached():
    assert make_environment("ES20M5", seed=4, draw=2) is make_environment("ES20M5", seed=4, draw=2)


@pytest.mark.parametrize(("name", "suggestion"),
                         [("ES10OM5", "ES100M5"), ("es20m5", None), ("foo", None),
                          ("ES1M5", None), ("ES20M0", None), ("ES20", None)],
                         ids=["letter-O", "lower-case", "foo", "side-1", "no-magnitude",
                              "truncated"])
def test_unknown_name_is_refused_with_a_suggestion(name, suggestion):
    with pytest.raises(ValueError, match="unknown environment") as info:
        make_environment(name, seed=0)
    message = str(info.value)
    assert repr(name) in message
    if suggestion is not None:
        assert f"did you mean `{suggestion}`" in message
    assert "ES100M5" in message  # the valid names are listed


@pytest.mark.parametrize(("seed", "draw"), [(-1, 0), (0, -1), (1.5, 0), (True, 0), (0, "1")],
                         ids=["negative-seed", "negative-draw", "float-seed", "bool-seed",
                              "str-draw"])
def test_bad_seed_or_draw_is_refused(seed, draw):
    with pytest.raises(ValueError, match="non-negative integer"):
        make_environment("ES20M5", seed=seed, draw=draw)


def test_cache_keeps_the_most_recent_and_defaults_count_as_draw_zero(monkeypatch):
    from agent import _environment

    monkeypatch.setattr(_environment, "CACHE_SIZE", 2)
    _environment.clear_cache()
    a = make_environment("ES20M5", seed=9)
    assert make_environment("ES20M5", seed=9, draw=0) is a  # one entry, however it is named
    make_environment("ES20M20", seed=9)
    make_environment("ES20M5", seed=9)  # touched: now the most recent
    make_environment("ES20M100", seed=9)  # evicts ES20M20, the least recently used
    assert make_environment("ES20M5", seed=9) is a
    assert len(_environment._CACHE) == 2 and ("ES20M20", 9, 0) not in _environment._CACHE


def test_prepared_environments_equal_one_by_one_builds():
    from agent._environment import clear_cache, prepare_environments

    clear_cache()
    prepare_environments(SUITE[:3], seed=12, draws=[0, 1])  # small: in this process
    for name in SUITE[:3]:
        for draw in (0, 1):
            fresh = build_environment(name, 12, draw)
            assert np.array_equal(make_environment(name, seed=12, draw=draw).grid, fresh.grid)
