"""The pick: one trial chosen from a study's search trials.

- `_confirm`: the confirmation race (the best search trials re-measured on fresh draws).
- `_benchmark`: a benchmark file run (`run_benchmark`): each sampler's studies to every
  checkpoint, the race's pick at each and that pick on the held-out draws.
- `_selection`: the trial `--trial N` names, else the race's pick, else the study's rule on the
  feasible Pareto set (a study whose race was skipped).

Uses `tuning.spec`, `tuning.storages` and `tuning.search`.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from tuning._lazy import lazy_exports

_PUBLIC = {
    "_confirm": ("NothingToConfirm", "Race", "load_race", "race_table", "run_race"),
    "_benchmark": ("run_benchmark",),
    "_selection": ("NoFeasibleTrial", "choice_text", "choose", "rule_text"),
}

__all__ = [
    "run_benchmark",
    "NothingToConfirm", "Race", "load_race", "race_table", "run_race", "NoFeasibleTrial",
    "choice_text", "choose", "rule_text"
]

__getattr__, __dir__ = lazy_exports(__name__, _PUBLIC, globals())

if TYPE_CHECKING:
    from tuning.pick._benchmark import run_benchmark
    from tuning.pick._confirm import NothingToConfirm, Race, load_race, race_table, run_race
    from tuning.pick._selection import NoFeasibleTrial, choice_text, choose, rule_text
