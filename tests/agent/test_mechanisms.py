"""The helpers of the step loop (docs/model.md §3-4), in agent._reference and agent._kernel.

Every case is small enough to check by hand; the kernel helpers (numba functions, callable from
Python with numpy arrays) are held to the same expectations as the reference ones.
"""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from scipy import stats

from agent import Params
from agent import _kernel as kernel
from agent import _reference as ref
from agent._params import ATTENTION_FLOOR, MODULE_FLOOR

P_VALUE = 1e-3  # frequencies are judged by a chi-square test at this level, with fixed seeds


# ---------------------------------------------------------------- sums ---------------------------

def test_lane_sum_adds_in_four_interleaved_lanes():
    values = [1e16, 1.0, 1.0, 1.0, -1e16]
    # lanes (1e16 - 1e16), 1, 1, 1  →  (0 + 1) + (1 + 1)
    assert ref.lane_sum(values) == 3.0
    # left to right, each 1 is lost against 1e16 (its ulp is 2), then 1e16 - 1e16
    assert ref.running_sum(values) == 0.0
    assert kernel.lane_sum(np.array(values), 0, 5) == 3.0


@pytest.mark.parametrize("n", range(10), ids=lambda n: f"len{n}")
def test_lane_sum_order_is_fixed(n):
    x = list(np.random.default_rng(n).standard_normal(n) * 10.0 ** np.arange(n))
    lanes = [running_sum_of(x[q::4]) for q in range(4)]
    assert ref.lane_sum(x) == (lanes[0] + lanes[1]) + (lanes[2] + lanes[3])
    padded = np.array([7.0] + x + [7.0])  # the kernel sums a slice [lo, hi) of a larger array
    assert kernel.lane_sum(padded, 1, n + 1) == ref.lane_sum(x)


def running_sum_of(values):
    total = 0.0
    for v in values:
        total += v
    return total


def test_running_sum_is_left_to_right():
    assert ref.running_sum([]) == 0.0
    assert ref.running_sum([1.0, 1e16, -1e16]) == 0.0
    assert ref.running_sum([1e16, -1e16, 1.0]) == 1.0


# ---------------------------------------------------------------- regimes ------------------------

@pytest.mark.parametrize(("h", "regime"), [
    (10.0, ref.GOOD), (4.0, ref.GOOD), (math.nextafter(4.0, 0), ref.RISK), (3.5, ref.RISK),
    (math.nextafter(3.0, 4), ref.RISK), (3.0, ref.CRITICAL), (2.5, ref.CRITICAL),
    (0.0, ref.CRITICAL),
], ids=["10", "tau_r", "below-tau_r", "between", "above-tau_c", "tau_c", "below-tau_c", "0"])
def test_regime_boundaries(h, regime):
    initial = Params.preset("initial")  # τc = 3, τr = 4
    assert ref.regime_of(h, initial) == regime
    assert kernel.regime_of(h, kernel.KernelParams.of(initial)) == regime


# ---------------------------------------------------------------- f_h ----------------------------

@pytest.mark.parametrize(("g", "regime", "expected"), [
    ([1.0, 3.0, 2.0], ref.GOOD, [1.0, 3.0, 2.0]),
    ([1.0, 3.0, 2.0], ref.RISK, [0.5, 6.0, 2.0]),
    ([0.0, 0.4], ref.RISK, [0.0, 0.8]),
    ([2.0, 2.0], ref.RISK, [2.0, 2.0]),
    ([2.0], ref.RISK, [2.0]),
    ([3.0, 1.0, 3.0], ref.RISK, [6.0, 0.5, 3.0]),
    ([1.0, 3.0, 1.0], ref.RISK, [0.5, 6.0, 1.0]),
    ([1.0, 3.0, 2.0], ref.CRITICAL, [0.0, 1.0, 0.0]),
    ([1.0, 3.0, 3.0], ref.CRITICAL, [0.0, 1.0, 0.0]),
    ([2.0, 2.0], ref.CRITICAL, [1.0, 0.0]),
    ([0.2], ref.CRITICAL, [1.0]),
], ids=["good-unchanged", "risk", "risk-with-zero", "risk-all-equal", "risk-single",
        "risk-best-tie-first", "risk-worst-tie-first", "critical", "critical-tie-first",
        "critical-all-equal", "critical-single"])
