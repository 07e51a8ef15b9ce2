"""Choosing one trial: the confirmation race's pick, else the study's rule on the feasible Pareto
set (a study whose race was skipped), or a trial by number."""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable

import optuna
from optuna.study import StudyDirection
from optuna.trial import FrozenTrial, TrialState

from tuning.spec import SelectionSpec, StudySpec
from tuning.storages import stored_pick


class NoFeasibleTrial(RuntimeError):
    """The study has no COMPLETE trial that meets its constraints."""


def _sign(direction: StudyDirection) -> float:
    """+1 where larger is better."""
    return 1.0 if direction == StudyDirection.MAXIMIZE else -1.0


def choose(study: optuna.Study, selection: SelectionSpec, trial: int | None = None,
           *, confirmed: bool = True) -> FrozenTrial:
    """The trial `--trial N` names, else the stored pick of the confirmation race, else (no race
    yet, or `confirmed=False`) the one the study's rule picks from the feasible Pareto set."""
    if trial is not None:
        return _by_number(study, trial)
    pick = stored_pick(study) if confirmed else None
    if pick is not None:
        return _by_number(study, pick.trial)
    front = study.best_trials
    if not front:
        raise NoFeasibleTrial(f"study `{study.study_name}` has no feasible trial: no COMPLETE "
                              f"trial meets its constraints; run more trials or relax "
                              f"`constraints`")
    signs = [_sign(d) for d in study.directions]
    return rule(selection, len(signs)).pick(front, signs, selection)


# ----------------------------------------------------------------------------- the rules
# Each rule is a function that picks a trial from the feasible Pareto set and one that says what
# it does; `rule_text` describes exactly what `choose` runs.

@dataclasses.dataclass(frozen=True)
class Rule:
    pick: Callable[[list[FrozenTrial], list[float], SelectionSpec], FrozenTrial]
    """(front, signs (+1 where larger is better), settings) → the chosen trial."""
    text: Callable[[list[tuple[str, str]], SelectionSpec], str]
    """(objectives as (metric, direction), settings) → what `pick` does, in words."""


def _best(front: list[FrozenTrial], signs: list[float], _: SelectionSpec) -> FrozenTrial:
    return max(front, key=lambda t: (signs[0] * t.values[0], -t.number))


def _best_text(objectives: list[tuple[str, str]], _: SelectionSpec) -> str:
    metric, direction = objectives[0]
    return f"the feasible trial with the {_most(direction)} {metric} (a single objective)"


def _mh_margin(front: list[FrozenTrial], signs: list[float],
               selection: SelectionSpec) -> FrozenTrial:
    best = max(signs[0] * t.values[0] for t in front)
    near = [t for t in front if signs[0] * t.values[0] >= best - selection.margin]
    return max(near, key=lambda t: (signs[1] * t.values[1], signs[0] * t.values[0], -t.number))


def _mh_margin_text(objectives: list[tuple[str, str]], selection: SelectionSpec) -> str:
    (first, way), (second, second_way) = objectives[:2]
    return (f"among feasible trials whose {first} is within {selection.margin:g} of the "
            f"{_most(way)} feasible {first}, the {_most(second_way)} {second} (rule mh-margin)")


def _knee(front: list[FrozenTrial], signs: list[float], _: SelectionSpec) -> FrozenTrial:
    scaled = []
    for i, sign in enumerate(signs):
        values = [sign * t.values[i] for t in front]
        lo, hi = min(values), max(values)
        scaled.append([(hi - v) / (hi - lo) if hi > lo else 0.0 for v in values])
    distance = [math.hypot(*point) for point in zip(*scaled, strict=True)]
    return min(zip(distance, [t.number for t in front], front, strict=True))[2]


def _knee_text(objectives: list[tuple[str, str]], _: SelectionSpec) -> str:
    return ("the knee of the feasible Pareto set: each objective scaled to [0, 1] over the set "
            "(0 = best), the trial nearest the ideal point (rule knee)")


SINGLE_OBJECTIVE = Rule(_best, _best_text)
RULES: dict[str, Rule] = {"mh-margin": Rule(_mh_margin, _mh_margin_text),
                          "knee": Rule(_knee, _knee_text)}
"""The `selection.rule`s of a study with two or more objectives (one objective has one rule)."""


def rule(selection: SelectionSpec, objectives: int) -> Rule:
    """The rule `choose` applies for these settings and that many objectives."""
    return SINGLE_OBJECTIVE if objectives < 2 else RULES[selection.rule]


def rule_text(spec: StudySpec) -> str:
    """The study's selection rule, in words."""
    objectives = [(o.metric, o.direction) for o in spec.objectives]
    return rule(spec.selection, len(objectives)).text(objectives, spec.selection)


def _most(direction: str) -> str:
    return "highest" if direction == "maximize" else "lowest"


# ----------------------------------------------------------------------------- lookups and words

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


def choice_text(study: optuna.Study, spec: StudySpec, trial_override: int | None) -> str:
    """How the chosen trial was chosen, in words (for the report, show and export)."""
    if trial_override is not None:
        return f"trial {trial_override}, chosen with --trial"
    pick = stored_pick(study)
    if pick is not None:
        caveat = "" if pick.confident else " (not confidently within the constraints)"
        complete = len(study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,)))
        stale = (f"; the race saw the first {pick.trials} complete trials and the study now has "
                 f"{complete}: gw-tune confirm confirms them all"
                 if pick.trials and complete > pick.trials else "")
        return (f"the confirmation race's pick{caveat}: {pick.reason}; {pick.draws} fresh "
                f"confirmation draws{stale}")
    return f"not confirmed (no confirmation race has run): {rule_text(spec)}"

