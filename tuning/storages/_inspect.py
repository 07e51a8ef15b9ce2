"""Reading stored studies: lists with counts, one study's summary and Pareto set."""

from __future__ import annotations

import copy
import math
from collections.abc import Container
from typing import Any, cast

import optuna
from optuna.trial import FrozenTrial, TrialState

from agent import did_you_mean
from tuning.spec import ConfigError, check_name
from tuning.storages import _schema as schema
from tuning.storages._trials import trial_id


class StudyNotFound(LookupError):
    """No study of that name in the storage."""


class _TrialsOnce:
    """A storage whose trials of one study are those of a single read (`snapshot`); everything
    else, writes included, goes to the storage itself."""

    def __init__(self, storage: optuna.storages.BaseStorage, study_id: int) -> None:
        self._inner, self._study_id = storage, study_id
        self._trials = storage.get_all_trials(study_id, deepcopy=False)
        self._by_id = {trial_id(t): t for t in self._trials}

    def get_all_trials(self, study_id: int, deepcopy: bool = True,
                       states: Container[TrialState] | None = None) -> list[FrozenTrial]:
        if study_id != self._study_id:
            return self._inner.get_all_trials(study_id, deepcopy, states)
        trials = [t for t in self._trials if states is None or t.state in states]
        return copy.deepcopy(trials) if deepcopy else trials

    def get_n_trials(self, study_id: int,
                     state: tuple[TrialState, ...] | TrialState | None = None) -> int:
        states = (state,) if isinstance(state, TrialState) else state
        return len(self.get_all_trials(study_id, deepcopy=False, states=states))

    def get_trial(self, trial_id: int) -> FrozenTrial:
        trial = self._by_id.get(trial_id)
        return copy.deepcopy(trial) if trial is not None else self._inner.get_trial(trial_id)

    def __getattr__(self, name: str) -> Any:
        return getattr(self._inner, name)


def snapshot(study: optuna.Study) -> optuna.Study:
    """The study with its trials read once: every later read of them (counts, tables, the Pareto
    set) sees that moment, however the stored study grows meanwhile (a run on it). Its attrs are
    read, and anything written is written, in the storage as usual."""
    if isinstance(study._storage, _TrialsOnce):  # noqa: SLF001
        return study
    frozen = copy.copy(study)
    frozen._storage = cast(optuna.storages.BaseStorage,  # noqa: SLF001
                           _TrialsOnce(study._storage, study._study_id))  # noqa: SLF001
    return frozen


def feasible(trial: FrozenTrial) -> bool:
    """COMPLETE with every constraint value ≤ 0 (Optuna 5's rule)."""
    return trial.state == TrialState.COMPLETE and all(v <= 0 for v in trial.constraints.values())


def feasible_front(study: optuna.Study) -> list[FrozenTrial]:
    """The feasible Pareto set, by trial number: what `study.best_trials` gives (complete
    trials, feasible ones only, none dominated), read without copying every trial (Optuna's
    copies each one, its per-run data included)."""
    import numpy as np

    trials = [t for t in study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,))
              if all(v <= 0 for v in t.constraints.values())]
    if not trials:
        return []
    signs = [-1.0 if d == optuna.study.StudyDirection.MAXIMIZE else 1.0 for d in study.directions]
    loss = np.array([[math.inf if v is None else s * v for v, s in zip(t.values, signs,
                                                                     strict=True)]
                     for t in trials])
    dominated = np.zeros(len(trials), dtype=bool)
    for start in range(0, len(trials), 256):  # 256 × n × objectives at a time
        block = loss[start:start + 256, None, :]
        beaten = np.all(loss <= block, axis=2) & np.any(loss < block, axis=2)
        dominated[start:start + 256] = np.any(beaten, axis=1)
    return sorted((t for t, out in zip(trials, dominated, strict=True) if not out),
                  key=lambda t: t.number)


def metric_names(study: optuna.Study) -> list[str]:
    """The objectives' names (`value0`, … for a study made without them)."""
    return study.metric_names or [f"value{i}" for i in range(len(study.directions))]


def load(storage: optuna.storages.BaseStorage, name: str) -> optuna.Study:
    try:
        check_name(name)
    except ValueError as exc:
        raise ConfigError(f"--study: {exc}") from None
    names = [printable(s.study_name) for s in storage.get_all_studies()]
    if name not in names:
        hint = did_you_mean(name, names)
        where = (f"; stored studies: {', '.join(sorted(names))}" if names
                 else "; the storage holds no study")
        raise StudyNotFound(f"no study named `{name}` in this storage{hint}{where}")
    return optuna.load_study(study_name=name, storage=storage)


def printable(name: str) -> str:
    """A stored name as text that can be printed (a lone surrogate is shown escaped)."""
    return name.encode("utf-8", "backslashreplace").decode("utf-8")


def list_studies(storage: optuna.storages.BaseStorage) -> list[dict[str, Any]]:
    rows = []
    for frozen in sorted(storage.get_all_studies(), key=lambda s: s.study_name):
        trials = storage.get_all_trials(frozen._study_id, deepcopy=False)
        states = [t.state for t in trials]
        rows.append({"study": printable(frozen.study_name),
                     "complete": states.count(TrialState.COMPLETE),
                     "failed": states.count(TrialState.FAIL),
                     "running": states.count(TrialState.RUNNING),
                     "waiting": states.count(TrialState.WAITING),
                     "feasible": sum(feasible(t) for t in trials),
                     "fingerprint": schema.stored_fingerprint(frozen.user_attrs)})
    return rows


def trial_row(study: optuna.Study, trial: FrozenTrial) -> dict[str, Any]:
    names = metric_names(study)
    row: dict[str, Any] = {"trial": trial.number}
    row.update({n: v for n, v in zip(names, trial.values or [], strict=False)})
    row.update({f"constraint:{k}": v for k, v in trial.constraints.items()})
    row["deaths"] = schema.aggregates(trial).get("deaths")
    row["baseline"] = schema.baseline_name(trial)
    row["params"] = dict(trial.params)
    return row


def summary(study: optuna.Study) -> dict[str, Any]:
    """Fingerprint, provenance, sessions, counts by state and the feasible Pareto set."""
    trials = study.get_trials(deepcopy=False)
    counts = {state.name.lower(): sum(t.state == state for t in trials) for state in TrialState}
    counts["feasible"] = sum(feasible(t) for t in trials)
    attrs = study.user_attrs
    front = feasible_front(study)
    pick = schema.pick_record(attrs)
    test = schema.latest_holdout(attrs, pick["trial"]) if pick else None
    return {
        "study": study.study_name,
        "fingerprint": schema.stored_fingerprint(attrs),
        "directions": [d.name.lower() for d in study.directions],
        "metrics": study.metric_names,
        "counts": counts,
        "spec": schema.stored_meaning(attrs) or None,
        "provenance": schema.stored_provenance(attrs),
        "sessions": schema.sessions(attrs),
        "pareto": [trial_row(study, t) for t in front],
        "pick": pick,
        "headline": test.get("headline") if test else None,
    }
