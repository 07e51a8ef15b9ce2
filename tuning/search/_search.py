"""The search loop: one sampler in this process, the suite evaluated by forked evaluators.

The sampler works on an in-memory *shadow* of the stored study: the stored trials it has seen,
plus the trials this process has in flight. A finished trial goes to the storage in one write
(`create_new_trial` with the whole trial as its template: parameters, values, constraint and
user attrs in one journal record or one database transaction), where asking and telling through
the storage would cost a write per parameter and per attribute (on PostgreSQL about 70 ms a
trial against 33 ms, measured with a free sampler).

Trials are asked and told in a fixed order, whatever the evaluators' timing: trial n is asked
once trial n − depth has been told (depth = 2 × evaluators: each has one trial queued behind the
one it runs, so it rarely waits for the sampler or for a slower evaluator's trial to be told
first; measured 1–2 s faster on the main study than evaluators + 1), so the same seed and
evaluator count give the same trials. Trials in flight are not in
the storage: a killed run loses them and nothing else, and leaves nothing RUNNING behind. The
exception is an enqueued trial (a baseline, a dead worker's retry): it is claimed in the storage
as Optuna's ask claims it, so no other process runs it twice.
"""

from __future__ import annotations

import collections
import contextlib
import copy
import dataclasses
import math
import multiprocessing
import os
import signal
import statistics
import time
from collections.abc import Callable
from multiprocessing.connection import Connection, wait
from typing import Any

import optuna
from optuna.trial import FrozenTrial, TrialState

from tuning._hold import hold
from tuning.search._objective import aim_values, constraint_value, evaluate, suggest
from tuning.search._processes import STOP_SIGNALS, die_with_parent, signals_held
from tuning.spec import ConfigError, StudySpec
from tuning.storages import (
    MAX_RETRIES,
    TrialStore,
    schema,
    set_trial_id,
    trial_id,
    warn,
    worker_id,
)

SYNC_INTERVAL = 1.0
"""Seconds between reads of the storage for other processes' trials (and enqueued ones)."""
FINISHED = (TrialState.COMPLETE, TrialState.FAIL, TrialState.PRUNED)
MAX_FAILURES = 25  # consecutive failed trials before the search gives up
EVALUATOR_NICENESS = 10
"""Added to the evaluators' nice value: the parent, which feeds them all, gets a core the moment
it has work (it queues trials ahead, so they do not starve for it)."""


@dataclasses.dataclass
class Outcome:
    """What an evaluator sends back for one parameter set."""

    runs: dict[str, Any] | None  # packed (`schema.pack_runs`)
    aggregates: dict[str, float] | None
    wall: float
    worker: str
    error: str | None = None
    ran: bool = True
    """False: never started, its evaluator killed first (`Evaluators.result` after a stop)."""


Store = Callable[[dict[str, Any]], dict[str, Any]]
"""Where an evaluator puts a trial's packed runs itself (a journal's run file): what the trial's
attr keeps instead."""


def evaluate_params(spec: StudySpec, values: dict[str, Any], store: Store | None = None) -> Outcome:
    """The study's suite for one point of its search space (never raises: errors are outcomes);
    with `store`, its runs' bytes are stored there (off the search loop: the sampler's process
    neither writes nor syncs them)."""
    start = time.perf_counter()
    try:
        params = spec.params_from(values)
        runs, agg = evaluate(spec, params)
        bad = [o.metric for o in spec.objectives if not math.isfinite(agg[o.metric])]
        if bad:
            raise ValueError(f"objective {', '.join(bad)} is not finite: "
                             f"{[agg[o.metric] for o in spec.objectives]}")
        columns = schema.pack_runs({str(k): v for k, v in runs.to_dict(orient="list").items()})
        if store is not None:
            columns = store(columns)
        return Outcome(columns, agg, time.perf_counter() - start, worker_id())
    except Exception as exc:  # noqa: BLE001 — the trial fails with its reason, the search goes on
        return Outcome(None, None, time.perf_counter() - start, worker_id(),
                       f"{type(exc).__name__}: {' '.join(str(exc).split())}")


