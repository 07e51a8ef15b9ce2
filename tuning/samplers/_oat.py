"""The paper's one-at-a-time tuning as an Optuna sampler (`sampler: {name: oat}`).

The paper tuned by hand, one parameter after another: try a few values of one parameter with the
others held, keep the best (lowest MWG, MH second), move on. `OATSampler` does that inside an
ordinary study, so storage, workers, resume, the race and the report are unchanged.

Its state is never kept in memory: every proposal replays the procedure over the study's stored
trials, looking each point up by its parameter values. A point already measured (by any trial,
a baseline included) is not run again; a point another worker is running counts as taken. So a
resumed study continues where it stopped, one worker with one seed is deterministic, and with
several workers every proposal is a one-parameter change of the incumbent known when it is made
(when a step's last points are still running, the next step starts from the best point measured so
far: a *speculative* step, marked as such). docs/studies.md (`sampler`) states the rules.
"""

from __future__ import annotations

import dataclasses
import json
import math
import time
from collections.abc import Sequence
from typing import Any

import numpy as np
import optuna
from optuna.distributions import (
    BaseDistribution,
    CategoricalDistribution,
    FloatDistribution,
    IntDistribution,
)
from optuna.study import StudyDirection
from optuna.trial import FrozenTrial, TrialState

from agent import Params
from tuning.spec import ParamSpec, StudySpec
from tuning.storages import schema

Distribution = FloatDistribution | IntDistribution | CategoricalDistribution
"""The distributions a study's search space holds (`distribution`)."""

PAPER_ORDER: tuple[str, ...] = ("fatigue", "h0", "tau_r", "tau_c", "attentional_limit",
                                "stm_capacity", "beta_s", "ltm_capacity", "beta_l", "lambda_l",
                                "lambda_m", "lambda_h")
"""The order of the paper's parameter-tuning section (docs/model.md §6); η was never tuned."""
START_PRESET = "initial"
DEFAULT_POINTS = 5
DEFAULT_TOLERANCE = 0.02
"""MWG differences up to this count as ties, which MH breaks (about a quarter of the sd of MWG
between blocks of 20 draws, benchmarks/objective_noise.py)."""
SHRINK = 0.5
"""Sweep s tries its points over a window of (1/2)^s of the range around the incumbent."""
MAX_STEPS = 100_000
CLAIM_WAIT = 5.0


@dataclasses.dataclass(frozen=True)
class Proposal:
    """One point: `base` (the incumbent) with `param` set to one value of the step's grid."""

    params: dict[str, Any]
    base: dict[str, Any]
    incumbent: int | None
    """The trial that measured `base` (None while the start point is unmeasured)."""
    sweep: int
    step: int
    param: str
    start: bool = False
    """The start point itself (the `initial` preset's values): no incumbent yet."""
    speculative: bool = False
    """Made while an earlier step still had points running (several workers)."""
    converged: bool = False
    """The procedure ran out of new points: a seeded random one-parameter change."""

    def tag(self) -> dict[str, Any]:
        return {"sweep": self.sweep, "step": self.step, "param": self.param,
                "incumbent": self.incumbent, "base": self.base, "start": self.start,
                "speculative": self.speculative, "converged": self.converged}


@dataclasses.dataclass(frozen=True)
class Rule:
    """The paper's choice: feasible first, then the best `primary` (MWG); values of `primary`
    within `tolerance` of the best count as ties, broken by `secondary` (MH)."""

    primary: int
    secondary: int | None
    tolerance: float

    def best(self, measured: Sequence[FrozenTrial], directions: Sequence[StudyDirection]) -> int:
        """Index into `measured` of the point to keep (ties: the earlier one, the incumbent
        comes first)."""
        excess = [sum(max(0.0, v) for v in t.constraints.values()) for t in measured]
        least = min(excess)
        pool = [i for i, e in enumerate(excess) if e == least]  # the feasible ones, if any

        def up(i: int, k: int) -> float:  # objective k of point i, larger is better
            sign = 1.0 if directions[k] == StudyDirection.MAXIMIZE else -1.0
            return sign * measured[i].values[k]

        top = max(up(i, self.primary) for i in pool)
        near = [i for i in pool if up(i, self.primary) >= top - self.tolerance]
        tiebreak = self.primary if self.secondary is None else self.secondary
        return max(near, key=lambda i: (up(i, tiebreak), -i))


