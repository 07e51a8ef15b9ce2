"""`gw-tune report`: compute the tables, draw the figures, write CSVs, PNGs and index.html."""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from pathlib import Path

import optuna
import pandas as pd
from matplotlib.figure import Figure
from optuna.trial import FrozenTrial, TrialState

from agent import Params, make_environment, simulate
from reports import _plots as plots
from reports._ablation_page import report_part as ablation_part
from reports._curves import alive_average, record_series
from reports._data import (
    PAPER_SETS,
    environment_tables,
    history_data,
    importance_data,
    objectives,
    paper_set,
    pareto_points,
    pareto_table,
    summary_table,
    trials_table,
)
from reports._files import replacing_folder, spreadsheet_safe, write_text, write_with
from reports._html import Section, page, table_html
from reports._validate import DEFAULT_DRAWS, Validation, held_out_test
from tuning import (
    Race,
    StudySpec,
    baseline_trials,
    choice_text,
    load_race,
    metric_names,
    race_table,
    snapshot,
    stored_pick,
    trial_params,
)

DPI = 110


@dataclasses.dataclass
class Report:
    directory: Path
    files: list[str]
    chosen: FrozenTrial
    notes: list[str]


def write_report(study: optuna.Study, spec: StudySpec, chosen: FrozenTrial, out: Path, *,
                 trial_override: int | None = None, validation_draws: int = DEFAULT_DRAWS,
                 log: Callable[[str], None] = lambda _: None) -> Report:
    """Everything from the stored study, read once (`snapshot`: every section counts the same
    trials, however the study grows meanwhile); only the curves, the path and the validation
    re-run. The folder is built aside and swapped in whole: a kill leaves the old report or the
    new one, never a mix (`replacing_folder`); a folder that is not a report is refused."""
    study = snapshot(study)
    with replacing_folder(out, is_report) as work:
        files, notes = _write(study, spec, chosen, work, trial_override, validation_draws, log)
    return Report(out, files, chosen, notes)


REPORT_MARK = ("summary.csv", "item,value")
"""A report folder's first file and the start of its text (what `is_report` looks for)."""


def is_report(folder: Path) -> bool:
    """A folder a report was written to (or begun in, by an older gw-tune killed meanwhile)."""
    name, start = REPORT_MARK
    try:
        with open(folder / name, encoding="utf-8") as f:
            return f.read(len(start)) == start
    except (OSError, UnicodeDecodeError):
        return False


def _write(study: optuna.Study, spec: StudySpec, chosen: FrozenTrial, out: Path,
           trial_override: int | None, validation_draws: int,
           log: Callable[[str], None]) -> tuple[list[str], list[str]]:
    """The report's files in `out`; (their names, notes)."""
    files: list[str] = []
    notes: list[str] = []

    def csv(frame: pd.DataFrame, name: str) -> None:
        write_with(out / name, lambda tmp: spreadsheet_safe(frame).to_csv(tmp, index=False))
        files.append(name)

    def png(fig: Figure, name: str) -> None:
        write_with(out / name, lambda tmp: fig.savefig(tmp, dpi=DPI, format="png"))
        files.append(name)

    names = metric_names(study)
    chosen_params = trial_params(chosen)
    baselines = baseline_trials(study)

    summary = summary_table(study, spec)
    trials = trials_table(study)
    pareto = pareto_table(study, chosen)
    by_env = environment_tables(study, spec, chosen)
    csv(summary, "summary.csv")
    csv(trials, "trials.csv")
    csv(pareto, "pareto.csv")
    for key, table in by_env.items():
        csv(table, f"by_env_{key.replace(' ', '_')}.csv")

    pick = stored_pick(study)
    race = load_race(study, spec, pick.race) if pick is not None else None
    race_frame = race_table(spec, study, race) if race is not None else None
    if race_frame is not None:
        csv(race_frame, "confirmation.csv")

    log("drawing the figures")
    confirmed = pick is not None and pick.trial == chosen.number and trial_override is None
    label = "confirmed pick" if confirmed else "chosen"
    complete = len(study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,)))
    png(plots.pareto_figure(pareto_points(study, chosen, baselines), objectives(study),
                            f"Study {study.study_name}: {complete} complete trials", label),
        "pareto.png")
    if race_frame is not None:
        png(plots.confirmation_figure(race_frame, names), "confirmation.png")
    png(plots.history_figure(history_data(study), objectives(study)), "history.png")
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
    png(plots.path_figure(env, run.recorded.position,
                          f"{env.name}, draw 0: chosen agent's path "
                          f"(NI {run.NI}, MH {run.MH:.2f})"),
        "path.png")

    check = held_out_test(study, spec, chosen.number, draws=validation_draws, log=log)
    csv(check.per_draw, "validation_per_draw.csv")
    csv(check.differences, "validation_differences.csv")
    csv(check.death_rates, "validation_death_rates.csv")

    ablation = ablation_part(chosen_params, out, label=f"trial {chosen.number}",
                             seed=spec.suite.seed, envs=spec.suite.envs,
                             iterations=spec.suite.iterations, log=log)
    files += ablation.files

    sections = _sections(study, spec, chosen, trial_override, summary, trials, pareto, by_env,
                         importances is not None, check, names, chosen_params)
    sections.insert(2, _confirmation_section(spec, race, race_frame))
    after_validation = next(n for n, section in enumerate(sections)
                            if section.id == "validation") + 1
    sections.insert(after_validation, ablation.section)
    write_text(out / "index.html", page(f"gw-tune report: study {study.study_name}",
                                        spec.description, sections, headline=check.headline()))
    files.append("index.html")
    return files, notes


