"""The confirmation race on real storages: drops, the pick, resume after SIGKILL, the statistics."""

from __future__ import annotations

import copy
import dataclasses
import math
import re
import shutil
import signal
from pathlib import Path

import numpy as np
import pytest
import scipy.stats
import yaml

from agent import METRICS
from tuning import (
    CONFIRM_FIRST_DRAW,
    HOLDOUT_FIRST_DRAW,
    load,
    open_storage,
    parse_study,
    run_race,
    run_study,
    stored_pick,
)
from tuning.pick._confirm import RULES, race_blocks, replay, select_candidates, verdict
from tuning.search._stats import holm, over_limit_p, paired, rate_bounds

from .conftest import TINY, gw_tune_subprocess, held, wait_for

SEARCH = {**TINY["search"],
          "lambda_l": {"type": "float", "low": 0.0, "high": 0.5},
          "lambda_m": {"type": "float", "low": 0.0, "high": 2.0},
          "eta": {"type": "float", "low": 0.0, "high": 0.2}}
# Nothing learned and one tuple a step: a set far worse than any the search proposes.
PLANTED = {"base": "paper-final", "lambda_l": 0.0, "lambda_m": 0.0, "lambda_h": 0.01, "eta": 0.0,
           "attentional_limit": 1}


def race_study(tmp_path: Path, **confirm) -> dict:
    bad = tmp_path / "planted.yaml"
    bad.write_text(yaml.safe_dump(PLANTED))
    return {**copy.deepcopy(TINY), "name": "race",
            "suite": {"envs": ["ES20M5", "ES20M20", "ES100M5"], "draws": 2, "iterations": 100,
                      "seed": 3},
            "search": SEARCH, "constraints": {}, "baselines": ["paper-final", str(bad)],
            "confirm": {"candidates": 3, "block": 6, "blocks": 2, **confirm}}


@pytest.fixture
def raced(tmp_path):
    spec = parse_study(race_study(tmp_path), source="race.yaml")
    storage = str(tmp_path / "s.journal")
    result = run_study(spec, storage_url=storage, trials=8)
    race, pick = run_race(spec, result.study)
    return spec, load(open_storage(storage), spec.name), race, pick, storage


def test_planted_bad_candidate_is_dropped_in_the_first_block(raced):
    spec, study, race, pick, _ = raced
    planted = next(e for e in race.entries if e.candidate.origin.endswith("planted.yaml"))
    assert planted.dropped_at == 1 and "its weakest objective" in planted.reason
    assert len(planted.per_draw) == spec.confirm.block  # it ran no further block
    assert pick.trial != planted.trial
    survivors = [e for e in race.entries if e.dropped_at is None]
    assert all(len(e.per_draw) == 2 * spec.confirm.block for e in survivors)


def test_candidates_are_top_search_trials_plus_baselines(raced):
    spec, study, race, _, _ = raced
    origins = [e.candidate.origin for e in race.entries]
    assert origins[:3] == ["search rank 1", "search rank 2", "search rank 3"]
    assert origins[3:] == ["baseline paper-final", f"baseline {spec.baselines[1]}"]
    scores = [e.candidate.search_score for e in race.entries[:3]]
    assert scores == sorted(scores, reverse=True)
    assert race.reference == 0  # the paper-final baseline
    numbers = [e.trial for e in race.entries]
    assert len(set(numbers)) == len(numbers)


def test_race_runs_on_confirmation_draws_and_is_stored(raced):
    spec, study, race, pick, _ = raced
    blocks = race_blocks(study, race.id)
    assert [b["draws"] for b in blocks] == [[CONFIRM_FIRST_DRAW, CONFIRM_FIRST_DRAW + 5],
                                           [CONFIRM_FIRST_DRAW + 6, CONFIRM_FIRST_DRAW + 11]]
    assert stored_pick(study) == pick
    assert HOLDOUT_FIRST_DRAW > CONFIRM_FIRST_DRAW + 12
    # Running it again does nothing new and returns the same pick.
    again, same = run_race(spec, study)
    assert same == pick and again.blocks_run == race.blocks_run


def test_export_after_a_race_writes_the_winner(raced, cli, tmp_path):
    spec, study, race, pick, storage = raced
    out = tmp_path / "best.yaml"
    code, _, err = cli("export", "--study", spec.name, "--storage", str(storage), "-o", str(out))
    assert code == 0, err
    exported = yaml.safe_load(out.read_text())
    assert exported["provenance"]["trial"] == pick.trial
    assert exported["provenance"]["confirmed"].startswith("yes")
    code, _, _ = cli("export", "--study", spec.name, "--storage", str(storage), "-o", str(out),
                     "--trial", "2")
    assert code == 0 and yaml.safe_load(out.read_text())["provenance"]["trial"] == 2


