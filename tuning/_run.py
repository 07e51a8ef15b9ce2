"""Running a study: create it once, then K worker processes on the same storage until N trials."""

from __future__ import annotations

import contextlib
import ctypes
import dataclasses
import multiprocessing
import os
import signal
import sys
import threading
import time
import warnings
from collections.abc import Callable, Iterator
from typing import Any

import numpy as np
import optuna
from optuna.study import MaxTrialsCallback
from optuna.trial import FrozenTrial, TrialState

from agent import Params
from agent._environment import prepare_environments
from agent._kernel import warm_up
from tuning._oat import oat_sampler, start_values
from tuning._objective import ATTR_BASELINE, ATTR_FAIL, ATTR_WALL, make_objective
from tuning._provenance import provenance
from tuning._spec import ConfigError, SamplerSpec, StudySpec, parse_study
from tuning._storage import (SESSION_PREFIX, SESSION_WORKERS, open_storage, reap_dead_trials,
                             worker_id)

ATTR_FINGERPRINT = "fingerprint"
ATTR_SPEC = "spec"
ATTR_PROVENANCE = "provenance"
ATTR_BASELINES_ENQUEUED = "baselines_enqueued"
MAX_FAILURES = 25  # consecutive failed trials in one worker before it gives up

# Optuna logs each failed trial with a traceback at WARNING; gw-tune prints one line per failure
# instead (`--debug` turns Optuna's own logging back on).
optuna.logging.set_verbosity(optuna.logging.ERROR)
warnings.filterwarnings("ignore", category=optuna.exceptions.ExperimentalWarning)


class StudyMismatch(ConfigError):
    """The stored study was made from a different suite, search space or objectives."""


@dataclasses.dataclass
class RunSummary:
    study: optuna.Study
    complete: int
    failed: int
    new_complete: int
    elapsed: float
    objective_time: float
    """Sum of the objective's wall time over the trials completed in this run (all workers)."""


def build_sampler(spec: SamplerSpec, seed: int,
                  study: StudySpec | None = None) -> optuna.samplers.BaseSampler:
    """TPE (multivariate by default), NSGA-II, GP, random or OAT (the paper's procedure, which
    needs the `study`'s search space), seeded `seed`."""
    options = dict(spec.options)
    if spec.name == "oat":
        if study is None:
            raise ConfigError("`sampler.name`: oat needs the study's search space")
        return oat_sampler(study)  # seeded by the study, so a resumed study draws the same
    try:
        if spec.name == "tpe":
            return optuna.samplers.TPESampler(**{"multivariate": True, **options}, seed=seed)
        if spec.name == "nsga2":
            return optuna.samplers.NSGAIISampler(**options, seed=seed)
        if spec.name == "random":
            return optuna.samplers.RandomSampler(**options, seed=seed)
        _require_torch()
        return optuna.samplers.GPSampler(**options, seed=seed)
    except TypeError as exc:
        raise ConfigError(f"`sampler.options`: {exc}") from None


def _require_torch() -> None:
    try:
        import torch  # noqa: F401
    except ImportError:
        raise ConfigError("`sampler.name`: gp needs PyTorch, which is not installed "
                          "(pip install torch; or choose tpe or nsga2)") from None


def session_seeds(spec: StudySpec, existing: int, workers: int, session: int = 0) -> list[int]:
    """One sampler seed per worker, from the study seed, the trials so far, this session's place
    among the storage's sessions (`session_rank`) and the worker's index.

    A resumed study thus never replays the random start-up suggestions of its first session, and
    two sessions started at the same moment (two hosts) draw different seeds.
    """
    return [int(np.random.SeedSequence([spec.sampler.seed, i, existing, session])
                .generate_state(1)[0]) for i in range(workers)]


def session_rank(attrs: dict[str, Any], key: str) -> int:
    """A number no other session sees for itself: (sessions visible, place of `key` among them).

    Read after this session's record is written: of two sessions racing, the later reader sees
    more sessions, or both see both and their keys differ.
    """
    keys = sorted(k for k in attrs if k.startswith(SESSION_PREFIX))
    return len(keys) * 1_000_003 + keys.index(key)


