"""The report's tables and the figures' data, computed from the stored study (nothing here draws
or re-runs a trial; `_plots` draws what these return)."""

from __future__ import annotations

import dataclasses
import functools
import warnings

import optuna
import pandas as pd
from optuna.study import StudyDirection
from optuna.trial import FrozenTrial, TrialState

from agent import Params
from reports._hypervolume import hypervolume_history
from reports._paper import published_table
from reports._tables import paper_table
from tuning import (
    StudySpec,
    baseline_name,
    evaluate,
    fail_reason,
    feasible,
    metric_names,
    rule_text,
    runs_frame,
    summary,
    trial_with_params,
    wall_time,
)

PAPER_SETS = ("initial", "paper-final")


def trials_table(study: optuna.Study) -> pd.DataFrame:
    """Every trial: number, state, parameters, objective and constraint values, feasible, duration,
    time in the objective, baseline, failure reason.

    Optuna's `trials_dataframe` with the report's column names (`param:NAME`, the objectives'
    names, `constraint:NAME`), and gw-tune's own attrs beside it.
    """
    frame = study.trials_dataframe(attrs=("number", "state", "params", "values", "constraints",
                                          "duration"))
    if frame.empty:
        return frame
    frame = frame.rename(columns=_report_names(study, frame.columns))
    frame["duration_s"] = pd.to_timedelta(frame.pop("duration")).dt.total_seconds()
    trials = {t.number: t for t in study.get_trials(deepcopy=False)}
    for column, value in (("feasible", feasible), ("objective_s", wall_time),
                          ("baseline", baseline_name), ("fail_reason", fail_reason)):
        frame[column] = [value(trials[n]) for n in frame["number"]]
    return frame


def _report_names(study: optuna.Study, columns: pd.Index) -> dict[str, str]:
    """trials_dataframe's column names → the report's (`values_MH` or `values_0` → `MH`, …)."""
    names = {f"values_{key}": name for i, name in enumerate(metric_names(study))
             for key in (i, name)}
    for column in columns:
        for prefix, short in (("params_", "param:"), ("constraints_", "constraint:")):
            if column.startswith(prefix):
                names[column] = short + column.removeprefix(prefix)
    return names


def pareto_table(study: optuna.Study, chosen: FrozenTrial) -> pd.DataFrame:
    """The feasible Pareto set (`study.best_trials`), best first objective first, chosen marked."""
    names = metric_names(study)
    rows = [{"number": t.number, "chosen": t.number == chosen.number,
             **{n: t.values[i] for i, n in enumerate(names)},
             **{f"constraint:{k}": v for k, v in t.constraints.items()},
             "baseline": baseline_name(t), **t.params} for t in study.best_trials]
    table = pd.DataFrame(rows, columns=["number", "chosen", *names] if not rows else None)
    if rows:
        maximize = study.directions[0] == optuna.study.StudyDirection.MAXIMIZE
        table = table.sort_values([names[0], "number"], ascending=[not maximize, True])
    return table.reset_index(drop=True)


def paper_set(spec: StudySpec, preset: str) -> Params:
    """A paper parameter set as the paper defines it (every value), at the study's T."""
    return Params.preset(preset).replace(iterations=spec.suite.iterations)


def paper_runs(study: optuna.Study, spec: StudySpec, preset: str) -> pd.DataFrame:
    """A paper set's runs on the study's draws: a stored trial with exactly those parameters
    (in the main study, the paper-final baseline), else simulated now with the study's seeds."""
    params = paper_set(spec, preset)
    stored = trial_with_params(study, params)
    return runs_frame(stored) if stored is not None else evaluate(spec, params)[0]


def environment_tables(study: optuna.Study, spec: StudySpec,
                       chosen: FrozenTrial) -> dict[str, pd.DataFrame]:
    """Per-environment tables in the paper's layout: chosen, the paper's sets and their numbers."""
    tables = {"chosen": paper_table(runs_frame(chosen))}
    for preset in PAPER_SETS:
        tables[preset] = paper_table(paper_runs(study, spec, preset))
    for preset in PAPER_SETS:
        tables[f"published {preset}"] = published_table(preset)
    return tables


