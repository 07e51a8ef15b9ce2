"""Optuna's multivariate TPE without going over every trial on every ask.

On each ask `optuna.samplers.TPESampler` goes over every trial of the study several times: it
sorts them out (running; infeasible, from the constraints in their system attrs; complete;
pruned), ranks the complete ones into Pareto fronts one front per pass, and converts each trial's
parameters to its internal representation: work that grows with the study, and slow in a run,
where the runs between two asks leave the caches cold. A finished trial never changes, so this
subclass keeps a ledger of the study's trials up to its first unfinished one, each sorted out
once, its parameters and values rows of arrays; an ask reads only the trials after them and
splits by position. It ranks two objectives with one sort (`nondomination_rank`), and builds the
Parzen estimators and computes their samples and log-densities with `_parzen`, which gives
Optuna's floats in fewer passes; otherwise it runs Optuna's own code. It samples exactly what
Optuna's sampler samples (tested against it, `tests/tuning/test_speedups.py`): it overrides
private methods of Optuna 5, which that test guards; `tuning.samplers._tpe_gate` builds it only on
the Optuna versions that test passed on.
"""

from __future__ import annotations

import math
import operator
from collections.abc import Sequence
from typing import Any, NamedTuple

import numpy as np
import optuna
from numba import njit
from optuna.distributions import BaseDistribution, CategoricalDistribution
from optuna.study import Study, StudyDirection
from optuna.trial import FrozenTrial, TrialState

from tuning.samplers import _parzen
from tuning.samplers._tpe_gate import optuna_multi_objective as _multi_objective
from tuning.samplers._tpe_gate import optuna_parzen_estimator as _pe
from tuning.samplers._tpe_gate import optuna_tpe as _optuna_tpe

_Space = tuple[tuple[str, BaseDistribution], ...]

# What a trial is to the split (Optuna's `_split_trials`); OTHER: a state TPE does not read.
COMPLETE, PRUNED, INFEASIBLE, RUNNING, OTHER = range(5)


class _Table:
    """Rows of floats, one per trial of the ledger (or of an ask's tail), appended in order."""

    def __init__(self, width: int) -> None:
        self.rows = np.empty((64, width))
        self.size = 0

    def add(self, row: tuple[float, ...] | list[float]) -> None:
        if self.size == len(self.rows):
            self.rows = np.concatenate([self.rows, np.empty_like(self.rows)])
        self.rows[self.size] = row
        self.size += 1

    def with_rows(self, extra: Sequence[tuple[float, ...]]) -> np.ndarray:
        """The rows, then `extra`'s."""
        if not extra:
            return self.rows[:self.size]
        return np.concatenate([self.rows[:self.size], np.array(extra, dtype=float)])


class _Ledger:
    """A study's trials up to its first unfinished one, sorted out once: a finished trial never
    changes, so each ask reads only the trials after them (its "tail") from the study."""

    def __init__(self, n_objectives: int) -> None:
        self.trials: list[FrozenTrial] = []
        self.facts = _Table(2)  # kind, infeasibility score (Optuna's, > 0: infeasible)
        self.values = _Table(n_objectives)  # a complete feasible trial's values, else NaN
        self.params: dict[_Space, _Table] = {}  # internal values and 1 (0: lacks one)
        self.nan = (math.nan,) * n_objectives

    def values_row(self, trial: FrozenTrial, kind: int) -> tuple[float, ...]:
        """A complete feasible trial's objective values, else NaNs (the split reads no other)."""
        return tuple(trial.values) if kind == COMPLETE else self.nan


class _View(NamedTuple):
    """One ask's trials: the ledger's, then the tail's (in number order, the asking one left
    out); arrays over both, indexed by position."""
    settled: list[FrozenTrial]  # the ledger's trials: positions below len(settled)
    tail: list[FrozenTrial]
    kinds: np.ndarray
    scores: np.ndarray
    values: np.ndarray

    def trial(self, position: int) -> FrozenTrial:
        n = len(self.settled)
        return self.settled[position] if position < n else self.tail[position - n]