# ----------------------------------------------------------------------------- evaluators

class EvaluatorDied(RuntimeError):
    """An evaluator process ended (killed, out of memory) with jobs of its own unanswered: the
    one line the run ends with names it, how it ended, and what that cost."""

    def __init__(self, pid: int | None, exitcode: int | None, lost: list[int]) -> None:
        super().__init__(f"evaluator process {pid} {_ending(exitcode)} with {len(lost)} "
                         f"trial(s) of its own unfinished; the trials in flight are not stored "
                         f"(claimed enqueued ones are queued again): run the same command to "
                         f"continue")
        self.pid, self.exitcode, self.lost = pid, exitcode, lost


def _ending(exitcode: int | None) -> str:
    """How a process ended, from its exit code (negative: the signal that killed it)."""
    if exitcode is None:
        return "closed its pipe"
    if exitcode < 0:
        try:
            name = signal.Signals(-exitcode).name
        except ValueError:
            name = f"signal {-exitcode}"
        oom = " (the out-of-memory killer sends it)" if -exitcode == signal.SIGKILL else ""
        return f"was killed by {name}{oom}"
    return f"exited with status {exitcode}"


SILENCE_FLOOR_VAR = "GW_TUNE_SILENCE_FLOOR"
"""Seconds (default 60): the least silence of an evaluator with work that is warned about."""
STOP_WAIT_VAR = "GW_TUNE_STOP_WAIT"
"""Seconds (default 60, within systemd's 90 s before its SIGKILL): after the first stop signal,
how long an evaluator may send nothing before it is killed as stuck."""
SILENCE_TRIALS = 10  # the warning's silence, in median trial times (the floor if longer)
_POLL = 1.0  # seconds between looks at the evaluators' silence while a result is waited for


def seconds_from_env(name: str, default: float) -> float:
    """A positive number of seconds from environment variable `name` (`default` if unset)."""
    text = os.environ.get(name, "").strip()
    if not text:
        return default
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not value > 0 or not math.isfinite(value):
        raise ConfigError(f"{name}={text!r}: must be a positive number of seconds")
    return value


def stop_wait() -> float:
    return seconds_from_env(STOP_WAIT_VAR, 60.0)


def silence_floor() -> float:
    return seconds_from_env(SILENCE_FLOOR_VAR, 60.0)


