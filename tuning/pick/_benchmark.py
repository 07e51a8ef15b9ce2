"""Running a benchmark file (`tuning.spec`'s `BenchmarkSpec`): every (sampler, seed) study to
every checkpoint, the race's pick at each, and that pick on the held-out draws.

At each checkpoint (a number of complete search trials) the study's confirmation race picks a
trial from the trials so far, and that pick runs on the held-out draws next to paper-final; the
result is stored in the study (`benchmark:<checkpoint>`), so a second run reads it instead of
computing it again. Work runs phase by phase (every study's search to the checkpoint, then every
race, then the held-out tests of every pick in one pass over the draws), so each phase's
environments are built once; the searches run on every core, one study per process
(`forked_map`), each with one worker (deterministic for its seed).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

import numpy as np
import optuna
import pandas as pd

from agent import Params, prepare_environments, usable_cores, warm_up
from tuning.pick._confirm import NothingToConfirm, run_race
from tuning.search import forked_map, run_study
from tuning.spec import HOLDOUT_FIRST_DRAW, BenchmarkSpec, StudySpec
from tuning.storages import (
    baseline_trial,
    benchmark_record,
    open_storage,
    trial_params,
    write_benchmark_record,
)

HeldOut = Callable[[StudySpec, dict[str, Params], int], pd.DataFrame]
"""The held-out test of named parameter sets on a number of draws, in one pass: one row per (set,
draw), `set` one of the names or "paper-final", the objectives' per-draw means and the deaths
(reports' `held_out`)."""


def run_benchmark(bench: BenchmarkSpec, storage_url: str | None, *, held_out: HeldOut,
                  log: Callable[[str], None] = lambda _: None) -> list[dict[str, Any]]:
    """Run (or resume) every study to every checkpoint; the stored checkpoint records."""
    storage = open_storage(storage_url)
    studies = bench.studies()
    warm_up()  # load the kernel here once: the forked searches and race runners inherit it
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
        _holdout_phase(bench, storage, todo, races, checkpoint, held_out, log)
    return records(bench, storage)


def records(bench: BenchmarkSpec, storage: optuna.storages.BaseStorage) -> list[dict[str, Any]]:
    """Every stored checkpoint record of the benchmark's studies."""
    out = []
    for _, _, spec in bench.studies():
        attrs = _attrs(storage, spec)
        found = [benchmark_record(attrs, c) for c in bench.checkpoints]
        out += [{**record, "study": spec.name} for record in found if record is not None]
    return out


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
    forked_map(_search, [(spec, url, checkpoint) for spec in specs], cores=usable_cores(),
               done=lambda name: log(f"  {name}: {checkpoint} trials"))
    log(f"  searches to {checkpoint} trials: {time.perf_counter() - start:.1f} s")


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
                   checkpoint: int, held_out: HeldOut, log: Callable[[str], None]) -> None:
    """Every new pick and paper-final on the held-out draws, in one pass (each distinct set run
    once: seeds often share a pick, a baseline or the reference); the checkpoint records stored."""
    start = time.perf_counter()
    problem = bench.problem
    draws = range(HOLDOUT_FIRST_DRAW, HOLDOUT_FIRST_DRAW + bench.holdout_draws)
    picked: dict[str, tuple[optuna.Study, list[optuna.trial.FrozenTrial], int]] = {}
    labels: dict[Params, str] = {}  # each distinct pick's name in the held-out run
    for _, _, spec in todo:
        study = _study(storage, spec)
        trials = study.get_trials(deepcopy=False)
        race = races[spec.name]
        number = race["pick"]["trial"] if race["pick"] else _reference(study, spec)
        picked[spec.name] = study, trials, number
        labels.setdefault(trial_params(trials[number]), f"set {len(labels)}")
    per_draw = held_out(problem, {name: params for params, name in labels.items()},
                        bench.holdout_draws).set_index("set")
    metrics = [o.metric for o in problem.objectives]

    def values(name: str) -> dict[str, list[float]]:
        return {column: [float(v) for v in np.asarray(per_draw.loc[name, column])]
                for column in (*metrics, "deaths")}

    for sampler, seed, spec in todo:
        study, trials, number = picked[spec.name]
        record = {"sampler": sampler, "seed": seed, "checkpoint": checkpoint,
                  "complete": sum(t.state == optuna.trial.TrialState.COMPLETE for t in trials),
                  "trial": number, **races[spec.name],
                  "search": dict(zip(metrics, trials[number].values, strict=True)),
                  "held_out": {"chosen": values(labels[trial_params(trials[number])]),
                               "paper-final": values("paper-final")},
                  "runs_per_draw": len(problem.suite.envs), "draws": [draws[0], draws[-1]]}
        write_benchmark_record(study, checkpoint, record)
    log(f"  held-out tests at {checkpoint}: {len(todo)} picks ({len(labels)} distinct sets) on "
        f"{bench.holdout_draws} draws, {time.perf_counter() - start:.1f} s")


def _reference(study: optuna.Study, spec: StudySpec) -> int:
    """The trial of the race's reference baseline (what stands when nothing can be confirmed)."""
    reference = baseline_trial(study, spec.confirm.reference or "")
    if reference is not None:
        return reference.number
    raise RuntimeError(f"study `{study.study_name}` has no trial of its reference baseline")
