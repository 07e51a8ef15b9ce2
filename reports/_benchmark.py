"""`gw-tune compare --benchmark FILE.yaml`: tuners compared at equal budget on one problem.

Each (sampler, seed) is its own study in the storage, on the problem of one study file (its suite,
search space, objectives, constraints, baselines and race). At each checkpoint (a number of
complete search trials) the study's confirmation race picks a trial from the trials so far, and
that pick runs on the held-out draws next to paper-final; the result is stored in the study
(`benchmark:<checkpoint>`), so a second run reads it instead of computing it again. Every pick is
chosen by the same race and tested on the same held-out draws.

The budget is counted in simulator runs: at a checkpoint of c trials every sampler has spent
c × (runs per trial) on its search and at most the race's cap, (candidates + baselines) ×
block × blocks × environments, on its confirmation: the same budget for all.

Work runs phase by phase (every study's search to the checkpoint, then every race, then every
held-out test), so each phase's environments are built once and stay in the cache; the searches
run on every core, one study per process, each with one worker (deterministic for its seed).
"""

from __future__ import annotations

import dataclasses
import multiprocessing
import os
import signal
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import optuna
import pandas as pd

from agent import did_you_mean, load_yaml_file, prepare_environments, usable_cores, warm_up
from reports import _plots as plots
from reports._files import OutputDir
from reports._html import Section, page
from reports._validate import validate
from tuning import (
    CONFIRM_FIRST_DRAW,
    DEATH_AGGREGATES,
    HOLDOUT_FIRST_DRAW,
    SAMPLERS,
    ConfigError,
    NothingToConfirm,
    StudySpec,
    baseline_trial,
    benchmark_record,
    die_with_parent,
    ending_pool,
    holm,
    load_study,
    open_storage,
    paired,
    parse_study,
    resolve_study_path,
    run_race,
    run_study,
    signals_held,
    trial_params,
    write_benchmark_record,
)

KEYS = ("name", "description", "study", "samplers", "seeds", "checkpoints", "holdout_draws",
        "options", "confirm")
SEEDLESS = ("oat",)
"""Samplers whose result does not depend on the seed on a space with a float parameter (oat's
seed matters only once it has converged): one study stands for every seed."""
MAX_SEEDS = 100
MAX_CHECKPOINT = 100_000
ALPHA = 0.05
DPI = 110


@dataclasses.dataclass(frozen=True)
class BenchmarkSpec:
    name: str
    description: str
    problem: StudySpec
    samplers: tuple[str, ...]
    seeds: int
    checkpoints: tuple[int, ...]
    holdout_draws: int
    options: dict[str, dict[str, Any]]
    path: str
    study: str = ""
    """The `study` key as written (a shipped name or a path)."""
    skipped: tuple[str, ...] = ()
    """Samplers left out because they cannot run here (gp without PyTorch)."""

    def studies(self) -> list[tuple[str, int, StudySpec]]:
        """(sampler, seed, spec) of every study, in a fixed order."""
        out = []
        for sampler in self.samplers:
            for seed in range(1 if self.seedless(sampler) else self.seeds):
                out.append((sampler, seed, self.study_spec(sampler, seed)))
        return out

    def study_spec(self, sampler: str, seed: int) -> StudySpec:
        name = f"{self.name}-{sampler}" + ("" if self.seedless(sampler) else f"-s{seed}")
        data = self.problem.to_dict()
        data.update(name=name, sampler={"name": sampler, "seed": seed,
                                        "options": self.options.get(sampler, {})})
        return parse_study(data, source=f"{self.path} ({sampler}, seed {seed})")

    def seedless(self, sampler: str) -> bool:
        return sampler in SEEDLESS and any(p.type == "float" for p in self.problem.search)

    @property
    def race_cap(self) -> int:
        """The most runs a race can make: every entrant on every block."""
        c = self.problem.confirm
        entrants = c.candidates + len(self.problem.baselines)
        return entrants * c.block * c.blocks * len(self.problem.suite.envs)

    def budget(self, checkpoint: int) -> int:
        return checkpoint * self.problem.runs_per_trial + self.race_cap


