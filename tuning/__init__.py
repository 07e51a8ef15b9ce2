"""The search: YAML studies, the Optuna objective, storage, workers and stored-study queries.

`_spec` parses study files, `_objective` is the objective, `_run` sets a run up and `_search`
runs its sampler and evaluators, `_confirm` the confirmation race; `_storage` opens storages;
`_schema` owns what a stored study holds (every user attr and its accessors) and `_inspect` reads
stored studies.

Each name is imported from its module when first used (`_PUBLIC`): listing or showing a stored
study loads neither the model (numba) nor SciPy, pandas or the RDB layer (SQLAlchemy).
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

_PUBLIC = {
    "_confirm": ("NothingToConfirm", "Race", "load_race", "race_table", "run_race"),
    "_inspect": ("StudyNotFound", "feasible", "list_studies", "load", "metric_names", "snapshot",
                 "summary"),
    "_limits": ("check_options",),
    "_objective": ("aggregate", "evaluate"),
    "_processes": ("die_with_parent", "ending_pool", "signals_held"),
    "_progress": ("Progress",),
    "_run": ("RunSummary", "StudyMismatch", "build_sampler", "prepare_study", "resolve_workers",
             "run_study", "trial_target"),
    "_schema": ("NotAGwTuneStudy", "Pick", "aggregates", "baseline_name", "baseline_trial",
                "baseline_trials", "benchmark_record", "fail_reason", "latest_holdout",
                "runs_frame", "stored_fingerprint", "stored_holdout", "stored_pick",
                "stored_provenance", "stored_spec", "trial_params", "trial_with_params",
                "wall_time", "write_benchmark_record", "write_holdout"),
    "_secrets": ("hide_password", "hide_passwords"),
    "_spec": ("CONFIRM_FIRST_DRAW", "DEATH_AGGREGATES", "HOLDOUT_FIRST_DRAW", "SAMPLERS",
              "ConfigError", "SelectionSpec", "StudySpec", "load_study", "mask_uri",
              "parse_study", "resolve_study_path"),
    "_stats": ("holm", "holm_adjusted", "paired", "rate_bounds", "rate_interval"),
    "_storage": ("DEFAULT_STORAGE", "connection_lost", "describe", "open_storage"),
}
_MODULE_OF = {name: module for module, names in _PUBLIC.items() for name in names}

__all__ = [
    # study files
    "CONFIRM_FIRST_DRAW", "DEATH_AGGREGATES", "HOLDOUT_FIRST_DRAW", "SAMPLERS", "ConfigError",
    "SelectionSpec", "StudySpec", "check_options", "load_study", "mask_uri", "parse_study",
    "resolve_study_path",
    # running
    "Progress", "RunSummary", "StudyMismatch", "aggregate", "build_sampler", "die_with_parent",
    "ending_pool", "evaluate", "prepare_study", "resolve_workers", "run_study", "signals_held",
    "trial_target",
    # the confirmation race
    "NothingToConfirm", "Pick", "Race", "load_race", "race_table", "run_race",
    # storages and stored studies
    "DEFAULT_STORAGE", "NotAGwTuneStudy", "StudyNotFound", "aggregates", "baseline_name",
    "baseline_trial", "baseline_trials", "benchmark_record", "connection_lost", "describe",
    "fail_reason", "feasible", "hide_password", "hide_passwords", "latest_holdout",
    "list_studies", "load", "metric_names", "open_storage", "runs_frame", "snapshot",
    "stored_fingerprint", "stored_holdout", "stored_pick", "stored_provenance", "stored_spec",
    "summary", "trial_params", "trial_with_params", "wall_time", "write_benchmark_record",
    "write_holdout",
    # statistics
    "holm", "holm_adjusted", "paired", "rate_bounds", "rate_interval",
]


def __getattr__(name: str) -> Any:
    """A public name, imported from its module on first use (PEP 562)."""
    module = _MODULE_OF.get(name)
    if module is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(f"{__name__}.{module}"), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted({*globals(), *__all__})


if TYPE_CHECKING:
    from tuning._confirm import NothingToConfirm, Race, load_race, race_table, run_race
    from tuning._inspect import (
        StudyNotFound,
        feasible,
        list_studies,
        load,
        metric_names,
        snapshot,
        summary,
    )
    from tuning._limits import check_options
    from tuning._objective import aggregate, evaluate
    from tuning._processes import die_with_parent, ending_pool, signals_held
    from tuning._progress import Progress
    from tuning._run import (
        RunSummary,
        StudyMismatch,
        build_sampler,
        prepare_study,
        resolve_workers,
        run_study,
        trial_target,
    )
    from tuning._schema import (
        NotAGwTuneStudy,
        Pick,
        aggregates,
        baseline_name,
        baseline_trial,
        baseline_trials,
        benchmark_record,
        fail_reason,
        latest_holdout,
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
    from tuning._secrets import hide_password, hide_passwords
    from tuning._spec import (
        CONFIRM_FIRST_DRAW,
        DEATH_AGGREGATES,
        HOLDOUT_FIRST_DRAW,
        SAMPLERS,
        ConfigError,
        SelectionSpec,
        StudySpec,
        load_study,
        mask_uri,
        parse_study,
        resolve_study_path,
    )
    from tuning._stats import holm, holm_adjusted, paired, rate_bounds, rate_interval
    from tuning._storage import DEFAULT_STORAGE, connection_lost, describe, open_storage
