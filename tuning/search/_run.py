"""Running a study: create it once, then K worker processes on the same storage until N trials."""

from __future__ import annotations

import contextlib
import dataclasses
import gc
import multiprocessing
import signal
import statistics
import threading
import time
from collections.abc import Callable, Iterator
from typing import Any

import numpy as np
import optuna
from optuna.study import StudyDirection
from optuna.trial import FrozenTrial, TrialState

from agent import Params, kernel_ready, prepare_environments, usable_cores, warm_up
from tuning._hold import hold
from tuning.samplers import build_sampler, require_torch, start_values
from tuning.search._processes import STOP_SIGNALS, signals_held
from tuning.search._provenance import provenance
from tuning.search._search import STOP_WAIT_VAR, search, silence_floor, stop_wait
from tuning.spec import ConfigError, StudySpec
from tuning.storages import (
    describe,
    open_storage,
    reap_dead_trials,
    schema,
    trial_store,
    worker_id,
)


class StudyMismatch(ConfigError):
    """The stored study was made from a different suite, search space or objectives."""


@dataclasses.dataclass
class RunSummary:
    study: optuna.Study
    complete: int
    failed: int
    """FAIL trials other than surplus ones."""
    new_complete: int
    elapsed: float
    objective_time: float
    """Sum of the objective's wall time over the trials completed in this run (all workers)."""
    target: int = 0
    """The COMPLETE trials the run aimed at (`trial_target`)."""
    surplus: int = 0
    """Trials that ran fine but finished after other hosts had completed the count (stored
    FAIL with the reason `surplus`)."""
    overheads: list[float] = dataclasses.field(default_factory=list)
    """Per trial this run stored, seconds of sampler and storage work (`_search.Search`)."""
    samplings: list[float] = dataclasses.field(default_factory=list)
    """Per trial this run stored, the sampler's part of `overheads`."""

    @property
    def last_failure(self) -> str | None:
        """The reason the study's last failed trial gives (None without one)."""
        return last_failure(self.study)


def trial_target(spec: StudySpec, trials: int) -> int:
    """The COMPLETE trials a run asked for `trials` aims at: a study that searches nothing needs
    one (every trial would be the same)."""
    return trials if spec.search else min(trials, 1)


def check_run(spec: StudySpec, trials: int, workers: int) -> None:
    """Everything `run_study` can refuse before it touches a storage."""
    if trials < 1 or workers < 1:
        raise ConfigError(f"--trials and --workers must be >= 1, got {trials} and {workers}")
    check_workers(workers)
    stop_wait(), silence_floor()  # read again where they are used; wrong ones refused here
    if spec.sampler.name == "gp":  # its options were checked with the file; it needs PyTorch
        require_torch(f"{spec.path}: ")


def session_seed(spec: StudySpec, existing: int, session: int = 0) -> int:
    """The session's sampler seed, from the study seed, the trials so far and this session's
    place among the storage's sessions (`session_rank`).

    A resumed study thus never replays the random start-up suggestions of its first session, and
    two sessions started at the same moment (two hosts) draw different seeds.
    """
    return int(np.random.SeedSequence([spec.sampler.seed, 0, existing, session])
               .generate_state(1)[0])


def session_rank(attrs: dict[str, Any], key: str) -> int:
    """A number no other session sees for itself: (sessions visible, place of `key` among them).

    Read after this session's record is written: of two sessions racing, the later reader sees
    more sessions, or both see both and their keys differ.
    """
    keys = schema.session_keys(attrs)
    return len(keys) * 1_000_003 + keys.index(key)


def prepare_study(spec: StudySpec, storage: optuna.storages.BaseStorage) -> optuna.Study:
    """Create the study with its attrs and baselines once, or load it and check its fingerprint.

    A study that exists without a fingerprint and without trials is one whose creator stopped (or
    is still busy, on another host) between creating it and describing it: finish the set-up.
    """
    directions = [o.direction for o in spec.objectives]
    try:
        study = optuna.create_study(study_name=spec.name, storage=storage,
                                    directions=[StudyDirection[d.upper()] for d in directions])
    except optuna.exceptions.DuplicatedStudyError:
        study = optuna.load_study(study_name=spec.name, storage=storage)
        if schema.stored_fingerprint(study.user_attrs) is None:
            time.sleep(1.0)  # another host may be setting it up right now
    if schema.stored_fingerprint(study.user_attrs) is None and not study.get_trials(deepcopy=False):
        schema.describe_study(study, spec, provenance())
    check_fingerprint(spec, study)
    if [d.name.lower() for d in study.directions] != directions:
        raise StudyMismatch(f"{spec.path}: study `{spec.name}` has directions "
                            f"{[d.name.lower() for d in study.directions]}, the file {directions}")
    if not schema.baselines_enqueued(study.user_attrs):
        for name in spec.baselines:
            params = Params.load(name)
            study.enqueue_trial(spec.optuna_values(params), user_attrs=schema.baseline_attrs(name),
                                skip_if_exists=True)
        schema.mark_baselines_enqueued(study)
    return study


