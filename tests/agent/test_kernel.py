"""The numba kernel equals the reference step loop bit for bit (same seed → identical series)."""

from __future__ import annotations

import inspect
import re

import numpy as np
import pytest

from agent import Params, make_environment, simulate
from agent import _kernel as kernel
from agent import _reference as reference
from agent._reference import CRITICAL, Trace

SERIES = ("happiness", "wg", "position", "chosen", "regime")
METRICS = ("FH", "MH", "HSD", "NI", "WGFP", "MWG", "died")


def same_run(env, params, seed, iterations, variant="full"):
    """Run both engines; assert identical series and metrics; return the kernel's result."""
    compiled = simulate(env, params, seed=seed, iterations=iterations, record=True,
                        variant=variant)
    reference = simulate(env, params, seed=seed, iterations=iterations, record=True,
                         reference=True, variant=variant)
    for field in SERIES:
        a, b = getattr(compiled.series, field), getattr(reference.series, field)
        assert a.dtype.kind == b.dtype.kind, field
        assert np.array_equal(a, b), f"{field} differs from step {first_difference(a, b)}"
    for metric in METRICS:
        assert getattr(compiled, metric) == getattr(reference, metric), metric
    return compiled


def first_difference(a, b):
    n = min(len(a), len(b))
    diff = np.flatnonzero(np.any((a[:n] != b[:n]).reshape(n, -1), axis=1))
    return int(diff[0]) + 1 if len(diff) else n + 1


@pytest.mark.parametrize("preset", Params.PRESETS)
@pytest.mark.parametrize("name", ["ES20M5", "ES20M20", "ES100M5", "ES20M100"])
@pytest.mark.parametrize("draw", [0, 1], ids=lambda d: f"draw{d}")
def test_presets_on_suite_environments(preset, name, draw):
    env = make_environment(name, seed=0, draw=draw)
    same_run(env, Params.preset(preset), env.agent_seed, 120)


@pytest.mark.parametrize("name", ["ES20M5", "ES20M20", "ES100M100"])
@pytest.mark.parametrize("seed", range(3), ids=lambda s: f"seed{s}")
def test_critical_start_with_tied_weights(name, seed):
    """h0 2.5 ≤ τc: the first selections rank uniform weights, every tie broken at random [A32]."""
    r = same_run(make_environment(name, seed=0), Params.preset("initial").replace(h0=2.5), seed, 80)
    assert r.series.regime[0] == CRITICAL


@pytest.mark.parametrize("preset", ["initial", "paper-final"])
@pytest.mark.parametrize("seed", range(3), ids=lambda s: f"seed{s}")
def test_attentional_limit_five(preset, seed):
    same_run(make_environment("ES20M5", seed=0), Params.preset(preset).replace(attentional_limit=5),
             seed, 150)


@pytest.mark.parametrize("seed", range(3), ids=lambda s: f"seed{s}")
def test_large_memories_that_are_often_recalled(seed):
    params = Params.preset("paper-final").replace(stm_capacity=10, ltm_capacity=8, beta_s=0.5,
                                                  beta_l=2.0, attentional_limit=3)
    same_run(make_environment("ES20M20", seed=0), params, seed, 150)


@pytest.mark.parametrize("limit", [1, 2, 5, 8], ids=lambda a: f"A{a}")
@pytest.mark.parametrize("seed", range(3), ids=lambda s: f"seed{s}")
def test_two_by_two_world_where_every_cell_is_a_corner(hand_env, limit, seed):
    """Two valid moves everywhere; m = 3 gives 6 candidates, so A = 8 takes them all."""
    satisfaction = np.random.default_rng(100 + seed).uniform(0, 10, size=(2, 2, 3))
    params = Params.preset("initial").replace(attentional_limit=limit)
    same_run(hand_env(satisfaction), params, seed, 120)


@pytest.mark.parametrize("seed", range(3), ids=lambda s: f"seed{s}")
def test_a_bad_world_visits_every_regime(hand_env, endless, seed):
    """Every score negative (rectified by a shift), then critical ranking and the near-death
    rate."""
    satisfaction = np.random.default_rng(seed).uniform(0, 4, size=(5, 5, 2))
    r = same_run(hand_env(satisfaction), endless.replace(attentional_limit=1), seed, 100)
    assert set(r.series.regime) == {0, 1, 2}


@pytest.mark.parametrize("seed", range(3), ids=lambda s: f"seed{s}")
def test_constant_layers_tie_the_memories(hand_env, layers, endless, seed):
    """Equal |f| everywhere in a layer: LTM eviction is decided by age, recalls are frequent."""
    params = endless.replace(attentional_limit=4, stm_capacity=2, ltm_capacity=2)
    same_run(hand_env(layers(2, 0.5, 0.3, 0.5)), params, seed, 60)


def test_kernel_runs_are_reproducible_and_depend_on_the_seed():
    env = make_environment("ES20M20", seed=0)
    params = Params.preset("initial")
    a, b, c = (simulate(env, params, seed=s, record=True).series.happiness for s in (7, 7, 8))
    assert np.array_equal(a, b)
    assert not np.array_equal(a, c)


def test_both_loops_return_one_record():
    env = make_environment("ES20M20", seed=0)
    params = Params.preset("paper-final")
    runs = [loop(env.satisfaction, env.start, params, np.random.default_rng(4), 200)
            for loop in (reference.run_reference, kernel.run_kernel)]
    assert all(type(run) is Trace for run in runs)
    for field, a, b in zip(Trace._fields, *runs, strict=True):
        assert a.dtype == b.dtype and np.array_equal(a, b), field


def numbered_steps(function) -> list[int]:
    return [int(n) for n in re.findall(r"^\s*# (\d+)\.", inspect.getsource(function), re.M)]


def test_the_kernel_keeps_the_reference_shape():
    """The fifteen numbered steps in both loops; each reference helper has an inlined numba twin."""
    assert numbered_steps(reference.run_reference) == list(range(1, 16))
    assert numbered_steps(kernel._step_loop.py_func) == list(range(1, 16))
    helpers = [name for name, f in vars(reference).items()
               if inspect.isfunction(f) and f.__module__ == reference.__name__
               and name != "run_reference"]
    assert "_remember_long" in helpers and "_learn_attention" in helpers
    for name in helpers:
        assert getattr(kernel, name).targetoptions.get("inline") == "always", name