def prepare_study(spec: StudySpec, storage: optuna.storages.BaseStorage) -> optuna.Study:
    """Create the study with its attrs and baselines once, or load it and check its fingerprint.

    A study that exists without a fingerprint and without trials is one whose creator stopped (or
    is still busy, on another host) between creating it and describing it: finish the set-up.
    """
    directions = [o.direction for o in spec.objectives]
    try:
        study = optuna.create_study(study_name=spec.name, storage=storage, directions=directions)
    except optuna.exceptions.DuplicatedStudyError:
        study = optuna.load_study(study_name=spec.name, storage=storage)
        if ATTR_FINGERPRINT not in study.user_attrs:
            time.sleep(1.0)  # another host may be setting it up right now
    if ATTR_FINGERPRINT not in study.user_attrs and not study.get_trials(deepcopy=False):
        _describe(study, spec)
    check_fingerprint(spec, study)
    if [d.name.lower() for d in study.directions] != directions:
        raise StudyMismatch(f"{spec.path}: study `{spec.name}` has directions "
                            f"{[d.name.lower() for d in study.directions]}, the file {directions}")
    if not study.user_attrs.get(ATTR_BASELINES_ENQUEUED):
        for name in spec.baselines:
            params = Params.preset(name) if name in Params.PRESETS else Params.from_yaml(name)
            study.enqueue_trial(spec.optuna_values(params), user_attrs={ATTR_BASELINE: name},
                                skip_if_exists=True)
        study.set_user_attr(ATTR_BASELINES_ENQUEUED, True)
    return study


def _describe(study: optuna.Study, spec: StudySpec) -> None:
    study.set_user_attr(ATTR_SPEC, {**spec.meaning(), "definition": spec.to_dict(), "file": spec.path})
    study.set_user_attr(ATTR_PROVENANCE, provenance())
    study.set_metric_names([o.metric for o in spec.objectives])
    study.set_user_attr(ATTR_FINGERPRINT, spec.fingerprint)  # last: it marks the set-up complete


def stored_spec(study: optuna.Study) -> StudySpec:
    """The study's own definition, as stored when it was created (the YAML file may have moved on)."""
    stored = study.user_attrs.get(ATTR_SPEC)
    if not stored or "definition" not in stored:
        raise ConfigError(f"study `{study.study_name}` was not made by gw-tune (no stored definition)")
    definition = dict(stored["definition"])
    definition["baselines"] = [b for b in definition.get("baselines", []) if b in Params.PRESETS]
    return parse_study(definition, source=f"study `{study.study_name}` (stored definition)")


def check_fingerprint(spec: StudySpec, study: optuna.Study) -> None:
    stored = study.user_attrs.get(ATTR_FINGERPRINT)
    if stored == spec.fingerprint:
        return
    old = study.user_attrs.get(ATTR_SPEC, {})
    changed = [k for k in ("suite", "fixed", "search", "objectives", "constraints")
               if old.get(k) != spec.meaning()[k]]
    raise StudyMismatch(
        f"{spec.path}: study `{spec.name}` in this storage was made from a different study file "
        f"(fingerprint {stored} != {spec.fingerprint}; changed: {', '.join(changed) or '?'}); "
        f"resuming would mix incomparable trials: give the study a new `name` or use another --storage")


def count(study: optuna.Study, state: TrialState) -> int:
    return len(study.get_trials(deepcopy=False, states=(state,)))