def check_fingerprint(spec: StudySpec, study: optuna.Study) -> None:
    stored = schema.stored_fingerprint(study.user_attrs)
    if stored == spec.fingerprint:
        return
    old = schema.stored_meaning(study.user_attrs)
    changed = [k for k in ("suite", "fixed", "search", "objectives", "constraints")
               if old.get(k) != spec.meaning()[k]]
    raise StudyMismatch(
        f"{spec.path}: study `{spec.name}` in this storage was made from a different study file "
        f"(fingerprint {stored} != {spec.fingerprint}; changed: {', '.join(changed) or '?'}); "
        f"resuming would mix incomparable trials: give the study a new `name` or use another "
        f"--storage")


def run_study(spec: StudySpec, *, storage_url: str | None, trials: int, workers: int = 1,
              log: Callable[[str], None] = lambda _: None,
              progress: Callable[[optuna.Study, float, int], None] | None = None,
              on_trial: Callable[[FrozenTrial], None] | None = None) -> RunSummary:
    """Run `spec` until the study holds `trials` COMPLETE trials (across restarts and workers);
    `trial_target` says how many a study that searches nothing needs. `on_trial` is told of each
    trial this run stores, as stored (experiment tracking)."""
    check_run(spec, trials, workers)
    where = describe(storage_url)
    storage = open_storage(storage_url)
    log(f"study `{spec.name}` ({spec.path}, fingerprint {spec.fingerprint}) in {where}")
    target = trial_target(spec, trials)
    if target < trials:
        log(f"study `{spec.name}` searches nothing: one trial is all it needs")
    trials = target
    study = prepare_study(spec, storage)
    reaped = reap_dead_trials(study)
    if reaped:
        log(f"trials {', '.join(map(str, reaped))} were left RUNNING by a dead worker: "
            f"marked FAIL and enqueued again")
    if spec.sampler.name == "oat":
        for note in start_values(spec)[1]:
            log(note)
    start = time.perf_counter()
    done_before = {t.number
                   for t in study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,))}
    before = len(done_before)
    if before >= trials:
        log(f"study `{spec.name}` already has {before} complete trials (>= {trials}): "
            f"nothing to do")
        return _summary(study, done_before, set(), time.perf_counter(), trials)
    existing = len(study.get_trials(deepcopy=False))
    session_key = schema.new_session_key(worker_id())
    # One shape from the first write: the workers and seeds are lists, filled in as they exist.
    session = provenance(trials=trials, worker_count=workers, worker_seeds=[],
                         **{schema.SESSION_WORKERS: [worker_id()]})
    mine = {worker_id()}  # the processes whose trials this session stores

    def record_evaluators(ids: list[str]) -> None:
        mine.update(ids)
        if ids:
            schema.write_session(study, session_key,
                                 {**session, schema.SESSION_WORKERS: [worker_id(), *ids]})

    stop = multiprocessing.get_context("fork").Event()
    overheads: list[float] = []
    samplings: list[float] = []
    overhead_cpu = 0.0
    killed: list[str] = []
    try:  # from its first record on, the session ends however this process stops, short of SIGKILL
        schema.write_session(study, session_key, session)
        seed = session_seed(spec, existing, session_rank(study.user_attrs, session_key))
        session["worker_seeds"] = [seed]  # one sampler per session, in this process
        schema.write_session(study, session_key, session)
        _warm_environments(spec, log)
        # What exists now (numba, the environments) outlives the search: keep it out of the
        # cyclic collector's full passes (~0.15 s each) and its pages unwritten in the forked
        # evaluators (Python's advice for fork without exec).
        gc.freeze()
        with _graceful_interrupt(stop, log):
            searched = search(
                spec, trial_store(study, storage), build_sampler(spec.sampler, seed, spec),
                target=trials,
                workers=workers, stop=stop, log=log, session=session_key,
                on_evaluators=record_evaluators,
                progress=(lambda: progress(study, start, before)) if progress else lambda: None,
                on_trial=on_trial or (lambda _: None))
            overheads, samplings = searched.overheads, searched.samplings
            overhead_cpu, killed = searched.overhead_cpu, searched.killed
    finally:  # other sessions stop counting on this one's trials (see `_search.Search.margin`)
        gc.unfreeze()
        with contextlib.suppress(Exception):
            n = max(len(overheads), 1)
            schema.end_session(study, session_key, session,
                               overhead_ms_per_trial=1000 * sum(overheads) / n,
                               sampler_ms_per_trial=1000 * sum(samplings) / n,
                               overhead_cpu_ms_per_trial=1000 * overhead_cpu / n,
                               overhead_ms_last_100=1000 * statistics.fmean(
                                   overheads[-100:] or [0.0]))
    if stop.is_set():  # the running trials finished and are stored (or failed: `killed`)
        raise KeyboardInterrupt("; ".join(killed))
    return dataclasses.replace(_summary(study, done_before, mine, start, trials),
                               overheads=overheads, samplings=samplings)