def rule_for(spec: StudySpec, tolerance: float) -> Rule:
    """MWG first and MH second when they are objectives, else the objectives in file order."""
    metrics = [o.metric for o in spec.objectives]
    primary = metrics.index("MWG") if "MWG" in metrics else 0
    rest = [i for i in range(len(metrics)) if i != primary]
    secondary = metrics.index("MH") if "MH" in metrics and primary != metrics.index("MH") else (
        rest[0] if rest else None)
    return Rule(primary, secondary, tolerance)


def default_order(search: Sequence[ParamSpec]) -> tuple[str, ...]:
    """The paper's order (in Optuna names: `tau_r_gap` for a gap), then the rest in file order."""
    by_name = {p.name: p.optuna_name for p in search}
    first = [by_name[n] for n in PAPER_ORDER if n in by_name]
    return (*first, *(p.optuna_name for p in search if p.optuna_name not in first))


def distribution(p: ParamSpec) -> Distribution:
    """The Optuna distribution `tuning.search._objective.suggest` asks for."""
    if p.choices is not None:  # categorical
        return CategoricalDistribution(list(p.choices))
    assert p.low is not None and p.high is not None  # parse_study requires both for a range
    if p.type == "int":
        return IntDistribution(int(p.low), int(p.high), log=p.log, step=int(p.step or 1))
    return FloatDistribution(p.low, p.high, log=p.log, step=p.step)


def start_values(spec: StudySpec) -> tuple[dict[str, Any], list[str]]:
    """The `initial` preset's values of the searched parameters in the study's world, each moved
    into its range where it lies outside (the notes say which)."""
    start = Params.preset(START_PRESET).replace(iterations=spec.suite.iterations)
    values = spec.optuna_values(start)
    notes = []
    for p in spec.search:
        name, value = p.optuna_name, values[p.optuna_name]
        inside = _nearest(distribution(p), value)
        if inside != value:
            notes.append(f"oat: the {START_PRESET} preset's {name} {value:g} lies outside its "
                         f"search range: the sweep starts at {inside:g}")
            values[name] = inside
    return values, notes


def _nearest(dist: Distribution, value: Any) -> Any:
    """`value` moved into `dist` (clipped into the range, snapped to its step or choices)."""
    if isinstance(dist, CategoricalDistribution):
        if value in dist.choices:
            return value
        return min(dist.choices, key=lambda c: abs(c - value))
    clipped = min(max(value, dist.low), dist.high)
    step = dist.step
    if step is not None:
        clipped = dist.low + round((clipped - dist.low) / step) * step
        clipped = min(max(clipped, dist.low), dist.high)
    return int(round(clipped)) if isinstance(dist, IntDistribution) else float(clipped)


def grid(dist: Distribution, current: Any, sweep: int, points: int) -> list[Any]:
    """The values one step tries, the current one first, then the others in ascending order.

    Sweep 0 spreads `points` values evenly over the whole range (on a log scale for log ranges);
    sweep s over a window of SHRINK**s of it, centred on `current` and kept inside the range. The
    value nearest `current` is replaced by `current`, so it is always one of them. An integer
    window holding at most `points` values tries them all; categories are all tried, always.
    """
    if isinstance(dist, CategoricalDistribution):
        return [current, *(c for c in dist.choices if c != current)]
    log = dist.log
    to = math.log if log else float
    back = math.exp if log else float
    low, high, here = to(dist.low), to(dist.high), to(current)
    width = (high - low) * SHRINK ** sweep
    start = min(max(here - width / 2, low), high - width)
    spread = [dist.low if u <= low else dist.high if u >= high else _nearest(dist, back(u))
              for u in np.linspace(start, start + width, points)]  # the ends exact, not exp(log)
    values: list[Any] = spread
    if isinstance(dist, IntDistribution):
        inside = [v for v in range(dist.low, dist.high + 1, dist.step)
                  if start - 1e-9 <= to(v) <= start + width + 1e-9]
        values = inside if len(inside) <= points else spread
    if values:
        nearest = min(range(len(values)), key=lambda i: abs(to(values[i]) - here))
        values[nearest] = current
    others = sorted({v for v in values if v != current})
    return [current, *others]


