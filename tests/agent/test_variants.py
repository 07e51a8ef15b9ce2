"""The ablation variants of docs/model.md §10: each switches its mechanism off and nothing else.

Three kinds of test per variant:
- *off*: the reference loop's `observe` hook shows the mechanism's state never changes (an empty
  memory, uniform attention, module weights at 1/3, every valid tuple selected, …), where the full
  model's does on the same world and seed;
- *nothing else*: on a world or parameter set where the full model's mechanism is already inert,
  the variant gives the full model's series exactly (so it changes no other step and draws the
  same random numbers);
- both loops agree for every variant (`same_run`, as for the full model).
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy import stats

from agent import ABLATIONS, VARIANTS, Params, make_environment, simulate, variant_flags
from agent._reference import DIRECTIONS, GOOD, Step, run_reference
from tests.agent.test_kernel import same_run

SERIES = ("happiness", "wg", "position", "chosen", "regime")
WORLD = make_environment("ES20M5", seed=0, draw=3)
BUSY = Params.preset("initial").replace(tau_d=0.0, fatigue=0.3)
"""Immortal but tired: on WORLD, 300 steps visit every regime and fill both memories."""
T = 300


def observed(env, params: Params, variant: str, seed: int = 1,
             iterations: int = T) -> list[Step]:
    steps: list[Step] = []
    run_reference(env.satisfaction, env.start, params, np.random.default_rng(seed), iterations,
                  variant_flags(variant), steps.append)
    return steps


def series(env, params: Params, variant: str = "full", seed: int = 1, iterations: int = T):
    return simulate(env, params, seed=seed, iterations=iterations, record=True,
                    variant=variant).series


def assert_same_series(a, b) -> None:
    for field in SERIES:
        assert np.array_equal(getattr(a, field), getattr(b, field)), field


@pytest.fixture(scope="module")
def full_steps() -> list[Step]:
    return observed(WORLD, BUSY, "full")


def test_the_busy_world_exercises_every_mechanism(full_steps):
    """The premise of the *off* tests: in the full model each mechanism's state does change."""
    assert any(s.stm for s in full_steps) and any(s.ltm for s in full_steps)
    assert any(s.credits[1] != 0 for s in full_steps) and any(s.credits[2] != 0 for s in full_steps)
    assert any(s.W != (1 / 3, 1 / 3, 1 / 3) for s in full_steps)
    assert any(len(set(s.w)) > 1 for s in full_steps)
    regimes = series(WORLD, BUSY).regime
    assert set(regimes) == {0, 1, 2}
    assert all(len(s.selected) == BUSY.attentional_limit for s in full_steps)


# ---------------------------------------------------------------- names ------------------------

def test_variant_names_and_flags():
    assert VARIANTS[0] == "full" and variant_flags("full") == 0
    assert ABLATIONS == VARIANTS[1:]
    assert set(ABLATIONS) == {"no-stm", "no-ltm", "no-memory", "no-attention-learning",
                              "no-workspace-learning", "no-bottleneck", "no-feeling",
                              "random-walk"}
    assert variant_flags("no-memory") == variant_flags("no-stm") | variant_flags("no-ltm")
    everything = 0
    for name in ("no-memory", "no-attention-learning", "no-workspace-learning", "no-bottleneck",
                 "no-feeling"):
        everything |= variant_flags(name)
    assert variant_flags("random-walk") == everything


@pytest.mark.parametrize(("name", "suggestion"), [("no-stn", "no-stm"), ("nofeeling", "no-feeling"),
                                                  ("random_walk", "random-walk")])
def test_a_misspelt_variant_gets_a_suggestion(name, suggestion):
    with pytest.raises(ValueError, match=f"did you mean `{suggestion}`"):
        simulate(WORLD, BUSY, seed=0, variant=name)


# ---------------------------------------------------------------- both loops -------------------

