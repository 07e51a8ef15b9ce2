"""The search: YAML studies, storages, samplers, the search loop and the pick, one subpackage each.

- `tuning.spec`: study files (`StudySpec`, `load_study`) and their limits.
- `tuning.storages`: opening storages (journal, RDB), worker liveness, the stored-study schema and
  reading stored studies.
- `tuning.samplers`: OAT, the TPE speedups, GP with its random start.
- `tuning.search`: a run (`run_study`), the search loop, the objective, forked processes,
  progress, provenance and the statistics.
- `tuning.pick`: the confirmation race and the fallback selection rule.

Each subpackage uses the ones before it in that list, through its `__init__` alone. This
`__init__` is the public API: each name is imported from its subpackage when first used
(`_PUBLIC`), so listing or showing a stored study loads neither the model (numba) nor SciPy,
pandas or the RDB layer (SQLAlchemy).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from tuning._lazy import lazy_exports

_PUBLIC = {
    "spec": ("CONFIRM_FIRST_DRAW", "DEATH_AGGREGATES", "HOLDOUT_FIRST_DRAW", "SAMPLERS",
             "BenchmarkSpec", "ConfigError", "SelectionSpec", "StudySpec", "check_options",
             "hide_password", "hide_passwords", "load_benchmark", "load_study", "mask_uri",
             "parse_study", "resolve_study_path"),
    "storages": ("DEFAULT_STORAGE", "NotAGwTuneStudy", "Pick", "StudyNotFound", "aggregates",
                 "baseline_name", "baseline_trial", "baseline_trials", "benchmark_record",
                 "connection_lost", "describe", "fail_reason", "feasible", "latest_holdout",
                 "list_studies", "load", "metric_names", "open_storage", "pid_alive", "runs_frame",
                 "stored_fingerprint", "stored_holdout", "stored_pick", "stored_provenance",
                 "stored_spec", "snapshot", "summary", "trial_params", "trial_with_params",
                 "wall_time", "write_benchmark_record", "write_holdout"),
    "samplers": ("build_sampler",),
    "search": ("Progress", "RunSummary", "StudyMismatch", "aggregate",
               "die_with_parent", "ending_pool", "evaluate", "holm", "holm_adjusted", "paired",
               "prepare_study", "rate_bounds", "rate_interval", "resolve_workers", "run_study",
               "signals_held", "trial_target"),
    "pick": ("NoFeasibleTrial", "NothingToConfirm", "Race", "choice_text", "choose", "load_race",
             "race_table", "rule_text", "run_benchmark", "run_race"),
}

__all__ = [
    # study files
    "CONFIRM_FIRST_DRAW", "DEATH_AGGREGATES", "HOLDOUT_FIRST_DRAW", "SAMPLERS", "ConfigError",
    "SelectionSpec", "StudySpec", "check_options", "load_study", "mask_uri", "parse_study",
    "resolve_study_path", "BenchmarkSpec", "load_benchmark",
    # running
    "Progress", "RunSummary", "StudyMismatch", "aggregate", "build_sampler", "die_with_parent",
    "ending_pool", "evaluate", "prepare_study", "resolve_workers", "run_study", "signals_held",
    "trial_target",
    # the pick: the confirmation race and the fallback rule
    "NoFeasibleTrial", "NothingToConfirm", "Pick", "Race", "choice_text", "choose", "load_race",
    "race_table", "rule_text", "run_race",
    # the tuner benchmark (its file, in study files; its run, in the pick)
    "run_benchmark",
    # storages and stored studies
    "DEFAULT_STORAGE", "NotAGwTuneStudy", "StudyNotFound", "aggregates", "baseline_name",
    "baseline_trial", "baseline_trials", "benchmark_record", "connection_lost", "describe",
    "fail_reason", "feasible", "hide_password", "hide_passwords", "latest_holdout",
    "list_studies", "load", "metric_names", "open_storage", "pid_alive", "runs_frame", "snapshot",
    "stored_fingerprint", "stored_holdout", "stored_pick", "stored_provenance", "stored_spec",
    "summary", "trial_params", "trial_with_params", "wall_time", "write_benchmark_record",
    "write_holdout",
    # statistics
    "holm", "holm_adjusted", "paired", "rate_bounds", "rate_interval",
]


__getattr__, __dir__ = lazy_exports(__name__, _PUBLIC, globals())

if TYPE_CHECKING:
    from tuning.pick import (
        NoFeasibleTrial,
        NothingToConfirm,
        Race,
        choice_text,
        choose,
        load_race,
        race_table,
        rule_text,
        run_benchmark,
        run_race,
    )
    from tuning.samplers import build_sampler
    from tuning.search import (
        Progress,
        RunSummary,
        StudyMismatch,
        aggregate,
        die_with_parent,
        ending_pool,
        evaluate,
        holm,
        holm_adjusted,
        paired,
        prepare_study,
        rate_bounds,
        rate_interval,
        resolve_workers,
        run_study,
        signals_held,
        trial_target,
    )
    from tuning.spec import (
        CONFIRM_FIRST_DRAW,
        DEATH_AGGREGATES,
        HOLDOUT_FIRST_DRAW,
        SAMPLERS,
        BenchmarkSpec,
        ConfigError,
        SelectionSpec,
        StudySpec,
        check_options,
        hide_password,
        hide_passwords,
        load_benchmark,
        load_study,
        mask_uri,
        parse_study,
        resolve_study_path,
    )
    from tuning.storages import (
        DEFAULT_STORAGE,
        NotAGwTuneStudy,
        Pick,
        StudyNotFound,
        aggregates,
        baseline_name,
        baseline_trial,
        baseline_trials,
        benchmark_record,
        connection_lost,
        describe,
        fail_reason,
        feasible,
        latest_holdout,
        list_studies,
        load,
        metric_names,
        open_storage,
        pid_alive,
        runs_frame,
        snapshot,
        stored_fingerprint,
        stored_holdout,
        stored_pick,
        stored_provenance,
        stored_spec,
        summary,
        trial_params,
        trial_with_params,
        wall_time,
        write_benchmark_record,
        write_holdout,
    )
