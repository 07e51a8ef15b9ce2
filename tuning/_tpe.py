"""Optuna's multivariate TPE without re-reading every finished trial on every ask.

On each ask `optuna.samplers.TPESampler` converts the parameters of every finished trial to its
internal representation and parses every trial's constraints from its system attrs: pure-Python
work that grows with the study. A finished trial never changes, so this subclass keeps both per
trial (the parameters as rows of one array), ranks two objectives' trials with one sort where
Optuna peels one Pareto front at a time over the whole study, and builds the Parzen estimators
and computes their samples and log-densities with `tuning._parzen`, which gives Optuna's floats
in fewer passes; otherwise it runs Optuna's own code. It samples exactly what Optuna's sampler
samples (tested against it, `tests/tuning/test_speedups.py`): it overrides private methods of
Optuna 5, which that test guards.
"""

from __future__ import annotations

import operator
from typing import Any, NamedTuple

import numpy as np
import optuna
from numba import njit
from optuna.distributions import BaseDistribution, CategoricalDistribution
from optuna.samplers._tpe import sampler as _optuna_tpe
from optuna.samplers._tpe.parzen_estimator import _ParzenEstimator
from optuna.study import Study, StudyDirection
from optuna.study._multi_objective import _fast_non_domination_rank
from optuna.trial import FrozenTrial, TrialState

from tuning import _parzen

_NUMBER = operator.attrgetter("_number")  # `FrozenTrial.number` without the property call
_Row = tuple[float, ...] | None  # a trial's internal values, None if it lacks a parameter


class _Table:
    """Floats kept per finished trial, one row each: its parameters' internal values (one table
    per search space) or its objective values."""

    def __init__(self, width: int) -> None:
        self.rows = np.empty((64, width))
        self.size = 0
        self.at: dict[int, int | None] = {}  # trial id -> its row (None: no row, lacks a value)

    def add(self, trial_id: int, row: _Row) -> int | None:
        if row is None:
            self.at[trial_id] = None
            return None
        if self.size == len(self.rows):
            self.rows = np.concatenate([self.rows, np.empty_like(self.rows)])
        self.rows[self.size] = row
        self.at[trial_id] = self.size
        self.size += 1
        return self.size - 1

    def take(self, picks: list[int], extra: list[tuple[float, ...]]) -> np.ndarray:
        """Rows `picks` in order; a negative pick -1-j is row j of `extra`."""
        if not extra:
            return self.rows[np.asarray(picks, dtype=np.intp)]
        rows = np.concatenate([self.rows[:self.size], np.array(extra, dtype=float)])
        index = np.asarray(picks, dtype=np.intp)
        return rows[np.where(index < 0, self.size - 1 - index, index)]


class _Groups(NamedTuple):
    complete: list[FrozenTrial]
    pruned: list[FrozenTrial]
    running: list[FrozenTrial]
    infeasible: list[FrozenTrial]


