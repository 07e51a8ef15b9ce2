"""Optuna's multivariate TPE without re-reading every finished trial on every ask.

On each ask `optuna.samplers.TPESampler` converts the parameters of every finished trial to its
internal representation and parses every trial's constraints from its system attrs: pure-Python
work that grows with the study (at trial 1,000 of the final study most of its ask). A finished
trial never changes, so this subclass remembers both per trial and otherwise runs Optuna's own
code. It samples exactly what Optuna's sampler samples (tested against it,
`tests/tuning/test_tpe.py`): it overrides private methods of Optuna 5, which that test guards.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import optuna
from optuna.distributions import BaseDistribution, CategoricalDistribution
from optuna.samplers._tpe import sampler as _optuna_tpe
from optuna.study import Study
from optuna.trial import FrozenTrial, TrialState

_Row = tuple[float, ...] | None  # a trial's internal values, None if it lacks a parameter


class TPESampler(optuna.samplers.TPESampler):
    """`optuna.samplers.TPESampler` with per-trial results remembered (same arguments)."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self._rows: dict[tuple[tuple[str, BaseDistribution], ...], dict[int, _Row]] = {}
        self._infeasibility: dict[int, float] = {}

    def _get_internal_repr(self, trials: list[FrozenTrial],
                           search_space: dict[str, BaseDistribution],
                           study: Study) -> dict[str, np.ndarray]:
        known = self._rows.setdefault(tuple(search_space.items()), {})
        rows = []
        for trial in trials:
            if not trial.state.is_finished():  # in flight: its parameters may still grow
                row = self._row(trial, search_space, study)
            elif (row := known.get(trial._trial_id, ())) == ():  # noqa: SLF001
                row = known[trial._trial_id] = self._row(trial, search_space, study)  # noqa: SLF001
            if row is not None:
                rows.append(row)
        table = np.array(rows, dtype=float).reshape(len(rows), len(search_space))
        # Optuna's columns are np.asarray of the values: int64 for a categorical's indices.
        return {name: (table[:, i].astype(np.int64)
                       if rows and isinstance(dist, CategoricalDistribution) else table[:, i])
                for i, (name, dist) in enumerate(search_space.items())}

    def _row(self, trial: FrozenTrial, search_space: dict[str, BaseDistribution],
             study: Study) -> _Row:
        params = self._get_params(trial, study)
        if not search_space.keys() <= params.keys():
            return None
        return tuple(dist.to_internal_repr(params[name]) for name, dist in search_space.items())

    def _sample(self, study: Study, trial: FrozenTrial,
                search_space: dict[str, BaseDistribution]) -> dict[str, Any]:
        # Optuna's `TPESampler._sample` (5.x), with `_split_trials` below.
        if self._constant_liar:
            states = [TrialState.COMPLETE, TrialState.PRUNED, TrialState.RUNNING]
        else:
            states = [TrialState.COMPLETE, TrialState.PRUNED]
        trials = study._get_trials(deepcopy=False, states=states,  # noqa: SLF001
                                   use_cache=not self._constant_liar)
        if self._constant_liar:
            trials = [t for t in trials if trial.number != t.number]
        if self._gamma is None:
            self._gamma = (_optuna_tpe.default_gamma if len(study.directions) <= 1
                           else _optuna_tpe.default_gamma_multiobjective)
        n = sum(t.state != TrialState.RUNNING for t in trials)
        below_trials, above_trials = self._split_trials(study, trials, self._gamma(n))
        mpe_below = self._build_parzen_estimator(study, search_space, below_trials,
                                                 handle_below=True)
        mpe_above = self._build_parzen_estimator(study, search_space, above_trials,
                                                 handle_below=False)
        samples_below = mpe_below.sample(self._rng.rng, self._n_ei_candidates)
        acq_func_vals = self._compute_acquisition_func(samples_below, mpe_below, mpe_above)
        ret = self._compare(samples_below, acq_func_vals)
        for param_name, dist in search_space.items():
            ret[param_name] = dist.to_external_repr(ret[param_name])
        return ret

    def _infeasible_score(self, trial: FrozenTrial) -> float:
        """Optuna's `_get_infeasible_trial_score`, remembered per finished trial."""
        score = self._infeasibility.get(trial._trial_id)  # noqa: SLF001
        if score is None:
            score = _optuna_tpe._get_infeasible_trial_score(trial)  # noqa: SLF001
            if trial.state.is_finished():
                self._infeasibility[trial._trial_id] = score  # noqa: SLF001
        return score

    def _split_trials(self, study: Study, trials: list[FrozenTrial],
                      n_below: int) -> tuple[list[FrozenTrial], list[FrozenTrial]]:
        """Optuna's `_split_trials` (5.x) with the infeasibility scores remembered."""
        complete, pruned, running, infeasible = [], [], [], []
        for t in trials:
            if t.state == TrialState.RUNNING:
                running.append(t)
            elif self._infeasible_score(t) > 0:
                infeasible.append(t)
            elif t.state == TrialState.COMPLETE:
                complete.append(t)
            else:
                pruned.append(t)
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
        below.sort(key=lambda t: t.number)
        above.sort(key=lambda t: t.number)
        return below, above
