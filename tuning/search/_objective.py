"""The objective: suggest, run the suite with the study's common random numbers, judge."""

from __future__ import annotations

from typing import Any

import optuna
import pandas as pd

from agent import METRICS, Params, run_suite
from tuning.search._stats import rate_bounds
from tuning.spec import DEATH_AGGREGATES, ParamSpec, StudySpec


def suggest(trial: optuna.Trial, search: tuple[ParamSpec, ...]) -> dict[str, Any]:
    """Ask Optuna for one value per searched parameter (gaps for `above` entries)."""
    values: dict[str, Any] = {}
    for p in search:
        name = p.optuna_name
        if p.choices is not None:  # categorical
            values[name] = trial.suggest_categorical(name, list(p.choices))
            continue
        assert p.low is not None and p.high is not None  # parse_study requires both for a range
        if p.type == "int":
            values[name] = trial.suggest_int(name, int(p.low), int(p.high), step=int(p.step or 1),
                                             log=p.log)
        else:
            values[name] = trial.suggest_float(name, p.low, p.high, step=p.step, log=p.log)
    return values


def aggregate(runs: pd.DataFrame) -> dict[str, float]:
    """Means of the metrics over all runs, `deaths` (the runs that died) and `death_rate`."""
    out = {metric: float(runs[metric].mean()) for metric in METRICS}
    out["deaths"] = float(runs["died"].sum())
    out["death_rate"] = out["deaths"] / len(runs)
    return out


def constraint_value(spec: StudySpec, name: str, agg: dict[str, float]) -> float:
    """What the search stores for a constraint (feasible ⇔ ≤ 0).

    A death constraint counts as broken only when the trial's runs show, at the study's
    confidence, a death rate above the limit (the one-sided Clopper–Pearson lower bound exceeds
    it): a set that is merely unlucky on the search draws stays in the search, and the
    confirmation race judges it on fresh draws. Other constraints compare the mean itself.
    """
    if name not in DEATH_AGGREGATES:
        return agg[name] - spec.constraints[name]
    runs = spec.runs_per_trial
    low, _ = rate_bounds(int(agg["deaths"]), runs, spec.confirm.confidence)
    excess = low - spec.rate_limit(name)
    return excess * runs if name == "deaths" else excess


_REFERENCES: dict[tuple[str, str], dict[str, float]] = {}


def aim_values(spec: StudySpec, agg: dict[str, float]) -> dict[str, float]:
    """The `aim` constraints' values for a trial's aggregates: sign · (reference − trial) per
    objective, on the same search draws (so the difference is the paired one), ≤ 0 when the
    trial is at least as good as the baseline it aims to beat."""
    if not spec.aim:
        return {}
    key = (spec.fingerprint, spec.aim)
    if key not in _REFERENCES:  # the baseline's own values: one evaluation per process
        params = spec.params_from(spec.optuna_values(Params.load(spec.aim)))
        _REFERENCES[key] = evaluate(spec, params)[1]
    reference = _REFERENCES[key]
    return {name: sign * (reference[metric] - agg[metric])
            for name, (metric, sign) in spec.aim_constraints().items()}


def evaluate(spec: StudySpec, params: Params) -> tuple[pd.DataFrame, dict[str, float]]:
    """The study's suite for one parameter set: per-run rows and their aggregates."""
    runs = run_suite(params, iterations=spec.suite.iterations, draws=spec.suite.draws,
                     seed=spec.suite.seed, envs=spec.suite.envs)
    return runs, aggregate(runs)
