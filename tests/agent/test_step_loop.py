"""The step loop (docs/model.md §4-5) in hand-built worlds where every quantity can be worked out.

A world whose magnitude k feels the same c_k in every cell makes f = c_k* − 5 known at each step,
whatever the agent does. With m = 1, ω = 1 and WG_t = 10 − c. With m = 2 and the layers at 5 ± x,
WG after one step reveals the learning rate r of that step (see `executed_rate`). Both engines
(the reference and the kernel) are held to the same hand-computed values.
"""

from __future__ import annotations

import numpy as np
import pytest

from agent import SUITE, Params, make_environment, simulate
from agent._reference import CRITICAL, DIRECTIONS, GOOD, RISK, Trace, run_reference

ENGINES = pytest.mark.parametrize("reference", [True, False], ids=["reference", "kernel"])


def run(env, params, seed, reference, iterations=None):
    return simulate(env, params, seed=seed, iterations=iterations, record=True, reference=reference)


# ---------------------------------------------------------------- happiness, death, metrics ------

RISING_H = [min(5 + 0.2 * t, 10.0) for t in range(1, 101)]  # f = +3: h += 0.3 − 0.1, clipped at 10


@ENGINES
def test_constant_good_world_raises_happiness_to_the_clip(hand_env, layers, initial, reference):
    r = run(hand_env(layers(3, 8.0)), initial, 1, reference)
    h = r.series.happiness
    np.testing.assert_allclose(h, RISING_H, rtol=0, atol=1e-9)
    assert (h[25:] == 10.0).all()  # clipped, exactly, from t = 26 on
    assert (r.series.regime == GOOD).all()


@ENGINES
def test_metrics_of_the_constant_good_world(hand_env, layers, initial, reference):
    r = run(hand_env(layers(3, 8.0)), initial, 2, reference)
    # 24 steps 5.2 … 9.8 (sum 120 + 0.2·300 = 180) and 76 steps at 10: mean 940 / 100
    assert r.MH == pytest.approx(9.4, abs=1e-9)
    assert r.HSD == pytest.approx(np.std(RISING_H), abs=1e-9)  # population std (ddof 0)
    assert r.HSD != pytest.approx(np.std(RISING_H, ddof=1), abs=1e-6)
    assert (r.FH, r.NI, r.died) == (10.0, 100, False)
    # m = 1: ω_0 = Σ w = 1, so WG_t = 10 − 8 at every step
    np.testing.assert_allclose(r.series.wg, 2.0, rtol=0, atol=1e-12)
    assert r.MWG == pytest.approx(2.0, abs=1e-12) and r.WGFP == pytest.approx(2.0, abs=1e-12)
    assert r.MTI > 0


DYING_H = [4.45, 3.9, 3.35, 2.8, 2.25, 1.7]  # f = −4.5: h += −0.45 − 0.1 from 5; 1.7 < τd = 2
DYING_REGIMES = [GOOD, GOOD, RISK, RISK, CRITICAL, CRITICAL]  # start-of-step h: 5, 4.45, 3.9, …


@ENGINES
def test_constant_bad_world_kills_at_the_hand_computed_step(hand_env, layers, initial, reference):
    r = run(hand_env(layers(5, 0.5)), initial, 3, reference)
    np.testing.assert_allclose(r.series.happiness, DYING_H, rtol=0, atol=1e-9)
    assert list(r.series.regime) == DYING_REGIMES
    assert r.NI == 6  # the fatal step counts [A19]
    assert r.died and r.FH < initial.tau_d
    assert r.FH == pytest.approx(1.7, abs=1e-9)
    assert r.MH == pytest.approx(np.mean(DYING_H), abs=1e-9)  # 18.45 / 6 = 3.075
    assert r.HSD == pytest.approx(np.std(DYING_H), abs=1e-9)
    np.testing.assert_allclose(r.series.wg, 9.5, rtol=0, atol=1e-12)
    assert r.WGFP == pytest.approx(9.5, abs=1e-12) and r.MWG == pytest.approx(9.5, abs=1e-12)


