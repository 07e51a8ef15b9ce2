"""The search loop: a study run to its count of complete trials.

- `_run`: a run set up (`run_study`: the storage, the study, its sessions, the sampler).
- `_search`: the loop itself: the sampler on an in-memory shadow, forked evaluators, one write
  per finished trial.
- `_objective`: the objective (suggest, run the suite, the constraints' values).
- `_processes`: forked helper processes (signals held while forking, dying with the parent,
  `forked_map`: the race's and the benchmark's map over forked processes).
- `_progress`: the progress line; `_provenance`: what a run records of where it ran.
- `_stats`: confidence bounds and paired tests (the objective's death constraint, the race).

Uses `tuning.spec`, `tuning.storages` and `tuning.samplers`.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from tuning._lazy import lazy_exports

_PUBLIC = {
    "_objective": ("aggregate", "evaluate"),
    "_processes": ("die_with_parent", "ending_pool", "forked_map", "signals_held"),
    "_progress": ("Progress",),
    "_run": ("RunSummary", "StudyMismatch", "prepare_study", "resolve_workers", "run_study",
             "trial_target"),
    "_stats": ("Paired", "holm", "holm_adjusted", "mean_bounds", "over_limit_p", "paired",
               "rate_bounds", "rate_interval"),
}

__all__ = [
    "aggregate", "evaluate", "die_with_parent", "ending_pool", "forked_map", "signals_held",
    "Progress", "RunSummary", "StudyMismatch", "prepare_study", "resolve_workers", "run_study",
    "trial_target", "Paired", "holm", "holm_adjusted", "mean_bounds", "over_limit_p", "paired",
    "rate_bounds", "rate_interval",
]

__getattr__, __dir__ = lazy_exports(__name__, _PUBLIC, globals())

if TYPE_CHECKING:
    from tuning.search._objective import aggregate, evaluate
    from tuning.search._processes import die_with_parent, ending_pool, forked_map, signals_held
    from tuning.search._progress import Progress
    from tuning.search._run import (
        RunSummary,
        StudyMismatch,
        prepare_study,
        resolve_workers,
        run_study,
        trial_target,
    )
    from tuning.search._stats import (
        Paired,
        holm,
        holm_adjusted,
        mean_bounds,
        over_limit_p,
        paired,
        rate_bounds,
        rate_interval,
    )
