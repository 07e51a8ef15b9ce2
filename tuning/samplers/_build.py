"""The study's sampler from its `sampler` section: which class, its options, its seed."""

from __future__ import annotations

import optuna

from tuning.samplers._handover import Handover, gp_sampler
from tuning.samplers._oat import oat_sampler
from tuning.samplers._tpe_gate import tpe_sampler
from tuning.spec import ConfigError, SamplerSpec, StudySpec


def build_sampler(spec: SamplerSpec, seed: int,
                  study: StudySpec | None = None) -> optuna.samplers.BaseSampler:
    """TPE (multivariate by default), NSGA-II, GP (handing over to TPE at `until`), random or
    OAT (the paper's procedure, which needs the `study`'s search space), seeded `seed`."""
    options = dict(spec.options)
    if spec.name == "oat":
        if study is None:
            raise ConfigError("`sampler.name`: oat needs the study's search space")
        return oat_sampler(study)  # seeded by the study, so a resumed study draws the same
    try:
        if spec.name == "tpe":
            return tpe_sampler(**{"multivariate": True, **options}, seed=seed)
        if spec.name == "nsga2":
            return optuna.samplers.NSGAIISampler(**options, seed=seed)
        if spec.name == "random":
            return optuna.samplers.RandomSampler(**options, seed=seed)
        require_torch()
        gp = gp_sampler(options, seed)
        if spec.until is None:
            return gp
        return Handover(gp, tpe_sampler(multivariate=True, seed=seed), spec.until)
    except TypeError as exc:
        raise ConfigError(f"`sampler.options`: {exc}") from None


def require_torch(where: str = "") -> None:
    try:
        import torch  # noqa: F401
    except ImportError:
        raise ConfigError(f"{where}`sampler.name`: gp needs PyTorch, which is not installed "
                          "(pip install -e '.[gp]'; or choose tpe or nsga2)") from None