def test_feeling(g, regime, expected):
    original = list(g)
    assert ref._feeling(g, regime) == expected
    assert g == original  # the input list is not modified
    scores = np.array(g + [7.0])  # the kernel reshapes the first n scores in place
    kernel._feeling(scores, len(g), regime)
    assert list(scores) == expected + [7.0]


# ---------------------------------------------------------------- categorical draws --------------

@pytest.mark.parametrize(("weights", "target", "expected"), [
    ([1.0, 2.0, 3.0], 0.0, (0, 0.0)),
    ([1.0, 2.0, 3.0], 0.5, (0, 0.5)),
    ([1.0, 2.0, 3.0], 1.0, (1, 0.0)),
    ([1.0, 2.0, 3.0], 2.5, (1, 1.5)),
    ([1.0, 2.0, 3.0], 5.0, (2, 2.0)),
    ([0.0, 1.0], 0.0, (1, 0.0)),
    ([1.0, 0.0, 1.0], 1.0, (2, 0.0)),
    ([1.0, 2.0, 0.0], 3.0, (1, 2.0)),
    ([1.0, 2.0, 0.0], 7.0, (1, 2.0)),
], ids=["start", "inside-first", "boundary-goes-right", "residual", "last", "skips-zero-first",
        "skips-zero-middle", "overflow-last-positive", "far-overflow"])
def test_pick(weights, target, expected):
    assert ref._pick(weights, target) == expected
    x = np.array([9.0] + weights)  # kernel indices are absolute within [lo, hi)
    n, residual = kernel._pick(x, 1, len(x), target)
    assert (n - 1, residual) == expected


@pytest.mark.parametrize(("u", "expected"), [(0.0, 0), (0.2, 0), (0.25, 2), (0.9, 2), (0.999, 2)],
                         ids=lambda v: str(v))
def test_categorical(u, expected):
    assert ref._categorical([1.0, 0.0, 3.0], u) == expected  # target u·4
    assert kernel._categorical(np.array([1.0, 0.0, 3.0, 9.0]), 3, u) == expected


def test_categorical_frequencies_follow_the_weights():
    g = [0.5, 0.0, 2.0, 1.5]
    rng = np.random.default_rng(11)
    counts = np.bincount([ref._categorical(g, rng.random()) for _ in range(8000)], minlength=4)
    assert counts[1] == 0
    assert stats.chisquare(counts[[0, 2, 3]], 8000 * np.array([0.125, 0.5, 0.375])).pvalue > P_VALUE


# ---------------------------------------------------------------- memories -----------------------

def test_recall_gives_the_sign_of_the_belief_with_the_key():
    memory = [(4, 2.5, 1), (7, -3.0, 2)]
    assert ref._recall(memory, 4) == 1.0
    assert ref._recall(memory, 7) == -1.0
    assert ref._recall(memory, 5) == 0.0
    assert ref._recall([], 4) == 0.0
    memory = kernel_memory(2, [(4, 2.5, 1), (7, -3.0, 2)])
    assert [kernel._recall(memory, key) for key in (4, 7, 5, 0)] == [1.0, -1.0, 0.0, 0.0]


def kernel_memory(capacity, beliefs=()):
    """A kernel memory holding `beliefs` (oldest first), filled through `kernel._upsert`."""
    memory = kernel.new_memory(capacity)
    for belief in beliefs:
        kernel._upsert(memory, *belief)
    return memory


def kernel_beliefs(memory) -> list[tuple[int, float, int]]:
    return [(int(memory.keys[n]), float(memory.fs[n]), int(memory.ts[n]))
            for n in range(memory.count[0])]


class EngineMemory:
    """One engine's memory helpers behind the reference's calls: remember(kind, belief)."""

    def __init__(self, reference: bool, capacity: int) -> None:
        self.reference, self.capacity = reference, capacity
        self.memory = [] if reference else kernel.new_memory(capacity)

    def upsert(self, belief):
        if self.reference:
            ref._upsert(self.memory, belief)
        else:
            kernel._upsert(self.memory, *belief)

    def remember(self, kind, belief):
        if self.reference:
            {"stm": ref._remember_short, "ltm": ref._remember_long}[kind](self.memory, belief,
                                                                            self.capacity)
        else:
            {"stm": kernel._remember_short, "ltm": kernel._remember_long}[kind](
                self.memory, *belief, self.capacity)

    def beliefs(self):
        return list(self.memory) if self.reference else kernel_beliefs(self.memory)