class Evaluators:
    """K forked processes running `evaluate_params`; they share the parent's built environments
    and compiled kernel copy-on-write, ignore Ctrl-C (the parent decides) and die with it.

    Results are waited for in the order the trials were asked, so one evaluator that stops
    answering (SIGSTOP, a hang) holds up every later trial: once one with work has sent nothing
    for `SILENCE_TRIALS` median trial times (and at least `GW_TUNE_SILENCE_FLOOR` seconds) a
    `warning:` line names it; once `stop` is set, one that sends nothing for `GW_TUNE_STOP_WAIT`
    seconds is killed, the trial it ran fails and those queued behind it never run."""

    def __init__(self, spec: StudySpec, count: int, store: Store | None = None,
                 stop: Any = None) -> None:
        ctx = multiprocessing.get_context("fork")
        self.procs: list[Any] = []
        self.conns: list[Connection] = []
        self.pending: list[list[int]] = []
        self.done: dict[int, Outcome] = {}
        self.stop = stop
        self.silence_floor = silence_floor()
        self.stop_wait = stop_wait()
        self.heard: list[float] = []
        """Per evaluator, when it last sent a result or was given work while it had none."""
        self.walls: collections.deque[float] = collections.deque(maxlen=100)
        self.warned: set[int] = set()
        self.stopped_at: float | None = None  # when this pool first saw `stop` set
        self.killed: dict[int, str] = {}
        """Evaluators killed as stuck after the stop: index → what the run's line says."""
        for i in range(count):
            mine, theirs = ctx.Pipe()
            proc = ctx.Process(target=_evaluator_main, args=(spec, theirs, os.getpid(), store),
                               name=f"gw-tune-evaluator-{i}", daemon=True)
            with signals_held():
                proc.start()
            theirs.close()
            self.procs.append(proc)
            self.conns.append(mine)
            self.pending.append([])
            self.heard.append(time.monotonic())

    def ids(self) -> list[str]:
        return [worker_id(p.pid) for p in self.procs]

    def submit(self, job: int, values: dict[str, Any]) -> None:
        """Give `job` to the evaluator with the fewest jobs waiting (ties: the first)."""
        live = [k for k in range(len(self.procs)) if k not in self.killed]
        i = min(live, key=lambda k: len(self.pending[k]))
        if not self.pending[i]:
            self.heard[i] = time.monotonic()
        self.pending[i].append(job)
        try:
            self.conns[i].send((job, values))
        except OSError:  # BrokenPipeError, ConnectionResetError: it is gone
            raise self._died(i) from None

    def result(self, job: int) -> Outcome:
        """Wait for `job`'s outcome (collecting any other that arrives meanwhile)."""
        while job not in self.done:
            live = [k for k in range(len(self.procs)) if k not in self.killed]
            ready = wait([*(self.conns[k] for k in live), *(self.procs[k].sentinel for k in live)],
                         timeout=_POLL)
            for i in live:
                conn, proc = self.conns[i], self.procs[i]
                if conn in ready:
                    try:
                        number, outcome = conn.recv()
                    except (EOFError, OSError):  # OSError: ConnectionResetError, mid-message
                        raise self._died(i) from None
                    self.pending[i].remove(number)
                    self.done[number] = outcome
                    self.heard[i] = time.monotonic()
                    self.warned.discard(i)
                    self.walls.append(outcome.wall)
                elif proc.sentinel in ready and not conn.poll():
                    raise self._died(i)
            self._watch()
        return self.done.pop(job)

    def _watch(self) -> None:
        """Warn of an evaluator long silent; after the stop, kill one silent too long."""
        now = time.monotonic()
        if self.stopped_at is None and self.stop is not None and self.stop.is_set():
            self.stopped_at = now
        for i, jobs in enumerate(self.pending):
            if not jobs or i in self.killed:
                continue
            silent = now - self.heard[i]
            if self.stopped_at is not None and now - max(self.heard[i], self.stopped_at) \
                    > self.stop_wait:
                self._abandon(i, silent)
            elif (i not in self.warned and self.walls and silent > self.silence_floor
                  and silent > self._silence_limit()):  # the floor first: the median is dearer
                self.warned.add(i)
                warn(f"evaluator process {self.procs[i].pid} has sent nothing for {silent:.0f} s "
                     f"(the median trial takes {statistics.median(self.walls):.1f} s): stopped "
                     f"or hung? Every later trial waits for it; Ctrl-C or SIGTERM ends the run, "
                     f"killing it after {self.stop_wait:.0f} s")

    def _silence_limit(self) -> float:
        return max(self.silence_floor, SILENCE_TRIALS * statistics.median(self.walls))

    def _abandon(self, i: int, silent: float) -> None:
        """Kill evaluator i, stuck after the stop: the trial it ran fails, the rest never ran."""
        proc = self.procs[i]
        proc.kill()  # a stopped process dies of SIGKILL too
        proc.join()
        self.conns[i].close()
        first, *rest = self.pending[i]
        why = (f"evaluator process {proc.pid} sent nothing for {self.stop_wait:.0f} s after the "
               f"stop (stopped or hung): killed")
        self.done[first] = Outcome(None, None, silent, worker_id(proc.pid), why)
        for job in rest:
            self.done[job] = Outcome(None, None, 0.0, worker_id(proc.pid), why, ran=False)
        self.pending[i] = []
        self.killed[i] = why

    def _died(self, i: int) -> EvaluatorDied:
        """Evaluator i is gone: how it ended (waited for briefly: its pipe may close first)."""
        proc = self.procs[i]
        proc.join(timeout=5.0)
        return EvaluatorDied(proc.pid, proc.exitcode, list(self.pending[i]))

    def close(self) -> None:
        for i, conn in enumerate(self.conns):  # a sentinel, not EOF: the others hold copies
            if i in self.killed:
                continue
            try:
                conn.send(None)
            except OSError:
                pass
            conn.close()
        for proc in self.procs:
            proc.join(timeout=1.0)
            if proc.is_alive():
                proc.kill()
                proc.join()


