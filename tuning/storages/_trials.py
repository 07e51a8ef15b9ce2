"""The stored study as the search loop uses it: one interface, whatever the storage.

The loop reads the study's trials for its sampler every second, writes each finished trial in one
write, completes a trial only within the study's count, claims enqueued trials and keeps their
heartbeat. `TrialStore` does all of it through Optuna's public storage API (a journal, any other
storage); `RDBTrialStore` reads and completes with its own few statements on gw-tune's RDB storage
(`_rdb`, only where `_rdb_gate` opened it). Optuna's names for these (a trial's id, the study's
storage object) are used here and nowhere in the loop.
"""

from __future__ import annotations

import copy
import warnings
from typing import TYPE_CHECKING, Any, Protocol, runtime_checkable

import optuna
from optuna.distributions import BaseDistribution
from optuna.storages import BaseStorage
from optuna.trial import FrozenTrial, TrialState

from tuning.storages import _schema as schema
from tuning.storages._rdb_gate import light_rows
from tuning.storages._runfile import RunFile
from tuning.storages._storage import run_file

if TYPE_CHECKING:
    from tuning.storages._rdb import SamplerRows


def trial_id(trial: FrozenTrial) -> int:
    """The storage's id of a stored trial (Optuna keeps it private to the trial)."""
    return trial._trial_id  # noqa: SLF001


def set_trial_id(trial: FrozenTrial, stored_as: int) -> None:
    """Give `trial` the id of the stored trial it now stands for."""
    trial._trial_id = stored_as  # noqa: SLF001


class TrialStore:
    """A study's trials through Optuna's storage API (the journal's reads come from memory)."""

    def __init__(self, study: optuna.Study) -> None:
        self.study = study
        # The object the study itself writes through (on an RDB storage, Optuna's cache around
        # it): written past, the study's own reads would miss what the loop stored.
        self.storage: BaseStorage = study._storage  # noqa: SLF001
        self.study_id = self.storage.get_study_id_from_name(study.study_name)

    def read(self) -> list[FrozenTrial]:
        """Every trial of the study, by number, as the sampler needs it."""
        return self.study.get_trials(deepcopy=False)

    def write(self, trial: FrozenTrial, *, running: bool = False) -> int:
        """Store `trial` whole (parameters, values, attrs: one write), or with `running` as a
        RUNNING trial with its values (to be completed within the count); its id, set on it."""
        template = trial
        if running:
            template = copy.copy(trial)
            template.state, template.datetime_complete = TrialState.RUNNING, None
        set_trial_id(trial, self.storage.create_new_trial(self.study_id, template_trial=template))
        if not running:
            self.wrote(trial)
        return trial_id(trial)

    def wrote(self, trial: FrozenTrial) -> None:
        """A finished trial was written (Optuna's storages keep what they wrote)."""

    def complete_within(self, trial_id: int, number: int, target: int) -> tuple[bool, int]:
        """Complete the RUNNING trial `trial_id` (numbered `number`, its values stored) if fewer
        than `target` trials numbered before it are complete or being completed; returns
        whether it did, and how many other trials are complete."""
        ahead, complete = ahead_of(self.read(), number)
        if ahead < target:  # its values are stored already (others count it by them)
            self.storage.set_trial_state_values(trial_id, TrialState.COMPLETE)
        return ahead < target, complete

    def claim_waiting(self) -> int | None:
        """An enqueued trial set RUNNING for this process (as Optuna's ask claims it), if any."""
        for trial in self.storage.get_all_trials(self.study_id, deepcopy=False,
                                                 states=(TrialState.WAITING,)):
            try:
                if self.storage.set_trial_state_values(trial_id(trial), TrialState.RUNNING):
                    return trial_id(trial)
            except optuna.exceptions.UpdateFinishedTrialError:
                continue  # another process finished it meanwhile
        return None

    def get_trial(self, trial_id: int) -> FrozenTrial:
        return self.storage.get_trial(trial_id)

    def number(self, trial_id: int) -> int:
        return self.storage.get_trial_number_from_id(trial_id)

    def write_attrs(self, trial_id: int, attrs: dict[str, Any]) -> None:
        schema.write_trial_attrs(self.storage, trial_id, attrs)

    def write_param(self, trial_id: int, name: str, value: Any, dist: BaseDistribution) -> None:
        self.storage.set_trial_param(trial_id, name, dist.to_internal_repr(value), dist)

    def write_system_attr(self, trial_id: int, key: str, value: Any) -> None:
        self.storage.set_trial_system_attr(trial_id, key, value)

    def set_state(self, trial_id: int, state: TrialState,
                  values: list[float] | None = None) -> None:
        """Raises `optuna.exceptions.UpdateFinishedTrialError` if it is finished already."""
        self.storage.set_trial_state_values(trial_id, state, values)

    def enqueue(self, values: dict[str, Any], user_attrs: dict[str, Any]) -> None:
        self.study.enqueue_trial(values, user_attrs=user_attrs)

    def user_attrs(self) -> dict[str, Any]:
        return self.study.user_attrs

    def run_file(self) -> RunFile | None:
        """The journal's run file, where evaluators store per-run columns themselves."""
        return run_file(self.storage)

    def heartbeat(self, trial_ids: list[int]) -> None:
        """Optuna's heartbeat for the claimed trials in flight (RDB storages with one), so a dead
        host's claimed trial is failed and retried by the others."""
        beating = self._beating()
        if beating is not None:
            for claimed in trial_ids:
                beating.record_heartbeat(claimed)

    def fail_stale(self) -> None:
        """Optuna's own recovery of trials whose heartbeat stopped (other hosts' claimed
        trials)."""
        if self._beating() is not None:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
                optuna.storages.fail_stale_trials(self.study)

    def _beating(self) -> _Heartbeat | None:
        """The storage, if it keeps a heartbeat."""
        storage = self.storage
        if isinstance(storage, _Heartbeat) and storage.get_heartbeat_interval() is not None:
            return storage
        return None


