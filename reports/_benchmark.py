"""`gw-tune compare --benchmark FILE.yaml`: the tuner benchmark's analysis and page.

tuning parses the file (`load_benchmark`) and runs it (`run_benchmark`: every (sampler, seed)
study to every checkpoint, the race's pick at each, that pick on the held-out draws with
`held_out` here, all stored in the studies); this module analyses the stored records and draws
them.

The budget is counted in simulator runs: at a checkpoint of c trials every sampler has spent
c × (runs per trial) on its search and at most the race's cap, (candidates + baselines) ×
block × blocks × environments, on its confirmation: the same budget for all.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import pandas as pd

from agent import Params
from reports import _plots as plots
from reports._data import paper_set
from reports._files import OutputDir
from reports._html import Section, page
from reports._validate import run_sets
from tuning import (
    CONFIRM_FIRST_DRAW,
    DEATH_AGGREGATES,
    HOLDOUT_FIRST_DRAW,
    BenchmarkSpec,
    StudySpec,
    holm,
    paired,
)

ALPHA = 0.05
DPI = 110


def held_out(spec: StudySpec, picks: dict[str, Params], draws: int) -> pd.DataFrame:
    """The held-out per-draw rows of every set in `picks` and of paper-final (`run_benchmark`'s
    `held_out`), in one pass over the draws: each draw's worlds are built once for all of them."""
    sets = {**picks, "paper-final": paper_set(spec, "paper-final")}
    return run_sets(spec, sets, draws=draws)[0]


# ----------------------------------------------------------------------------- analysis

@dataclasses.dataclass
class BenchmarkResult:
    picks: pd.DataFrame
    """One row per (study, checkpoint): the pick, its search and held-out values, the budget."""
    table: pd.DataFrame
    """One row per (sampler, checkpoint): differences vs paper-final over seeds, shares, the
    Holm-corrected paired test against OAT."""
    directions: dict[str, str]
    paper_final: dict[str, float]
    """paper-final's held-out means (the same draws for every study)."""


def analyse(bench: BenchmarkSpec, found: Sequence[dict[str, Any]]) -> BenchmarkResult:
    directions = {o.metric: o.direction for o in bench.problem.objectives}
    picks = pd.DataFrame([_pick_row(bench, r, directions) for r in found])
    rows = []
    for checkpoint in bench.checkpoints:
        at = picks[picks.checkpoint == checkpoint]
        rows += _sampler_rows(bench, at, directions, checkpoint)
    first = found[0]["held_out"]["paper-final"] if found else {}
    paper = {m: sum(v) / len(v) for m, v in first.items() if m in directions}
    return BenchmarkResult(picks, pd.DataFrame(rows), directions, paper)


def _pick_row(bench: BenchmarkSpec, r: dict[str, Any], directions: dict[str, str]) -> dict:
    held = r["held_out"]
    row: dict[str, Any] = {"sampler": r["sampler"], "seed": r["seed"], "study": r["study"],
                           "checkpoint": r["checkpoint"], "trial": r["trial"],
                           "confirmed": r["pick"] is not None,
                           "confident": bool(r["pick"] and r["pick"]["confident"]),
                           "search runs": r["checkpoint"] * bench.problem.runs_per_trial,
                           "race runs": r["race_runs"],
                           "budget runs": bench.budget(r["checkpoint"])}
    better = []
    for metric, direction in directions.items():
        test = paired(held["chosen"][metric], held["paper-final"][metric])
        row[f"search {metric}"] = r["search"][metric]
        row[f"held-out {metric}"] = sum(held["chosen"][metric]) / len(held["chosen"][metric])
        row[f"{metric} diff"], row[f"{metric} 95% low"], row[f"{metric} 95% high"] = (
            test.mean, test.low, test.high)
        row[f"{metric} gap"] = row[f"search {metric}"] - row[f"held-out {metric}"]
        up = direction == "maximize"
        better.append(test.low > 0 if up else test.high < 0)
    deaths, runs = sum(held["chosen"]["deaths"]), len(held["chosen"]["deaths"]) * r["runs_per_draw"]
    row.update({"held-out deaths": int(deaths), "held-out runs": runs,
                "death rate": deaths / runs,
                "feasible": all(deaths / runs <= bench.problem.rate_limit(name)
                                for name in bench.problem.constraints if name in DEATH_AGGREGATES),
                "beats paper-final": all(better)})
    return row