def _key(params: dict[str, Any]) -> str:
    return json.dumps(params, sort_keys=True)


def _point(trial: FrozenTrial) -> dict[str, Any]:
    """The point a trial measures or will measure: its params, its fixed params while it
    waits, or the proposal it was tagged with while its params are being set."""
    if trial.state == TrialState.COMPLETE:
        return trial.params
    tag = schema.oat_tag(trial)
    if tag:
        return {**tag["base"], tag["param"]: tag["value"]}
    return trial.system_attrs.get("fixed_params") or trial.params  # params: maybe still partial


@dataclasses.dataclass
class _Index:
    """The study's points by state: measured (first COMPLETE trial), taken, failed."""

    complete: dict[str, FrozenTrial]
    taken: set[str]
    failed: set[str]

    @classmethod
    def of(cls, trials: Sequence[FrozenTrial], exclude: int) -> _Index:
        complete: dict[str, FrozenTrial] = {}
        taken: set[str] = set()
        failed: set[str] = set()
        retried = {schema.retry_of(t) for t in trials} - {None}
        for t in trials:
            if t.number == exclude or t.number in retried:  # a dead worker's: its retry counts
                continue
            key = _key(_point(t))
            if t.state == TrialState.COMPLETE:
                complete.setdefault(key, t)
            elif t.state in (TrialState.RUNNING, TrialState.WAITING):
                taken.add(key)
            elif t.state == TrialState.FAIL:
                failed.add(key)
        return cls(complete, taken - set(complete), failed - set(complete) - taken)

    def open(self, key: str) -> bool:
        return key not in self.complete and key not in self.taken and key not in self.failed


def plan(trials: Sequence[FrozenTrial], directions: Sequence[StudyDirection], *,
         space: dict[str, Distribution], order: Sequence[str], start: dict[str, Any],
         points: int, rule: Rule, exclude: int = -1) -> Proposal:
    """The next point of the procedure given the stored trials.

    Replays the steps from the start: each step's grid is built around the incumbent; the first
    point no trial has measured or taken is the proposal. A step whose points are all measured
    keeps the best of them; one with points still taken keeps the best measured so far, and the
    steps after it are speculative. A full round of steps that brings no new point means the
    procedure has converged: the proposal is then the final incumbent, marked `converged`.
    """
    index = _Index.of(trials, exclude)
    base = dict(start)
    incumbent = index.complete.get(_key(base))
    seen = {_key(base)}
    dry = 0
    speculative = False
    for step in range(MAX_STEPS):
        sweep, j = divmod(step, len(order))
        name = order[j]
        candidates = [{**base, name: v} for v in grid(space[name], base[name], sweep, points)]
        keys = [_key(p) for p in candidates]
        dry = 0 if any(k not in seen for k in keys) else dry + 1
        seen.update(keys)
        if dry >= len(order):
            return Proposal(base, base, incumbent.number if incumbent else None, sweep, step, "",
                            converged=True)
        for point, key in zip(candidates, keys, strict=True):
            if index.open(key):
                return Proposal(point, base, incumbent.number if incumbent else None, sweep,
                                step, name, start=key == _key(start), speculative=speculative)
        measured = [(p, index.complete[k])
                    for p, k in zip(candidates, keys, strict=True) if k in index.complete]
        speculative = speculative or any(k in index.taken for k in keys)
        if measured:
            best = rule.best([t for _, t in measured], directions)
            base, incumbent = dict(measured[best][0]), measured[best][1]
    raise RuntimeError(f"the one-at-a-time replay did not end within {MAX_STEPS} steps")