@pytest.mark.parametrize("variant", ABLATIONS)
@pytest.mark.parametrize(("name", "params"), [
    ("ES20M5", BUSY), ("ES20M20", Params.preset("paper-final")),
    ("ES100M5", Params.preset("initial").replace(h0=2.5)),
], ids=["busy", "paper-final", "critical-start"])
def test_both_loops_agree_on_every_variant(variant, name, params):
    env = make_environment(name, seed=0, draw=1)
    same_run(env, params, env.agent_seed, 150, variant=variant)


@pytest.mark.parametrize("variant", ABLATIONS)
def test_both_loops_agree_in_a_two_by_two_world(hand_env, variant):
    satisfaction = np.random.default_rng(7).uniform(0, 10, size=(2, 2, 3))
    same_run(hand_env(satisfaction), BUSY, 3, 120, variant=variant)


# ---------------------------------------------------------------- memories ---------------------

@pytest.mark.parametrize(("variant", "empty", "kept"), [
    ("no-stm", ("stm",), ("ltm",)), ("no-ltm", ("ltm",), ("stm",)),
    ("no-memory", ("stm", "ltm"), ()),
])
def test_a_switched_off_memory_stays_empty_and_earns_no_credit(variant, empty, kept):
    """§10.1–§10.3: nothing stored, so every lookup is 0 and the module never earns credit (its
    weight moves only when another module's update shares its step with it, §4.14)."""
    steps = observed(WORLD, BUSY, variant)
    module = {"stm": 1, "ltm": 2}
    for memory in empty:
        assert all(getattr(s, memory) == () for s in steps), memory
        assert all(s.credits[module[memory]] == 0 for s in steps), memory
    for memory in kept:
        assert any(getattr(s, memory) for s in steps), memory
        assert any(s.credits[module[memory]] != 0 for s in steps), memory
    assert any(len(set(s.w)) > 1 for s in steps)  # attention still learns


def test_no_memory_is_the_full_model_with_thresholds_no_evaluation_reaches():
    """|f| ≤ 5 < β_s: the full model stores nothing either. Equal rates make the tier irrelevant."""
    rates = dict(lambda_l=0.1, lambda_m=0.1, lambda_h=0.1)
    params = BUSY.replace(**rates)
    assert_same_series(series(WORLD, params, "no-memory"),
                       series(WORLD, params.replace(beta_s=98.0, beta_l=99.0)))


@pytest.mark.parametrize("variant", ["no-stm", "no-ltm", "no-memory"])
def test_memory_variants_change_nothing_where_no_evaluation_is_stored(hand_env, variant):
    """Every |f| ≤ β_s = 2: neither memory would store anything, so all four models agree."""
    satisfaction = np.random.default_rng(3).uniform(3.05, 6.95, size=(9, 9, 4))
    env = hand_env(satisfaction)
    assert_same_series(series(env, BUSY, variant), series(env, BUSY))


def test_no_ltm_changes_nothing_where_only_the_stm_stores(hand_env):
    """β_s = 2 < |f| ≤ β_l = 4 everywhere: the STM stores and is recalled, the LTM never stores."""
    rng = np.random.default_rng(4)
    satisfaction = 5 + rng.choice([-1, 1], size=(9, 9, 4)) * rng.uniform(2.05, 3.95, (9, 9, 4))
    env = hand_env(satisfaction)
    steps = observed(env, BUSY, "full")
    assert any(s.stm for s in steps) and not any(s.ltm for s in steps)
    assert any(s.credits[1] != 0 for s in steps)
    assert_same_series(series(env, BUSY, "no-ltm"), series(env, BUSY))
    assert not np.array_equal(series(env, BUSY, "no-stm").position, series(env, BUSY).position)


# ---------------------------------------------------------------- attention learning -----------