def load_benchmark(path: str) -> BenchmarkSpec:
    """Parse and check a benchmark file; errors name the file, the key and the rule."""
    source = Path(path)
    if not source.is_file():
        raise ConfigError(f"{path}: no such benchmark file")
    try:
        data = load_yaml_file(source)
    except ValueError as exc:
        raise ConfigError(str(exc)) from None

    def fail(key: str, rule: str) -> ConfigError:
        return ConfigError(f"{path}: `{key}`: {rule}")

    if not isinstance(data, dict):
        raise ConfigError(f"{path}: must be a mapping of benchmark keys")
    for key in data:
        if key not in KEYS:
            raise ConfigError(f"{path}: unknown key `{key}`{did_you_mean(str(key), KEYS)}")
    name = data.get("name")
    if not isinstance(name, str) or not name:
        raise fail("name", f"must be a non-empty string, got {name!r}")
    problem = _problem(data, path, fail)
    samplers = data.get("samplers", ["oat", "random", "tpe", "nsga2", "gp"])
    if not isinstance(samplers, list) or not samplers or len(set(samplers)) != len(samplers):
        raise fail("samplers", f"must be a non-empty list of distinct samplers, got {samplers!r}")
    for s in samplers:
        if s not in SAMPLERS:
            raise fail("samplers", f"unknown sampler {s!r}{did_you_mean(str(s), SAMPLERS)}; "
                       f"choose from {', '.join(SAMPLERS)}")
    seeds = _integer(data, "seeds", 5, 1, MAX_SEEDS, fail)
    checkpoints = data.get("checkpoints", [25, 50, 100, 200])
    if (not isinstance(checkpoints, list) or not checkpoints
            or not all(isinstance(c, int) and not isinstance(c, bool) for c in checkpoints)
            or checkpoints != sorted(set(checkpoints)) or not 2 <= checkpoints[0]
            or checkpoints[-1] > MAX_CHECKPOINT):
        raise fail("checkpoints", f"must be increasing integers from 2 to {MAX_CHECKPOINT} "
                   f"(complete trials), got {checkpoints!r}")
    if checkpoints[0] <= len(problem.baselines):
        raise fail("checkpoints", f"the first must exceed the {len(problem.baselines)} baseline "
                   f"trials, got {checkpoints[0]}")
    options = data.get("options", {}) or {}
    if not isinstance(options, dict) or not all(k in samplers and isinstance(v, dict)
                                                for k, v in options.items()):
        raise fail("options", f"must map samplers of `samplers` to their options, got {options!r}")
    bench = BenchmarkSpec(name=name, description=str(data.get("description", "")), problem=problem,
                          samplers=tuple(samplers), seeds=seeds, checkpoints=tuple(checkpoints),
                          holdout_draws=_integer(data, "holdout_draws", 20, 2, 1000, fail),
                          options={k: dict(v) for k, v in options.items()}, path=path,
                          study=str(data["study"]))
    for sampler in bench.samplers:  # every study file must parse (names, sampler options)
        bench.study_spec(sampler, 0)
    return _without_unavailable(bench)


def _problem(data: dict, path: str, fail: Callable[[str, str], ConfigError]) -> StudySpec:
    """The problem's study file, with the benchmark's `confirm` overrides."""
    study = data.get("study")
    if not isinstance(study, str):
        raise fail("study", f"must name a study file (e.g. final), got {study!r}")
    try:
        spec = load_study(str(resolve_study_path(study)))
    except ConfigError as exc:
        raise fail("study", str(exc)) from None
    overrides = data.get("confirm", {}) or {}
    if not isinstance(overrides, dict):
        raise fail("confirm", f"must be a mapping of `confirm` keys, got {overrides!r}")
    definition = spec.to_dict()
    definition["confirm"] = {**definition["confirm"], **overrides}
    return parse_study(definition, source=f"{path} (study {study} with its `confirm` overrides)")


