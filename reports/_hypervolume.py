"""Hypervolume of a two-objective front (Optuna keeps its own implementation private)."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import optuna
from optuna.study import StudyDirection
from optuna.trial import TrialState

from tuning import feasible


def hypervolume_2d(points: Sequence[Sequence[float]], reference: Sequence[float]) -> float:
    """Area dominated by `points` (both objectives minimised) and bounded by `reference`."""
    inside = sorted((x, y) for x, y in points if x < reference[0] and y < reference[1])
    area, ceiling = 0.0, reference[1]
    for x, y in inside:
        if y < ceiling:
            area += (reference[0] - x) * (ceiling - y)
            ceiling = y
    return area


def hypervolume_history(study: optuna.Study) -> tuple[list[int], list[float]]:
    """Trial numbers and the hypervolume of the feasible front after each of them.

    Objectives are turned into minimisation; the reference point is the worst feasible value of
    each objective plus 1 % of its range, so every feasible trial counts.
    """
    if len(study.directions) != 2:
        return [], []
    signs = np.array([-1.0 if d == StudyDirection.MAXIMIZE else 1.0 for d in study.directions])
    trials = [t for t in study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,))]
    points = {t.number: signs * np.array(t.values) for t in trials if feasible(t)}
    if not points:
        return [], []
    stacked = np.array(list(points.values()))
    span = np.ptp(stacked, axis=0)
    reference = stacked.max(axis=0) + 0.01 * np.where(span > 0, span, 1.0)
    numbers, volumes, seen = [], [], []
    for t in sorted(trials, key=lambda t: t.number):
        if t.number in points:
            seen.append(points[t.number])
        numbers.append(t.number)
        volumes.append(hypervolume_2d(seen, reference))
    return numbers, volumes
