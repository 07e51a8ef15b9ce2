"""One sampler for the first trials of a study, another for the rest (through Optuna's public
sampler interface).

GP is the most sample-efficient of Optuna's samplers on the final study (docs/tuning.md, "The
search"), but each of its asks costs more as the study grows (it fits its Gaussian processes to
every trial and searches the acquisition over the integer parameters exhaustively: ~1 s an ask at
200 trials on 2 cores, far more at 1,000). `Handover` asks GP for the trials numbered below
`until` and multivariate TPE after them: TPE then models the region GP found, at a few
milliseconds an ask, so a study can grow to thousands of trials.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import optuna
from optuna.distributions import BaseDistribution
from optuna.samplers import BaseSampler
from optuna.study import Study
from optuna.trial import FrozenTrial, TrialState


class Handover(BaseSampler):
    """`first` proposes the trials numbered below `until`, `then` every later one."""

    def __init__(self, first: BaseSampler, then: BaseSampler, until: int) -> None:
        self.first, self.then, self.until = first, then, until

    def _active(self, trial: FrozenTrial) -> BaseSampler:
        return self.first if trial.number < self.until else self.then

    def infer_relative_search_space(self, study: Study,
                                    trial: FrozenTrial) -> dict[str, BaseDistribution]:
        return self._active(trial).infer_relative_search_space(study, trial)

    def sample_relative(self, study: Study, trial: FrozenTrial,
                        search_space: dict[str, BaseDistribution]) -> dict[str, Any]:
        return self._active(trial).sample_relative(study, trial, search_space)

    def sample_independent(self, study: Study, trial: FrozenTrial, param_name: str,
                           param_distribution: BaseDistribution) -> Any:
        return self._active(trial).sample_independent(study, trial, param_name,
                                                      param_distribution)

    def before_trial(self, study: Study, trial: FrozenTrial) -> None:
        self._active(trial).before_trial(study, trial)

    def after_trial(self, study: Study, trial: FrozenTrial, state: TrialState,
                    values: Sequence[float] | None) -> None:
        self._active(trial).after_trial(study, trial, state, values)

    def reseed_rng(self) -> None:
        self.first.reseed_rng()
        self.then.reseed_rng()


def limit_torch_threads() -> None:
    """GP's fits in this process on one thread: the evaluators already use every core, and two
    threads fighting them for the cores made each ask slower, not faster (measured: 10.7–12.9 s
    against 4.7–6.7 s for one ask at 150 trials while 2 evaluators ran)."""
    import torch

    torch.set_num_threads(1)


def gp_sampler(options: dict[str, Any], seed: int) -> optuna.samplers.GPSampler:
    limit_torch_threads()
    return optuna.samplers.GPSampler(**options, seed=seed)