def test_no_confident_candidate_picks_the_lowest_death_rate(tmp_path):
    # A limit no set can be confidently within (0 deaths allowed, but the bound is never 0).
    data = race_study(tmp_path)
    data["constraints"] = {"death_rate": 0.0}
    spec = parse_study(data, source="race.yaml")
    result = run_study(spec, storage_url=str(tmp_path / "s.journal"), trials=6)
    race, pick = run_race(spec, result.study)
    assert not pick.confident and "lowest death rate" in pick.reason
    alive = [e for e in race.entries if e.dropped_at is None]
    assert race.entry(pick.trial).deaths / race.entry(pick.trial).runs == min(
        e.deaths / e.runs for e in alive)


def test_kill_mid_race_resumes_without_repeating_blocks(tmp_path):
    data = race_study(tmp_path, blocks=8, block=3)
    data["suite"] = {**data["suite"], "envs": ["ES100M5", "ES100M20"], "iterations": 400}
    path = tmp_path / "race.yaml"
    path.write_text(yaml.safe_dump(data))
    storage = str(tmp_path / "s.journal")
    spec = parse_study(data, source=str(path))
    run_study(spec, storage_url=storage, trials=6)
    shutil.copy(storage, tmp_path / "copy.journal")  # for an uninterrupted race to compare with

    env, hold = held("block-2", tmp_path)  # the race holds once it has stored block 2
    proc = gw_tune_subprocess("confirm", "--study", "race", "--storage", storage, cwd=tmp_path,
                              env=env)
    wait_for(hold.exists, proc, what="block 2")
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    study = load(open_storage(storage), "race")
    done = max(int(k.rsplit(":", 1)[1]) for k in study.user_attrs if ":block:" in k)
    assert 2 <= done < 8 and stored_pick(study) is None

    proc = gw_tune_subprocess("confirm", "--study", "race", "--storage", storage, cwd=tmp_path)
    _, err = proc.communicate(timeout=300)
    assert proc.returncode == 0, err
    assert f"resuming after block {done}" in err
    assert err.count("confirmation block ") <= 8 - done  # finished blocks were not run again

    resumed = load(open_storage(storage), "race")
    straight = load(open_storage(str(tmp_path / "copy.journal")), "race")
    _, pick = run_race(spec, straight)
    assert stored_pick(resumed) == pick
    assert (_without_mti(race_blocks(resumed, pick.race))
            == _without_mti(race_blocks(straight, pick.race)))


def _without_mti(blocks: list[dict]) -> list[dict]:
    """The stored blocks less the wall-clock column (MTI depends on the machine's load)."""
    return [{**b, "runs": {n: {k: v for k, v in r.items() if k != "MTI"}
                           for n, r in b["runs"].items()}}
            for b in blocks]


@pytest.mark.parametrize("body, message", [
    ({"confirm": {"block": 1}}, r"`confirm.block`: must be an integer >= 2"),
    ({"confirm": {"candidate": 3}},
     r"unknown key `confirm.candidate` \(did you mean `confirm.candidates`\?\)"),
    ({"confirm": {"confidence": 1.5}},
     r"`confirm.confidence`: must lie strictly between 0.5 and 1"),
    ({"confirm": {"reference": "paper-finale"}},
     r"`confirm.reference`: must be one of the study's baselines"),
    ({"confirm": {"blocks": 0}}, r"`confirm.blocks`: must be an integer >= 1"),
    ({"confirm": {"finalists": 0}}, r"`confirm.finalists`: must be an integer >= 1"),
    ({"confirm": {"finalists": 201}}, r"`confirm.finalists` must be <= 200"),
    ({"confirm": "yes"}, r"`confirm`: must be a mapping"),
    ({"constraints": {"death_rate": 5}}, r"`constraints.death_rate`: is a share of the runs"),
])
def test_bad_confirm_keys_exit_2(write_study, cli, body, message):
    code, out, err = cli("--study", str(write_study(**body)), "--trials", "2")
    assert code == 2 and out == ""
    assert err.count("\n") == 1 and err.startswith("Error: ")
    assert re.search(message, err), err


