"""The global-workspace agent of Garrido-Merchán, Molina and Mendoza (2020): docs/model.md in code.

Importable without Optuna: environments, parameters, one run, the nine-environment suite, and
the ablation variants; also the helpers the other packages share (the one error type for bad
input, the "did you mean" hint, the guarded YAML loader).

Each name is imported from its module when first used (`_PUBLIC`), so a command that only reads
parameters or checks a name does not load the compiled model (numba) or SciPy.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

_PUBLIC = {
    "_environment": ("SUITE", "Environment", "build_environment", "clear_cache",
                     "make_environment", "parse_name", "prepare_environments", "usable_cores"),
    "_errors": ("ConfigError",),
    "_kernel": ("kernel_ready", "warm_up"),
    "_metrics": ("METRICS", "REGIMES"),
    "_params": ("MAX_ITERATIONS", "Params"),
    "_simulate": ("Result", "Series", "simulate"),
    "_suite": ("SUITE_COLUMNS", "run_suite", "suite_runs"),
    "_text": ("did_you_mean",),
    "_variants": ("ABLATIONS", "VARIANT_SUMMARY", "VARIANTS", "variant_flags"),
    "_yaml": ("load_yaml_file",),
}
_MODULE_OF = {name: module for module, names in _PUBLIC.items() for name in names}

__all__ = ["ABLATIONS", "MAX_ITERATIONS", "METRICS", "REGIMES", "SUITE", "SUITE_COLUMNS",
           "VARIANTS", "VARIANT_SUMMARY", "ConfigError", "Environment", "Params", "Result",
           "Series", "build_environment", "clear_cache", "did_you_mean", "load_yaml_file",
           "make_environment", "parse_name",
           "prepare_environments", "run_suite", "simulate", "suite_runs", "usable_cores",
           "variant_flags", "warm_up", "kernel_ready"]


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
    from agent._environment import (
        SUITE,
        Environment,
        build_environment,
        clear_cache,
        make_environment,
        parse_name,
        prepare_environments,
        usable_cores,
    )
    from agent._errors import ConfigError
    from agent._kernel import kernel_ready, warm_up
    from agent._metrics import METRICS, REGIMES
    from agent._params import MAX_ITERATIONS, Params
    from agent._simulate import Result, Series, simulate
    from agent._suite import SUITE_COLUMNS, run_suite, suite_runs
    from agent._text import did_you_mean
    from agent._variants import ABLATIONS, VARIANT_SUMMARY, VARIANTS, variant_flags
    from agent._yaml import load_yaml_file