def _sampler_rows(bench: BenchmarkSpec, at: pd.DataFrame, directions: dict[str, str],
                  checkpoint: int) -> list[dict[str, Any]]:
    """Per sampler at one checkpoint, each seed's pick as a replicate (a seedless sampler's one
    study stands for every seed)."""
    def per_seed(sampler: str) -> pd.DataFrame:
        frame = at[at.sampler == sampler].sort_values("seed")
        if bench.seedless(sampler) and len(frame):
            frame = pd.concat([frame] * bench.seeds,
                              ignore_index=True).assign(seed=range(bench.seeds))
        return frame

    rows: list[dict[str, Any]] = []
    tests: list[tuple[int, str, float]] = []
    oat = per_seed("oat") if "oat" in bench.samplers else None
    for sampler in bench.samplers:
        frame = per_seed(sampler)
        if frame.empty:
            continue
        row: dict[str, Any] = {"sampler": sampler, "checkpoint": checkpoint,
                               "budget runs": bench.budget(checkpoint),
                               "studies": int(at[at.sampler == sampler].shape[0]),
                               "race runs (median)": float(frame["race runs"].median())}
        for metric in directions:
            diff = frame[f"{metric} diff"].to_numpy(dtype=float)
            spread = paired(diff, [0.0] * len(diff))
            row.update({f"{metric} diff (mean)": spread.mean, f"{metric} 95% low": spread.low,
                        f"{metric} 95% high": spread.high,
                        f"held-out {metric} (median)": float(frame[f"held-out {metric}"].median()),
                        f"{metric} gap (median)": float(frame[f"{metric} gap"].median())})
            if oat is not None and sampler != "oat" and len(oat) == len(frame):
                vs = paired(diff, oat[f"{metric} diff"].to_numpy(dtype=float))
                row[f"{metric} vs oat"] = vs.mean
                row[f"{metric} vs oat p"] = vs.p
                tests.append((len(rows), metric, vs.p))
        row["feasible share"] = float(frame["feasible"].mean())
        row["beats paper-final share"] = float(frame["beats paper-final"].mean())
        rows.append(row)
    for (i, metric, _), rejected in zip(tests, holm([p for _, _, p in tests], ALPHA),
                                        strict=True):
        rows[i][f"{metric} vs oat (Holm 5 %)"] = (
            ("better" if (rows[i][f"{metric} vs oat"] > 0) == (directions[metric] == "maximize")
             else "worse") if rejected else "no detectable difference")
    return rows


# ----------------------------------------------------------------------------- the directory

def write_benchmark(bench: BenchmarkSpec, result: BenchmarkResult, out: Path,
                    seconds: float) -> list[str]:
    files = OutputDir(out, DPI)
    files.csv(result.table, "benchmark.csv")
    files.csv(result.picks, "picks.csv")
    files.png(plots.benchmark_budget_figure(result.picks, result.directions, result.paper_final),
              "budget.png")
    files.png(plots.benchmark_gap_figure(result.picks, result.directions), "gap.png")
    files.text(page(f"gw-tune benchmark: {bench.name}", bench.description or
                    "Tuners compared at equal budget on held-out draws.",
                    _sections(bench, result, seconds)), "index.html")
    return files.files


def _setup(bench: BenchmarkSpec) -> str:
    p, c = bench.problem, bench.problem.confirm
    skipped = f" ({', '.join(bench.skipped)} skipped: not installed)" if bench.skipped else ""
    return (f"Samplers {', '.join(bench.samplers)}{skipped} × {bench.seeds} seeds (oat is "
            f"deterministic: one study stands for every seed) on study {bench.study}: "
            f"{len(p.suite.envs)} environments × {p.suite.draws} draws, T = {p.suite.iterations} "
            f"({p.runs_per_trial} runs a trial). At each checkpoint "
            f"({', '.join(map(str, bench.checkpoints))} complete trials, baselines included) the "
            f"study's race picks (at most {c.candidates} candidates + {len(p.baselines)} "
            f"baselines, {c.blocks} blocks of {c.block} draws from {CONFIRM_FIRST_DRAW}: at most "
            f"{bench.race_cap} runs) and the pick is tested on {bench.holdout_draws} held-out "
            f"draws from {HOLDOUT_FIRST_DRAW} against "
            f"paper-final. Budget = search runs + the race's cap, the same for every sampler.")


def _sections(bench: BenchmarkSpec, result: BenchmarkResult, seconds: float) -> list[Section]:
    last = result.table[result.table.checkpoint == bench.checkpoints[-1]]
    setup = Section("setup", "Setup").text(_setup(bench)).text(
        f"This run took {seconds:.0f} s (studies already stored are read, not run again).",
        note=True)
    curves = (Section("budget", "Held-out value of the pick against budget")
              .image("budget.png", "Held-out MH and MWG of each sampler's pick against budget")
              .text("Median over seeds (line) and interquartile band; the dashed line is "
                    "paper-final on the same held-out draws.", note=True))
    side = last.set_index("sampler").T.rename_axis(columns=None).reset_index(names="sampler")
    table = (Section("table", f"Per sampler at {bench.checkpoints[-1]} trials")
             .table(side, "t-benchmark", caption="One column per sampler. Differences vs "
                    "paper-final: mean over seeds with a 95 % t interval over seeds; vs oat: "
                    "paired over seeds, two-sided, Holm over samplers × objectives at 5 %")
             .table(result.table, "t-benchmark-all", caption="Every checkpoint"))
    gap = (Section("gap", "Search versus held-out")
           .image("gap.png", "Search value minus held-out value of each pick, per sampler")
           .text("How much better each pick looked on the search draws than on the held-out "
                 "draws (its optimism), over every seed and checkpoint.", note=True))
    picks = Section("picks", "Every pick").table(result.picks, "t-picks", tall=True)
    return [setup, curves, table, gap, picks]