# ----------------------------------------------------------------------------- statistics

@pytest.mark.parametrize("k, n", [(0, 10), (10, 10), (3, 20), (15, 270), (0, 1)])
def test_rate_bounds_are_clopper_pearson(k, n):
    """One-sided 95 % bounds: Beta quantiles, and the closed forms at k = 0 and k = n."""
    low, high = rate_bounds(k, n, 0.95)
    expect_low = 0.0 if k == 0 else scipy.stats.beta.ppf(0.05, k, n - k + 1)
    expect_high = 1.0 if k == n else scipy.stats.beta.ppf(0.95, k + 1, n - k)
    assert low == pytest.approx(expect_low, rel=1e-9, abs=1e-12)
    assert high == pytest.approx(expect_high, rel=1e-9)
    if k == 0:
        assert high == pytest.approx(1 - 0.05 ** (1 / n), rel=1e-9)  # the "rule of three" form
    if k == n:
        assert low == pytest.approx(0.05 ** (1 / n), rel=1e-9)


def test_rate_bound_hand_values():
    # 15 deaths in 270 runs (paper-final on 30 confirmation draws): 95 % upper bound 8.43 %.
    assert rate_bounds(15, 270, 0.95)[1] == pytest.approx(0.08426, abs=5e-5)
    # The search's rule for `death_rate: 0.10` on 180 runs: 25 deaths stay in, 26 are over.
    assert rate_bounds(25, 180, 0.95)[0] < 0.10 < rate_bounds(26, 180, 0.95)[0]


def test_over_limit_p_matches_the_binomial_tail():
    assert over_limit_p(5, 20, 0.1) == pytest.approx(scipy.stats.binom.sf(4, 20, 0.1))
    assert over_limit_p(0, 20, 0.0) == 1.0 and over_limit_p(1, 20, 0.0) == 0.0


def test_paired_is_scipys_ttest_rel():
    a, b = [9.1, 9.4, 8.8, 9.9, 9.0], [9.0, 9.1, 8.9, 9.2, 8.7]
    test, expected = paired(a, b, 0.9), scipy.stats.ttest_rel(a, b)
    ci = expected.confidence_interval(confidence_level=0.9)
    expect = (ci.low, ci.high, expected.pvalue)
    assert (test.low, test.high, test.p) == pytest.approx(expect, rel=1e-12)
    assert test.t == pytest.approx(expected.statistic, rel=1e-12)
    # A difference that never varies: scipy gives NaN; it is certain, or there is none.
    assert paired([2.0, 3.0], [1.0, 2.0]).p == 0.0 and paired([1.0, 2.0], [1.0, 2.0]).p == 1.0


def test_holm_step_down():
    # Sorted p: 0.01 ≤ 0.05/4, 0.015 ≤ 0.05/3, 0.03 > 0.05/2 stops: the first two are rejected.
    assert holm([0.03, 0.01, 0.5, 0.015], 0.05) == [False, True, False, True]
    assert holm([0.03, 0.01, 0.5, 0.02], 0.05) == [False, True, False, False]  # 0.02 > 0.05/3
    assert holm([], 0.05) == []
    assert holm([0.04], 0.05) == [True]


def test_select_candidates_without_a_reference(tmp_path):
    data = race_study(tmp_path)
    data["confirm"] = {**data["confirm"], "reference": None}
    spec = parse_study(data, source="race.yaml")
    result = run_study(spec, storage_url=str(tmp_path / "s.journal"), trials=6)
    candidates, reference = select_candidates(result.study, spec)
    assert reference is None
    assert [c.origin for c in candidates][-2:] == ["baseline paper-final",
                                                   f"baseline {spec.baselines[1]}"]


# ----------------------------------------------------------------------------- the rules, planted

