"""The confirmation race: re-measure the best search trials on fresh draws, keep the one that holds.

A search trial's values are means over the same few draws every trial saw; the best of many such
noisy means is biased upwards (the winner's curse). The race (irace's and F-Race's idea, with
paired t-tests) runs a handful of candidates — the top search trials by a noise-aware rule, and the
study's baselines — on fresh confirmation draws in blocks, all on the same worlds and agent seeds,
and drops after each block the candidates that are significantly worse. Everything it runs is
stored in the study (one user attr per block), so a killed race resumes at its next block, and the
report reads it back instead of re-simulating. docs/studies.md (`confirm`) states the rules.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
from collections.abc import Callable, Sequence
from typing import Any

import optuna
import pandas as pd
from optuna.trial import FrozenTrial, TrialState

from agent import METRICS, Params, prepare_environments, run_suite, usable_cores, warm_up
from tuning._hold import hold
from tuning.search import (
    Paired,
    forked_map,
    holm,
    mean_bounds,
    over_limit_p,
    paired,
    rate_bounds,
)
from tuning.spec import CONFIRM_FIRST_DRAW, DEATH_AGGREGATES, ConfigError, ConfirmSpec, StudySpec
from tuning.storages import Pick, race_blocks, runs_frame, schema, stored_pick, trial_params


class NothingToConfirm(RuntimeError):
    """No trial can enter the race (none complete, or all confidently over a constraint)."""


@dataclasses.dataclass(frozen=True)
class Candidate:
    trial: int
    origin: str
    """"baseline NAME" or "search rank R"."""
    search_score: float | None = None


@dataclasses.dataclass
class Entry:
    """One candidate's state in the race after the blocks replayed so far."""

    candidate: Candidate
    per_draw: pd.DataFrame
    """Index: confirmation draw; columns: the objectives' per-draw values, `deaths`, `runs`, and
    the per-draw means of every metric."""
    dropped_at: int | None = None
    """The block (1-based) after which it was dropped."""
    reason: str = ""
    score: float = 0.0

    @property
    def trial(self) -> int:
        return self.candidate.trial

    @property
    def deaths(self) -> int:
        return int(self.per_draw["deaths"].sum())

    @property
    def runs(self) -> int:
        return int(self.per_draw["runs"].sum())


@dataclasses.dataclass
class Race:
    """A race replayed from its stored blocks: every candidate's runs, drops and the verdict."""

    id: str
    settings: ConfirmSpec
    entries: list[Entry]
    reference: int | None
    blocks_run: int
    complete_at_start: int
    finished: bool = False
    rules: int = 1
    """Which rules the race runs under (`RULES`)."""

    def entry(self, trial: int) -> Entry:
        return next(e for e in self.entries if e.trial == trial)

    @property
    def alive(self) -> list[Entry]:
        return [e for e in self.entries if e.dropped_at is None]

    @property
    def contenders(self) -> list[Entry]:
        """The candidates still in, the reference left out (it runs every block to the end)."""
        return [e for e in self.alive if e.trial != self.reference]


# ----------------------------------------------------------------------------- candidates

def per_draw_values(runs: pd.DataFrame, spec: StudySpec) -> pd.DataFrame:
    """Per draw: the mean of every metric, `deaths`, `runs`, `death_rate` (what objectives use)."""
    grouped = runs.groupby("draw")
    frame = grouped[list(METRICS)].mean()
    frame["deaths"] = grouped["died"].sum().astype(int)
    frame["runs"] = grouped["died"].size()
    frame["death_rate"] = frame["deaths"] / frame["runs"]
    return frame


def _signs(spec: StudySpec) -> list[tuple[str, float]]:
    return [(o.metric, 1.0 if o.direction == "maximize" else -1.0) for o in spec.objectives]