@runtime_checkable
class _Heartbeat(Protocol):
    """Optuna's heartbeat methods (its RDB storage and the cache around it have them)."""

    def record_heartbeat(self, trial_id: int) -> None: ...

    def get_heartbeat_interval(self) -> int | None: ...


class RDBTrialStore(TrialStore):
    """On gw-tune's RDB storage: light reads (no per-run metrics, not back what it wrote) and a
    conditional update to complete within the count (`_rdb.SamplerRows`)."""

    def __init__(self, study: optuna.Study, rows: SamplerRows) -> None:
        super().__init__(study)
        self.rows = rows

    def read(self) -> list[FrozenTrial]:
        return self.rows.read()

    def wrote(self, trial: FrozenTrial) -> None:
        self.rows.wrote(trial)

    def complete_within(self, trial_id: int, number: int, target: int) -> tuple[bool, int]:
        return self.rows.complete_within(trial_id, number, target)


def trial_store(study: optuna.Study, storage: BaseStorage) -> TrialStore:
    """The search loop's store for `study`, opened on `storage` (`open_storage`'s)."""
    plain = TrialStore(study)
    rows = light_rows(storage, plain.study_id, omit=schema.RESULT_ATTRS)
    return plain if rows is None else RDBTrialStore(study, rows)


def ahead_of(trials: list[FrozenTrial], number: int) -> tuple[int, int]:
    """How many of `trials` numbered before `number` are complete or being completed (RUNNING
    with their values stored: another host's near the count), and how many are complete."""
    before = sum(t.number < number and (t.state == TrialState.COMPLETE or (
        t.state == TrialState.RUNNING and t.values is not None)) for t in trials)
    return before, sum(t.state == TrialState.COMPLETE for t in trials)
