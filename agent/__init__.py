"""The global-workspace agent of Garrido-Merchán, Molina and Mendoza (2020): docs/model.md in code.

Importable without Optuna: environments, parameters, one run, the nine-environment suite, and
the ablation variants.
"""

from agent._environment import SUITE, Environment, make_environment, prepare_environments
from agent._params import Params
from agent._simulate import METRICS, REGIMES, Result, Series, simulate
from agent._suite import SUITE_COLUMNS, run_suite, suite_runs
from agent._variants import ABLATIONS, VARIANT_SUMMARY, VARIANTS, variant_flags

__all__ = ["ABLATIONS", "METRICS", "REGIMES", "SUITE", "SUITE_COLUMNS", "VARIANTS",
           "VARIANT_SUMMARY", "Environment", "Params", "Result", "Series", "make_environment",
           "prepare_environments", "run_suite", "simulate", "suite_runs", "variant_flags"]
