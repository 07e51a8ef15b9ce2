"""The compiled step loop: `agent._reference` step for step, in numba.

Same numbered steps, helpers of the same names (inlined by numba), the same random stream and the
same order of floating-point additions; only the data structures differ (fixed arrays instead of
lists; a selected tuple's weight is held aside while §4.2 draws the others), so both loops return
identical `Trace`s for a seed.
A variant (docs/model.md §10) is the integer `KernelParams.variant`, read once per run.
"""

from __future__ import annotations

import functools
from typing import NamedTuple

import numpy as np
from numba import njit

from agent._params import (
    ATTENTION_FLOOR,
    H_MAX,
    KAPPA,
    MODULE_FLOOR,
    RATE_SD,
    REWARD_CENTRE,
    Params,
)
from agent._reference import ATT, CRITICAL, GOOD, LANES, LTM, MODULE_ORDERS, RISK, STM, Trace
from agent._variants import (
    NO_ATTENTION_LEARNING,
    NO_BOTTLENECK,
    NO_FEELING,
    NO_LTM,
    NO_STM,
    NO_WORKSPACE_LEARNING,
)

_DR = np.array([-1, 1, 0, 0], dtype=np.int64)
_DC = np.array([0, 0, -1, 1], dtype=np.int64)
_ORDERS = np.array(MODULE_ORDERS, dtype=np.int64)


class KernelParams(NamedTuple):
    """The `Params` the step loop reads, as a record numba compiles (floats and ints typed)."""

    h0: float
    fatigue: float
    tau_d: float
    tau_c: float
    tau_r: float
    attentional_limit: int
    stm_capacity: int
    beta_s: float
    ltm_capacity: int
    beta_l: float
    lambda_l: float
    lambda_m: float
    lambda_h: float
    eta: float
    variant: int
    """The mechanisms switched off: a mask of `agent._variants` flags, 0 for the full model."""

    @classmethod
    def of(cls, p: Params, variant: int = 0) -> KernelParams:
        """The record of `p`; fixed Python types, so every call hits the same compiled signature."""
        return cls._make([*(int(getattr(p, name)) if name in Params.INTEGER_FIELDS else
                            float(getattr(p, name)) for name in cls._fields[:-1]), int(variant)])


class Memory(NamedTuple):
    """One memory: beliefs (keys[n], fs[n], ts[n]) for n < count[0], oldest first.

    One slot more than the capacity: a belief is inserted before the eviction it may cause.
    """

    keys: np.ndarray
    fs: np.ndarray
    ts: np.ndarray
    count: np.ndarray  # type: ignore[assignment]  # shadows tuple.count, which the kernel never calls


def run_kernel(satisfaction: np.ndarray, start: tuple[int, int], p: Params,
               rng: np.random.Generator, iterations: int, variant: int = 0) -> Trace:
    """`run_reference`, compiled: the same arguments, the same `Trace`."""
    row, col = start
    return _step_loop(satisfaction, row, col, _kernel_params(p, variant), rng, iterations)


@functools.lru_cache(maxsize=64)
def _kernel_params(p: Params, variant: int) -> KernelParams:
    """`KernelParams.of`, remembered: a trial runs one parameter set 180 times."""
    return KernelParams.of(p, variant)


_warm = False


def kernel_ready() -> bool:
    """Whether this process has the compiled kernel loaded (`warm_up` has run)."""
    return _warm


def warm_up() -> None:
    """Compile (or load from cache) before the first timed run, so MTI measures the model."""
    global _warm
    if not _warm:
        sat = np.full((3, 3, 1), 5.0)
        sat.setflags(write=False)  # environments are read-only: the same compiled signature
        run_kernel(sat, (1, 1), Params(), np.random.default_rng(0), 1)
        _warm = True


@njit(cache=True)
def new_memory(capacity: int) -> Memory:
    return Memory(np.zeros(capacity + 1, dtype=np.int64), np.zeros(capacity + 1),
                  np.zeros(capacity + 1, dtype=np.int64), np.zeros(1, dtype=np.int64))


