"""The global-workspace agent of Garrido-Merchán, Molina and Mendoza (2020): docs/model.md in code.

Importable without Optuna: environments, parameters, one run, the nine-environment suite, and
the ablation variants; also the helpers the other packages share (the one error type for bad
input, the "did you mean" hint, the guarded YAML loader).
"""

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
from agent._params import MAX_ITERATIONS, Params
from agent._simulate import METRICS, REGIMES, Result, Series, simulate
from agent._suite import SUITE_COLUMNS, run_suite, suite_runs
from agent._text import did_you_mean
from agent._variants import ABLATIONS, VARIANT_SUMMARY, VARIANTS, variant_flags
from agent._yaml import load_yaml_file

__all__ = ["ABLATIONS", "MAX_ITERATIONS", "METRICS", "REGIMES", "SUITE", "SUITE_COLUMNS",
           "VARIANTS", "VARIANT_SUMMARY", "ConfigError", "Environment", "Params", "Result",
           "Series", "build_environment", "clear_cache", "did_you_mean", "load_yaml_file",
           "make_environment", "parse_name",
           "prepare_environments", "run_suite", "simulate", "suite_runs", "usable_cores",
           "variant_flags", "warm_up", "kernel_ready"]