def score(spec: StudySpec, mine: pd.DataFrame, theirs: pd.DataFrame,
          confidence: float) -> tuple[float, list[Paired]]:
    """How confidently `mine` beats `theirs` in its worst objective: min over the objectives of the
    paired t statistic of the improvement (positive = better), over their common units."""
    common = mine.index.intersection(theirs.index)
    comparisons = [paired(sign * mine.loc[common, metric], sign * theirs.loc[common, metric],
                          confidence) for metric, sign in _signs(spec)]
    return min(c.t for c in comparisons), comparisons


def _search_units(trial: FrozenTrial, spec: StudySpec) -> pd.DataFrame:
    """A trial's search runs as paired units: per draw, or per run when the suite has one draw."""
    runs = runs_frame(trial)
    if spec.suite.draws < 2:
        runs = runs.assign(draw=range(len(runs)))
    return per_draw_values(runs, spec)


def select_candidates(study: optuna.Study, spec: StudySpec) -> tuple[list[Candidate], int | None]:
    """The race's entrants and the reference trial's number (None without one).

    The search trials are ranked by the race's own score on the search draws — how confidently each
    beats the reference baseline in its worst objective, a paired t statistic, so a large lucky
    difference on noisy draws counts for less than a steady one — and the top `candidates` enter,
    with the study's baselines. Trials whose constraints the search judged confidently broken,
    and repeats of a parameter set already in, stay out.
    """
    complete = study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,))
    baselines = schema.baseline_trials(study)
    reference = baselines.get(spec.confirm.reference) if spec.confirm.reference else None
    seen = {json.dumps(t.params, sort_keys=True) for t in baselines.values()}
    pool = []
    for t in complete:
        key = json.dumps(t.params, sort_keys=True)
        broken = any(t.constraints.get(name, 0.0) > 0 for name in spec.constraints)
        if schema.baseline_name(t) or key in seen or broken:
            continue
        seen.add(key)
        pool.append(t)
    units = {t.number: _search_units(t, spec) for t in pool}
    against = (_search_units(reference, spec) if reference is not None
               else _field(list(units.values())))
    scored = sorted(((score(spec, units[t.number], against, spec.confirm.confidence)[0], t.number)
                     for t in pool), key=lambda s: (-s[0], s[1]))
    chosen = [Candidate(n, f"search rank {r + 1}", s)
              for r, (s, n) in enumerate(scored[:spec.confirm.candidates])]
    chosen += [Candidate(t.number, f"baseline {name}") for name, t in baselines.items()]
    return chosen, reference.number if reference is not None else None


def _field(frames: Sequence[pd.DataFrame]) -> pd.DataFrame:
    """The per-unit mean over several candidates: the yardstick when the study has no reference."""
    if not frames:
        return pd.DataFrame()
    stacked = pd.concat(frames)
    return stacked.groupby(level=0).mean()


# ----------------------------------------------------------------------------- replay

def _race_id(candidates: list[Candidate], reference: int | None, settings: ConfirmSpec,
             spec: StudySpec) -> str:
    """Derived from what the race is (its entrants and rules, not its budget): the same search
    state gives the same race, so a resumed or repeated command continues it."""
    text = json.dumps({"candidates": [c.trial for c in candidates], "reference": reference,
                       "settings": {**dataclasses.asdict(settings), "blocks": None},
                       "fingerprint": spec.fingerprint, "rules": RULES}, sort_keys=True)
    return hashlib.sha256(text.encode()).hexdigest()[:12]


RULES = 2
"""The race's rules, stored with it: 1 dropped only dominated candidates and picked the best
score; 2 adds the worst-objective drop and the halving, and picks by lower confidence bound. A
stored race replays under the rules it ran with."""