def _confirmation_section(spec: StudySpec, race: Race | None,
                          frame: pd.DataFrame | None) -> Section:
    section = Section("confirmation", "Confirmation")
    if race is None or frame is None:
        return section.text("No confirmation race has run on this study (it was run with "
                            "--no-confirm, or stopped before): the chosen trial is the search's, "
                            "measured on the search draws only. gw-tune confirm --study NAME runs "
                            "it.")
    c = race.settings
    limits = ", ".join(f"{k} {v:g}" for k, v in spec.constraints.items()) or "none"
    return (section
            .text(f"Race {race.id}: {len(race.entries)} candidates (the top {c.candidates} search "
                  f"trials by their score, and the baselines) on {race.blocks_run} block(s) of "
                  f"{c.block} fresh draws (numbered from 100000), every candidate on the same "
                  f"worlds and agent seeds. Score: how confidently a candidate beats the reference "
                  f"({c.reference or 'the field average'}) in its worst objective (the smallest "
                  f"paired t statistic). After each block a candidate is dropped when its death "
                  f"rate is confidently above the limit (exact binomial test) or when the leader "
                  f"is nowhere worse and significantly better in an objective (paired t-test); "
                  f"each of the two is a Holm family at {1 - c.confidence:.2g} over that block. "
                  f"Constraints ({limits}) count as met when the one-sided "
                  f"{100 * c.confidence:g} % Clopper–Pearson upper bound of the pooled death rate "
                  f"is within the limit.")
            .image("confirmation.png", "Each candidate's move from its search values to its "
                                       "confirmed means")
            .table(frame, "t-confirmation", caption="Candidates (the pick highlighted)",
                   mark="pick"))


def _importances(study: optuna.Study, notes: list[str]) -> pd.DataFrame | None:
    complete = study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,))
    if len(complete) < 3 or not complete[0].params:
        notes.append("parameter importances need at least 3 complete trials with searched "
                     "parameters")
        return None
    try:
        return importance_data(study)
    except (RuntimeError, ValueError, ZeroDivisionError) as exc:
        notes.append(f"parameter importances could not be computed: {exc}")
        return None


def _constraint_text(spec: StudySpec, trial: FrozenTrial) -> str:
    """"deaths 5 (limit 8)": the aggregate is the stored constraint value plus its limit."""
    limits = {k: spec.constraints.get(k, 0.0) for k in trial.constraints}
    return ", ".join(f"{k} {v + limits[k]:g} (limit {limits[k]:g})"
                     for k, v in trial.constraints.items()) or "none"