MEMORY_ENGINES = pytest.mark.parametrize("reference", [True, False], ids=["reference", "kernel"])


@MEMORY_ENGINES
def test_upsert_replaces_the_same_key_and_moves_it_to_the_end(reference):
    memory = EngineMemory(reference, capacity=4)
    for belief in [(1, 2.5, 1), (2, -3.0, 2), (3, 4.0, 3), (1, -4.5, 4)]:
        memory.upsert(belief)
    assert memory.beliefs() == [(2, -3.0, 2), (3, 4.0, 3), (1, -4.5, 4)]
    memory.upsert((5, 2.2, 5))
    assert memory.beliefs() == [(2, -3.0, 2), (3, 4.0, 3), (1, -4.5, 4), (5, 2.2, 5)]


def test_kernel_remove_closes_the_gap():
    memory = kernel_memory(3, [(1, 2.5, 1), (2, -3.0, 2), (3, 4.0, 3)])
    kernel._remove(memory, 1)
    assert kernel_beliefs(memory) == [(1, 2.5, 1), (3, 4.0, 3)]


@MEMORY_ENGINES
def test_stm_evicts_the_oldest(reference):
    memory = EngineMemory(reference, capacity=2)
    memory.remember("stm", (1, 2.5, 1))
    memory.remember("stm", (2, -3.0, 2))
    memory.remember("stm", (3, 4.5, 3))  # over capacity: the oldest (key 1) goes, whatever its |f|
    assert memory.beliefs() == [(2, -3.0, 2), (3, 4.5, 3)]
    memory.remember("stm", (2, 2.1, 4))  # same key: replaced and renewed, nothing evicted
    assert memory.beliefs() == [(3, 4.5, 3), (2, 2.1, 4)]
    memory.remember("stm", (4, -2.2, 5))  # key 3 is now the oldest
    assert memory.beliefs() == [(2, 2.1, 4), (4, -2.2, 5)]


@MEMORY_ENGINES
def test_ltm_evicts_the_smallest_magnitude_oldest_first_on_ties(reference):
    memory = EngineMemory(reference, capacity=2)
    memory.remember("ltm", (0, 4.5, 1))
    memory.remember("ltm", (1, -4.2, 2))
    memory.remember("ltm", (2, 4.2, 3))  # |f| 4.2 twice: the older (key 1, t = 2) goes
    assert memory.beliefs() == [(0, 4.5, 1), (2, 4.2, 3)]
    memory.remember("ltm", (3, -4.1, 4))  # the new belief is the least relevant: it evicts itself
    assert memory.beliefs() == [(0, 4.5, 1), (2, 4.2, 3)]
    memory.remember("ltm", (0, -4.05, 5))  # same key: replaced in place of the old one, no eviction
    assert memory.beliefs() == [(2, 4.2, 3), (0, -4.05, 5)]
    memory.remember("ltm", (4, 4.9, 6))  # smallest |f| is now the renewed key 0
    assert memory.beliefs() == [(2, 4.2, 3), (4, 4.9, 6)]


# ---------------------------------------------------------------- attention learning -------------

def test_learn_attention_by_hand():
    w = ref._learn_attention([0.25] * 4, 0, 0.3)  # +0.3 on tuple 0, -0.1 on the others
    assert w == pytest.approx([0.55, 0.15, 0.15, 0.15], abs=1e-15)
    w = ref._learn_attention([0.25] * 4, 2, -0.15)
    assert w == pytest.approx([0.3, 0.3, 0.1, 0.3], abs=1e-15)