def _evaluator_main(spec: StudySpec, conn: Connection, parent: int,
                    store: Store | None = None) -> None:
    for sig in STOP_SIGNALS:
        signal.signal(sig, signal.SIG_IGN)
    die_with_parent(parent)
    os.nice(EVALUATOR_NICENESS)
    while True:
        try:
            message = conn.recv()
        except (EOFError, OSError):
            return
        if message is None:
            return
        job, values = message
        conn.send((job, evaluate_params(spec, values, store)))


class _InProcess:
    """The one-worker case: evaluate in this process, when the result is asked for."""

    def __init__(self, spec: StudySpec, store: Store | None = None) -> None:
        self.spec, self.store = spec, store
        self.jobs: dict[int, dict[str, Any]] = {}

    def ids(self) -> list[str]:
        return []

    @property
    def killed(self) -> dict[int, str]:
        return {}

    def submit(self, job: int, values: dict[str, Any]) -> None:
        self.jobs[job] = values

    def result(self, job: int) -> Outcome:
        return evaluate_params(self.spec, self.jobs.pop(job), self.store)

    def close(self) -> None:
        self.jobs.clear()


# ----------------------------------------------------------------------------- the shadow

@dataclasses.dataclass
class _Ticket:
    """A trial in flight: its shadow trial and, for an enqueued one, its stored trial id."""

    job: int
    trial: optuna.Trial
    values: dict[str, Any]
    claimed: int | None = None


