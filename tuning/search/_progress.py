"""Progress lines on stderr: trials done / total, rate, ETA, best feasible values so far."""

from __future__ import annotations

import sys
import time
from typing import TextIO

import optuna
from optuna.trial import TrialState

from tuning.storages import is_surplus, metric_names


class Progress:
    """Prints at most one line per `every` seconds (and always the last one, via `finish`)."""

    def __init__(self, total: int, *, every: float = 2.0, stream: TextIO | None = None) -> None:
        self.total, self.every, self.stream = total, every, stream
        self.last_print = 0.0
        self.last_line = ""

    def __call__(self, study: optuna.Study, start: float, before: int, *,
                 force: bool = False) -> None:
        now = time.perf_counter()
        if not force and now - self.last_print < self.every:
            return
        self.last_print = now
        line = self.line(study, now - start, before)
        if line != self.last_line:
            print(line, file=self.stream or sys.stderr, flush=True)
            self.last_line = line

    def line(self, study: optuna.Study, elapsed: float, before: int) -> str:
        trials = study.get_trials(deepcopy=False)
        done = sum(t.state == TrialState.COMPLETE for t in trials)
        surplus = sum(map(is_surplus, trials))
        failed = sum(t.state == TrialState.FAIL for t in trials) - surplus
        rate = (done - before) / elapsed if elapsed > 0 else 0.0
        eta = (self.total - done) / rate if rate > 0 and done < self.total else 0.0
        parts = [f"{done}/{self.total} complete", f"{failed} failed",
                 *([f"{surplus} surplus"] if surplus else []), f"{rate:.1f} trials/s",
                 f"ETA {eta:.0f} s"]
        return f"[{study.study_name}] " + " · ".join(parts) + " · " + best_feasible(study)


def best_feasible(study: optuna.Study) -> str:
    """"best feasible: MH 9.71 (max), MWG 1.23 (min)": each objective's best over the Pareto set."""
    front = study.best_trials
    if not front:
        return "no feasible trial yet"
    names = metric_names(study)
    parts = []
    for i, (name, direction) in enumerate(zip(names, study.directions, strict=True)):
        values = [t.values[i] for t in front]
        maximize = direction == optuna.study.StudyDirection.MAXIMIZE
        best = max(values) if maximize else min(values)
        parts.append(f"{name} {best:.3f} ({'max' if maximize else 'min'})")
    return "best feasible: " + ", ".join(parts)