def test_learn_attention_clips_at_the_floor_then_renormalises():
    """[A10]: δ = -0.2 on a uniform 1/400 sends w_* below 0; it is floored, then all are
    rescaled."""
    K = 400
    w = ref._learn_attention([1 / K] * K, 7, -0.2)
    others = 1 / K + 0.2 / (K - 1)
    total = ATTENTION_FLOOR + (K - 1) * others
    assert w[7] == pytest.approx(ATTENTION_FLOOR / total, rel=1e-12)
    assert w[0] == pytest.approx(others / total, rel=1e-12)
    assert sum(w) == pytest.approx(1.0, abs=1e-12)
    assert 0 < w[7] < ATTENTION_FLOOR  # the floor holds before the renormalisation, not after


def test_learn_attention_caps_at_one():
    """0.7 + 0.6 is capped at 1, 0.1 − 0.2 floored at 1e−6: the total is 1 + 3e−6."""
    w = ref._learn_attention([0.7, 0.1, 0.1, 0.1], 0, 0.6)
    total = 1.0 + 3 * ATTENTION_FLOOR
    assert w == pytest.approx([1 / total] + [ATTENTION_FLOOR / total] * 3, rel=1e-12)


@pytest.mark.parametrize("m", [1, 5, 100], ids=lambda m: f"K{4 * m}")
def test_attention_weights_stay_normalised_and_positive_over_many_updates_and_match_the_kernel(m):
    K = 4 * m
    rng = np.random.default_rng(m)
    w = [1 / K] * K
    w_kernel = np.full(K, 1 / K)
    for _ in range(400):
        executed = int(rng.integers(K))
        delta = float(rng.choice([-1, 1]) * rng.choice([0.05, 0.2, 1.0, 2.0]) * rng.random())
        before = w[executed]
        w = ref._learn_attention(w, executed, delta)
        kernel._learn_attention(w_kernel, executed, delta)
        assert list(w_kernel) == w
        assert abs(math.fsum(w) - 1.0) < 1e-12
        # clipped at ATTENTION_FLOOR, then divided by a total of at most 1 + |δ| + K·floor
        assert min(w) >= ATTENTION_FLOOR / (1 + abs(delta) + K * ATTENTION_FLOOR)
        assert max(w) <= 1.0
        # w_* rises unless capped at 1, or unless δ is too small to outweigh the others being
        # lifted back to the floor:
        # (b + δ) / (1 + δ + (K - 1)·floor) > b ⇔ δ(1 - b) > b(K - 1)·floor
        lifted = before * (K - 1) * ATTENTION_FLOOR
        if delta > 0 and before + delta <= 1 and delta * (1 - before) > lifted:
            assert w[executed] > before


def test_learn_attention_raises_the_executed_tuple_for_a_positive_delta():
    w = [0.1, 0.2, 0.3, 0.4]
    up = ref._learn_attention(w, 1, 0.06)
    down = ref._learn_attention(w, 1, -0.06)
    assert up[1] > w[1] > down[1]
    assert all(up[n] < w[n] < down[n] for n in (0, 2, 3))


# ---------------------------------------------------------------- module learning ----------------

def test_learn_module_by_hand():
    third = 1 / 3
    W = ref._learn_module([third] * 3, ref.STM, 0.05)
    assert W == pytest.approx([third - 0.025, third + 0.05, third - 0.025], abs=1e-15)
    W = ref._learn_module([0.5, 0.3, 0.2], ref.LTM, -0.05)
    assert W == pytest.approx([0.525, 0.325, 0.15], abs=1e-15)


def test_learn_module_floor():
    W = ref._learn_module([0.002, 0.499, 0.499], ref.ATT, -0.05)
    moved = [MODULE_FLOOR, 0.524, 0.524]
    assert W == pytest.approx([x / sum(moved) for x in moved], rel=1e-12)


def test_module_weights_stay_normalised_over_many_updates_and_match_the_kernel():
    rng = np.random.default_rng(3)
    W = [1 / 3] * 3
    W_kernel = np.full(3, 1 / 3)
    for _ in range(500):
        module = int(rng.integers(3))
        step = 0.05 * float(rng.choice([-1.0, 1.0]))
        W = ref._learn_module(W, module, step)
        kernel._learn_module(W_kernel, module, step)
        assert list(W_kernel) == W
        assert abs(math.fsum(W) - 1.0) < 1e-12
        assert min(W) >= MODULE_FLOOR / (1 + 1.5 * abs(step) + 3 * MODULE_FLOOR)