class Search:
    """The stored study (through its `TrialStore`), its in-memory shadow and the sampler that
    works on the shadow."""

    def __init__(self, spec: StudySpec, store: TrialStore,
                 sampler: optuna.samplers.BaseSampler, session: str = "") -> None:
        self.spec, self.store, self.session = spec, store, session
        self.shadow_storage = optuna.storages.InMemoryStorage()
        self.shadow = optuna.create_study(storage=self.shadow_storage, sampler=sampler,
                                          directions=store.study.directions)
        self.shadow_id = self.shadow_storage.get_study_id_from_name(self.shadow.study_name)
        self.known: set[int] = set()
        """Stored trial ids the shadow holds (its own finished trials among them)."""
        self.complete = 0
        self.waiting = 0
        self.others_pace = 0
        """The most trials other processes completed between two reads (0: none seen)."""
        self.synced_at = -math.inf
        self.overhead = self.sampling = 0.0
        self.overheads: list[float] = []
        """Per trial told, the seconds this process spent outside the evaluations: sampling,
        reading and writing the storage, progress (the sampler + storage overhead)."""
        self.samplings: list[float] = []
        """Per trial told, the part of its overhead spent asking the sampler."""
        self.killed: list[str] = []
        """Why each evaluator killed as stuck after the stop was killed (`Evaluators`)."""
        self.overhead_cpu = 0.0
        """This process's CPU time in those overheads, all trials (the rest of their wall time
        it waited: for a core, for the storage's lock or its round trips)."""
        attrs = store.user_attrs()
        self.ended_before = {k for k in schema.session_keys(attrs) if k != session
                             and isinstance(attrs[k], dict) and attrs[k].get(schema.SESSION_ENDED)}
        """Other sessions that had ended when this one started: they store nothing more."""
        self.sync(force=True)

    def sync(self, *, force: bool = False) -> None:
        """Copy the storage's finished trials the shadow lacks (other processes', earlier
        sessions'); at most every `SYNC_INTERVAL` seconds unless forced."""
        if not force and time.monotonic() - self.synced_at < SYNC_INTERVAL:
            return
        trials = self.store.read()
        others = 0
        for t in trials:
            if t.state in FINISHED and trial_id(t) not in self.known:
                others += t.state == TrialState.COMPLETE and self.synced_at > -math.inf
                self.known.add(trial_id(t))
                # Not `add_trial`: it refuses a baseline's value outside the searched range,
                # which Optuna stores (with a warning) when such a baseline is enqueued.
                self.shadow_storage.create_new_trial(self.shadow_id,
                                                     template_trial=schema.sampler_view(t))
        self.complete = sum(t.state == TrialState.COMPLETE for t in trials)
        self.waiting = sum(t.state == TrialState.WAITING for t in trials)
        self.others_pace = max(self.others_pace, others)
        self.synced_at = time.monotonic()
        self._others_open: bool | None = None  # read again when asked (`others_open`)

    def charge(self, since: tuple[float, float]) -> None:
        """Add the wall and CPU time since `since` (a `_clock()`) to this trial's overhead."""
        wall, cpu = _clock()
        self.overhead += wall - since[0]
        self.overhead_cpu += cpu - since[1]

    def others_open(self) -> bool:
        """Another session may be storing trials, or has stored some this process has not seen:
        one that had not ended when this one started (open, killed, or ended since). Asked only
        near the count (the study's attrs hold the races' runs too: not something to fetch every
        second); read on every call until one is seen. (Read once per sync and only for open
        ones, a session that opened after the read, or ended before it with a trial this
        process had not synced, went unseen: two hosts started together overshot the count.)"""
        if not self._others_open:
            attrs = self.store.user_attrs()
            self._others_open = any(k != self.session and k not in self.ended_before
                                    for k in schema.session_keys(attrs))
        return self._others_open

    def ask(self, job: int) -> _Ticket:
        """The next trial: an enqueued one claimed from the storage if there is one, else the
        sampler's."""
        claimed = self.store.claim_waiting() if self.waiting else None
        if claimed is None:
            self.waiting = 0
            trial = self.shadow.ask()
        else:
            stored = self.store.get_trial(claimed)
            self.store.write_attrs(claimed, {schema.ATTR_WORKER: worker_id()})
            self.store.heartbeat([claimed])
            self.shadow.enqueue_trial(stored.system_attrs.get("fixed_params", stored.params),
                                      user_attrs=stored.user_attrs)
            trial = self.shadow.ask()
            self.waiting -= 1
        return _Ticket(job, trial, suggest(trial, self.spec.search), claimed)

    def tell(self, ticket: _Ticket, outcome: Outcome, *, target: int,
             behind: int) -> FrozenTrial:
        """Tell the shadow and store the finished trial (one write); returns it as stored.

        While another session is open, near the study's count (`behind` more of this process's
        trials in flight, the others' recent pace) a complete trial is stored RUNNING first and
        completed only if fewer than `target` trials numbered before it are complete or being
        completed: the storage hands out numbers one at a time, so hosts finishing at once never
        overshoot. One that comes too late is stored FAIL as surplus.
        """
        trial = ticket.trial
        if outcome.error is None:
            assert outcome.runs is not None and outcome.aggregates is not None
            agg = outcome.aggregates
            for name in self.spec.constraints:
                trial.set_constraint(name, constraint_value(self.spec, name, agg))
            for name, value in aim_values(self.spec, agg).items():
                trial.set_constraint(name, value)
            values = [agg[o.metric] for o in self.spec.objectives]
            frozen = self.shadow.tell(trial, values)
            attrs = schema.result_attrs(self.spec.params_from(ticket.values), outcome.runs, agg,
                                        outcome.wall, outcome.worker)
        else:
            frozen = self.shadow.tell(trial, state=TrialState.FAIL)
            attrs = schema.failure_attrs(outcome.error, outcome.wall, outcome.worker)
        stored = copy.copy(frozen)
        stored.user_attrs = {**frozen.user_attrs, **attrs}
        near = self.complete + behind + 1 + self.margin() >= target and self.others_open()
        if ticket.claimed is not None:
            self._finish_claimed(ticket.claimed, stored, target if near else None)
        elif stored.state != TrialState.COMPLETE or not near:
            self.store.write(stored)
        else:
            self.store.write(stored, running=True)
            self._complete_within(stored, target)
        self.known.add(trial_id(stored))
        return stored

    def margin(self) -> int:
        """How many trials other open sessions may complete unseen: twice the most they completed
        between two reads (this process's count is at most one read old), and some."""
        return 2 * self.others_pace + 16

    def _complete_within(self, stored: FrozenTrial, target: int) -> None:
        """Complete the RUNNING trial `stored` if it is within the study's count, else fail it."""
        stored_as = trial_id(stored)
        number = self.store.number(stored_as)
        stored.number = number
        done, self.complete = self.store.complete_within(stored_as, number, target)
        if done:  # the loop adds it to the count
            return
        self.store.write_attrs(stored_as, {schema.ATTR_FAIL: schema.SURPLUS})
        self.store.set_state(stored_as, TrialState.FAIL)
        stored.state = TrialState.FAIL
        stored.user_attrs = {**stored.user_attrs, schema.ATTR_FAIL: schema.SURPLUS}

    def _finish_claimed(self, claimed: int, stored: FrozenTrial, target: int | None) -> None:
        """An enqueued trial, claimed in the storage: its writes one by one (a few per study);
        with `target`, completed only within the study's count."""
        set_trial_id(stored, claimed)
        for name, value in stored.params.items():
            self.store.write_param(claimed, name, value, stored.distributions[name])
        self.store.write_attrs(claimed, stored.user_attrs)
        for key, value in stored.system_attrs.items():
            if key.startswith("constraints"):
                self.store.write_system_attr(claimed, key, value)
        try:
            if stored.state == TrialState.COMPLETE and target is not None:
                self.store.set_state(claimed, TrialState.RUNNING, stored.values)
                self._complete_within(stored, target)
            else:
                self.store.set_state(claimed, stored.state, stored.values)
        except optuna.exceptions.UpdateFinishedTrialError:
            stored.state = TrialState.FAIL  # judged dead by another process; its retry is queued

    def drop(self, ticket: _Ticket, reason: str, *, again: bool = True) -> None:
        """A trial that will never finish here: failed in the shadow; a claimed one failed in the
        storage too and, with `again`, enqueued again (it is not this process's to lose)."""
        self.shadow.tell(ticket.trial, state=TrialState.FAIL)
        if ticket.claimed is None:
            return
        stored = self.store.get_trial(ticket.claimed)
        self.store.write_attrs(ticket.claimed, {schema.ATTR_FAIL: reason})
        try:
            self.store.set_state(ticket.claimed, TrialState.FAIL)
        except optuna.exceptions.UpdateFinishedTrialError:
            return
        if again and schema.retries(stored) < MAX_RETRIES:
            self.store.enqueue(ticket.values, schema.retry_attrs(stored))