@contextlib.contextmanager
def _graceful_interrupt(stop: Any, log: Callable[[str], None]) -> Iterator[None]:
    """First Ctrl-C or SIGTERM: set `stop`, so every worker finishes its trial and stops; a second
    one interrupts at once (what is left RUNNING is failed on the way out)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def second(_signum: int, _frame: object) -> None:
        raise KeyboardInterrupt

    def first(signum: int, _frame: object) -> None:
        stop.set()
        log(f"interrupted ({signal.Signals(signum).name}): finishing the running trials "
            f"(an evaluator silent for {STOP_WAIT_VAR} = {stop_wait():.0f} s is killed; Ctrl-C "
            f"again to stop at once)")
        for sig in STOP_SIGNALS:
            signal.signal(sig, second)

    previous = {sig: signal.signal(sig, first) for sig in STOP_SIGNALS}
    try:
        yield
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)


def _warm_environments(spec: StudySpec, log: Callable[[str], None]) -> None:
    """Build every environment once here, so forked evaluators share them (copy-on-write), and
    load the compiled kernel; on a fresh install numba compiles it meanwhile in a process of its
    own (into its on-disk cache, which this process then loads), alongside the building."""
    hold("build")  # test-only
    t0 = time.perf_counter()
    compiling = _compile_aside()
    prepare_environments(spec.suite.envs, seed=spec.suite.seed, draws=range(spec.suite.draws))
    if compiling is not None:
        compiling.join()
    warm_up()
    log(f"{spec.suite.draws * len(spec.suite.envs)} environments ready in "
        f"{time.perf_counter() - t0:.1f} s (built, or read from the environment cache)")


def _compile_aside() -> Any:
    """A forked process that compiles or loads the kernel (None if this process has it)."""
    if kernel_ready() or usable_cores() < 2:
        return None
    process = multiprocessing.get_context("fork").Process(target=warm_up, daemon=True,
                                                          name="gw-tune-compile")
    with signals_held():
        process.start()
    return process


MAX_WORKERS_PER_CORE = 4


def resolve_workers(workers: int | str) -> int:
    """`--workers`: a count, or "auto" for every usable core."""
    if workers == "auto":
        return usable_cores()
    if isinstance(workers, str):
        if not workers.isdigit():
            raise ConfigError(f"--workers {workers!r}: give a count or `auto`")
        workers = int(workers)
    return workers


def check_workers(workers: int) -> None:
    """More worker processes than a few per core only add memory and contention."""
    cores = usable_cores()
    cap = MAX_WORKERS_PER_CORE * cores
    if not 1 <= workers <= cap:
        raise ConfigError(f"--workers {workers}: must be between 1 and {cap} on this machine "
                          f"({MAX_WORKERS_PER_CORE} per core, {cores} cores); for more, add hosts "
                          f"on a shared PostgreSQL storage")


def _summary(study: optuna.Study, done_before: set[int], mine: set[str], start: float,
             target: int) -> RunSummary:
    """The study's counts, and the trials this session completed (`mine`: its processes; other
    hosts complete trials at the same time)."""
    done = study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,))
    new = [t for t in done if t.number not in done_before and schema.worker_of(t) in mine]
    failed = study.get_trials(deepcopy=False, states=(TrialState.FAIL,))
    surplus = sum(map(schema.is_surplus, failed))
    return RunSummary(study=study, complete=len(done), failed=len(failed) - surplus,
                      surplus=surplus,
                      new_complete=len(new), elapsed=time.perf_counter() - start,
                      objective_time=sum(schema.wall_time(t) or 0.0 for t in new), target=target)


def last_failure(study: optuna.Study) -> str | None:
    failed = [t for t in study.get_trials(deepcopy=False, states=(TrialState.FAIL,))
              if not schema.is_surplus(t)]
    return schema.fail_reason(failed[-1]) if failed else None