class TPESampler(optuna.samplers.TPESampler):
    """`optuna.samplers.TPESampler` with finished trials sorted out once (same arguments)."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self._parzen_estimator_cls = _parzen.ParzenEstimator
        self._ledger: _Ledger | None = None

    def _sample_relative(self, study: Study, trial: FrozenTrial,
                         search_space: dict[str, BaseDistribution]) -> dict[str, Any]:
        # Optuna's, with its count of finished trials from the ledger.
        if search_space == {}:
            return {}
        view = self._view(study, trial)
        if np.count_nonzero(view.kinds <= INFEASIBLE) < self._n_startup_trials:
            return {}
        return self._sample_view(study, search_space, view)

    def _sample_view(self, study: Study, search_space: dict[str, BaseDistribution],
                     view: _View) -> dict[str, Any]:
        # Optuna's `TPESampler._sample` (5.x) on positions of the view, not lists of trials.
        if self._gamma is None:
            self._gamma = (_optuna_tpe.default_gamma if len(study.directions) <= 1
                           else _optuna_tpe.default_gamma_multiobjective)
        n = int(np.count_nonzero(view.kinds <= INFEASIBLE))  # Optuna's: not RUNNING
        below, above = self._split(study, view, self._gamma(n))
        mpe_below = self._estimator(study, search_space, self._observations(
            study, search_space, view, below), handle_below=True)
        mpe_above = self._estimator(study, search_space, self._observations(
            study, search_space, view, above), handle_below=False)
        samples_below = mpe_below._untransform(_parzen.sample(  # noqa: SLF001
            mpe_below._mixture_distribution, self._rng.rng, self._n_ei_candidates))  # noqa: SLF001
        acq_func_vals = self._compute_acquisition_func(samples_below, mpe_below, mpe_above)
        ret = self._compare(samples_below, acq_func_vals)
        for param_name, dist in search_space.items():
            ret[param_name] = dist.to_external_repr(ret[param_name])
        return ret

    def _compute_acquisition_func(self, samples: dict[str, np.ndarray],
                                  mpe_below: _pe._ParzenEstimator,
                                  mpe_above: _pe._ParzenEstimator) -> np.ndarray:
        x = mpe_below._transform(samples)  # noqa: SLF001 (both share the search space)
        return (_parzen.log_pdf(mpe_below._mixture_distribution, x)  # noqa: SLF001
                - _parzen.log_pdf(mpe_above._mixture_distribution, x))  # noqa: SLF001

    # ------------------------------------------------------------------------- the ledger

    def _view(self, study: Study, me: FrozenTrial) -> _View:
        """The study's trials as the split reads them (Optuna's COMPLETE, PRUNED and RUNNING
        ones but `me`), the ledger brought up to date first."""
        # Optuna reads the study afresh for the constant liar (other threads' running trials).
        trials = study._get_trials(deepcopy=False,  # noqa: SLF001
                                   use_cache=not self._constant_liar)
        ledger = self._ledger
        if (ledger is None or len(trials) < len(ledger.trials)
                or not all(map(operator.is_, trials, ledger.trials))):  # another study
            ledger = self._ledger = _Ledger(len(study.directions))
        settled = len(ledger.trials)
        while settled < len(trials) and trials[settled].state.is_finished():
            self._settle(ledger, trials[settled], study)
            settled += 1
        tail = [t for t in trials[settled:] if t._number != me._number]  # noqa: SLF001
        facts = [self._facts(t) for t in tail]
        values = [ledger.values_row(t, kind) for t, (kind, _) in zip(tail, facts, strict=True)]
        all_facts = ledger.facts.with_rows(facts)
        return _View(ledger.trials, tail, all_facts[:, 0], all_facts[:, 1],
                     ledger.values.with_rows(values))

    def _settle(self, ledger: _Ledger, trial: FrozenTrial, study: Study) -> None:
        ledger.trials.append(trial)
        kind, score = self._facts(trial)
        ledger.facts.add((kind, score))
        ledger.values.add(ledger.values_row(trial, kind))
        for space, table in ledger.params.items():
            table.add(self._row(trial, dict(space), study))

    @staticmethod
    def _facts(trial: FrozenTrial) -> tuple[int, float]:
        """Its kind and Optuna's infeasibility score, sorted out as `_split_trials` does."""
        state = trial.state
        if state is TrialState.RUNNING:  # its constraints are not set yet
            return RUNNING, 0.0
        if state is not TrialState.COMPLETE and state is not TrialState.PRUNED:
            return OTHER, 0.0
        score = _optuna_tpe._get_infeasible_trial_score(trial)  # noqa: SLF001
        if score > 0:
            return INFEASIBLE, score
        return (COMPLETE if state is TrialState.COMPLETE else PRUNED), score

    def _row(self, trial: FrozenTrial, search_space: dict[str, BaseDistribution],
             study: Study) -> tuple[float, ...]:
        """Its internal values and a 1, or NaNs and a 0 if it lacks one (Optuna's
        `_get_internal_repr` skips such a trial)."""
        params = self._get_params(trial, study)
        if not search_space.keys() <= params.keys():
            return (math.nan,) * len(search_space) + (0.0,)
        return tuple(dist.to_internal_repr(params[name])
                     for name, dist in search_space.items()) + (1.0,)

    def _observations(self, study: Study, search_space: dict[str, BaseDistribution],
                      view: _View, positions: np.ndarray) -> dict[str, np.ndarray]:
        """Optuna's `_get_internal_repr` of the trials at `positions` (ascending)."""
        assert self._ledger is not None
        ledger = self._ledger
        table = ledger.params.get(space := tuple(search_space.items()))
        if table is None:
            table = ledger.params[space] = _Table(len(search_space) + 1)
            for t in ledger.trials:
                table.add(self._row(t, search_space, study))
        in_tail = positions >= (settled := len(view.settled))
        rows = table.rows[positions[~in_tail]]
        if in_tail.any():  # their parameters may still grow: read afresh
            rows = np.concatenate([rows, np.array([
                self._row(view.tail[p - settled], search_space, study)
                for p in positions[in_tail]])])
        rows = rows[rows[:, -1] == 1.0]
        # Optuna's columns are np.asarray of the values: int64 for a categorical's indices.
        return {name: (rows[:, i].astype(np.int64)
                       if len(rows) and isinstance(dist, CategoricalDistribution) else rows[:, i])
                for i, (name, dist) in enumerate(search_space.items())}

    def _estimator(self, study: Study, search_space: dict[str, BaseDistribution],
                   observations: dict[str, np.ndarray], handle_below: bool) -> _pe._ParzenEstimator:
        """Optuna's `_build_parzen_estimator` from the observations."""
        if handle_below and study._is_multi_objective():  # noqa: SLF001
            n_below = len(next(iter(observations.values()))) if observations else 0
            return self._parzen_estimator_cls(observations, search_space,
                                              self._parzen_estimator_parameters, np.ones(n_below))
        return self._parzen_estimator_cls(observations, search_space,
                                          self._parzen_estimator_parameters)

    # ------------------------------------------------------------------------- the split

    def _split(self, study: Study, view: _View,
               n_below: int) -> tuple[np.ndarray, np.ndarray]:
        """Optuna's `_split_trials` (5.x): positions of `n_below` trials below, the rest above,
        each in number order."""
        complete = np.flatnonzero(view.kinds == COMPLETE)
        n_complete_below = min(n_below, len(complete))
        values = view.values[complete]
        if len(study.directions) > 1:
            is_below = _below_multi_objective(values, study, n_complete_below)
        else:  # Optuna's `sorted` by value, reversed to maximise: both stable
            column = values[:, 0] if study.direction == StudyDirection.MINIMIZE else -values[:, 0]
            is_below = np.zeros(len(complete), dtype=bool)
            is_below[np.argsort(column, kind="stable")[:n_complete_below]] = True
        below, above = [complete[is_below]], [complete[~is_below]]
        n_below = max(0, n_below - int(is_below.sum()))
        if (pruned := np.flatnonzero(view.kinds == PRUNED).tolist()):
            trials = [view.trial(p) for p in pruned]
            at = {id(t): p for t, p in zip(trials, pruned, strict=True)}
            below_pruned, above_pruned = _optuna_tpe._split_pruned_trials(  # noqa: SLF001
                trials, study, n_below)
            below.append(np.array([at[id(t)] for t in below_pruned], dtype=np.intp))
            above.append(np.array([at[id(t)] for t in above_pruned], dtype=np.intp))
            n_below = max(0, n_below - len(below_pruned))
        infeasible = np.flatnonzero(view.kinds == INFEASIBLE)
        infeasible = infeasible[np.argsort(view.scores[infeasible], kind="stable")]
        below.append(infeasible[:n_below])
        above += [infeasible[n_below:], np.flatnonzero(view.kinds == RUNNING)]
        return np.sort(np.concatenate(below)), np.sort(np.concatenate(above))


