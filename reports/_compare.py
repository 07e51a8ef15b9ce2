"""`gw-tune compare --study A --study B …`: stored studies side by side.

Every study is judged by the same rule: its chosen trial is the confirmation race's pick (the
study file's selection rule when no race has run, and the table says so), tested on the same
kind of held-out draws against paper-final (`reports._validate.held_out_test`: a test the
study already holds on those draws is read back, a new one is stored). This module computes
the tables; `_plots` draws them and `write_comparison` writes the directory.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np
import optuna
import pandas as pd
from optuna.study import StudyDirection
from optuna.trial import FrozenTrial, TrialState

from reports import _plots as plots
from reports._files import OutputDir
from reports._html import Section, page
from reports._validate import DEFAULT_DRAWS, Validation, check_validation, held_out_test
from tuning import StudySpec, choose, feasible, metric_names, stored_pick

DPI = 110


@dataclasses.dataclass(frozen=True)
class Entry:
    """One study to compare: its label in the tables (its name, made unique), where it is stored."""

    label: str
    study: optuna.Study
    spec: StudySpec
    where: str


@dataclasses.dataclass
class Comparison:
    table: pd.DataFrame
    """One row per study: sampler, trials, times, the pick, its held-out differences, deaths."""
    differences: dict[str, pd.DataFrame]
    """Per study: the held-out test's paired differences chosen − paper-final."""
    sentences: dict[str, str]
    history: pd.DataFrame
    """Long: study, complete (1, 2, …), metric, value, best (the best feasible so far)."""
    directions: dict[str, str]
    """Objective metric → maximize / minimize (of the first study)."""


def labels(names: Sequence[str], wheres: Sequence[str]) -> list[str]:
    """Study names, with the storage added where a name appears twice."""
    return [name if list(names).count(name) == 1 else f"{name} [{where}]"
            for name, where in zip(names, wheres, strict=True)]


def compare(entries: Sequence[Entry], *, draws: int = DEFAULT_DRAWS,
            log: Callable[[str], None] = lambda _: None) -> Comparison:
    """Choose and test each study's pick on `draws` held-out draws; tabulate."""
    for entry in entries:  # every study's sizes, before the first one runs
        check_validation(entry.spec, draws)
    rows, differences, sentences, histories = [], {}, {}, []
    for entry in entries:
        chosen = choose(entry.study, entry.spec.selection)
        log(f"{entry.label}: trial {chosen.number} on {draws} held-out draws")
        check = held_out_test(entry.study, entry.spec, chosen.number, draws=draws, log=log)
        rows.append(study_row(entry, chosen, check))
        differences[entry.label] = check.differences
        sentences[entry.label] = check.sentence
        histories.append(history(entry.study).assign(study=entry.label))
    first = entries[0].spec
    return Comparison(pd.DataFrame(rows), differences, sentences,
                      pd.concat(histories, ignore_index=True),
                      {o.metric: o.direction for o in first.objectives})


def study_row(entry: Entry, chosen: FrozenTrial, check: Validation) -> dict[str, object]:
    """The table's row of one study (the search facts, the pick, its held-out test)."""
    study, spec = entry.study, entry.spec
    trials = study.get_trials(deepcopy=False)
    complete = [t for t in trials if t.state == TrialState.COMPLETE]
    pick = stored_pick(study)
    confirmed = pick is not None and pick.trial == chosen.number
    sampler = spec.sampler
    row: dict[str, object] = {
        "study": entry.label, "storage": entry.where,
        "sampler": f"{sampler.name} (seed {sampler.seed})", "complete": len(complete),
        "failed": sum(t.state == TrialState.FAIL for t in trials),
        "feasible": sum(feasible(t) for t in complete),
        "search s": search_seconds(trials), "trial s": sum(t.duration.total_seconds()
                                                          for t in trials if t.duration),
        "pick": chosen.number,
        "chosen by": ("race" if confirmed else "selection rule (unconfirmed)"),
        "confident": pick.confident if confirmed and pick is not None else None,
    }
    for name, value in zip(metric_names(study), chosen.values, strict=True):
        row[f"search {name}"] = value
    diff = check.differences.set_index("metric")
    for o in spec.objectives:
        d = diff.loc[o.metric]
        row.update({f"held-out {o.metric}": d["chosen"],
                    f"paper-final {o.metric}": d["paper-final"],
                    f"{o.metric} diff": d["difference"], f"{o.metric} 95% low": d["ci95_low"],
                    f"{o.metric} 95% high": d["ci95_high"], f"{o.metric} verdict": d["verdict"]})
    rates = check.death_rates.set_index("set").loc["chosen"].to_dict()
    row.update({"held-out deaths": int(rates["deaths"]), "runs": int(rates["runs"]),
                "death rate": rates["death rate"], "rate 95% low": rates["rate 95% low"],
                "rate 95% high": rates["rate 95% high"]})
    return row


