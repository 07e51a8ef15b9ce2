"""`gw-tune report`: compute the tables, draw the figures, write CSVs, PNGs and index.html."""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from pathlib import Path

import optuna
import pandas as pd
from matplotlib.figure import Figure
from optuna.trial import FrozenTrial, TrialState

from agent import make_environment, simulate
from reports import _plots as plots
from reports._curves import alive_average, record_series
from reports._data import (PAPER_SETS, environment_tables, pareto_table, paper_set,
                           summary_table, trials_table)
from reports._html import Section, page, table_html
from reports._validate import Validation, validate
from tuning._objective import ATTR_BASELINE
from tuning import metric_names, trial_params
from tuning._spec import StudySpec

DPI = 110


@dataclasses.dataclass
class Report:
    directory: Path
    files: list[str]
    chosen: FrozenTrial
    notes: list[str]


def rule_text(spec: StudySpec, trial_override: int | None) -> str:
    if trial_override is not None:
        return f"trial {trial_override}, chosen with --trial"
    names = [o.metric for o in spec.objectives]
    if spec.selection.rule == "knee" or len(names) < 2:
        return "the knee of the feasible Pareto set (nearest the ideal point, objectives scaled to [0, 1])"
    return (f"among feasible trials with {names[0]} within {spec.selection.margin:g} of the best "
            f"feasible {names[0]}, the best {names[1]} (rule mh-margin)")


def write_report(study: optuna.Study, spec: StudySpec, chosen: FrozenTrial, out: Path, *,
                 trial_override: int | None = None, validation_draws: int = 5,
                 log: Callable[[str], None] = lambda _: None) -> Report:
    """Everything from the stored study; only the curves, the path and the validation re-run."""
    out.mkdir(parents=True, exist_ok=True)
    files: list[str] = []
    notes: list[str] = []

    def csv(frame: pd.DataFrame, name: str) -> None:
        frame.to_csv(out / name, index=False)
        files.append(name)

    def png(fig: Figure, name: str) -> None:
        fig.savefig(out / name, dpi=DPI)
        files.append(name)

    names = metric_names(study)
    chosen_params = trial_params(chosen)
    baselines = {t.user_attrs[ATTR_BASELINE]: t
                 for t in study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,))
                 if t.user_attrs.get(ATTR_BASELINE)}

    summary = summary_table(study, spec)
    trials = trials_table(study)
    pareto = pareto_table(study, chosen)
    by_env = environment_tables(study, spec, chosen)
    csv(summary, "summary.csv")
    csv(trials, "trials.csv")
    csv(pareto, "pareto.csv")
    for key, table in by_env.items():
        csv(table, f"by_env_{key.replace(' ', '_')}.csv")

    log("drawing the figures")
    png(plots.pareto_figure(study, chosen, baselines), "pareto.png")
    png(plots.history_figure(study), "history.png")
    importances = _importances(study, notes)
    if importances is not None:
        csv(importances.reset_index(names="parameter"), "importances.csv")
        png(plots.importance_figure(importances), "importances.png")
    sets = {"chosen": chosen_params, **{p: paper_set(spec, p) for p in PAPER_SETS}}
    curves = {name: alive_average(record_series(spec, params), spec.suite.iterations)
              for name, params in sets.items()}
    for name, frame in curves.items():
        csv(frame, f"curves_{name}.csv")
    png(plots.curves_figure(curves), "curves.png")
    env = make_environment(spec.suite.envs[0], seed=spec.suite.seed, draw=0)
    run = simulate(env, chosen_params, seed=env.agent_seed, record=True)
    png(plots.path_figure(env, run.series.position,
                          f"{env.name}, draw 0: chosen agent's path (NI {run.NI}, MH {run.MH:.2f})"),
        "path.png")

    log(f"validating on {validation_draws} fresh draws")
    check = validate(spec, chosen_params, draws=validation_draws)
    csv(check.per_draw, "validation_per_draw.csv")
    csv(check.differences, "validation_differences.csv")

    sections = _sections(study, spec, chosen, trial_override, summary, trials, pareto, by_env,
                         importances is not None, check, names, chosen_params)
    (out / "index.html").write_text(page(f"gw-tune report: study {study.study_name}",
                                         spec.description, sections))
    files.append("index.html")
    return Report(out, files, chosen, notes)


def _importances(study: optuna.Study, notes: list[str]) -> pd.DataFrame | None:
    complete = study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,))
    if len(complete) < 3 or not complete[0].params:
        notes.append("parameter importances need at least 3 complete trials with searched parameters")
        return None
    try:
        return plots.importance_data(study)
    except (RuntimeError, ValueError, ZeroDivisionError) as exc:
        notes.append(f"parameter importances could not be computed: {exc}")
        return None