@njit(cache=True)
def _step_loop(sat, row, col, p, rng, iterations):
    """One agent for up to `iterations` steps; the series cut to NI (see `run_reference`)."""
    side, m = sat.shape[0], sat.shape[2]
    K = 4 * m
    limit = K if p.variant & NO_BOTTLENECK else p.attentional_limit  # §10.6
    feel = not p.variant & NO_FEELING
    store_stm, store_ltm = not p.variant & NO_STM, not p.variant & NO_LTM
    learn_attention = not p.variant & NO_ATTENTION_LEARNING
    learn_modules = not p.variant & NO_WORKSPACE_LEARNING
    w = np.full(K, 1.0 / K)
    W = np.full(3, 1.0 / 3)
    h = p.h0
    stm, ltm = new_memory(p.stm_capacity), new_memory(p.ltm_capacity)
    valid = np.zeros(4, dtype=np.bool_)
    selected = np.zeros(limit, dtype=np.int64)
    held = np.zeros(limit)  # §4.2: the weights of the tuples selected so far
    a, s, l, g = np.zeros(limit), np.zeros(limit), np.zeros(limit), np.zeros(limit)  # noqa: E741
    omega, goodness = np.zeros(m), np.zeros(m)
    log = Trace(np.empty(iterations), np.empty(iterations), np.empty(iterations, dtype=np.int64),
                np.empty(iterations, dtype=np.int64), np.empty(iterations, dtype=np.int64),
                np.empty(iterations, dtype=np.int64))
    ni = iterations

    for t in range(1, iterations + 1):
        regime = regime_of(h, p) if feel else GOOD  # §10.7
        h_pre = h
        # 1. Perception: the valid moves.
        for d in range(4):
            valid[d] = 0 <= row + _DR[d] < side and 0 <= col + _DC[d] < side
        # 2. Attention selection.
        if regime == CRITICAL:
            n = _top_attention(w, valid, m, limit, rng, selected, held)
        else:
            n = _sample_attention(w, valid, m, limit, rng, selected, held)
        # 3. Attention importance.
        for j in range(n):
            a[j] = w[selected[j]]
        total = lane_sum(a, 0, n)
        for j in range(n):
            a[j] /= total
        # 4. Memory lookup (memories as before this step).
        for j in range(n):
            s[j] = _recall(stm, selected[j])
            l[j] = 2.0 * _recall(ltm, selected[j])
        # 5. Raw scores.
        for j in range(n):
            g[j] = W[ATT] * a[j] + W[STM] * s[j] + W[LTM] * l[j]
        # 6. Rectify.
        _rectify(g, n)
        # 7. f_h by regime.
        _feeling(g, n, regime)
        # 8. Conscious decision.
        j_star = _categorical(g, n, rng.random())
        i_star = selected[j_star]
        d_star, k_star = i_star // m, i_star % m
        # 9. Move and evaluate.
        row += _DR[d_star]
        col += _DC[d_star]
        f = sat[row, col, k_star] - REWARD_CENTRE
        # 10. Happiness.
        h = min(max(h + f / KAPPA - p.fatigue, 0.0), H_MAX)
        # 11. Death: finish this step, then stop.
        dead = h < p.tau_d
        # 12. Memories, each with its own threshold.
        if abs(f) > p.beta_s and store_stm:  # §10.1
            _remember_short(stm, i_star, f, t, p.stm_capacity)
        if abs(f) > p.beta_l and store_ltm:  # §10.2
            _remember_long(ltm, i_star, f, t, p.ltm_capacity)
        # 13. Attention learning on the executed tuple.
        if regime == CRITICAL:
            r = min(max(1.0 - (h_pre - p.tau_d) / (p.tau_c - p.tau_d), 0.0), 1.0)
        else:
            rate = (p.lambda_l if abs(f) <= p.beta_s else p.lambda_m if abs(f) <= p.beta_l
                    else p.lambda_h)
            r = max(rate + RATE_SD * rng.standard_normal(), 0.0)
        if f != 0 and learn_attention:  # §10.4
            _learn_attention(w, i_star, sign(f) * r)
        # 14. Module learning, in a fresh random order.
        order = int(rng.random() * 6)
        for q in range(3):
            module = _ORDERS[order, q]
            credit = _module_credit(module, f, s[j_star], l[j_star])
            if credit != 0 and learn_modules:  # §10.5
                _learn_module(W, module, p.eta * credit)
        # 15. Log happiness and weighted goodness (updated w, new position).
        for k in range(m):
            omega[k] = w[k] + w[m + k] + w[2 * m + k] + w[3 * m + k]
            goodness[k] = omega[k] * (H_MAX - sat[row, col, k])
        log.happiness[t - 1] = h
        log.wg[t - 1] = lane_sum(goodness, 0, m)
        log.row[t - 1] = row
        log.col[t - 1] = col
        log.executed[t - 1] = i_star
        log.regime[t - 1] = regime
        if dead:
            ni = t
            break
    return Trace(log.happiness[:ni], log.wg[:ni], log.row[:ni], log.col[:ni], log.executed[:ni],
                 log.regime[:ni])


