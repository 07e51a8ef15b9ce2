"""The readable definition of one run: docs/model.md §4, step by step, in plain Python.

`agent._kernel` is the compiled version of this file. Both draw from the agent's generator in the
same order and add floating-point numbers in the same order (see `lane_sum`), so for the same seed
they produce identical series; `tests/agent/test_kernel.py` holds them to that.

Random stream, per iteration: selection (one `random()` per sampled tuple, or per tie broken when
critical), one `random()` for the conscious decision, one `standard_normal()` for the learning rate
outside the critical regime, one `random()` for the order of the module updates. A variant
(docs/model.md §10) changes the regime or skips parts of steps 2, 12, 13 and 14, and keeps these
draws (but for the selection's, §10.6).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

import numpy as np

from agent._params import (
    ATTENTION_FLOOR,
    H_MAX,
    KAPPA,
    MODULE_FLOOR,
    RATE_SD,
    REWARD_CENTRE,
    Params,
)
from agent._variants import (
    NO_ATTENTION_LEARNING,
    NO_BOTTLENECK,
    NO_FEELING,
    NO_LTM,
    NO_STM,
    NO_WORKSPACE_LEARNING,
)

DIRECTIONS = ((-1, 0), (1, 0), (0, -1), (0, 1))
"""up, down, left, right as (row, column) offsets."""
GOOD, RISK, CRITICAL = 0, 1, 2
ATT, STM, LTM = 0, 1, 2
MODULE_ORDERS = ((0, 1, 2), (0, 2, 1), (1, 0, 2), (1, 2, 0), (2, 0, 1), (2, 1, 0))
LANES = 4


class Trace(NamedTuple):
    """What either loop returns: per-iteration series of one run, length NI (index t−1 = step t)."""

    happiness: np.ndarray
    """h after the step (float)."""
    wg: np.ndarray
    """WG_t (float)."""
    row: np.ndarray
    """The cell after the move (int)."""
    col: np.ndarray
    executed: np.ndarray
    """Index i* = d·m + k of the executed tuple (int)."""
    regime: np.ndarray
    """Start-of-step regime: GOOD, RISK or CRITICAL (int)."""


class Step(NamedTuple):
    """The state at the end of step t, for `run_reference`'s `observe` (copies, safe to keep)."""

    t: int
    h: float
    w: tuple[float, ...]
    """Attention weights after §4.13."""
    W: tuple[float, float, float]
    """Module weights (att, stm, ltm) after §4.14."""
    stm: tuple[tuple[int, float, int], ...]
    """Short-term memory beliefs (key, f, t), oldest first, after §4.12."""
    ltm: tuple[tuple[int, float, int], ...]
    selected: tuple[int, ...]
    """The tuples §4.2 passed to the workspace, in selection order."""
    credits: tuple[float, float, float]
    """Each module's credit σ of §4.14 (att, stm, ltm)."""


def lane_sum(values: list[float]) -> float:
    """Sum in LANES interleaved partial sums, then ((s0 + s1) + (s2 + s3)).

    A fixed order the compiled kernel can pipeline; the reference uses it too so both agree exactly.
    """
    lanes = [0.0] * LANES
    for n, v in enumerate(values):
        lanes[n % LANES] += v
    return (lanes[0] + lanes[1]) + (lanes[2] + lanes[3])


def running_sum(values: list[float]) -> float:
    """Left-to-right sum (Python 3.12's `sum` compensates, so it is not used for floats)."""
    total = 0.0
    for v in values:
        total += v
    return total


def sign(x: float) -> float:
    return 1.0 if x > 0 else -1.0 if x < 0 else 0.0


def regime_of(h: float, p: Params) -> int:
    """good h ≥ τr; risk τc < h < τr; critical h ≤ τc [A5]."""
    return GOOD if h >= p.tau_r else CRITICAL if h <= p.tau_c else RISK