def _sections(study: optuna.Study, spec: StudySpec, chosen: FrozenTrial, trial_override: int | None,
              summary: pd.DataFrame, trials: pd.DataFrame, pareto: pd.DataFrame,
              by_env: dict[str, pd.DataFrame], has_importances: bool, check: Validation,
              names: list[str], chosen_params: Params) -> list[Section]:
    values = ", ".join(f"{n} {v:.4f}" for n, v in zip(names, chosen.values, strict=True))
    params = pd.DataFrame({"parameter": list(chosen_params.to_dict()),
                           "value": [f"{v:.4g}" if isinstance(v, float) else str(v)
                                     for v in chosen_params.to_dict().values()]})
    env_tables = [("chosen", f"Chosen trial {chosen.number}"),
                  ("paper-final", "The paper's final set, same draws"),
                  ("initial", "The paper's initial set, same draws"),
                  ("published paper-final", "The paper's published final table (one draw)"),
                  ("published initial", "The paper's published initial table (one draw, T = 100)")]
    env_grid = "".join("<div>" + table_html(by_env[key], "t-env-" + key.replace(" ", "-"),
                                            caption=caption, digits=3) + "</div>"
                       for key, caption in env_tables)
    diff = check.differences
    return [
        Section("summary", "Summary").table(summary, "t-summary", key_value=True),
        Section("chosen", f"Chosen: trial {chosen.number}")
        .text(f"How: {choice_text(study, spec, trial_override)}. Values on the search draws: "
              f"{values}; constraints: {_constraint_text(spec, chosen)}.")
        .table(params, "t-chosen-params", digits=4),
        Section("pareto", "Pareto front")
        .image("pareto.png", "Pareto front: feasible and infeasible trials, the front, the chosen "
                             "trial and the paper's sets")
        .text("Each point is a complete trial. Grey crosses break a constraint; the dark line "
              "joins the feasible Pareto set (best_trials); squares are the baseline trials: the "
              "paper's values of the searched parameters in the study's world.", note=True)
        .table(pareto, "t-pareto", caption="Feasible Pareto set (chosen row highlighted)",
               mark="chosen"),
        Section("environments", "Per environment")
        .text(f"Means over the study's {spec.suite.draws} draws (seed {spec.suite.seed}, T = "
              f"{spec.suite.iterations}) in the paper's layout; deaths counts runs. The paper's "
              "sets run with all their values (initial: fatigue 0.1, thresholds 2/3/4) on the "
              "same draws, seeds and T. The published tables are the paper's single draw.",
              note=True)
        .raw(f'<div class="grid">{env_grid}</div>'),
        Section("validation", "Held-out test")
        .text(check.sentence)
        .text(f"Held-out draws {check.draws[0]}–{check.draws[-1]} of seed {check.seed}, used by "
              f"neither the search nor the confirmation race. The pre-stated test, for each "
              f"objective: a two-sided paired t-test of chosen − paper-final over the "
              f"{len(check.draws)} per-draw means at 95 %; better in every objective is an "
              f"intersection–union claim, so each test at 5 % keeps it at 5 %. Death rates with "
              f"exact (Clopper–Pearson) 95 % intervals.", note=True)
        .table(diff, "t-validation-differences", caption="chosen − paper-final (detectable: the "
               "difference these draws find at 80 % power)")
        .table(check.death_rates, "t-validation-deaths", caption="Death rates")
        .text("Every draw's means, per set: validation_per_draw.csv.", note=True),
        Section("history", "History")
        .image("history.png", "Objective values per trial and hypervolume of the feasible front")
        .text("Dots: each trial's value; red steps: the best feasible value so far; green: "
              "hypervolume of the feasible front (objectives turned into minimisation, reference = "
              "worst feasible values).", note=True),
        Section("importances", "Parameter importances")
        .raw('<img src="importances.png" alt="Parameter importances per objective">'
             if has_importances
             else '<p class="note">Not enough trials to compute importances.</p>'),
        Section("curves", "Happiness and weighted goodness over time")
        .image("curves.png", "Happiness and weighted goodness over iterations, chosen vs the "
                             "paper's sets")
        .text("Averaged over the agents alive at each iteration (docs/model.md [A21]), over the "
              "study's environments and draws; the band spans the 25th to 75th percentile; the "
              "bottom panel shows the share still alive.", note=True),
        Section("path", "A path")
        .image("path.png", "Heat map of the first magnitude with the chosen agent's path"),
        Section("trials", "All trials").table(trials, "t-trials", tall=True),
    ]