@pytest.mark.parametrize(("module", "f", "s_sel", "l_sel", "credit"), [
    (ref.ATT, 3.2, 0.0, 0.0, 1.0),
    (ref.ATT, -0.4, 1.0, 2.0, -1.0),
    (ref.ATT, 0.0, 1.0, 2.0, 0.0),
    (ref.STM, 3.2, 0.0, 2.0, 0.0),
    (ref.STM, 3.2, 1.0, 0.0, 1.0),
    (ref.STM, 3.2, -1.0, 0.0, -1.0),
    (ref.STM, -3.2, -1.0, 0.0, 1.0),
    (ref.STM, -3.2, 1.0, 0.0, -1.0),
    (ref.LTM, 4.5, 1.0, 0.0, 0.0),
    (ref.LTM, 4.5, 0.0, 2.0, 1.0),
    (ref.LTM, 4.5, 0.0, -2.0, -1.0),
    (ref.LTM, -4.5, 0.0, -2.0, 1.0),
], ids=["att-positive", "att-negative", "att-zero", "stm-no-belief", "stm-agree-positive",
        "stm-disagree", "stm-agree-negative", "stm-disagree-negative", "ltm-no-belief",
        "ltm-agree", "ltm-disagree", "ltm-agree-negative"])
def test_module_credit(module, f, s_sel, l_sel, credit):
    assert ref._module_credit(module, f, s_sel, l_sel) == credit
    assert kernel._module_credit(module, f, s_sel, l_sel) == credit


# ---------------------------------------------------------------- attention selection ------------

EDGE_VALID = [False, True, False, True]  # only down and right are inside the grid
EDGE_M = 2
EDGE_W = [0.05, 0.10, 0.30, 0.05, 0.02, 0.08, 0.15, 0.25]  # tuples 2, 3 (down), 6, 7 (right)
EDGE_CANDIDATES = (2, 3, 6, 7)


def draws(select, w, valid, m, limit, seed, n):
    rng = np.random.default_rng(seed)
    return [select(w, valid, m, limit, rng) for _ in range(n)]


@pytest.mark.parametrize("limit", [1, 2, 3, 4, 9], ids=lambda a: f"A{a}")
def test_sample_attention_returns_distinct_valid_tuples(limit):
    for taken in draws(ref._sample_attention, EDGE_W, EDGE_VALID, EDGE_M, limit, 0, 300):
        assert len(taken) == min(limit, 4)
        assert len(set(taken)) == len(taken)
        assert set(taken) <= set(EDGE_CANDIDATES)


def test_sample_attention_frequencies_follow_the_weights():
    counts = np.zeros(8)
    for (i,) in draws(ref._sample_attention, EDGE_W, EDGE_VALID, EDGE_M, 1, 1, 10000):
        counts[i] += 1
    expected = np.array([EDGE_W[i] for i in EDGE_CANDIDATES])
    assert counts.sum() == counts[list(EDGE_CANDIDATES)].sum()
    assert stats.chisquare(counts[list(EDGE_CANDIDATES)],
                           10000 * expected / expected.sum()).pvalue > P_VALUE


def test_sample_attention_draws_pairs_without_replacement():
    """P({i, j}) = w_i/W · w_j/(W − w_i) + w_j/W · w_i/(W − w_j), W the valid total."""
    total = sum(EDGE_W[i] for i in EDGE_CANDIDATES)
    pairs = list(itertools.combinations(EDGE_CANDIDATES, 2))
    probability = [EDGE_W[i] / total * EDGE_W[j] / (total - EDGE_W[i])
                   + EDGE_W[j] / total * EDGE_W[i] / (total - EDGE_W[j]) for i, j in pairs]
    taken = draws(ref._sample_attention, EDGE_W, EDGE_VALID, EDGE_M, 2, 2, 10000)
    counts = [sum(1 for t in taken if set(t) == set(pair)) for pair in pairs]
    assert sum(counts) == 10000
    assert stats.chisquare(counts, 10000 * np.array(probability)).pvalue > P_VALUE