def _constraint_text(spec: StudySpec, trial: FrozenTrial) -> str:
    """"deaths 5 (limit 8)": the aggregate is the stored constraint value plus its limit."""
    return ", ".join(f"{k} {v + spec.constraints.get(k, 0.0):g} (limit {spec.constraints.get(k, 0.0):g})"
                     for k, v in trial.constraints.items()) or "none"


def _sections(study, spec, chosen, trial_override, summary, trials, pareto, by_env, has_importances,
              check: Validation, names, chosen_params) -> list[Section]:
    chosen_row = pareto.index[pareto["chosen"]].tolist() if "chosen" in pareto else []
    values = ", ".join(f"{n} {v:.4f}" for n, v in zip(names, chosen.values))
    params = pd.DataFrame({"parameter": list(chosen_params.to_dict()),
                           "value": [f"{v:.4g}" if isinstance(v, float) else str(v)
                                     for v in chosen_params.to_dict().values()]})
    env_tables = [("chosen", f"Chosen trial {chosen.number}"),
                  ("paper-final", "The paper's final set, same draws"),
                  ("initial", "The paper's initial set, same draws"),
                  ("published paper-final", "The paper's published final table (one draw)"),
                  ("published initial", "The paper's published initial table (one draw, T = 100)")]
    env_grid = "".join(f"<div>{table_html(by_env[key], 't-env-' + key.replace(' ', '-'), caption=caption, digits=3)}</div>"
                       for key, caption in env_tables)
    diff = check.differences
    return [
        Section("summary", "Summary").table(summary, "t-summary", key_value=True),
        Section("chosen", f"Chosen: trial {chosen.number}")
        .text(f"Rule: {rule_text(spec, trial_override)}. Values: {values}; constraints: "
              f"{_constraint_text(spec, chosen)}.")
        .table(params, "t-chosen-params", digits=4),
        Section("pareto", "Pareto front")
        .image("pareto.png", "Pareto front: feasible and infeasible trials, the front, the chosen trial "
                             "and the paper's sets")
        .text("Each point is a complete trial. Grey crosses break a constraint; the dark line joins the "
              "feasible Pareto set (best_trials); squares are the baseline trials: the paper's values of "
              "the searched parameters in the study's world.", note=True)
        .table(pareto, "t-pareto", caption="Feasible Pareto set (chosen row highlighted)",
               chosen_rows=chosen_row),
        Section("environments", "Per environment")
        .text(f"Means over the study's {spec.suite.draws} draws (seed {spec.suite.seed}, T = "
              f"{spec.suite.iterations}) in the paper's layout; deaths counts runs. The paper's sets run "
              "with all their values (initial: fatigue 0.1, thresholds 2/3/4) on the same draws, seeds "
              "and T. The published tables are the paper's single draw.", note=True)
        .raw(f'<div class="grid">{env_grid}</div>'),
        Section("validation", "Held-out validation")
        .text(f"Fresh draws {check.draws[0]}–{check.draws[-1]} of seed {check.seed}, never used by the "
              f"study: per-draw means over the environments, and the paired difference chosen − "
              f"paper-final with a 95 % t confidence interval over the {len(check.draws)} draws.")
        .table(diff, "t-validation-differences", caption="chosen − paper-final")
        .table(check.per_draw, "t-validation-per-draw", caption="Per draw"),
        Section("history", "History")
        .image("history.png", "Objective values per trial and hypervolume of the feasible front")
        .text("Dots: each trial's value; red steps: the best feasible value so far; green: hypervolume "
              "of the feasible front (objectives turned into minimisation, reference = worst feasible "
              "values).", note=True),
        Section("importances", "Parameter importances")
        .raw('<img src="importances.png" alt="Parameter importances per objective">' if has_importances
             else '<p class="note">Not enough trials to compute importances.</p>'),
        Section("curves", "Happiness and weighted goodness over time")
        .image("curves.png", "Happiness and weighted goodness over iterations, chosen vs the paper's sets")
        .text("Averaged over the agents alive at each iteration (docs/model.md [A21]), over the "
              "study's environments and draws; the band spans the 25th to 75th percentile; the "
              "bottom panel shows the share still alive.", note=True),
        Section("path", "A path")
        .image("path.png", "Heat map of the first magnitude with the chosen agent's path"),
        Section("trials", "All trials").table(trials, "t-trials", tall=True),
    ]