def _integer(data: dict, key: str, default: int, low: int, high: int,
             fail: Callable[[str, str], ConfigError]) -> int:
    value = data.get(key, default)
    if isinstance(value, bool) or not isinstance(value, int) or not low <= value <= high:
        raise fail(key, f"must be an integer from {low} to {high}, got {value!r}")
    return value


def _without_unavailable(bench: BenchmarkSpec) -> BenchmarkSpec:
    """gp needs PyTorch: without it the benchmark runs the other samplers and says so."""
    if "gp" not in bench.samplers:
        return bench
    try:
        import torch  # noqa: F401
    except ImportError:
        return dataclasses.replace(bench, samplers=tuple(s for s in bench.samplers if s != "gp"),
                                   skipped=("gp",))
    return bench


# ----------------------------------------------------------------------------- running

def run_benchmark(bench: BenchmarkSpec, storage_url: str | None, *,
                  log: Callable[[str], None] = lambda _: None) -> list[dict[str, Any]]:
    """Run (or resume) every study to every checkpoint; the stored checkpoint records."""
    storage = open_storage(storage_url)
    studies = bench.studies()
    warm_up()  # load the kernel here once: the race's forked block runners inherit it
    for checkpoint in bench.checkpoints:
        todo = [(sampler, seed, spec) for sampler, seed, spec in studies
                if benchmark_record(_attrs(storage, spec), checkpoint) is None]
        if not todo:
            log(f"checkpoint {checkpoint}: stored for all {len(studies)} studies")
            continue
        log(f"checkpoint {checkpoint}: {len(todo)} of {len(studies)} studies to run")
        _search_phase(bench, [spec for _, _, spec in todo], storage_url, checkpoint, log)
        races = {spec.name: _race(spec, _study(storage, spec), checkpoint, log)
                 for _, _, spec in todo}
        _holdout_phase(bench, storage, todo, races, checkpoint, log)
    return records(bench, storage)


def _study(storage: optuna.storages.BaseStorage, spec: StudySpec) -> optuna.Study:
    return optuna.load_study(study_name=spec.name, storage=storage)


def _attrs(storage: optuna.storages.BaseStorage, spec: StudySpec) -> dict[str, Any]:
    """The study's user attrs; none for a study not made yet."""
    try:
        return _study(storage, spec).user_attrs
    except KeyError:
        return {}


def _search_phase(bench: BenchmarkSpec, specs: list[StudySpec], url: str | None, checkpoint: int,
                  log: Callable[[str], None]) -> None:
    """Every study to `checkpoint` complete trials: one process per study on every core."""
    suite = bench.problem.suite
    prepare_environments(suite.envs, seed=suite.seed, draws=range(suite.draws))
    start = time.perf_counter()
    cores = usable_cores()
    jobs = [(spec, url, checkpoint) for spec in specs]
    if cores < 2 or len(jobs) < 2:
        for job in jobs:
            _search(job)
    else:
        context = multiprocessing.get_context("fork")
        with signals_held():
            pool = context.Pool(min(cores, len(jobs)), initializer=_search_worker,
                                initargs=(os.getpid(),))
        with ending_pool(pool):
            for name in pool.imap_unordered(_search, jobs):
                log(f"  {name}: {checkpoint} trials")
    log(f"  searches to {checkpoint} trials: {time.perf_counter() - start:.1f} s")


def _search_worker(parent: int) -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the parent stops the pool on Ctrl-C
    die_with_parent(parent)