@ENGINES
def test_fatigue_alone_is_a_slow_death(hand_env, layers, initial, reference):
    """f = 0 (satisfaction 5): h falls by the fatigue only, 5 − 0.1·t < 2 first at t = 31."""
    r = run(hand_env(layers(3, 5.0)), initial, 4, reference)
    np.testing.assert_allclose(r.series.happiness, [5 - 0.1 * t for t in range(1, 32)], atol=1e-9)
    assert r.NI == 31 and r.died


def test_death_on_the_last_iteration_is_still_a_death(hand_env, layers, initial):
    r = simulate(hand_env(layers(5, 0.5)), initial, seed=3, iterations=6)
    assert r.NI == 6 and r.died


def test_the_reference_loop_returns_its_series_directly(layers, initial):
    log = run_reference(layers(5, 0.5), (2, 2), initial, np.random.default_rng(0), 100)
    assert isinstance(log, Trace)
    assert all(len(series) == 6 for series in log)
    np.testing.assert_allclose(log.happiness, DYING_H, rtol=0, atol=1e-9)


@ENGINES
def test_the_agent_walks_one_valid_step_at_a_time(hand_env, reference, initial):
    """Each position is a neighbour of the previous one, inside the grid; chosen d is that move."""
    satisfaction = np.random.default_rng(0).uniform(0, 10, size=(4, 4, 3))
    env = hand_env(satisfaction)
    r = run(env, initial.replace(h0=10.0), 5, reference, iterations=80)
    before = np.vstack([env.start, r.series.position[:-1]])
    moves = np.array(DIRECTIONS)[r.series.chosen[:, 0]]
    np.testing.assert_array_equal(before + moves, r.series.position)
    assert ((r.series.position >= 0) & (r.series.position < 4)).all()
    f = satisfaction[r.series.position[:, 0], r.series.position[:, 1], r.series.chosen[:, 1]] - 5
    h = [10.0]
    for value in f:
        h.append(min(max(h[-1] + value / 10 - 0.1, 0.0), 10.0))
    np.testing.assert_allclose(r.series.happiness, h[1:len(f) + 1], rtol=0, atol=1e-9)


# ---------------------------------------------------------------- learning rates -----------------

def executed_rate(log, x0: float, x1: float) -> float:
    """r of step 1 in a 3 × 3 world, m = 2, layer k feeling 5 + x_k everywhere.

    K = 8 and w starts at 1/8: after δ on the executed tuple (d*, k*) and −δ/7 on the others,
    ω_k* = (1/8 + δ) + 3·(1/8 − δ/7) = 1/2 + 4δ/7, and WG_1 = ω_0(5 − x0) + ω_1(5 − x1).
    """
    omega0 = (log.wg[0] - 5 + x1) / (x1 - x0)
    omega_star = omega0 if log.executed[0] % 2 == 0 else 1 - omega0
    return abs(omega_star - 0.5) * 7 / 4


def first_step(layers, params, x0, x1, seed):
    return run_reference(layers(3, 5 + x0, 5 + x1), (1, 1), params, np.random.default_rng(seed), 1)


TIERS = {  # name: (preset, changes, (x0, x1), expected λ); |x0| and |x1| lie in the same tier
    # with f < 0 the executed weight 1/8 − r must stay above 0, so layers 5 ± x only when λ < 1/8
    "initial-low": ("initial", {}, (1.0, -1.0), 0.05),
    "initial-at-beta_s": ("initial", {}, (2.0, -2.0), 0.05),
    "initial-mid": ("initial", {}, (3.0, -3.0), 0.1),
    "initial-at-beta_l": ("initial", {}, (4.0, -4.0), 0.1),
    "initial-high": ("initial", {}, (4.5, 4.8), 0.2),
    "final-at-beta_s": ("paper-final", {}, (1.5, -1.5), 0.05),
    "final-mid": ("paper-final", {}, (2.0, 3.0), 0.15),
    "final-at-beta_l": ("paper-final", {}, (4.0, 3.0), 0.15),
    "final-high": ("paper-final", {}, (4.5, 4.8), 0.2),
    # h0 3.05 is risk; f = −2 ends the step at 2.75, critical: the start-of-step regime rules the
    # learning [A31] (λl = 0.05, where the near-death rate would be 0.25)
    "risk-start": ("initial", {"h0": 3.05}, (-2.0, 2.0), 0.05),
}