def test_no_attention_learning_keeps_the_weights_uniform(full_steps):
    """§10.4: w stays 1/K, so WG_t is the plain mean of 10 − p_k at the cell; all else learns."""
    steps = observed(WORLD, BUSY, "no-attention-learning")
    K = 4 * WORLD.magnitudes
    assert all(s.w == (1 / K,) * K for s in steps)
    assert any(s.stm for s in steps) and any(s.W != (1 / 3, 1 / 3, 1 / 3) for s in steps)
    run = series(WORLD, BUSY, "no-attention-learning")
    at_cell = WORLD.satisfaction[run.position[:, 0], run.position[:, 1]]
    np.testing.assert_allclose(run.wg, (10 - at_cell).mean(axis=1), rtol=0, atol=1e-12)
    assert not np.allclose(series(WORLD, BUSY).wg[1:], (10 - WORLD.satisfaction[
        series(WORLD, BUSY).position[1:, 0], series(WORLD, BUSY).position[1:, 1]]).mean(axis=1))


def test_no_attention_learning_changes_nothing_where_nothing_is_learnt(hand_env, layers):
    """f = 0 everywhere: the full model never moves w either; the variant still draws the rate's
    normal number (else every later draw, and so the path, would differ)."""
    env = hand_env(layers(15, 5.0, 5.0, 5.0))
    params = Params.preset("initial").replace(tau_d=0.0)
    full = series(env, params, iterations=120)
    assert set(full.regime) == {0, 1, 2}  # fatigue drains h through every regime
    assert_same_series(series(env, params, "no-attention-learning", iterations=120), full)


# ---------------------------------------------------------------- workspace learning -----------

def test_no_workspace_learning_keeps_the_module_weights_at_a_third():
    steps = observed(WORLD, BUSY, "no-workspace-learning")
    assert all(s.W == (1 / 3, 1 / 3, 1 / 3) for s in steps)
    assert any(s.credits != (0.0, 0.0, 0.0) for s in steps)  # credits earned, never applied
    assert any(s.stm for s in steps) and any(len(set(s.w)) > 1 for s in steps)


def test_no_workspace_learning_is_the_full_model_with_eta_zero():
    """η = 0 makes every module update a no-op in the full model (the weights stay exactly 1/3)."""
    assert_same_series(series(WORLD, BUSY, "no-workspace-learning"),
                       series(WORLD, BUSY.replace(eta=0.0)))
    assert not np.array_equal(series(WORLD, BUSY).position,
                              series(WORLD, BUSY, "no-workspace-learning").position)


# ---------------------------------------------------------------- bottleneck -------------------

def valid_tuples(side: int, m: int, cell: tuple[int, int]) -> set[int]:
    return {d * m + k for d, (dr, dc) in enumerate(DIRECTIONS)
            if 0 <= cell[0] + dr < side and 0 <= cell[1] + dc < side for k in range(m)}


def cells_before(run, start: tuple[int, int]) -> list[tuple[int, int]]:
    """The cell each step starts from."""
    return [start] + [tuple(p) for p in run.position[:-1]]


def test_no_bottleneck_passes_every_valid_tuple():
    steps = observed(WORLD, BUSY, "no-bottleneck")
    run = series(WORLD, BUSY, "no-bottleneck")
    for step, cell in zip(steps, cells_before(run, WORLD.start), strict=True):
        assert len(step.selected) == len(set(step.selected))
        assert set(step.selected) == valid_tuples(WORLD.side, WORLD.magnitudes, cell)


@pytest.mark.parametrize("name", ["ES20M5", "ES20M20"])
def test_no_bottleneck_is_the_full_model_with_a_limit_above_every_candidate(name):
    env = make_environment(name, seed=0, draw=2)
    wide = BUSY.replace(attentional_limit=4 * env.magnitudes)
    assert_same_series(series(env, BUSY, "no-bottleneck"), series(env, wide))


# ---------------------------------------------------------------- feeling ----------------------

def test_no_feeling_runs_every_step_in_the_good_regime():
    run = series(WORLD, BUSY, "no-feeling")
    assert (run.regime == GOOD).all()
    assert (run.happiness < BUSY.tau_r).any()  # it felt nothing where the full model would
    assert not np.array_equal(run.position, series(WORLD, BUSY).position)


