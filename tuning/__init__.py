"""The search: YAML studies, the Optuna objective, storage, workers and stored-study queries."""

from tuning._confirm import NothingToConfirm, Pick, Race, load_race, race_table, run_race, stored_pick
from tuning._inspect import StudyNotFound, feasible, list_studies, load, metric_names, summary
from tuning._objective import aggregate, evaluate, make_objective, runs_frame, trial_params
from tuning._run import RunSummary, StudyMismatch, build_sampler, prepare_study, run_study
from tuning._spec import (CONFIRM_FIRST_DRAW, HOLDOUT_FIRST_DRAW, ConfigError, StudySpec, load_study,
                          parse_study)
from tuning._stats import holm, holm_adjusted, paired, rate_bounds, rate_interval
from tuning._storage import DEFAULT_STORAGE, describe, open_storage

__all__ = ["CONFIRM_FIRST_DRAW", "HOLDOUT_FIRST_DRAW", "NothingToConfirm", "Pick", "Race",
           "holm", "holm_adjusted", "load_race", "paired",
           "race_table", "rate_bounds", "rate_interval", "run_race", "stored_pick",
           "DEFAULT_STORAGE", "ConfigError", "RunSummary", "StudyMismatch", "StudyNotFound",
           "StudySpec", "aggregate", "build_sampler", "describe", "evaluate", "feasible",
           "list_studies", "load", "load_study", "metric_names", "make_objective", "open_storage", "parse_study",
           "prepare_study", "run_study", "runs_frame", "summary", "trial_params"]