def replay(spec: StudySpec, meta: dict[str, Any], blocks: list[dict[str, Any]],
           budget: int) -> Race:
    """The race's state after its stored blocks: the drops are recomputed from the stored runs,
    block by block, so they never depend on when or where the blocks ran."""
    settings = ConfirmSpec(**{**meta["settings"], "blocks": budget})
    entries = [Entry(Candidate(**c), pd.DataFrame()) for c in meta["candidates"]]
    race = Race(meta["id"], settings, entries, meta["reference"], 0, meta["complete_at_start"],
                rules=int(meta.get("rules", 1)))
    for number, block in enumerate(blocks, start=1):
        for entry in race.alive:
            runs = pd.DataFrame(block["runs"][str(entry.trial)])
            frame = per_draw_values(runs, spec)
            entry.per_draw = frame if entry.per_draw.empty else pd.concat([entry.per_draw, frame])
        race.blocks_run = number
        _eliminate(spec, race, number)
        if _decided(race):
            break
    race.finished = _decided(race) or race.blocks_run >= budget
    return race


def _decided(race: Race) -> bool:
    """One candidate (besides the reference, which always runs) is left, after at least a block."""
    return race.blocks_run >= 1 and len(race.contenders) <= 1


def _yardstick(race: Race) -> pd.DataFrame:
    if race.reference is not None:
        return race.entry(race.reference).per_draw
    return _field([e.per_draw for e in race.alive])


def _eliminate(spec: StudySpec, race: Race, block: int) -> None:
    """After a block: drop the candidates confidently breaking a constraint; then (rules 2) those
    the leader beats in their own worst objective, and the lowest scores beyond the halving cap;
    (rules 1) those the leader dominates. Each test family is Holm's at level 1 − confidence."""
    alpha = 1.0 - race.settings.confidence
    _update_scores(spec, race)
    contenders = race.contenders
    broken = [_constraint_p(spec, e) for e in contenders]
    drops = holm([p for p, _ in broken], alpha)
    if all(drops) and race.reference is None:  # keep them all: the verdict needs one to pick
        drops = [False] * len(drops)
    for entry, (_, why), drop in zip(contenders, broken, drops, strict=True):
        if drop:
            entry.dropped_at, entry.reason = block, why
    leader = max(race.alive, key=lambda e: (e.score, -e.trial))
    others = [e for e in race.alive if e.trial not in (race.reference, leader.trial)]
    if race.rules == 1:
        tests = [(_dominated_p(spec, leader, e), f"dominated by trial {leader.trial}")
                 for e in others]
    else:
        tests = [_beaten_p(spec, race, leader, e) for e in others]
    for entry, (_, why), drop in zip(others, tests, holm([p for p, _ in tests], alpha),
                                     strict=True):
        if drop:
            entry.dropped_at, entry.reason = block, why
    if race.rules >= 2:
        _halve(race, block)


def _halve(race: Race, block: int) -> None:
    """Successive halving: after block b at most max(finalists, ⌈K / 2^(b−1)⌉) of the K
    contenders that entered stay, the best by score (the first block cuts nothing: one block of
    draws is too few to rank near-equal sets), so the later draws go to the few that can win."""
    entered = len([e for e in race.entries if e.trial != race.reference])
    cap = max(race.settings.finalists, math.ceil(entered / 2 ** (block - 1)))
    ranked = sorted(race.contenders, key=lambda e: (-e.score, e.trial))
    for entry in ranked[cap:]:
        entry.dropped_at = block
        entry.reason = f"not among the best {cap} by score (halving)"


def _update_scores(spec: StudySpec, race: Race) -> None:
    against = _yardstick(race)
    for entry in race.alive:
        entry.score = (0.0 if entry.trial == race.reference
                       else score(spec, entry.per_draw, against, race.settings.confidence)[0])


def _constraint_p(spec: StudySpec, entry: Entry) -> tuple[float, str]:
    """The smallest p-value, over the constraints, of "this candidate breaks it" (Bonferroni)."""
    tests = []
    for name, limit in spec.constraints.items():
        if name in DEATH_AGGREGATES:
            tests.append((over_limit_p(entry.deaths, entry.runs, spec.rate_limit(name)),
                          f"death rate above the limit ({entry.deaths} of {entry.runs} runs)"))
        else:
            values = entry.per_draw[name]
            comparison = paired(values, [limit] * len(values))
            tests.append((comparison.p_greater(), f"{name} above its limit {limit:g}"))
    if not tests:
        return 1.0, ""
    p, why = min(tests)
    return min(1.0, p * len(tests)), why