def run_reference(satisfaction: np.ndarray, start: tuple[int, int], p: Params,
                  rng: np.random.Generator, iterations: int, variant: int = 0,
                  observe: Callable[[Step], None] | None = None) -> Trace:
    """Run one agent from `start` for up to `iterations` steps; its series, cut to NI.

    `variant` is the mask of mechanisms switched off (`agent._variants`, docs/model.md §10);
    `observe`, if given, sees the `Step` state at the end of every step.
    """
    side, _, m = satisfaction.shape
    K = 4 * m
    limit = K if variant & NO_BOTTLENECK else p.attentional_limit  # §10.6
    w = [1.0 / K] * K  # attention weights over tuples i = d·m + k
    W = [1.0 / 3, 1.0 / 3, 1.0 / 3]  # module weights (att, stm, ltm)
    h = p.h0
    stm: list[tuple[int, float, int]] = []  # beliefs (key, f, t), oldest first
    ltm: list[tuple[int, float, int]] = []
    row, col = start
    log: list[list[float]] = [[] for _ in Trace._fields]

    for t in range(1, iterations + 1):
        regime = GOOD if variant & NO_FEELING else regime_of(h, p)  # §10.7
        h_pre = h
        # 1. Perception: the valid moves (perceived values are not used [A9]).
        valid = [0 <= row + dr < side and 0 <= col + dc < side for dr, dc in DIRECTIONS]
        # 2. Attention selection.
        if regime == CRITICAL:
            selected = _top_attention(w, valid, m, limit, rng)
        else:
            selected = _sample_attention(w, valid, m, limit, rng)
        # 3. Attention importance.
        total = lane_sum([w[i] for i in selected])
        a = [w[i] / total for i in selected]
        # 4. Memory lookup (memories as before this step).
        s = [_recall(stm, i) for i in selected]
        l = [2.0 * _recall(ltm, i) for i in selected]  # noqa: E741 — the spec's l, the LTM score
        # 5. Raw scores.
        g = [W[ATT] * a[j] + W[STM] * s[j] + W[LTM] * l[j] for j in range(len(selected))]
        # 6. Rectify [A11].
        g = _rectify(g)
        # 7. f_h by regime.
        g = _feeling(g, regime)
        # 8. Conscious decision: sample j* with probability g / Σg [A12].
        j_star = _categorical(g, rng.random())
        i_star = selected[j_star]
        d_star, k_star = divmod(i_star, m)
        # 9. Move and evaluate.
        row, col = row + DIRECTIONS[d_star][0], col + DIRECTIONS[d_star][1]
        f = float(satisfaction[row, col, k_star]) - REWARD_CENTRE
        # 10. Happiness.
        h = min(max(h + f / KAPPA - p.fatigue, 0.0), H_MAX)
        # 11. Death: finish this step, then stop.
        dead = h < p.tau_d
        # 12. Memories, each with its own threshold [A13-A15].
        if abs(f) > p.beta_s and not variant & NO_STM:  # §10.1
            _remember_short(stm, (i_star, f, t), p.stm_capacity)
        if abs(f) > p.beta_l and not variant & NO_LTM:  # §10.2
            _remember_long(ltm, (i_star, f, t), p.ltm_capacity)
        # 13. Attention learning on the executed tuple.
        if regime == CRITICAL:
            r = min(max(1.0 - (h_pre - p.tau_d) / (p.tau_c - p.tau_d), 0.0), 1.0)
        else:
            rate = (p.lambda_l if abs(f) <= p.beta_s else
                    p.lambda_m if abs(f) <= p.beta_l else p.lambda_h)
            r = max(rate + RATE_SD * rng.standard_normal(), 0.0)
        if f != 0 and not variant & NO_ATTENTION_LEARNING:  # §10.4
            w = _learn_attention(w, i_star, sign(f) * r)
        # 14. Module learning, in a fresh random order [A20, A30].
        credits = [0.0, 0.0, 0.0]
        for module in MODULE_ORDERS[int(rng.random() * 6)]:
            credits[module] = credit = _module_credit(module, f, s[j_star], l[j_star])
            if credit != 0 and not variant & NO_WORKSPACE_LEARNING:  # §10.5
                W = _learn_module(W, module, p.eta * credit)
        # 15. Log happiness and weighted goodness (updated w, new position).
        omega = [w[k] + w[m + k] + w[2 * m + k] + w[3 * m + k] for k in range(m)]
        wg = lane_sum([omega[k] * (H_MAX - float(satisfaction[row, col, k])) for k in range(m)])
        for series, value in zip(log, (h, wg, row, col, i_star, regime), strict=True):
            series.append(value)
        if observe is not None:
            observe(Step(t, h, tuple(w), (W[0], W[1], W[2]), tuple(stm), tuple(ltm),
                         tuple(selected), (credits[0], credits[1], credits[2])))
        if dead:
            break
    return Trace(*(np.asarray(series) for series in log))


def _sample_attention(w: list[float], valid: list[bool], m: int, limit: int,
                      rng: np.random.Generator) -> list[int]:
    """A distinct valid tuples drawn with probability ∝ w, without replacement [A8].

    Drawn in two stages that multiply to w_i / Σw: a direction by its share of the weight, then a
    magnitude within it (the kernel scans m weights rather than 4m).
    """
    taken: list[int] = []
    block = [lane_sum(w[d * m:(d + 1) * m]) if valid[d] else 0.0 for d in range(4)]
    left = [m if valid[d] else 0 for d in range(4)]
    for _ in range(min(limit, left[0] + left[1] + left[2] + left[3])):
        d, target = _pick(block, rng.random() * running_sum(block))
        lo = d * m
        k, _ = _pick([0.0 if lo + k in taken else w[lo + k] for k in range(m)], target)
        taken.append(lo + k)
        left[d] -= 1
        block[d] = block[d] - w[lo + k] if left[d] else 0.0
    return taken