def run_study(spec: StudySpec, *, storage_url: str | None, trials: int, workers: int = 1,
              log: Callable[[str], None] = lambda _: None,
              progress: Callable[[optuna.Study, float, int], None] | None = None) -> RunSummary:
    """Run `spec` until the study holds `trials` COMPLETE trials (across restarts and workers)."""
    check_workers(workers)
    storage = open_storage(storage_url)
    study = prepare_study(spec, storage)
    reaped = reap_dead_trials(study)
    if reaped:
        log(f"trials {', '.join(map(str, reaped))} were left RUNNING by a dead worker: "
            f"marked FAIL and enqueued again")
    if not spec.search:
        trials = min(trials, 1)  # no search space: every trial would be the same
    if spec.sampler.name == "oat":
        for note in start_values(spec)[1]:
            log(note)
    start = time.perf_counter()
    done_before = {t.number for t in study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,))}
    before = len(done_before)
    if before >= trials:
        log(f"study `{spec.name}` already has {before} complete trials (>= {trials}): nothing to do")
        return RunSummary(study, before, count(study, TrialState.FAIL), 0, 0.0, 0.0)
    existing = len(study.get_trials(deepcopy=False))
    session_key = f"{SESSION_PREFIX}{time.strftime('%Y%m%dT%H%M%S')}:{worker_id()}"
    # One shape from the first write: the workers and seeds are lists, filled in as they exist.
    session = provenance(trials=trials, worker_count=workers, worker_seeds=[],
                         **{SESSION_WORKERS: [worker_id()]})
    study.set_user_attr(session_key, session)
    seeds = session_seeds(spec, existing, workers, session_rank(study.user_attrs, session_key))
    session["worker_seeds"] = seeds
    study.set_user_attr(session_key, session)

    def record_workers(ids: list[str]) -> None:  # lets the reaper judge trials of dead workers
        study.set_user_attr(session_key, {**session, SESSION_WORKERS: [worker_id(), *ids]})

    _warm_environments(spec, log)
    stop = multiprocessing.get_context("fork").Event()
    with _graceful_interrupt(stop, log):
        if workers == 1:
            _optimize(spec, study, trials, seeds[0], log, stop, progress, start, before)
        else:
            _run_workers(spec, storage_url, study, trials, seeds, log, stop, record_workers,
                         progress, start, before)
    reap_dead_trials(study)
    if stop.is_set():
        raise KeyboardInterrupt  # the running trials finished and are stored; nothing is RUNNING
    return _summary(study, done_before, start)


STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)
"""Ctrl-C, and what `kill`, `timeout` and systemd send: both stop the study the same way."""