def _beaten_p(spec: StudySpec, race: Race, leader: Entry, entry: Entry) -> tuple[float, str]:
    """p-value of "the leader is better than `entry` in the objective where `entry` is weakest
    against the yardstick" (one-sided, paired): its score is set by that objective, so a leader
    that beats it there leaves it little chance of being picked."""
    _, against = score(spec, entry.per_draw, _yardstick(race), race.settings.confidence)
    metric, sign = _signs(spec)[min(range(len(against)), key=lambda i: against[i].t)]
    common = entry.per_draw.index.intersection(leader.per_draw.index)
    test = paired(sign * leader.per_draw.loc[common, metric],
                  sign * entry.per_draw.loc[common, metric])
    who = "the reference" if leader.trial == race.reference else f"trial {leader.trial}"
    return test.p_greater(), f"{who} is better in {metric}, its weakest objective"


def _dominated_p(spec: StudySpec, leader: Entry, entry: Entry) -> float:
    """p-value of "the leader is better in some objective" when it is nowhere worse, else 1."""
    common = entry.per_draw.index.intersection(leader.per_draw.index)
    tests = [paired(sign * leader.per_draw.loc[common, m], sign * entry.per_draw.loc[common, m])
             for m, sign in _signs(spec)]
    if any(t.mean < 0 for t in tests):
        return 1.0
    return min(1.0, min(t.p_greater() for t in tests) * len(tests))


# ----------------------------------------------------------------------------- verdict

def within(spec: StudySpec, entry: Entry, confidence: float) -> bool:
    """Every constraint confidently met on the confirmation runs (one-sided upper bounds)."""
    for name, limit in spec.constraints.items():
        if name in DEATH_AGGREGATES:
            if rate_bounds(entry.deaths, entry.runs, confidence)[1] > spec.rate_limit(name):
                return False
        elif mean_bounds(entry.per_draw[name], confidence)[1] > limit:
            return False
    return True


def lower_bound(spec: StudySpec, race: Race, entry: Entry) -> float:
    """The improvement over the yardstick that `entry` shows with confidence in its weaker
    objective: min over the objectives of the one-sided lower t bound of the paired difference
    (positive = better), in the objectives' own units."""
    against = _yardstick(race)
    common = entry.per_draw.index.intersection(against.index)
    bounds = [mean_bounds(sign * (entry.per_draw.loc[common, m] - against.loc[common, m]),
                          race.settings.confidence)[0] for m, sign in _signs(spec)]
    return min(bounds)


def verdict(spec: StudySpec, race: Race) -> Pick:
    """Among the candidates still in and confidently within the limits: (rules 2) of those better
    than the reference in every objective's mean, the highest `lower_bound` — not the best point
    score, whose maximum over near-equal candidates is mostly noise — else the reference;
    (rules 1) the best score. With none within the limits, the lowest death rate (or the best
    score, with no death constraint)."""
    alive = race.alive
    confident = [e for e in alive if within(spec, e, race.settings.confidence)]
    draws = len(race.entry(alive[0].trial).per_draw)
    if confident and race.rules >= 2:
        return _verdict_by_bound(spec, race, confident, draws)
    if confident:
        best = max(confident, key=lambda e: (e.score, -e.trial))
        reason = (f"the best score of the {len(alive)} candidates left after {race.blocks_run} "
                  f"block(s), confidently within the constraints")
        if best.trial == race.reference:
            reason = "no candidate beat the reference in every objective: the pick is the reference"
        return Pick(race.id, best.trial, True, reason, race.blocks_run, draws,
                    race.complete_at_start)
    if any(name in DEATH_AGGREGATES for name in spec.constraints):
        best = min(alive, key=lambda e: (e.deaths / max(e.runs, 1), -e.score, e.trial))
        reason = ("no candidate is confidently within the survival limit: the pick is the one "
                  "with the lowest death rate")
    else:
        best = max(alive, key=lambda e: (e.score, -e.trial))
        reason = "no candidate is confidently within the constraints: the pick has the best score"
    return Pick(race.id, best.trial, False, reason, race.blocks_run, draws, race.complete_at_start)


