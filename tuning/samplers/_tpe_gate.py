"""The TPE speedups' gate: the one place gw-tune imports Optuna's private TPE internals, and where
the study's TPE sampler is built (`tuning.samplers._tpe`'s, or Optuna's own: `tuning._gate`).

`_tpe` and `_parzen` take Optuna's private modules from here and are imported only
once the gate is open, so an Optuna that moved them still runs gw-tune, on the stock path.
"""

from __future__ import annotations

from typing import Any

import optuna

from tuning._gate import use_speedups

TESTED_OPTUNA = ("5.1.0",)
"""The Optuna versions `tests/tuning/test_speedups.py` and `test_parzen.py` passed on."""

try:  # already loaded by `import optuna` (its TPESampler): costs nothing
    from optuna.samplers._tpe import _erf as optuna_erf
    from optuna.samplers._tpe import _truncnorm as optuna_truncnorm
    from optuna.samplers._tpe import parzen_estimator as optuna_parzen_estimator
    from optuna.samplers._tpe import probability_distributions as optuna_distributions
    from optuna.samplers._tpe import sampler as optuna_tpe
    from optuna.study import _multi_objective as optuna_multi_objective
except ImportError:  # a release that moved them: `_tpe` cannot import, the stock path
    pass

__all__ = ["TESTED_OPTUNA", "optuna_distributions", "optuna_erf",
           "optuna_multi_objective", "optuna_parzen_estimator", "optuna_tpe", "optuna_truncnorm",
           "speedups", "tpe_sampler"]


def speedups() -> bool:
    """Whether the TPE speedups run (a tested Optuna, not turned off)."""
    return use_speedups(TESTED_OPTUNA, _importable)


def _importable() -> bool:
    """`_tpe` imports: Optuna still has every private name it and `_parzen` use."""
    try:
        import tuning.samplers._tpe  # noqa: F401
    except (ImportError, AttributeError):
        return False
    return True


def tpe_sampler(**options: Any) -> optuna.samplers.TPESampler:
    """`optuna.samplers.TPESampler(**options)`, or gw-tune's subclass that samples the same
    (`tuning.samplers._tpe`) when the gate is open."""
    if speedups():
        from tuning.samplers._tpe import TPESampler

        return TPESampler(**options)
    return optuna.samplers.TPESampler(**options)