def _below_multi_objective(values: np.ndarray, study: Study, n_below: int) -> np.ndarray:
    """Optuna's `_split_complete_trials_multi_objective` (5.x) as a mask of the trials below."""
    is_below = np.zeros(len(values), dtype=bool)
    if n_below == 0:
        return is_below
    if n_below == len(values):
        return ~is_below
    lvals = values * [-1.0 if d == StudyDirection.MAXIMIZE else 1.0 for d in study.directions]
    ranks = nondomination_rank(lvals, n_below)
    rank_values, rank_counts = np.unique(ranks, return_counts=True)
    last_rank = int(np.max(rank_values[np.cumsum(rank_counts) <= n_below], initial=-1))
    indices = np.arange(len(values))
    indices_below = indices[ranks <= last_rank]
    if indices_below.size < n_below:  # tie-break by hypervolume subset selection (HSSP)
        tie = ranks == last_rank + 1
        tie_lvals = lvals[tie]
        indices_below = np.append(indices_below, _optuna_tpe._solve_hssp_with_cache(  # noqa: SLF001
            tuple(tie_lvals.ravel()), tuple(indices[tie]), n_below - indices_below.size,
            tuple(_optuna_tpe._get_reference_point(tie_lvals))))  # noqa: SLF001
    is_below[indices_below] = True
    return is_below