@pytest.mark.parametrize(("preset", "changes", "xs", "rate"), list(TIERS.values()), ids=list(TIERS))
def test_learning_rate_tier(layers, preset, changes, xs, rate):
    """|f| picks the tier [A16]: λl up to β_s, λm up to β_l, λh above; r ~ N(λ, 0.001)."""
    params = Params.preset(preset).replace(**changes)
    for seed in range(8):
        log = first_step(layers, params, *xs, seed)
        assert log.regime[0] == (GOOD if params.h0 >= params.tau_r else RISK)
        assert executed_rate(log, *xs) == pytest.approx(rate, abs=0.005)


def test_learning_rate_noise_has_standard_deviation_0_001(layers, initial):
    rates = [executed_rate(first_step(layers, initial, 3.0, -3.0, seed), 3.0, -3.0)
             for seed in range(60)]
    assert np.mean(rates) == pytest.approx(0.1, abs=0.0006)
    assert 0.0007 < np.std(rates) < 0.0014


def test_no_attention_update_when_f_is_zero(layers, initial):
    """Layers 5 (f = 0) and 8: when the f = 0 magnitude is executed, w stays uniform (WG = 3.5)."""
    zero_steps = 0
    for seed in range(12):
        log = first_step(layers, initial, 0.0, 3.0, seed)
        if log.executed[0] % 2 == 0:
            zero_steps += 1
            assert log.wg[0] == pytest.approx(0.5 * 5 + 0.5 * 2, abs=1e-12)
        else:
            assert log.wg[0] < 3.5  # the f = +3 magnitude gained weight
    assert 0 < zero_steps < 12


NEAR_DEATH = {  # name: (preset, h0, r = clip(1 − (h0 − τd)/(τc − τd), 0, 1))
    "initial-0.1": ("initial", 2.9, 0.1),
    "initial-0.5": ("initial", 2.5, 0.5),
    "initial-0.8": ("initial", 2.2, 0.8),
    "initial-at-tau_c": ("initial", 3.0, 0.0),
    # band 1.5 wide: the printed 1 − (h − τd) would give −0.2 here [A7]
    "final-0.2": ("paper-final", 3.2, 0.2),
    "final-0.8": ("paper-final", 2.3, 0.8),
}


@pytest.mark.parametrize(("preset", "h0", "rate"), list(NEAR_DEATH.values()), ids=list(NEAR_DEATH))
def test_near_death_rate(layers, preset, h0, rate):
    """Critical at the start: r is the rescaled, clipped distance to death, without noise."""
    params = Params.preset(preset).replace(h0=h0)
    for seed in range(4):
        log = first_step(layers, params, 1.0, 3.0, seed)  # both magnitudes rewarding
        assert log.regime[0] == CRITICAL
        assert executed_rate(log, 1.0, 3.0) == pytest.approx(rate, abs=1e-9)


# ---------------------------------------------------------------- memories and rectification -----

def valid_tuples(position, side, m):
    row, col = position
    return {d * m + k for d, (dr, dc) in enumerate(DIRECTIONS)
            if 0 <= row + dr < side and 0 <= col + dc < side for k in range(m)}


def remembered_before_each_step(tuples, fs, p):
    """Keys in STM ∪ LTM at the start of each step, by docs/model.md §4.12 [A13-A15]."""
    stm, ltm, out = [], [], []
    for t, (key, f) in enumerate(zip(tuples, fs, strict=True), start=1):
        out.append({b[0] for b in stm + ltm})
        if abs(f) > p.beta_s:
            stm = [b for b in stm if b[0] != key] + [(key, f, t)]
            if len(stm) > p.stm_capacity:
                stm.pop(0)
        if abs(f) > p.beta_l:
            ltm = [b for b in ltm if b[0] != key] + [(key, f, t)]
            if len(ltm) > p.ltm_capacity:
                ltm.remove(min(ltm, key=lambda b: (abs(b[1]), b[2])))
    return out


