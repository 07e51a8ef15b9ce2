"""Choosing one trial from the feasible Pareto set, by the study's declared rule or by number."""

from __future__ import annotations

import math

import optuna
from optuna.study import StudyDirection
from optuna.trial import FrozenTrial, TrialState

from tuning._spec import SelectionSpec


class NoFeasibleTrial(RuntimeError):
    """The study has no COMPLETE trial that meets its constraints."""


def _sign(direction: StudyDirection) -> float:
    """+1 where larger is better."""
    return 1.0 if direction == StudyDirection.MAXIMIZE else -1.0


def choose(study: optuna.Study, selection: SelectionSpec, trial: int | None = None) -> FrozenTrial:
    """The trial `--trial N` names, or the one the rule picks from the feasible Pareto set.

    mh-margin: among feasible trials whose first objective is within `margin` of its best feasible
    value, the best second objective (ties: the better first objective, then the lower number).
    knee: on the feasible Pareto set, each objective scaled to [0, 1] (0 = best), the trial nearest
    the ideal point.
    """
    if trial is not None:
        return _by_number(study, trial)
    front = study.best_trials
    if not front:
        raise NoFeasibleTrial(f"study `{study.study_name}` has no feasible trial: no COMPLETE trial "
                              f"meets its constraints; run more trials or relax `constraints`")
    signs = [_sign(d) for d in study.directions]
    if len(signs) == 1:
        return max(front, key=lambda t: (signs[0] * t.values[0], -t.number))
    if selection.rule == "knee":
        return _knee(front, signs)
    best = max(signs[0] * t.values[0] for t in front)
    near = [t for t in front if signs[0] * t.values[0] >= best - selection.margin]
    return max(near, key=lambda t: (signs[1] * t.values[1], signs[0] * t.values[0], -t.number))


def _knee(front: list[FrozenTrial], signs: list[float]) -> FrozenTrial:
    scaled = []
    for i, sign in enumerate(signs):
        values = [sign * t.values[i] for t in front]
        lo, hi = min(values), max(values)
        scaled.append([(hi - v) / (hi - lo) if hi > lo else 0.0 for v in values])
    distance = [math.hypot(*point) for point in zip(*scaled)]
    return min(zip(distance, [t.number for t in front], front))[2]


def _by_number(study: optuna.Study, number: int) -> FrozenTrial:
    trials = study.get_trials(deepcopy=False)
    if not 0 <= number < len(trials):
        raise LookupError(f"study `{study.study_name}` has no trial {number} "
                          f"(trials 0–{len(trials) - 1})")
    chosen = trials[number]
    if chosen.state != TrialState.COMPLETE:
        raise LookupError(f"trial {number} of study `{study.study_name}` is {chosen.state.name}, "
                          f"not COMPLETE: it has no values to report")
    return chosen