def _pick(weights: list[float], target: float) -> tuple[int, float]:
    """The first index whose running sum exceeds target, and target less the sum before it.

    When rounding leaves target at or above the total, the last positive weight is taken.
    """
    running = 0.0
    for n, x in enumerate(weights):
        if target < running + x:
            return n, target - running
        running += x
    last = max(n for n, x in enumerate(weights) if x > 0)
    return last, weights[last]


def _top_attention(w: list[float], valid: list[bool], m: int, limit: int,
                   rng: np.random.Generator) -> list[int]:
    """The top-A valid tuples by weight, ties broken at random [A32]."""
    taken: list[int] = []
    candidates = [i for i in range(4 * m) if valid[i // m]]
    for _ in range(min(limit, len(candidates))):
        best = max(w[i] for i in candidates if i not in taken)
        ties = [i for i in candidates if i not in taken and w[i] == best]
        taken.append(ties[int(rng.random() * len(ties))] if len(ties) > 1 else ties[0])
    return taken


def _recall(memory: list[tuple[int, float, int]], key: int) -> float:
    """sign(f) of the belief with this key, 0 if there is none."""
    for belief_key, f, _ in memory:
        if belief_key == key:
            return sign(f)
    return 0.0


def _rectify(g: list[float]) -> list[float]:
    """Keep positive scores (negatives to 0); if none is positive, shift so the lowest is 1e−9."""
    if any(x > 0 for x in g):
        return [max(x, 0.0) for x in g]
    low = min(g)
    return [x - low + 1e-9 for x in g]


def _feeling(g: list[float], regime: int) -> list[float]:
    """f_h: good unchanged; risk best ×2, worst ×0.5; critical best 1, rest 0 (first wins ties)."""
    if regime == GOOD:
        return g
    best = g.index(max(g))
    if regime == CRITICAL:
        return [1.0 if j == best else 0.0 for j in range(len(g))]
    worst = g.index(min(g))
    g = list(g)
    if g[best] != g[worst]:
        g[best] *= 2.0
        g[worst] *= 0.5
    return g


def _categorical(g: list[float], u: float) -> int:
    return _pick(g, u * running_sum(g))[0]


def _upsert(memory: list[tuple[int, float, int]], belief: tuple[int, float, int]) -> None:
    """Drop a belief with the same key, append the new one [A14]."""
    memory[:] = [b for b in memory if b[0] != belief[0]]
    memory.append(belief)


def _remember_short(stm: list[tuple[int, float, int]], belief: tuple[int, float, int],
                    capacity: int) -> None:
    """STM: upsert, then evict the oldest beyond capacity (FIFO)."""
    _upsert(stm, belief)
    if len(stm) > capacity:
        stm.pop(0)


def _remember_long(ltm: list[tuple[int, float, int]], belief: tuple[int, float, int],
                   capacity: int) -> None:
    """LTM: upsert, then evict the least relevant (smallest |f|, the oldest first): maybe the new
    one."""
    _upsert(ltm, belief)
    if len(ltm) > capacity:
        ltm.pop(min(range(len(ltm)), key=lambda n: (abs(ltm[n][1]), ltm[n][2])))


def _learn_attention(w: list[float], executed: int, delta: float) -> list[float]:
    """w_* += δ, every other −= δ/(K−1), clip to [1e−6, 1], renormalise [A10]."""
    share = delta / (len(w) - 1)
    moved = [min(max(x + (delta if n == executed else -share), ATTENTION_FLOOR), 1.0)
             for n, x in enumerate(w)]
    total = lane_sum(moved)
    return [x / total for x in moved]


def _module_credit(module: int, f: float, s_sel: float, l_sel: float) -> float:
    """σ: att by sign(f); a memory by whether its recalled sign agreed with f (0 if none)."""
    if module == ATT:
        return sign(f)
    recalled = s_sel if module == STM else l_sel
    if recalled == 0:
        return 0.0
    return 1.0 if sign(recalled) == sign(f) else -1.0


def _learn_module(W: list[float], module: int, step: float) -> list[float]:
    """W_mod += ησ, the other two −= ησ/2, clip to [1e−3, 1], renormalise."""
    moved = [min(max(x + (step if n == module else -step / 2), MODULE_FLOOR), 1.0)
             for n, x in enumerate(W)]
    total = (moved[0] + moved[1]) + moved[2]
    return [x / total for x in moved]