def summary_table(study: optuna.Study, spec: StudySpec) -> pd.DataFrame:
    """Key facts: fingerprint, provenance, counts by state, sampler, elapsed time."""
    info = summary(study)
    prov = info["provenance"] or {}
    trials = study.get_trials(deepcopy=False)
    starts = [t.datetime_start for t in trials if t.datetime_start]
    ends = [t.datetime_complete for t in trials if t.datetime_complete]
    elapsed = (max(ends) - min(starts)).total_seconds() if starts and ends else None
    busy = sum(t.duration.total_seconds() for t in trials if t.duration)
    rows = [
        ("study", study.study_name), ("description", spec.description),
        ("fingerprint", info["fingerprint"]),
        ("objectives", ", ".join(f"{o.metric} ({o.direction})" for o in spec.objectives)),
        ("constraints", ", ".join(f"{k} <= {v:g}" for k, v in spec.constraints.items()) or "none"),
        ("suite", f"{len(spec.suite.envs)} environments x {spec.suite.draws} draws, "
                  f"T = {spec.suite.iterations}, seed {spec.suite.seed}"),
        ("sampler", f"{spec.sampler.name} (seed {spec.sampler.seed}"
                    + (f", {spec.sampler.options}" if spec.sampler.options else "") + ")"),
        ("selection", rule_text(spec)),
        ("trials", ", ".join(f"{k} {v}" for k, v in info["counts"].items() if v) or "none"),
        ("elapsed", f"{elapsed:.1f} s from first start to last finish" if elapsed else "-"),
        ("trial time", f"{busy:.1f} s summed over trials"),
        ("sessions", str(len(info["sessions"]))),
        ("created", f"{prov.get('date')} on {prov.get('host')}"),
        ("gw-tune", f"{prov.get('gw_tune')} (commit {prov.get('git_commit')})"),
        ("python", str(prov.get("python"))),
        ("packages", ", ".join(f"{k} {v}" for k, v in (prov.get("packages") or {}).items())),
        ("command", str(prov.get("command"))),
    ]
    return pd.DataFrame(rows, columns=["item", "value"])


# ----------------------------------------------------------------------------- the figures' data

def objectives(study: optuna.Study) -> list[tuple[str, str]]:
    """(name, "maximize" or "minimize") of each objective, in order."""
    return [(name, "maximize" if d == StudyDirection.MAXIMIZE else "minimize")
            for name, d in zip(metric_names(study), study.directions, strict=True)]


def pareto_points(study: optuna.Study, chosen: FrozenTrial,
                  baselines: dict[str, FrozenTrial]) -> pd.DataFrame:
    """One row per COMPLETE trial: its number, objective values, whether it is feasible, on the
    feasible Pareto front (`best_trials`) or the chosen trial, and the baseline it is (if one)."""
    names = metric_names(study)
    front = {t.number for t in study.best_trials}
    baseline_of = {t.number: name for name, t in baselines.items()}
    rows = [{"number": t.number, **dict(zip(names, t.values, strict=True)), "feasible": feasible(t),
             "front": t.number in front, "chosen": t.number == chosen.number,
             "baseline": baseline_of.get(t.number)}
            for t in study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,))]
    return pd.DataFrame(rows, columns=["number", *names, "feasible", "front", "chosen", "baseline"])


@dataclasses.dataclass(frozen=True)
class History:
    trials: pd.DataFrame
    """One row per COMPLETE trial: number, feasible, each objective's value and, on feasible rows,
    `best NAME`: the best feasible value so far."""
    hypervolume: pd.DataFrame
    """number, hypervolume: of the feasible front after each trial (empty unless two objectives)."""


def history_data(study: optuna.Study) -> History:
    complete = study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,))
    trials = pd.DataFrame({"number": [t.number for t in complete],
                           "feasible": [feasible(t) for t in complete]})
    for i, (name, direction) in enumerate(objectives(study)):
        trials[name] = [t.values[i] for t in complete]
        ok = trials.loc[trials["feasible"], name]
        trials[f"best {name}"] = ok.cummax() if direction == "maximize" else ok.cummin()
    numbers, volumes = hypervolume_history(study)
    return History(trials, pd.DataFrame({"number": numbers, "hypervolume": volumes}))


def importance_data(study: optuna.Study) -> pd.DataFrame:
    """Parameter importance per objective (PED-ANOVA; maximised objectives negated first, since it
    assumes lower is better)."""
    columns = {}
    for i, (name, direction) in enumerate(objectives(study)):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            columns[name] = optuna.importance.get_param_importances(
                study, target=functools.partial(_lower_is_better, i, direction == "maximize"))
    return pd.DataFrame(columns).fillna(0.0)


def _lower_is_better(i: int, maximize: bool, trial: FrozenTrial) -> float:
    """Objective i of `trial`, negated where larger is better."""
    return -trial.values[i] if maximize else trial.values[i]