# ----------------------------------------------------------------------------- the loop

def search(spec: StudySpec, store: TrialStore, sampler: optuna.samplers.BaseSampler, *,
           target: int, workers: int, stop: Any, log: Callable[[str], None], session: str = "",
           on_evaluators: Callable[[list[str]], None] = lambda _: None,
           progress: Callable[[], None] = lambda: None,
           on_trial: Callable[[FrozenTrial], None] = lambda _: None) -> Search:
    """Ask, evaluate and tell until the study holds `target` COMPLETE trials, `stop` is set, or
    `MAX_FAILURES` trials fail in a row; returns the search, its overheads measured
    (`Search.overheads`, `Search.samplings`, `Search.overhead_cpu`). `on_trial` sees each trial
    as stored, within the overhead (experiment tracking: it must return at once)."""
    state = Search(spec, store, sampler, session)
    flight: collections.deque[_Ticket] = collections.deque()
    try:
        _loop(state, flight, target=target, workers=workers, stop=stop, log=log,
              on_evaluators=on_evaluators, progress=progress, on_trial=on_trial)
        return state
    except BaseException:  # a second Ctrl-C, a dead evaluator: nothing claimed stays RUNNING
        for ticket in flight:
            state.drop(ticket, "the search stopped at once while it ran")
        raise