@pytest.mark.parametrize("limit", [1, 2, 5], ids=lambda a: f"A{a}")
def test_kernel_sample_attention_draws_like_the_reference(limit):
    w = np.array(EDGE_W)
    valid = np.array(EDGE_VALID)
    rng = np.random.default_rng(5)
    selected = np.zeros(limit, dtype=np.int64)
    held = np.zeros(limit)
    compiled = []
    for _ in range(300):
        n = kernel._sample_attention(w, valid, EDGE_M, limit, rng, selected, held)
        compiled.append(list(selected[:n]))
        assert list(w) == EDGE_W  # the held weights are put back
    assert compiled == draws(ref._sample_attention, EDGE_W, EDGE_VALID, EDGE_M, limit, 5, 300)


@pytest.mark.parametrize(("valid", "limit", "expected"), [
    ([True] * 4, 2, {1, 2}),
    ([True] * 4, 3, {1, 2, 3}),
    ([True, False, True, True], 1, {2}),
    ([True, False, False, True], 2, {3, 0}),
    ([True, False, False, False], 4, {0}),
], ids=["top-two-tied", "top-three", "best-masked", "two-masked", "limit-above-candidates"])
def test_top_attention_takes_the_largest_valid_weights(valid, limit, expected):
    w = [0.1, 0.3, 0.3, 0.2]  # m = 1: tuple = direction
    for seed in range(5):
        assert set(ref._top_attention(w, valid, 1, limit, np.random.default_rng(seed))) == expected


def test_top_attention_breaks_ties_at_random():
    w = [0.1, 0.3, 0.3, 0.2]
    firsts = {ref._top_attention(w, [True] * 4, 1, 1, np.random.default_rng(seed))[0]
              for seed in range(20)}
    assert firsts == {1, 2}


def test_top_attention_uses_the_generator_only_for_ties():
    rng = np.random.default_rng(0)
    state = rng.bit_generator.state
    assert ref._top_attention([0.1, 0.4, 0.3, 0.2], [True] * 4, 1, 2, rng) == [1, 2]
    assert rng.bit_generator.state == state


def test_top_attention_ties_of_uniform_weights_are_uniform():
    """[A32]: uniform initial weights must not always favour direction 0."""
    m, n = 2, 8000
    counts = np.zeros(4 * m)
    rng = np.random.default_rng(9)
    for _ in range(n):
        counts[ref._top_attention([1 / 8] * 8, [True] * 4, m, 2, rng)[0]] += 1
    assert stats.chisquare(counts).pvalue > P_VALUE


@pytest.mark.parametrize(("valid", "limit"), [([True] * 4, 1), ([True] * 4, 3),
                                              ([False, True, True, False], 2)],
                         ids=["A1", "A3", "edge-A2"])
def test_kernel_top_attention_draws_like_the_reference(valid, limit):
    m = 2
    w = [0.1, 0.2, 0.2, 0.05, 0.2, 0.05, 0.1, 0.1]
    rng = np.random.default_rng(13)
    selected = np.zeros(limit, dtype=np.int64)
    weights, held = np.array(w), np.zeros(limit)
    compiled = []
    for _ in range(200):
        n = kernel._top_attention(weights, np.array(valid), m, limit, rng, selected, held)
        compiled.append(list(selected[:n]))
        assert list(weights) == w
    assert compiled == draws(ref._top_attention, w, valid, m, limit, 13, 200)


# ---------------------------------------------------------------- rectify ----------------------

from agent._reference import _rectify  # noqa: E402


def kernel_rectify(g):
    scores = np.array(g + [-7.0])  # the kernel rectifies the first n scores in place
    kernel._rectify(scores, len(g))
    assert scores[-1] == -7.0
    return list(scores[:-1])


def test_rectify_keeps_positives_and_zeroes_negatives():
    assert _rectify([0.5, -0.2, 0.0]) == kernel_rectify([0.5, -0.2, 0.0]) == [0.5, 0.0, 0.0]


def test_rectify_shifts_when_nothing_is_positive():
    assert _rectify([-0.5, -0.2]) == pytest.approx([1e-9, 0.3 + 1e-9])
    assert kernel_rectify([-0.5, -0.2]) == _rectify([-0.5, -0.2])
    assert _rectify([0.0, 0.0]) == kernel_rectify([0.0, 0.0]) == [1e-9, 1e-9]