class OATSampler(optuna.samplers.BaseSampler):
    """One-at-a-time tuning (the paper's procedure) over `space`, in `order`, from `start`.

    Every proposal is derived from the stored trials (`plan`), so the sampler holds no state but
    its seed, which only the rare converged case uses.
    """

    def __init__(self, space: dict[str, Distribution], start: dict[str, Any], *,
                 order: Sequence[str], points: int = DEFAULT_POINTS, rule: Rule,
                 seed: int | None = None) -> None:
        self._space = dict(space)
        self._start = dict(start)
        self._order = tuple(order)
        self._points = points
        self._rule = rule
        self._seed = seed
        self._random = optuna.samplers.RandomSampler(seed=seed)

    def infer_relative_search_space(self, study: optuna.Study,
                                    trial: FrozenTrial) -> dict[str, BaseDistribution]:
        return dict(self._space)

    def sample_relative(self, study: optuna.Study, trial: FrozenTrial,
                        search_space: dict[str, BaseDistribution]) -> dict[str, Any]:
        if not search_space:
            return {}
        proposal = self.propose(study, trial.number)
        fixed = trial.system_attrs.get("fixed_params") or {}
        if fixed:  # an enqueued trial with some values given: fill the rest, untagged
            return {k: v for k, v in proposal.params.items() if k not in fixed}
        tag = {**proposal.tag(), "value": proposal.params[proposal.param]}
        # Tagged before its params are stored, so other workers see the point as taken.
        schema.record_oat_tag(study, trial, tag)
        return proposal.params

    def propose(self, study: optuna.Study, number: int) -> Proposal:
        proposal = plan(_after_earlier_claims(study, number), study.directions, space=self._space,
                        order=self._order, start=self._start, points=self._points,
                        rule=self._rule, exclude=number)
        return self._random_change(proposal, number) if proposal.converged else proposal

    def _random_change(self, final: Proposal, number: int) -> Proposal:
        """Nothing new to try: a seeded random one-parameter change of the final incumbent."""
        rng = np.random.default_rng([self._seed or 0, number])
        name = self._order[int(rng.integers(len(self._order)))]
        values = grid(self._space[name], final.base[name], 0, 4 * self._points)[1:]
        value = values[int(rng.integers(len(values)))] if values else final.base[name]
        return dataclasses.replace(final, params={**final.base, name: value}, param=name)

    def sample_independent(self, study: optuna.Study, trial: FrozenTrial, param_name: str,
                           param_distribution: BaseDistribution) -> Any:
        return self._random.sample_independent(study, trial, param_name, param_distribution)

    def reseed_rng(self) -> None:
        self._random.reseed_rng()


def _after_earlier_claims(study: optuna.Study, number: int) -> list[FrozenTrial]:
    """The study's trials once every RUNNING trial numbered below `number` shows its point.

    Two workers that plan at the same moment would propose the same point. Trial numbers order
    them: a trial plans only after every earlier one has claimed its point (they tag it before
    anything else), so of two simultaneous plans the later one knows the earlier's claim. The wait
    is the few milliseconds between another worker's trial starting and its tag; after
    CLAIM_WAIT seconds (a worker that died in between) the plan goes ahead.
    """
    deadline = time.monotonic() + CLAIM_WAIT
    while True:
        trials = study.get_trials(deepcopy=False)
        unclaimed = [t for t in trials if t.number < number and t.state == TrialState.RUNNING
                     and not _point(t)]
        if not unclaimed or time.monotonic() > deadline:
            return trials
        time.sleep(0.002)


def oat_sampler(spec: StudySpec) -> OATSampler:
    """The sampler of a study file whose `sampler.name` is `oat` (options checked by the parser).

    Seeded with the study's `sampler.seed`, not a worker's: its only random draws (once it has
    converged) then depend on the trial number alone, so a resumed study draws the same.
    """
    options = spec.sampler.options
    space = {p.optuna_name: distribution(p) for p in spec.search}
    start, _ = start_values(spec)
    return OATSampler(space, start, order=options.get("order") or default_order(spec.search),
                      points=int(options.get("points", DEFAULT_POINTS)),
                      rule=rule_for(spec, float(options.get("tolerance", DEFAULT_TOLERANCE))),
                      seed=spec.sampler.seed)