def _search(job: tuple[StudySpec, str | None, int]) -> str:
    spec, url, checkpoint = job
    storage = open_storage(url)
    try:
        complete = len(_study(storage, spec).get_trials(
            deepcopy=False, states=(optuna.trial.TrialState.COMPLETE,)))
    except KeyError:
        complete = 0
    if complete > checkpoint:
        raise RuntimeError(f"study `{spec.name}` already holds {complete} complete trials, more "
                           f"than the checkpoint {checkpoint} it has no record of: the benchmark's "
                           f"checkpoints changed; give the benchmark a new `name`")
    run_study(spec, storage_url=url, trials=checkpoint)
    return spec.name


def _race(spec: StudySpec, study: optuna.Study, checkpoint: int,
          log: Callable[[str], None]) -> dict[str, Any]:
    """The race on the trials so far: its pick and the runs it made."""
    start = time.perf_counter()
    try:
        race, pick = run_race(spec, study)
    except NothingToConfirm:  # every trial confidently over a constraint: paper-final stands in
        return {"pick": None, "race_runs": 0}
    runs = sum(e.runs for e in race.entries)  # every run of every block (drops run no more)
    log(f"  {spec.name}: race at {checkpoint} picks trial {pick.trial} ({runs} runs, "
        f"{time.perf_counter() - start:.1f} s)")
    return {"pick": pick.to_dict(), "race_runs": runs}


def _holdout_phase(bench: BenchmarkSpec, storage: optuna.storages.BaseStorage,
                   todo: list[tuple[str, int, StudySpec]], races: dict[str, dict[str, Any]],
                   checkpoint: int, log: Callable[[str], None]) -> None:
    """Each new pick and paper-final on the held-out draws; the checkpoint record stored."""
    start = time.perf_counter()
    problem = bench.problem
    draws = range(HOLDOUT_FIRST_DRAW, HOLDOUT_FIRST_DRAW + bench.holdout_draws)
    prepare_environments(problem.suite.envs, seed=problem.suite.seed, draws=draws)
    metrics = [o.metric for o in problem.objectives]
    for sampler, seed, spec in todo:
        study = _study(storage, spec)
        race = races[spec.name]
        trials = study.get_trials(deepcopy=False)
        number = race["pick"]["trial"] if race["pick"] else _reference(study, spec)
        check = validate(spec, trial_params(trials[number]), draws=bench.holdout_draws)
        per_draw = check.per_draw.set_index("set")
        held = {name: {column: [float(v) for v in np.asarray(per_draw.loc[name, column])]
                       for column in (*metrics, "deaths")} for name in ("chosen", "paper-final")}
        record = {"sampler": sampler, "seed": seed, "checkpoint": checkpoint,
                  "complete": sum(t.state == optuna.trial.TrialState.COMPLETE for t in trials),
                  "trial": number, **race,
                  "search": dict(zip(metrics, trials[number].values, strict=True)),
                  "held_out": held, "runs_per_draw": len(problem.suite.envs),
                  "draws": [draws[0], draws[-1]]}
        write_benchmark_record(study, checkpoint, record)
    log(f"  held-out tests at {checkpoint}: {len(todo)} picks on {bench.holdout_draws} draws, "
        f"{time.perf_counter() - start:.1f} s")


def _reference(study: optuna.Study, spec: StudySpec) -> int:
    """The trial of the race's reference baseline (what stands when nothing can be confirmed)."""
    reference = baseline_trial(study, spec.confirm.reference or "")
    if reference is not None:
        return reference.number
    raise RuntimeError(f"study `{study.study_name}` has no trial of its reference baseline")


def records(bench: BenchmarkSpec, storage: optuna.storages.BaseStorage) -> list[dict[str, Any]]:
    """Every stored checkpoint record of the benchmark's studies."""
    out = []
    for _, _, spec in bench.studies():
        attrs = _attrs(storage, spec)
        found = [benchmark_record(attrs, c) for c in bench.checkpoints]
        out += [{**record, "study": spec.name} for record in found if record is not None]
    return out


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