class TPESampler(optuna.samplers.TPESampler):
    """`optuna.samplers.TPESampler` with per-trial results remembered (same arguments)."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self._parzen_estimator_cls = _parzen.ParzenEstimator
        self._tables: dict[tuple[tuple[str, BaseDistribution], ...], _Table] = {}
        self._infeasibility: dict[int, float] = {}
        self._values: _Table | None = None  # complete trials' objective values

    def _get_internal_repr(self, trials: list[FrozenTrial],
                           search_space: dict[str, BaseDistribution],
                           study: Study) -> dict[str, np.ndarray]:
        table = self._tables.get(key := tuple(search_space.items()))
        if table is None:
            table = self._tables[key] = _Table(len(search_space))
        in_flight: list[tuple[float, ...]] = []  # their parameters may still grow: not kept
        picks = []
        for trial in trials:
            if (state := trial.state) is TrialState.RUNNING or state is TrialState.WAITING:
                if (row := self._row(trial, search_space, study)) is not None:
                    picks.append(-1 - len(in_flight))
                    in_flight.append(row)
                continue
            if (trial_id := trial._trial_id) in table.at:  # noqa: SLF001
                at = table.at[trial_id]
            else:
                at = table.add(trial_id, self._row(trial, search_space, study))
            if at is not None:
                picks.append(at)
        values = table.take(picks, in_flight)
        # Optuna's columns are np.asarray of the values: int64 for a categorical's indices.
        return {name: (values[:, i].astype(np.int64)
                       if picks and isinstance(dist, CategoricalDistribution) else values[:, i])
                for i, (name, dist) in enumerate(search_space.items())}

    def _row(self, trial: FrozenTrial, search_space: dict[str, BaseDistribution],
             study: Study) -> _Row:
        params = self._get_params(trial, study)
        if not search_space.keys() <= params.keys():
            return None
        return tuple(dist.to_internal_repr(params[name]) for name, dist in search_space.items())

    def _sample(self, study: Study, trial: FrozenTrial,
                search_space: dict[str, BaseDistribution]) -> dict[str, Any]:
        # Optuna's `TPESampler._sample` (5.x), with its `_split_trials` in `_sort_out` and `_split`.
        if self._constant_liar:
            states = [TrialState.COMPLETE, TrialState.PRUNED, TrialState.RUNNING]
        else:
            states = [TrialState.COMPLETE, TrialState.PRUNED]
        trials = study._get_trials(deepcopy=False, states=states,  # noqa: SLF001
                                   use_cache=not self._constant_liar)
        if self._constant_liar:
            me = trial.number
            trials = [t for t in trials if t._number != me]  # noqa: SLF001
        if self._gamma is None:
            self._gamma = (_optuna_tpe.default_gamma if len(study.directions) <= 1
                           else _optuna_tpe.default_gamma_multiobjective)
        groups = self._sort_out(trials)
        n = len(trials) - len(groups.running)
        below_trials, above_trials = self._split(study, groups, self._gamma(n))
        mpe_below = self._build_parzen_estimator(study, search_space, below_trials,
                                                 handle_below=True)
        mpe_above = self._build_parzen_estimator(study, search_space, above_trials,
                                                 handle_below=False)
        samples_below = mpe_below._untransform(_parzen.sample(  # noqa: SLF001
            mpe_below._mixture_distribution, self._rng.rng, self._n_ei_candidates))  # noqa: SLF001
        acq_func_vals = self._compute_acquisition_func(samples_below, mpe_below, mpe_above)
        ret = self._compare(samples_below, acq_func_vals)
        for param_name, dist in search_space.items():
            ret[param_name] = dist.to_external_repr(ret[param_name])
        return ret

    def _compute_acquisition_func(self, samples: dict[str, np.ndarray],
                                  mpe_below: _ParzenEstimator,
                                  mpe_above: _ParzenEstimator) -> np.ndarray:
        x = mpe_below._transform(samples)  # noqa: SLF001 (both share the search space)
        return (_parzen.log_pdf(mpe_below._mixture_distribution, x)  # noqa: SLF001
                - _parzen.log_pdf(mpe_above._mixture_distribution, x))  # noqa: SLF001

    def _infeasible_score(self, trial: FrozenTrial) -> float:
        """Optuna's `_get_infeasible_trial_score`, remembered per finished trial."""
        score = self._infeasibility.get(trial._trial_id)  # noqa: SLF001
        if score is None:
            score = _optuna_tpe._get_infeasible_trial_score(trial)  # noqa: SLF001
            if trial.state.is_finished():
                self._infeasibility[trial._trial_id] = score  # noqa: SLF001
        return score

    def _sort_out(self, trials: list[FrozenTrial]) -> _Groups:
        """The trials as Optuna's `_split_trials` sorts them out first, the infeasibility scores
        remembered; a pass over the whole study on every ask, so one dict lookup a trial."""
        groups = _Groups([], [], [], [])
        known = self._infeasibility
        for t in trials:
            if (state := t.state) is TrialState.RUNNING:
                groups.running.append(t)
                continue
            if (score := known.get(t._trial_id)) is None:  # noqa: SLF001
                score = self._infeasible_score(t)
            if score > 0:
                groups.infeasible.append(t)
            elif state is TrialState.COMPLETE:
                groups.complete.append(t)
            else:
                groups.pruned.append(t)
        return groups

    def _split(self, study: Study, groups: _Groups,
               n_below: int) -> tuple[list[FrozenTrial], list[FrozenTrial]]:
        """The rest of Optuna's `_split_trials` (5.x): `n_below` trials below, the rest above."""
        complete, pruned, running, infeasible = groups
        if len(study.directions) > 1:
            below_complete, above_complete = self._split_multi_objective(complete, study, n_below)
        else:
            below_complete, above_complete = _optuna_tpe._split_complete_trials(  # noqa: SLF001
                complete, study, n_below)
        n_below = max(0, n_below - len(below_complete))
        below_pruned, above_pruned = _optuna_tpe._split_pruned_trials(  # noqa: SLF001
            pruned, study, n_below)
        n_below = max(0, n_below - len(below_pruned))
        infeasible.sort(key=self._infeasible_score)
        n_infeasible = min(n_below, len(infeasible))
        below = below_complete + below_pruned + infeasible[:n_infeasible]
        above = above_complete + above_pruned + infeasible[n_infeasible:] + running
        below.sort(key=_NUMBER)
        above.sort(key=_NUMBER)
        return below, above

    def _split_multi_objective(self, trials: list[FrozenTrial], study: Study,
                               n_below: int) -> tuple[list[FrozenTrial], list[FrozenTrial]]:
        """Optuna's `_split_complete_trials_multi_objective` (5.x), each trial's values read
        once."""
        n_below = min(n_below, len(trials))
        if n_below == 0:
            return [], list(trials)
        if n_below == len(trials):
            return list(trials), []
        if self._values is None:
            self._values = _Table(len(study.directions))
        rows = []
        for t in trials:
            if (row := self._values.at.get(t._trial_id)) is None:  # noqa: SLF001
                row = self._values.add(t._trial_id, tuple(t.values))  # noqa: SLF001
            assert row is not None  # a complete trial has its values
            rows.append(row)
        lvals = self._values.take(rows, [])
        lvals *= [-1.0 if d == StudyDirection.MAXIMIZE else 1.0 for d in study.directions]
        ranks = nondomination_rank(lvals, n_below)
        rank_values, rank_counts = np.unique(ranks, return_counts=True)
        last_rank = int(np.max(rank_values[np.cumsum(rank_counts) <= n_below], initial=-1))
        indices = np.arange(len(trials))
        indices_below = indices[ranks <= last_rank]
        if indices_below.size < n_below:  # tie-break by hypervolume subset selection (HSSP)
            tie = ranks == last_rank + 1
            tie_lvals = lvals[tie]
            indices_below = np.append(indices_below, _optuna_tpe._solve_hssp_with_cache(  # noqa: SLF001
                tuple(tie_lvals.ravel()), tuple(indices[tie]), n_below - indices_below.size,
                tuple(_optuna_tpe._get_reference_point(tie_lvals))))  # noqa: SLF001
        is_below = np.zeros(len(trials), dtype=bool)
        is_below[indices_below] = True
        flags = is_below.tolist()
        return ([t for t, b in zip(trials, flags, strict=True) if b],
                [t for t, b in zip(trials, flags, strict=True) if not b])


def nondomination_rank(lvals: np.ndarray, n_below: int) -> np.ndarray:
    """Optuna's `_fast_non_domination_rank(lvals, n_below=n_below)` (no penalty, `n_below` ≥ 1):
    each row's Pareto rank, ranks past the one that reaches `n_below` rows cut to one worse.

    Optuna peels one front at a time, each pass over the whole study; with two objectives one
    sort and one pass give the same ranks (`_ranks_2d`). Other shapes, and NaN, go to Optuna.
    """
    if lvals.ndim != 2 or lvals.shape[1] != 2 or len(lvals) == 0 or np.isnan(lvals).any():
        return _fast_non_domination_rank(lvals, n_below=n_below)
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