@njit(cache=True, inline="always")
def sign(x: float) -> float:
    return 1.0 if x > 0 else -1.0 if x < 0 else 0.0


@njit(cache=True, inline="always")
def regime_of(h, p) -> int:
    """good h ≥ τr; risk τc < h < τr; critical h ≤ τc [A5]."""
    return GOOD if h >= p.tau_r else CRITICAL if h <= p.tau_c else RISK


@njit(cache=True, inline="always")
def lane_sum(x, lo, hi):
    """The reference's `lane_sum(x[lo:hi])`: LANES interleaved partial sums."""
    s0 = s1 = s2 = s3 = 0.0
    n = lo
    while n + LANES <= hi:
        s0 += x[n]
        s1 += x[n + 1]
        s2 += x[n + 2]
        s3 += x[n + 3]
        n += LANES
    if n < hi:
        s0 += x[n]
    if n + 1 < hi:
        s1 += x[n + 1]
    if n + 2 < hi:
        s2 += x[n + 2]
    return (s0 + s1) + (s2 + s3)


@njit(cache=True, inline="always")
def running_sum(x, lo, hi):
    """The reference's `running_sum(x[lo:hi])`: left to right."""
    total = 0.0
    for n in range(lo, hi):
        total += x[n]
    return total


@njit(cache=True, inline="always")
def _sample_attention(w, valid, m, limit, rng, selected, held):
    """Two-stage weighted sampling without replacement [A8]; fills `selected`, returns the count.

    A drawn tuple's weight is set to 0 until the draws are done (`_hold`), so later picks pass it by
    as the reference's do, at no cost per entry scanned; `held` keeps the weights to put back.
    """
    block = np.zeros(4)
    left = np.zeros(4, dtype=np.int64)
    for d in range(4):
        if valid[d]:
            block[d] = lane_sum(w, d * m, (d + 1) * m)
            left[d] = m
    n_take = min(limit, left[0] + left[1] + left[2] + left[3])
    for j in range(n_take):
        d, target = _pick(block, 0, 4, rng.random() * running_sum(block, 0, 4))
        i, _ = _pick(w, d * m, (d + 1) * m, target)
        _hold(w, i, selected, held, j)
        left[d] -= 1
        block[d] = block[d] - held[j] if left[d] > 0 else 0.0
    _put_back(w, selected, held, n_take)
    return n_take


@njit(cache=True, inline="always")
def _hold(w, i, selected, held, j):
    """Select tuple i as the j-th: its weight goes to held[j] and w[i] to 0 until `_put_back`."""
    selected[j] = i
    held[j] = w[i]
    w[i] = 0.0


@njit(cache=True, inline="always")
def _put_back(w, selected, held, n):
    for j in range(n):
        w[selected[j]] = held[j]


@njit(cache=True, inline="always")
def _pick(x, lo, hi, target):
    """Index in [lo, hi) whose running sum first exceeds target, and target less the sum before it.

    On rounding overflow the last positive entry.
    """
    running = 0.0
    last = -1
    for n in range(lo, hi):
        v = x[n]
        if target < running + v:
            return n, target - running
        running += v
        if v > 0:
            last = n
    return last, x[last]