def replay(env, r):
    """(valid tuples, executed tuple, f) of every step of a recorded run."""
    m = env.magnitudes
    before = [env.start] + [tuple(p) for p in r.series.position[:-1]]
    tuples = [int(d) * m + int(k) for d, k in r.series.chosen]
    fs = [float(env.satisfaction[row, col, k]) - 5
          for (row, col), (_, k) in zip(r.series.position, r.series.chosen, strict=True)]
    return [valid_tuples(p, env.side, m) for p in before], tuples, fs


@ENGINES
@pytest.mark.parametrize(("stm", "ltm"), [(1, 2), (2, 1), (3, 3)], ids=["stm1-ltm2", "stm2-ltm1",
                                                                       "stm3-ltm3"])
def test_a_bad_memory_is_never_chosen_over_an_unremembered_tuple(hand_env, layers, endless,
                                                                  reference, stm, ltm):
    """2 × 2 world: every cell has two valid moves, so with m = 2 and A = 4 all four valid tuples
    are selected. Every reward is negative (f = −4.5 or −4.7, both above β_l), so a remembered tuple
    scores W_att·a − W_stm − 2·W_ltm < 0 and is rectified to 0 while an unremembered one scores
    W_att·a > 0 [A11]: in every regime the agent executes an unremembered tuple when one is valid.
    The test rebuilds the memories from the record (FIFO STM, LTM evicting the smallest |f| and
    the oldest on ties), so a wrong eviction shows up as a remembered tuple being chosen.
    """
    env = hand_env(layers(2, 0.5, 0.3))
    params = endless.replace(attentional_limit=4, stm_capacity=stm, ltm_capacity=ltm)
    decisive = 0
    for seed in range(6):
        r = run(env, params, seed, reference, iterations=40)
        valid, tuples, fs = replay(env, r)
        for t, (candidates, memory, chosen) in enumerate(
                zip(valid, remembered_before_each_step(tuples, fs, params), tuples, strict=True),
                start=1):
            fresh = candidates - memory
            if fresh:
                assert chosen in fresh, f"seed {seed}, step {t}: chose remembered {chosen}"
                decisive += bool(candidates & memory)
        assert set(r.series.regime) == {GOOD, RISK, CRITICAL}
    assert decisive >= 30


@ENGINES
def test_an_all_negative_choice_still_decides(hand_env, layers, endless, reference):
    """A = 1 and every tuple remembered as bad: the lone score is negative and rectified to
    g − min(g) + 1e−9 > 0, so the agent keeps moving [A11]."""
    env = hand_env(layers(2, 1.0))
    params = endless.replace(attentional_limit=1, stm_capacity=4)
    r = run(env, params, 8, reference, iterations=60)
    assert r.NI == 60
    _, tuples, fs = replay(env, r)
    memory = remembered_before_each_step(tuples, fs, params)
    assert sum(chosen in known for chosen, known in zip(tuples, memory, strict=True)) > 20


# ---------------------------------------------------------------- suite worlds -------------------

@pytest.mark.parametrize("name", SUITE)
def test_happiness_and_weighted_goodness_stay_in_range(name):
    env = make_environment(name, seed=0)
    r = simulate(env, Params.preset("initial"), seed=env.agent_seed, record=True)
    assert len(r.series.wg) == r.NI
    assert ((0 <= r.series.wg) & (r.series.wg <= 10)).all()
    assert ((0 <= r.series.happiness) & (r.series.happiness <= 10)).all()
    assert set(r.series.regime) <= {GOOD, RISK, CRITICAL}
    assert ((0 <= r.series.chosen[:, 1]) & (r.series.chosen[:, 1] < env.magnitudes)).all()
