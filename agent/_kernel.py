"""The compiled step loop: `agent._reference` step for step, in numba.

Same numbering, same random stream, same order of floating-point additions; only the data
structures differ (fixed arrays instead of lists), so both give identical series for a seed.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from agent._params import (ATTENTION_FLOOR, H_MAX, KAPPA, MODULE_FLOOR, RATE_SD, REWARD_CENTRE,
                           Params)
from agent._reference import CRITICAL, GOOD, LANES, MODULE_ORDERS, RISK

_DR = np.array([-1, 1, 0, 0], dtype=np.int64)
_DC = np.array([0, 0, -1, 1], dtype=np.int64)
_ORDERS = np.array(MODULE_ORDERS, dtype=np.int64)


def pack(p: Params) -> np.ndarray:
    """The parameters as the float vector the kernel reads (order of `_P_*` below)."""
    return np.array([p.h0, p.fatigue, p.tau_d, p.tau_c, p.tau_r, p.attentional_limit,
                     p.stm_capacity, p.beta_s, p.ltm_capacity, p.beta_l, p.lambda_l, p.lambda_m,
                     p.lambda_h, p.eta], dtype=np.float64)


_warm = False


def warm_up() -> None:
    """Compile (or load from cache) before the first timed run, so MTI measures the model."""
    global _warm
    if not _warm:
        sat = np.full((3, 3, 1), 5.0)
        sat.setflags(write=False)  # environments are read-only: the same compiled signature
        out = [np.empty(1) for _ in range(2)] + [np.empty(1, dtype=np.int64) for _ in range(4)]
        run_kernel(sat, 1, 1, pack(Params()), np.random.default_rng(0), 1, *out)
        _warm = True


@njit(cache=True, inline="always")
def _sign(x: float) -> float:
    return 1.0 if x > 0 else -1.0 if x < 0 else 0.0


@njit(cache=True, inline="always")
def _lane_sum(x, lo, hi):
    """`lane_sum(x[lo:hi])` of the reference: LANES interleaved partial sums."""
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


@njit(cache=True)
def _pick(x, lo, hi, target, skip, n_skip):
    """Index in [lo, hi) whose running sum first exceeds target (entries in skip count as 0).

    Returns (index, residual target); on rounding overflow the last positive entry.
    """
    running = 0.0
    last = -1
    for n in range(lo, hi):
        v = x[n]
        for s in range(n_skip):
            if skip[s] == n:
                v = 0.0
        if target < running + v:
            return n, target - running
        running += v
        if v > 0:
            last = n
    v = x[last]
    return last, v


@njit(cache=True)
def _sample_attention(w, valid, m, limit, rng, selected):
    """Two-stage weighted sampling without replacement; fills `selected`, returns the count."""
    block = np.zeros(4)
    left = np.zeros(4, dtype=np.int64)
    for d in range(4):
        if valid[d]:
            block[d] = _lane_sum(w, d * m, (d + 1) * m)
            left[d] = m
    n_take = min(limit, left[0] + left[1] + left[2] + left[3])
    for j in range(n_take):
        total = 0.0
        for d in range(4):
            total += block[d]
        d, target = _pick(block, 0, 4, rng.random() * total, selected, 0)
        i, _ = _pick(w, d * m, (d + 1) * m, target, selected, j)
        selected[j] = i
        left[d] -= 1
        block[d] = block[d] - w[i] if left[d] > 0 else 0.0
    return n_take


@njit(cache=True)
def _top_attention(w, valid, m, limit, rng, selected):
    """Top-A valid tuples by weight, ties broken at random; returns the count."""
    n_cand = 0
    for d in range(4):
        if valid[d]:
            n_cand += m
    n_take = min(limit, n_cand)
    for j in range(n_take):
        best = -1.0
        ties = 0
        for i in range(4 * m):
            if not valid[i // m] or _in(selected, j, i):
                continue
            if w[i] > best:
                best = w[i]
                ties = 1
            elif w[i] == best:
                ties += 1
        chosen = int(rng.random() * ties) if ties > 1 else 0
        for i in range(4 * m):
            if valid[i // m] and not _in(selected, j, i) and w[i] == best:
                if chosen == 0:
                    selected[j] = i
                    break
                chosen -= 1
    return n_take


@njit(cache=True, inline="always")
def _in(array, n, value) -> bool:
    for s in range(n):
        if array[s] == value:
            return True
    return False


@njit(cache=True)
def _recall(keys, fs, count, key) -> float:
    for n in range(count):
        if keys[n] == key:
            return _sign(fs[n])
    return 0.0


@njit(cache=True)
def _remove(keys, fs, ts, count, n) -> int:
    for q in range(n, count - 1):
        keys[q] = keys[q + 1]
        fs[q] = fs[q + 1]
        ts[q] = ts[q + 1]
    return count - 1


@njit(cache=True)
def _upsert(keys, fs, ts, count, key, f, t) -> int:
    for n in range(count):
        if keys[n] == key:
            count = _remove(keys, fs, ts, count, n)
            break
    keys[count] = key
    fs[count] = f
    ts[count] = t
    return count + 1


@njit(cache=True)
def _evict_least_relevant(keys, fs, ts, count) -> int:
    worst = 0
    for n in range(1, count):
        a, b = abs(fs[n]), abs(fs[worst])
        if a < b or (a == b and ts[n] < ts[worst]):
            worst = n
    return _remove(keys, fs, ts, count, worst)


@njit(cache=True)
def _learn_module(W, module, step):
    for n in range(3):
        v = W[n] + (step if n == module else -step / 2)
        W[n] = min(max(v, MODULE_FLOOR), 1.0)
    total = (W[0] + W[1]) + W[2]
    for n in range(3):
        W[n] /= total


@njit(cache=True)
def run_kernel(sat, row, col, P, rng, iterations, out_h, out_wg, out_row, out_col, out_tuple,
               out_regime) -> int:
    """One agent for up to `iterations` steps; fills the out_* series and returns NI."""
    side, m = sat.shape[0], sat.shape[2]
    K = 4 * m
    h0, fatigue, tau_d, tau_c, tau_r = P[0], P[1], P[2], P[3], P[4]
    limit, stm_cap, beta_s, ltm_cap, beta_l = int(P[5]), int(P[6]), P[7], int(P[8]), P[9]
    lambda_l, lambda_m, lambda_h, eta = P[10], P[11], P[12], P[13]

    w = np.full(K, 1.0 / K)
    W = np.full(3, 1.0 / 3)
    h = h0
    stm_k = np.zeros(stm_cap + 1, dtype=np.int64)
    stm_f = np.zeros(stm_cap + 1)
    stm_t = np.zeros(stm_cap + 1, dtype=np.int64)
    ltm_k = np.zeros(ltm_cap + 1, dtype=np.int64)
    ltm_f = np.zeros(ltm_cap + 1)
    ltm_t = np.zeros(ltm_cap + 1, dtype=np.int64)
    n_stm = n_ltm = 0
    valid = np.zeros(4, dtype=np.bool_)
    selected = np.zeros(max(limit, 1), dtype=np.int64)
    a = np.zeros(limit)
    s = np.zeros(limit)
    l = np.zeros(limit)
    g = np.zeros(limit)
    omega = np.zeros(m)

    for t in range(1, iterations + 1):
        regime = GOOD if h >= tau_r else CRITICAL if h <= tau_c else RISK
        h_pre = h
        # 1. Perception.
        for d in range(4):
            r2, c2 = row + _DR[d], col + _DC[d]
            valid[d] = 0 <= r2 < side and 0 <= c2 < side
        # 2. Attention selection.
        if regime == CRITICAL:
            n = _top_attention(w, valid, m, limit, rng, selected)
        else:
            n = _sample_attention(w, valid, m, limit, rng, selected)
        # 3. Attention importance.
        for j in range(n):
            a[j] = w[selected[j]]
        total = _lane_sum(a, 0, n)
        for j in range(n):
            a[j] = w[selected[j]] / total
        # 4.-5. Memory lookup and raw scores.
        any_positive = False
        for j in range(n):
            s[j] = _recall(stm_k, stm_f, n_stm, selected[j])
            l[j] = 2.0 * _recall(ltm_k, ltm_f, n_ltm, selected[j])
            g[j] = W[0] * a[j] + W[1] * s[j] + W[2] * l[j]
            any_positive = any_positive or g[j] > 0
        # 6. Rectify.
        low = g[0]
        for j in range(1, n):
            low = min(low, g[j])
        for j in range(n):
            g[j] = max(g[j], 0.0) if any_positive else g[j] - low + 1e-9
        # 7. f_h by regime (first index wins ties).
        if regime != GOOD:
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
        # 8. Conscious decision.
        gsum = 0.0
        for j in range(n):
            gsum += g[j]
        j_star, _ = _pick(g, 0, n, rng.random() * gsum, selected, 0)
        i_star = selected[j_star]
        d_star, k_star = i_star // m, i_star % m
        # 9. Move and evaluate.
        row += _DR[d_star]
        col += _DC[d_star]
        f = sat[row, col, k_star] - REWARD_CENTRE
        # 10. Happiness.
        h = min(max(h + f / KAPPA - fatigue, 0.0), H_MAX)
        # 11. Death.
        dead = h < tau_d
        # 12. Memories.
        if abs(f) > beta_s:
            n_stm = _upsert(stm_k, stm_f, stm_t, n_stm, i_star, f, t)
            if n_stm > stm_cap:
                n_stm = _remove(stm_k, stm_f, stm_t, n_stm, 0)
        if abs(f) > beta_l:
            n_ltm = _upsert(ltm_k, ltm_f, ltm_t, n_ltm, i_star, f, t)
            if n_ltm > ltm_cap:
                n_ltm = _evict_least_relevant(ltm_k, ltm_f, ltm_t, n_ltm)
        # 13. Attention learning.
        if regime == CRITICAL:
            r = min(max(1.0 - (h_pre - tau_d) / (tau_c - tau_d), 0.0), 1.0)
        else:
            rate = lambda_l if abs(f) <= beta_s else lambda_m if abs(f) <= beta_l else lambda_h
            r = max(rate + RATE_SD * rng.standard_normal(), 0.0)
        if f != 0:
            delta = _sign(f) * r
            share = delta / (K - 1)
            for i in range(K):
                v = w[i] + (delta if i == i_star else -share)
                w[i] = min(max(v, ATTENTION_FLOOR), 1.0)
            total = _lane_sum(w, 0, K)
            for i in range(K):
                w[i] /= total
        # 14. Module learning.
        order = int(rng.random() * 6)
        for q in range(3):
            module = _ORDERS[order, q]
            if module == 0:
                credit = _sign(f)
            else:
                recalled = s[j_star] if module == 1 else l[j_star]
                credit = 0.0 if recalled == 0 else (1.0 if _sign(recalled) == _sign(f) else -1.0)
            if credit != 0:
                _learn_module(W, module, eta * credit)
        # 15. Log.
        for k in range(m):
            omega[k] = w[k] + w[m + k] + w[2 * m + k] + w[3 * m + k]
        s0 = s1 = s2 = s3 = 0.0
        k = 0
        while k + LANES <= m:
            s0 += omega[k] * (H_MAX - sat[row, col, k])
            s1 += omega[k + 1] * (H_MAX - sat[row, col, k + 1])
            s2 += omega[k + 2] * (H_MAX - sat[row, col, k + 2])
            s3 += omega[k + 3] * (H_MAX - sat[row, col, k + 3])
            k += LANES
        if k < m:
            s0 += omega[k] * (H_MAX - sat[row, col, k])
        if k + 1 < m:
            s1 += omega[k + 1] * (H_MAX - sat[row, col, k + 1])
        if k + 2 < m:
            s2 += omega[k + 2] * (H_MAX - sat[row, col, k + 2])
        out_h[t - 1] = h
        out_wg[t - 1] = (s0 + s1) + (s2 + s3)
        out_row[t - 1] = row
        out_col[t - 1] = col
        out_tuple[t - 1] = i_star
        out_regime[t - 1] = regime
        if dead:
            return t
    return iterations