@pytest.mark.parametrize("preset", ["initial", "paper-final"])
def test_no_feeling_is_the_full_model_with_thresholds_at_the_death_line(preset):
    """τc, τr just above τd: the full model is in the good regime at every step it lives, so
    selection, f_h and the learning rate all take their good-regime form, as in no-feeling."""
    env = make_environment("ES100M5", seed=0, draw=4)
    params = Params.preset(preset)
    numb = params.replace(tau_c=params.tau_d + 1e-9, tau_r=params.tau_d + 2e-9)
    full = series(env, numb, iterations=500)
    assert (full.regime == GOOD).all()
    assert_same_series(series(env, params, "no-feeling", iterations=500), full)


def test_no_feeling_changes_nothing_where_the_agent_is_always_good(hand_env):
    satisfaction = np.random.default_rng(5).uniform(2, 10, size=(9, 9, 4))
    env = hand_env(satisfaction)
    params = Params.preset("initial").replace(h0=10.0, fatigue=0.0)
    full = series(env, params)
    assert (full.regime == GOOD).all() and len(full.regime) == T
    assert_same_series(series(env, params, "no-feeling"), full)


# ---------------------------------------------------------------- random walk ------------------

def rank_statistic(run, side: int, m: int, start: tuple[int, int]) -> tuple[float, int]:
    """Chi-square of the executed tuple's rank among the valid tuples of its cell, summed over
    the kinds of cell (interior, edge, corner: each its own uniform); (statistic, dof)."""
    counts: dict[tuple[int, ...], np.ndarray] = {}
    for cell, (d, k) in zip(cells_before(run, start), run.chosen, strict=True):
        valid = sorted(valid_tuples(side, m, cell))
        key = tuple(sorted({i // m for i in valid}))
        counts.setdefault(key, np.zeros(len(valid)))[valid.index(d * m + k)] += 1
    statistic, dof = 0.0, 0
    for observed_counts in counts.values():
        statistic += stats.chisquare(observed_counts).statistic
        dof += len(observed_counts) - 1
    return statistic, dof


def test_random_walk_moves_uniformly_over_the_valid_tuples(hand_env):
    """A 6 × 6 world with m = 3: corners, edges and interior cells (2, 3 and 4 valid moves)."""
    satisfaction = np.random.default_rng(6).uniform(4, 10, size=(6, 6, 3))
    env = hand_env(satisfaction)
    params = Params.preset("initial").replace(tau_d=0.0, fatigue=0.0)
    run = series(env, params, "random-walk", iterations=30_000)
    statistic, dof = rank_statistic(run, 6, 3, env.start)
    assert stats.chi2.sf(statistic, dof) > 0.01
    # The same test rejects the full model, which learns to prefer some tuples.
    statistic, dof = rank_statistic(series(env, params, iterations=30_000), 6, 3, env.start)
    assert stats.chi2.sf(statistic, dof) < 1e-6


def test_random_walk_learns_nothing_and_still_feels_the_world():
    steps = observed(WORLD, BUSY, "random-walk")
    K = 4 * WORLD.magnitudes
    for s in steps:
        assert s.stm == () and s.ltm == ()
        assert s.w == (1 / K,) * K and s.W == (1 / 3, 1 / 3, 1 / 3)
    run = series(WORLD, BUSY, "random-walk")
    assert (run.regime == GOOD).all()
    assert len(set(np.round(run.happiness, 9))) > 10  # happiness follows the cells it meets


def test_random_walk_ignores_the_parameters_of_the_mind():
    """Only the world's parameters (h0, fatigue, τd) matter to a random walk."""
    other = BUSY.replace(attentional_limit=4, stm_capacity=9, beta_s=0.5, lambda_h=1.0, eta=0.2,
                         tau_c=2.0, tau_r=6.0)
    assert_same_series(series(WORLD, BUSY, "random-walk"), series(WORLD, other, "random-walk"))


def test_variants_keep_the_common_random_numbers():
    """Same world and agent seed for every variant: the first step starts from the same state, so
    variants that leave step 1's choice alone make the same first move."""
    moves = {v: tuple(series(WORLD, BUSY, v).chosen[0]) for v in VARIANTS}
    same_first = {v for v in VARIANTS if v not in ("no-bottleneck", "random-walk")}
    assert len({moves[v] for v in same_first}) == 1