def search_seconds(trials: Sequence[FrozenTrial]) -> float | None:
    """Wall time of the search: first trial start to last trial end (race not included)."""
    starts = [t.datetime_start for t in trials if t.datetime_start]
    ends = [t.datetime_complete for t in trials if t.datetime_complete]
    return (max(ends) - min(starts)).total_seconds() if starts and ends else None


def history(study: optuna.Study) -> pd.DataFrame:
    """Per objective, each complete trial's value and the best feasible value so far."""
    complete = study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,))
    frames = []
    for i, (name, direction) in enumerate(zip(metric_names(study), study.directions,
                                              strict=True)):
        values = np.array([t.values[i] for t in complete], dtype=float)
        ok = np.array([feasible(t) for t in complete])
        better = np.fmax if direction == StudyDirection.MAXIMIZE else np.fmin
        best = better.accumulate(np.where(ok, values, np.nan)) if len(values) else values
        frames.append(pd.DataFrame({"complete": np.arange(1, len(values) + 1), "metric": name,
                                    "value": values, "best": best}))
    return pd.concat(frames, ignore_index=True)


# ----------------------------------------------------------------------------- the directory

def write_comparison(result: Comparison, out: Path) -> list[str]:
    """CSV tables, PNG figures and a static index.html in `out`; returns the files written."""
    files = OutputDir(out, DPI)
    files.csv(result.table, "compare.csv")
    files.csv(result.history, "history.csv")
    for n, (label, frame) in enumerate(result.differences.items(), start=1):
        files.csv(frame.assign(study=label), f"held_out_{n}.csv")
    files.png(plots.comparison_history_figure(result.history, result.directions), "history.png")
    files.png(plots.comparison_differences_figure(result.table, list(result.directions)),
              "held_out.png")
    files.text(page("gw-tune compare: " + ", ".join(result.table["study"]), _subtitle(result),
                    _sections(result)), "index.html")
    return files.files


def _subtitle(result: Comparison) -> str:
    return (f"{len(result.table)} studies side by side. Each study's chosen trial is its "
            f"confirmation race's pick (or, where no race ran, its selection rule's choice: "
            f"'unconfirmed'), tested against paper-final on held-out draws never used by its "
            f"search or race.")


def _sections(result: Comparison) -> list[Section]:
    side = (result.table.set_index("study").T.rename_axis(columns=None)
            .reset_index(names="study"))  # a column per study
    summary = (Section("summary", "Side by side")
               .table(side, "t-compare", caption="One column per study (compare.csv: one row "
                                                 "per study)"))
    held = (Section("held-out", "Held-out differences against paper-final")
            .image("held_out.png", "Held-out paired differences chosen − paper-final with 95 % "
                                   "intervals, per study and objective")
            .text("Each point is the mean over the held-out draws of the chosen set's per-draw "
                  "mean minus paper-final's on the same draws and agent seeds; the bar is its "
                  "95 % paired t interval. Better is up for a maximised objective, down for a "
                  "minimised one.", note=True))
    for n, (label, frame) in enumerate(result.differences.items(), start=1):
        held.text(f"{label}: {result.sentences[label]}")
        held.table(frame, f"t-held-out-{n}", caption=f"{label}: chosen − paper-final")
    curves = (Section("history", "History")
              .image("history.png", "Best feasible value so far per study, per objective")
              .text("The best feasible value on the study's own search draws after each complete "
                    "trial (baselines included). Studies with different suites measure on "
                    "different draws: compare the held-out section, not these levels.",
                    note=True))
    return [summary, held, curves]