@njit(cache=True, inline="always")
def _top_attention(w, valid, m, limit, rng, selected, held):
    """The top-A valid tuples by weight, ties broken at random [A32]; returns the count.

    Taken tuples are held at weight 0 as in `_sample_attention`; every other weight is positive
    (the floor of §4.13), so 0 marks exactly the taken ones.
    """
    n_candidates = 0
    for d in range(4):
        if valid[d]:
            n_candidates += m
    n_take = min(limit, n_candidates)
    for j in range(n_take):
        best = 0.0
        ties = 0
        for i in range(4 * m):
            if not valid[i // m] or w[i] == 0.0:
                continue
            if w[i] > best:
                best = w[i]
                ties = 1
            elif w[i] == best:
                ties += 1
        chosen = int(rng.random() * ties) if ties > 1 else 0
        for i in range(4 * m):
            if valid[i // m] and w[i] == best:
                if chosen == 0:
                    _hold(w, i, selected, held, j)
                    break
                chosen -= 1
    _put_back(w, selected, held, n_take)
    return n_take


@njit(cache=True, inline="always")
def _recall(memory, key) -> float:
    """sign(f) of the belief with this key, 0 if there is none."""
    for n in range(memory.count[0]):
        if memory.keys[n] == key:
            return sign(memory.fs[n])
    return 0.0


@njit(cache=True, inline="always")
def _rectify(g, n):
    """Keep positive scores (negatives to 0); if none is positive, shift so the lowest is 1e−9."""
    positive = False
    low = g[0]
    for j in range(n):
        positive = positive or g[j] > 0
        low = min(low, g[j])
    for j in range(n):
        g[j] = max(g[j], 0.0) if positive else g[j] - low + 1e-9


@njit(cache=True, inline="always")
def _feeling(g, n, regime):
    """f_h: good unchanged; risk best ×2, worst ×0.5; critical best 1, rest 0 (first wins ties)."""
    if regime == GOOD:
        return
    best = worst = 0
    for j in range(1, n):
        if g[j] > g[best]:
            best = j
        if g[j] < g[worst]:
            worst = j
    if regime == CRITICAL:
        for j in range(n):
            g[j] = 1.0 if j == best else 0.0
    elif g[best] != g[worst]:
        g[best] *= 2.0
        g[worst] *= 0.5


@njit(cache=True, inline="always")
def _categorical(g, n, u):
    return _pick(g, 0, n, u * running_sum(g, 0, n))[0]


@njit(cache=True, inline="always")
def _remove(memory, n):
    """Drop belief n, closing the gap."""
    count = memory.count[0]
    for q in range(n, count - 1):
        memory.keys[q] = memory.keys[q + 1]
        memory.fs[q] = memory.fs[q + 1]
        memory.ts[q] = memory.ts[q + 1]
    memory.count[0] = count - 1


@njit(cache=True, inline="always")
def _upsert(memory, key, f, t):
    """Drop a belief with the same key, append the new one [A14]."""
    for n in range(memory.count[0]):
        if memory.keys[n] == key:
            _remove(memory, n)
            break
    count = memory.count[0]
    memory.keys[count] = key
    memory.fs[count] = f
    memory.ts[count] = t
    memory.count[0] = count + 1


@njit(cache=True, inline="always")
def _remember_short(stm, key, f, t, capacity):
    """STM: upsert, then evict the oldest beyond capacity (FIFO)."""
    _upsert(stm, key, f, t)
    if stm.count[0] > capacity:
        _remove(stm, 0)


@njit(cache=True, inline="always")
def _remember_long(ltm, key, f, t, capacity):
    """LTM: upsert, then evict the least relevant (smallest |f|, oldest first): maybe the new."""
    _upsert(ltm, key, f, t)
    if ltm.count[0] > capacity:
        worst = 0
        for n in range(1, ltm.count[0]):
            a, b = abs(ltm.fs[n]), abs(ltm.fs[worst])
            if a < b or (a == b and ltm.ts[n] < ltm.ts[worst]):
                worst = n
        _remove(ltm, worst)


@njit(cache=True, inline="always")
def _learn_attention(w, executed, delta):
    """w_* += δ, every other −= δ/(K−1), clip to [1e−6, 1], renormalise [A10]."""
    K = len(w)
    share = delta / (K - 1)
    for i in range(K):
        w[i] = min(max(w[i] + (delta if i == executed else -share), ATTENTION_FLOOR), 1.0)
    total = lane_sum(w, 0, K)
    for i in range(K):
        w[i] /= total


@njit(cache=True, inline="always")
def _module_credit(module, f, s_sel, l_sel) -> float:
    """σ: att by sign(f); a memory by whether its recalled sign agreed with f (0 if none)."""
    if module == ATT:
        return sign(f)
    recalled = s_sel if module == STM else l_sel
    if recalled == 0:
        return 0.0
    return 1.0 if sign(recalled) == sign(f) else -1.0


@njit(cache=True, inline="always")
def _learn_module(W, module, step):
    """W_mod += ησ, the other two −= ησ/2, clip to [1e−3, 1], renormalise."""
    for n in range(3):
        W[n] = min(max(W[n] + (step if n == module else -step / 2), MODULE_FLOOR), 1.0)
    total = (W[0] + W[1]) + W[2]
    for n in range(3):
        W[n] /= total
