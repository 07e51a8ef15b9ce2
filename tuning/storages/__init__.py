"""Storages: where studies are kept, and what a stored study holds.

- `_storage`: opening a storage from a URL or journal path (`open_storage`), and worker liveness
  (`worker_id`, `reap_dead_trials`: trials of dead processes failed and queued again).
- `_journal`: the journal file guarded against torn and damaged writes (and `warn`, the
  `warning:` line every part of the search prints); `_runfile`: the per-run
  columns kept in a file beside it.
- `_rdb`: the RDB storage with one write per finished trial and light reads for the sampler.
- `_trials`: the stored study as the search loop uses it (`trial_store`): the sampler's reads,
  one write per finished trial, completing within the count, claims and heartbeats.
- `_schema` (exported as `schema`): every user attr a stored study holds, written and read only
  there; `_columns`: the per-run columns packed.
- `_inspect`: reading stored studies (`list_studies`, `load`, `summary`; `snapshot`: one read
  of a study's trials that every section of a report uses).

Uses `tuning.spec`.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from tuning._lazy import lazy_exports

_PUBLIC = {
    "_storage": ("DEFAULT_STORAGE", "MAX_RETRIES", "connection_lost", "describe", "open_storage",
                 "pid_alive", "reap_dead_trials", "run_file", "worker_id"),
    "_journal": ("warn",),
    "_inspect": ("StudyNotFound", "feasible", "list_studies", "load", "metric_names", "snapshot",
                 "summary"),
    "_schema": ("schema", "NotAGwTuneStudy", "Pick", "aggregates", "baseline_name",
                "baseline_trial", "baseline_trials", "benchmark_record", "fail_reason",
                "is_surplus", "latest_holdout", "race_blocks", "runs_frame", "stored_fingerprint",
                "stored_holdout", "stored_pick", "stored_provenance", "stored_spec",
                "trial_params", "trial_with_params", "wall_time", "write_benchmark_record",
                "write_holdout"),
    "_trials": ("RDBTrialStore", "TrialStore", "set_trial_id", "trial_id", "trial_store"),
}

__all__ = [
    "DEFAULT_STORAGE", "MAX_RETRIES", "connection_lost", "describe", "open_storage",
    "pid_alive", "reap_dead_trials", "run_file", "worker_id", "warn", "StudyNotFound", "feasible",
    "list_studies", "load", "metric_names", "snapshot", "summary", "schema", "NotAGwTuneStudy",
    "Pick", "aggregates",
    "baseline_name", "baseline_trial", "baseline_trials", "benchmark_record", "fail_reason",
    "is_surplus", "latest_holdout", "race_blocks", "runs_frame", "stored_fingerprint",
    "stored_holdout", "stored_pick", "stored_provenance", "stored_spec", "trial_params",
    "trial_with_params", "wall_time", "write_benchmark_record", "write_holdout", "RDBTrialStore",
    "TrialStore", "set_trial_id", "trial_id", "trial_store",
]

__getattr__, __dir__ = lazy_exports(__name__, _PUBLIC, globals())

if TYPE_CHECKING:
    from tuning.storages import _schema as schema
    from tuning.storages._inspect import (
        StudyNotFound,
        feasible,
        list_studies,
        load,
        metric_names,
        snapshot,
        summary,
    )
    from tuning.storages._journal import warn
    from tuning.storages._schema import (
        NotAGwTuneStudy,
        Pick,
        aggregates,
        baseline_name,
        baseline_trial,
        baseline_trials,
        benchmark_record,
        fail_reason,
        is_surplus,
        latest_holdout,
        race_blocks,
        runs_frame,
        stored_fingerprint,
        stored_holdout,
        stored_pick,
        stored_provenance,
        stored_spec,
        trial_params,
        trial_with_params,
        wall_time,
        write_benchmark_record,
        write_holdout,
    )
    from tuning.storages._storage import (
        DEFAULT_STORAGE,
        MAX_RETRIES,
        connection_lost,
        describe,
        open_storage,
        pid_alive,
        reap_dead_trials,
        run_file,
        worker_id,
    )
    from tuning.storages._trials import (
        RDBTrialStore,
        TrialStore,
        set_trial_id,
        trial_id,
        trial_store,
    )
