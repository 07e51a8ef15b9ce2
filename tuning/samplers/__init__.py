"""Samplers: what proposes the next trial.

- `_oat`: one-at-a-time search, on Optuna's public `BaseSampler`, its state replayed from trials.
- `_tpe` with `_parzen`: Optuna's TPE sampler, faster, sampling exactly what Optuna's samples.
- `_handover`: GP after a random start (`gp_sampler`).
- `_build`: the study's sampler from its `sampler` section (`build_sampler`).

Uses `tuning.spec` and `tuning.storages`.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from tuning._lazy import lazy_exports

_PUBLIC = {
    "_build": ("build_sampler", "require_torch"),
    "_handover": ("Handover", "gp_sampler"),
    "_oat": ("oat_sampler", "start_values"),
    "_tpe": ("TPESampler",),
}

__all__ = [
    "build_sampler", "require_torch",
    "Handover", "gp_sampler", "oat_sampler", "start_values", "TPESampler"
]

__getattr__, __dir__ = lazy_exports(__name__, _PUBLIC, globals())

if TYPE_CHECKING:
    from tuning.samplers._build import build_sampler, require_torch
    from tuning.samplers._handover import Handover, gp_sampler
    from tuning.samplers._oat import oat_sampler, start_values
    from tuning.samplers._tpe import TPESampler