def _verdict_by_bound(spec: StudySpec, race: Race, confident: list[Entry], draws: int) -> Pick:
    better = [e for e in confident if e.trial != race.reference and e.score > 0]
    in_race = f"{len(race.contenders)} candidate(s) left after {draws} draws"
    if better:
        best = max(better, key=lambda e: (lower_bound(spec, race, e), -e.trial))
        reason = (f"the highest lower {race.settings.confidence:.0%} bound of the improvement in "
                  f"its weaker objective, of the {in_race} that beat the "
                  f"{'reference' if race.reference is not None else 'field'} in every objective "
                  f"and are confidently within the constraints")
    elif race.reference is not None and any(e.trial == race.reference for e in confident):
        best = race.entry(race.reference)
        reason = (f"none of the {in_race} beat the reference in every objective: the pick is "
                  f"the reference")
    else:
        best = max(confident, key=lambda e: (e.score, -e.trial))
        reason = (f"none of the {in_race} beat the reference in every objective; the pick has "
                  f"the best score of those confidently within the constraints")
    return Pick(race.id, best.trial, True, reason, race.blocks_run, draws,
                race.complete_at_start)


# ----------------------------------------------------------------------------- running

def load_race(study: optuna.Study, spec: StudySpec, race_id: str,
              budget: int | None = None) -> Race | None:
    meta = schema.race_meta(study, race_id)
    if meta is None:
        return None
    budget = budget or int(meta["settings"]["blocks"])
    return replay(spec, meta, race_blocks(study, race_id), budget)


def run_race(spec: StudySpec, study: optuna.Study, *, blocks: int | None = None,
             log: Callable[[str], None] = lambda _: None) -> tuple[Race, Pick]:
    """Start or continue the race of the study's current trials until it is decided or its budget
    (`blocks`, default `confirm.blocks`) is spent; store and return the pick."""
    if blocks is not None and blocks < 1:
        raise ConfigError(f"--blocks must be >= 1, got {blocks}")
    settings = spec.confirm if blocks is None else dataclasses.replace(spec.confirm, blocks=blocks)
    candidates, reference = select_candidates(study, spec)
    if not candidates:
        raise NothingToConfirm(f"study `{study.study_name}` has nothing to confirm: no complete "
                               f"trial that the search did not judge confidently over a constraint")
    race_id = _race_id(candidates, reference, settings, spec)
    if schema.race_meta(study, race_id) is None:
        complete = len(study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,)))
        schema.write_race_meta(study, race_id, {
            "id": race_id, "settings": dataclasses.asdict(settings), "reference": reference,
            "candidates": [dataclasses.asdict(c) for c in candidates],
            "complete_at_start": complete, "rules": RULES})
    race = load_race(study, spec, race_id, settings.blocks)
    assert race is not None
    if race.blocks_run:
        log(f"confirmation race {race_id}: resuming after block {race.blocks_run}")
    while not race.finished:
        _run_block(spec, study, race, log)
        race = load_race(study, spec, race_id, settings.blocks)
        assert race is not None
        _log_block(race, log)
    pick = verdict(spec, race)
    schema.write_pick(study, pick)
    return race, pick