def _synthetic_race(spec, means: dict[int, tuple[float, float]], *, block: int, blocks: int,
                    sd: float = 0.25, seed: int = 0, reference: int = 0):
    """A race replayed from planted blocks: candidate t's per-draw MH and MWG are its means plus
    noise shared by every candidate on a draw (common random numbers) and noise of its own (a
    paired difference's sd ≈ 0.35 a draw, as between good sets of the final study)."""
    rng = np.random.default_rng(seed)
    settings = {**dataclasses.asdict(spec.confirm), "block": block, "blocks": blocks}
    meta = {"id": "planted", "settings": settings, "reference": reference,
            "complete_at_start": len(means), "rules": RULES,
            "candidates": [{"trial": t, "origin": f"search rank {t}"} for t in means]}
    stored = []
    for b in range(blocks):
        draws = np.arange(b * block, (b + 1) * block)
        shared = rng.normal(0, sd, size=(len(draws), 2))
        runs = {}
        for t, (mh, mwg) in means.items():
            own = rng.normal(0, sd, size=(len(draws), 2))
            frame = {"draw": draws.tolist(), "died": [0] * len(draws)}
            frame.update({m: [0.0] * len(draws) for m in METRICS})
            frame["MH"] = (mh + shared[:, 0] + own[:, 0]).tolist()
            frame["MWG"] = (mwg + shared[:, 1] + own[:, 1]).tolist()
            runs[str(t)] = frame
        stored.append({"draws": [int(draws[0]), int(draws[-1])], "runs": runs})
    race = replay(spec, meta, stored, blocks)
    return race, verdict(spec, race)


@pytest.fixture
def planted_spec(tmp_path):
    data = race_study(tmp_path)
    data["constraints"] = {}
    data["confirm"] = {"candidates": 12, "block": 10, "blocks": 10, "finalists": 3}
    return parse_study(data, source="race.yaml")


def test_near_equal_but_worse_candidate_is_dropped_within_the_budget(planted_spec):
    # Reference 0; trial 1 better in both by 0.12; trial 2 as good in MH, 0.12 worse in MWG
    # than trial 1 (no better than the reference there). Over 10 seeded races (the race's power
    # measured over 100: 95 %) the race drops it within its 100 draws and picks trial 1.
    means = {0: (9.50, 1.80), 1: (9.62, 1.68), 2: (9.62, 1.80)}
    races = [_synthetic_race(planted_spec, means, block=10, blocks=10, seed=s) for s in range(10)]
    assert sum(race.entry(2).dropped_at is not None for race, _ in races) >= 8
    assert sum(pick.trial == 1 for _, pick in races) >= 8


def test_clearly_better_candidate_wins_against_a_field_of_equal_ones(planted_spec):
    # Twelve equal candidates 0.05 better than the reference in both, one 0.15 better.
    field = {t: (9.55, 1.75) for t in range(2, 14)}
    means = {0: (9.50, 1.80), 1: (9.65, 1.65), **field}
    races = [_synthetic_race(planted_spec, means, block=10, blocks=10, seed=s) for s in range(10)]
    assert sum(pick.trial == 1 for _, pick in races) >= 8
    race, pick = races[0]
    assert len(race.contenders) <= planted_spec.confirm.finalists
    assert "lower 95% bound" in pick.reason


def test_halving_keeps_at_most_the_cap(planted_spec):
    means = {0: (9.50, 1.80), **{t: (9.55, 1.75) for t in range(1, 13)}}
    race, _ = _synthetic_race(planted_spec, means, block=10, blocks=3, seed=1)
    dropped = [e.dropped_at for e in race.entries if e.dropped_at is not None]
    alive_after = [12 - sum(1 for d in dropped if d <= b) for b in (1, 2, 3)]
    assert all(n <= max(3, math.ceil(12 / 2 ** (b - 1)))
               for n, b in zip(alive_after, (1, 2, 3), strict=True)), alive_after


def test_reference_is_the_pick_when_nothing_beats_it(planted_spec):
    means = {0: (9.60, 1.70), 1: (9.50, 1.80), 2: (9.52, 1.78)}
    race, pick = _synthetic_race(planted_spec, means, block=10, blocks=4, seed=2)
    assert pick.trial == 0 and "the pick is the reference" in pick.reason


def test_a_race_stored_under_the_first_rules_replays_under_them(planted_spec):
    # Rules 1 never halve: with equal candidates all stay in to the end.
    means = {0: (9.50, 1.80), **{t: (9.55, 1.75) for t in range(1, 9)}}
    race, _ = _synthetic_race(planted_spec, means, block=10, blocks=3, seed=3)
    assert race.rules == RULES and len(race.contenders) <= 3
    meta_v1 = {"id": "old", "settings": dataclasses.asdict(planted_spec.confirm),
               "reference": 0, "complete_at_start": 9,
               "candidates": [{"trial": t, "origin": "x"} for t in means]}
    old = replay(planted_spec, meta_v1, [], 3)
    assert old.rules == 1


def race_summary(race) -> str:
    return "; ".join(f"{e.trial}: {e.dropped_at} {e.reason} score {e.score:.2f}"
                     for e in race.entries)