@contextlib.contextmanager
def _graceful_interrupt(stop: Any, log: Callable[[str], None]) -> Iterator[None]:
    """First Ctrl-C or SIGTERM: set `stop`, so every worker finishes its trial and stops; a second
    one interrupts at once (what is left RUNNING is failed on the way out)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def second(_signum, _frame) -> None:
        raise KeyboardInterrupt

    def first(signum, _frame) -> None:
        stop.set()
        log(f"interrupted ({signal.Signals(signum).name}): finishing the running trials "
            f"(Ctrl-C again to stop at once)")
        for sig in STOP_SIGNALS:
            signal.signal(sig, second)

    previous = {sig: signal.signal(sig, first) for sig in STOP_SIGNALS}
    try:
        yield
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)


def _warm_environments(spec: StudySpec, log: Callable[[str], None]) -> None:
    """Build every environment once here, so forked workers share them (copy-on-write)."""
    t0 = time.perf_counter()
    prepare_environments(spec.suite.envs, seed=spec.suite.seed, draws=range(spec.suite.draws))
    warm_up()
    log(f"built {spec.suite.draws * len(spec.suite.envs)} environments in "
        f"{time.perf_counter() - t0:.1f} s")


class _Failures:
    """One log line per failed trial; stop after `limit` failures in a row (a broken objective)."""

    def __init__(self, limit: int, log: Callable[[str], None]) -> None:
        self.limit, self.log, self.streak = limit, log, 0

    def __call__(self, study: optuna.Study, trial: FrozenTrial) -> None:
        if trial.state != TrialState.FAIL:
            self.streak = 0
            return
        self.streak += 1
        self.log(f"trial {trial.number} failed: {trial.user_attrs.get(ATTR_FAIL, 'unknown reason')}")
        if self.streak >= self.limit:
            self.log(f"{self.limit} trials failed in a row: this worker stops")
            study.stop()


def _optimize(spec: StudySpec, study: optuna.Study, trials: int, seed: int,
              log: Callable[[str], None], stop: Any, progress: Callable[..., None] | None = None,
              start: float = 0.0, before: int = 0) -> None:
    study.sampler = build_sampler(spec.sampler, seed, spec)
    callbacks: list[Any] = [MaxTrialsCallback(trials, states=(TrialState.COMPLETE,)),
                            _Failures(MAX_FAILURES, log),
                            lambda s, _t: s.stop() if stop.is_set() else None]
    if progress is not None:
        callbacks.append(lambda s, _t: progress(s, start, before))
    while count(study, TrialState.COMPLETE) < trials and not stop.is_set():
        try:
            study.optimize(make_objective(spec, worker_id()), catch=(Exception,), callbacks=callbacks)
            return
        except ValueError as exc:  # Optuna's tell, when another process failed the trial meanwhile
            if not str(exc).startswith("Cannot tell a"):
                raise
            log(f"a trial of this worker was judged dead by another process and failed ({exc}); "
                f"its retry is queued, this worker continues")
        except AssertionError as exc:  # Optuna's optimize masks a failed tell (a full disk) this way
            if isinstance(exc.__context__, OSError):
                raise exc.__context__ from None
            raise


def _worker_main(spec: StudySpec, storage_url: str | None, trials: int, seed: int,
                 log: Callable[[str], None], stop: Any, parent: int) -> None:
    """Entry point of a forked worker: its own storage connection and sampler.

    It dies with its parent (SIGKILL from the kernel, whatever killed the parent); Ctrl-C and
    SIGTERM reach the whole process group, and the parent alone handles them (through `stop`).
    """
    for sig in STOP_SIGNALS:
        signal.signal(sig, signal.SIG_IGN)
    die_with_parent(parent)
    try:
        storage = open_storage(storage_url)
        study = optuna.load_study(study_name=spec.name, storage=storage)
        _optimize(spec, study, trials, seed, log, stop)
    except Exception as exc:  # noqa: BLE001 — one line, not a multiprocessing traceback
        log(f"{multiprocessing.current_process().name} stopped: {type(exc).__name__}: "
            f"{' '.join(str(exc).split())}")
        sys.exit(1)


def die_with_parent(parent: int) -> None:
    """PR_SET_PDEATHSIG: the kernel SIGKILLs this process when its parent ends (Linux)."""
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(_PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0)
    except (OSError, AttributeError):
        return
    if os.getppid() != parent:  # the parent died before the request took effect
        os._exit(1)


_PR_SET_PDEATHSIG = 1
MAX_WORKERS_PER_CORE = 4


def check_workers(workers: int) -> None:
    """More worker processes than a few per core only add memory and contention."""
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1
    cap = MAX_WORKERS_PER_CORE * cores
    if not 1 <= workers <= cap:
        raise ConfigError(f"--workers {workers}: must be between 1 and {cap} on this machine "
                          f"({MAX_WORKERS_PER_CORE} per core, {cores} cores); for more, add hosts "
                          f"on a shared PostgreSQL storage")


def _run_workers(spec: StudySpec, storage_url: str | None, study: optuna.Study, trials: int,
                 seeds: list[int], log: Callable[[str], None], stop: Any,
                 record_workers: Callable[[list[str]], None],
                 progress: Callable[..., None] | None, start: float, before: int) -> None:
    """K processes (fork: they inherit the built environments and the compiled kernel)."""
    ctx = multiprocessing.get_context("fork")
    procs = [ctx.Process(target=_worker_main,
                         args=(spec, storage_url, trials, seed, log, stop, os.getpid()),
                         name=f"gw-tune-worker-{i}", daemon=False) for i, seed in enumerate(seeds)]
    started: list[Any] = []
    try:
        for p in procs:
            try:
                p.start()
            except OSError as exc:
                raise RuntimeError(f"cannot start worker {len(started) + 1} of {len(procs)} "
                                   f"({exc.strerror or exc}); the started ones were stopped") from None
            started.append(p)
        record_workers([worker_id(p.pid) for p in started])
        while any(p.is_alive() for p in started):
            for p in started:
                p.join(timeout=0.5)
            if any(p.exitcode not in (None, 0) for p in started):
                reap_dead_trials(study)
            if progress is not None:
                progress(study, start, before)
    finally:  # normally every worker has stopped by itself; after a second Ctrl-C, not
        for p in started:
            if p.is_alive():
                p.kill()  # the workers ignore SIGTERM: the parent decides when they stop
            p.join()
        reap_dead_trials(study)  # a worker stopped mid-trial leaves nothing RUNNING


def _summary(study: optuna.Study, done_before: set[int], start: float) -> RunSummary:
    done = study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,))
    new = [t for t in done if t.number not in done_before]
    return RunSummary(study=study, complete=len(done), failed=count(study, TrialState.FAIL),
                      new_complete=len(new), elapsed=time.perf_counter() - start,
                      objective_time=sum(float(t.user_attrs.get(ATTR_WALL, 0.0)) for t in new))


def last_failure(study: optuna.Study) -> str | None:
    failed = study.get_trials(deepcopy=False, states=(TrialState.FAIL,))
    return failed[-1].user_attrs.get(ATTR_FAIL) if failed else None