def _run_block(spec: StudySpec, study: optuna.Study, race: Race,
               log: Callable[[str], None]) -> None:
    number = race.blocks_run + 1
    first = CONFIRM_FIRST_DRAW + race.blocks_run * race.settings.block
    draws = range(first, first + race.settings.block)
    log(f"confirmation block {number}/{race.settings.blocks}: {len(race.alive)} candidates on "
        f"draws {draws[0]}–{draws[-1]}")
    prepare_environments(spec.suite.envs, seed=spec.suite.seed, draws=draws)
    trials = study.get_trials(deepcopy=False)
    jobs = [(spec, trial_params(trials[e.trial]), first, race.settings.block) for e in race.alive]
    frames = _map(_block_runs, jobs)
    runs = {str(e.trial): frame for e, frame in zip(race.alive, frames, strict=True)}
    schema.write_race_block(study, race.id, number, {"draws": [draws[0], draws[-1]], "runs": runs})
    hold(f"block-{number}")  # test-only


def _block_runs(job: tuple[StudySpec, Params, int, int]) -> dict[str, list[Any]]:
    """One candidate's runs on one block's draws (the environments are already built)."""
    spec, params, first, draws = job
    frame = run_suite(params, iterations=spec.suite.iterations, draws=draws, seed=spec.suite.seed,
                      envs=spec.suite.envs, first_draw=first)
    return {str(column): values for column, values in frame.to_dict(orient="list").items()}


def _map(func: Callable[[Any], Any], jobs: list[Any]) -> list[Any]:
    """`func` over `jobs` on every core, the results in the jobs' order (`forked_map`)."""
    warm_up()  # load the compiled kernel once here, not once per forked runner and block
    return forked_map(func, jobs, cores=usable_cores())


def _log_block(race: Race, log: Callable[[str], None]) -> None:
    dropped = [e for e in race.entries if e.dropped_at == race.blocks_run]
    for e in dropped:
        log(f"  dropped trial {e.trial} ({e.candidate.origin}): {e.reason}")
    if race.finished:
        log(f"confirmation race decided after {race.blocks_run} block(s): "
            f"{len(race.alive)} candidate(s) left")


def race_table(spec: StudySpec, study: optuna.Study, race: Race) -> pd.DataFrame:
    """One row per candidate: search values, confirmed means with 95 % intervals, paired difference
    to the reference, the block it was dropped at, its death rate with bounds, its score."""
    trials = study.get_trials(deepcopy=False)
    pick = stored_pick(study)
    confidence = race.settings.confidence
    against = _yardstick(race)
    rows = []
    for e in race.entries:
        seen = schema.aggregates(trials[e.trial])
        picked = pick is not None and pick.race == race.id and pick.trial == e.trial
        row: dict[str, Any] = {"trial": e.trial, "origin": e.candidate.origin, "pick": picked,
                               "status": f"dropped after block {e.dropped_at}: {e.reason}"
                               if e.dropped_at else "in at the end",
                               "draws": len(e.per_draw)}
        for metric, _ in _signs(spec):
            values = e.per_draw[metric]
            low, high = mean_bounds(values, 0.975) if len(values) > 1 else (math.nan, math.nan)
            row[f"search {metric}"] = seen.get(metric)
            row[f"confirmed {metric}"] = float(values.mean())
            row[f"{metric} 95% low"], row[f"{metric} 95% high"] = low, high
            if e.trial != race.reference and len(against):
                common = e.per_draw.index.intersection(against.index)
                row[f"{metric} vs reference"] = float(values.loc[common].mean()
                                                      - against.loc[common, metric].mean())
        low, high = rate_bounds(e.deaths, e.runs, confidence)
        row.update({"search deaths": seen.get("deaths"), "deaths": e.deaths, "runs": e.runs,
                    "death rate": e.deaths / max(e.runs, 1), "rate lower": low, "rate upper": high,
                    "within": within(spec, e, confidence), "score": e.score,
                    "lower bound": (lower_bound(spec, race, e)
                                    if e.trial != race.reference and len(e.per_draw) > 1
                                    else math.nan)})
        rows.append(row)
    return pd.DataFrame(rows)