def _loop(state: Search, flight: collections.deque[_Ticket], *, target: int, workers: int,
          stop: Any, log: Callable[[str], None], on_evaluators: Callable[[list[str]], None],
          progress: Callable[[], None], on_trial: Callable[[FrozenTrial], None]) -> None:
    spec = state.spec
    depth = 1 if workers == 1 else 2 * workers
    runs = state.store.run_file()
    if runs is not None:
        runs.ensure()  # its id known before the evaluators fork
    with _evaluators(spec, workers, runs.store if runs is not None else None, stop) as pool:
        on_evaluators(pool.ids())
        streak, job = 0, 0
        beat = time.monotonic()
        busy = _clock()  # since when the sampler and the storage have had this process
        while True:
            state.sync()
            if time.monotonic() - beat > 1.0:
                beat = time.monotonic()
                state.store.heartbeat([t.claimed for t in flight if t.claimed is not None])
                state.store.fail_stale()
            while (not stop.is_set() and streak < MAX_FAILURES and len(flight) < depth
                   and state.complete + len(flight) < target):
                asked = time.perf_counter()
                ticket = state.ask(job)
                state.sampling += time.perf_counter() - asked
                job += 1
                pool.submit(ticket.job, ticket.values)
                flight.append(ticket)
            if not flight:
                state.killed = list(pool.killed.values())
                break
            ticket = flight[0]
            state.charge(busy)
            outcome = pool.result(ticket.job)  # EvaluatorDied: the run's one line says it all
            busy = _clock()
            flight.popleft()
            if not outcome.ran:
                state.drop(ticket, outcome.error or "")
                continue
            stored = state.tell(ticket, outcome, target=target, behind=len(flight))
            on_trial(stored)
            if stored.state == TrialState.COMPLETE:
                state.complete += 1
                streak = 0
                hold(f"complete-{state.complete}")  # test-only
            elif outcome.error is None:
                log(f"trial {stored.number} was not needed: the study already held {target} "
                    f"complete trials when it finished (another process got there first)")
            else:
                streak += 1
                log(f"trial {stored.number} failed: {outcome.error}")
                if streak == MAX_FAILURES:
                    log(f"{MAX_FAILURES} trials failed in a row: the search stops")
            progress()
            state.charge(busy)
            state.overheads.append(state.overhead)
            state.samplings.append(state.sampling)
            state.overhead, state.sampling = 0.0, 0.0
            busy = _clock()


def _clock() -> tuple[float, float]:
    """Wall time and this process's CPU time, in seconds."""
    return time.perf_counter(), time.process_time()


def _evaluators(spec: StudySpec, workers: int, store: Store | None,
                stop: Any) -> contextlib.closing[Evaluators | _InProcess]:
    return contextlib.closing(_InProcess(spec, store) if workers == 1
                              else Evaluators(spec, workers, store, stop))
