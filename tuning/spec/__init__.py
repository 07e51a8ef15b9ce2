"""Study files: a study's YAML parsed and checked into a typed `StudySpec`.

- `_spec`: every key of a study file, its rules, and `StudySpec` (with `load_study`, `parse_study`).
- `_benchmark`: benchmark files (`load_benchmark`): tuners compared at equal budget on the
  problem of one study file, checked by the same checker.
- `_limits`: the bounds on names, suites and sampler options, shared with `gw-tune simulate`.
- `_secrets`: database passwords hidden in every URL gw-tune stores, writes or prints.

The lowest layer of tuning: it imports no other subpackage.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from tuning._lazy import lazy_exports

_PUBLIC = {
    "_spec": ("CONFIRM_FIRST_DRAW", "DEATH_AGGREGATES", "HOLDOUT_FIRST_DRAW", "SAMPLERS",
              "ConfigError", "ConfirmSpec", "ParamSpec", "SamplerSpec", "SelectionSpec",
              "StudySpec", "load_study", "mask_uri", "parse_study", "resolve_study_path"),
    "_benchmark": ("BenchmarkSpec", "load_benchmark", "parse_benchmark"),
    "_limits": ("check_name", "check_options"),
    "_secrets": ("hidden_argv", "hide_password", "hide_passwords"),
}

__all__ = [
    "BenchmarkSpec", "load_benchmark", "parse_benchmark",
    "CONFIRM_FIRST_DRAW", "DEATH_AGGREGATES", "HOLDOUT_FIRST_DRAW", "SAMPLERS", "ConfigError",
    "ConfirmSpec", "ParamSpec", "SamplerSpec", "SelectionSpec", "StudySpec", "load_study",
    "mask_uri", "parse_study", "resolve_study_path", "check_name", "check_options", "hidden_argv",
    "hide_password", "hide_passwords"
]

__getattr__, __dir__ = lazy_exports(__name__, _PUBLIC, globals())

if TYPE_CHECKING:
    from tuning.spec._benchmark import BenchmarkSpec, load_benchmark, parse_benchmark
    from tuning.spec._limits import check_name, check_options
    from tuning.spec._secrets import hidden_argv, hide_password, hide_passwords
    from tuning.spec._spec import (
        CONFIRM_FIRST_DRAW,
        DEATH_AGGREGATES,
        HOLDOUT_FIRST_DRAW,
        SAMPLERS,
        ConfigError,
        ConfirmSpec,
        ParamSpec,
        SamplerSpec,
        SelectionSpec,
        StudySpec,
        load_study,
        mask_uri,
        parse_study,
        resolve_study_path,
    )