RANKED_FROM = 300  # trials from which `_ranks_2d` pays for its compiling (~0.75 s, once)


def nondomination_rank(lvals: np.ndarray, n_below: int) -> np.ndarray:
    """Optuna's `_fast_non_domination_rank(lvals, n_below=n_below)` (no penalty, `n_below` ≥ 1):
    each row's Pareto rank, ranks past the one that reaches `n_below` rows cut to one worse.

    Optuna peels one front at a time, each pass over the whole study; with two objectives one
    sort and one compiled pass give the same ranks (`_ranks_2d`), from `RANKED_FROM` trials on
    (the 200-trial main command never compiles it). Other shapes, and NaN, go to Optuna.
    """
    if (len(lvals) < RANKED_FROM or lvals.ndim != 2 or lvals.shape[1] != 2
            or np.isnan(lvals).any()):
        return _multi_objective._fast_non_domination_rank(  # noqa: SLF001
            lvals, n_below=n_below)
    order = np.lexsort((lvals[:, 1], lvals[:, 0]))
    return _ranks_2d(lvals[order, 0], lvals[order, 1], order, n_below)


@njit(cache=True)
def _ranks_2d(x, y, order, n_below):  # type: ignore[no-untyped-def]
    """Ranks of lexsorted points (x, y): a point is dominated by any earlier one, not equal to
    it, with y no greater; its rank is one more than its dominators' highest, found by binary
    search over the least y of each rank so far (non-decreasing with the rank)."""
    n = len(x)
    ranks = np.empty(n, np.int64)
    least_y = np.empty(n)
    per_rank = np.zeros(n + 1, np.int64)  # distinct points of each rank
    n_ranks = 0
    for i in range(n):
        if i > 0 and x[i] == x[i - 1] and y[i] == y[i - 1]:
            ranks[i] = ranks[i - 1]  # a duplicate shares its twin's rank
            continue
        lo, hi = 0, n_ranks
        while lo < hi:
            mid = (lo + hi) // 2
            if least_y[mid] <= y[i]:
                lo = mid + 1
            else:
                hi = mid
        ranks[i] = lo
        least_y[lo] = y[i]
        n_ranks = max(n_ranks, lo + 1)
        per_rank[lo] += 1
    n_below = min(n_below, per_rank.sum())  # Optuna's peeling stops once n_below are ranked
    cut, ranked = 0, 0
    while ranked < n_below:
        ranked += per_rank[cut]
        cut += 1
    out = np.empty(n, np.int64)
    for i in range(n):
        out[order[i]] = min(ranks[i], cut)
    return out
