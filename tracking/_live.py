"""Logging a study to MLflow while it runs, from a process of its own.

The search loop hands each stored trial's id to `Tracker.trial_done`, which puts it on a queue
(tens of microseconds) and returns. A forked logger process reads the trial back from the
storage and sends its run (`_client.StudyLog.log_trial`: create, one batch, terminate). When the
server is down, slow or refuses, the logger keeps the ids, tells the parent once (one `warning:`
line) and tries again later, with back-off; the study never waits for it. At the end `finish`
asks for one full sync (every finished trial, the race, the pick) and waits for it a bounded
time; whatever is still missing then, `gw-tune track` logs later, from the storage.
"""

from __future__ import annotations

import dataclasses
import multiprocessing
import os
import queue
import signal
import time
from collections.abc import Callable
from typing import Any

from optuna.trial import FrozenTrial

from tuning import StudySpec, die_with_parent, mask_uri, signals_held

FINISH_WAIT = float(os.environ.get("GW_TUNE_TRACK_WAIT", "20"))
"""Seconds the main job waits at its end for a logger that sends nothing: every run it logs in
the final sync starts the wait again (up to `MAX_WAIT` in all)."""
MAX_WAIT = 300.0
MAX_DELAY = 10.0
"""Most seconds between two attempts of a logger that fell behind."""
LOGGER_NICENESS = 5


class Tracker:
    """The parent's end of the logger: cheap calls, one warning at most."""

    def __init__(self, uri: str, spec: StudySpec, storage_url: str | None, *,
                 warn: Callable[[str], None], log: Callable[[str], None]) -> None:
        self.uri, self.spec, self.warn, self.log = uri, spec, warn, log
        ctx = multiprocessing.get_context("fork")
        self.inbox: Any = ctx.Queue()
        self.outbox: Any = ctx.Queue()
        self.warned = False
        self.sent = 0
        self.process = ctx.Process(
            target=_logger_main, name="gw-tune-mlflow",
            args=(uri, spec, storage_url, self.inbox, self.outbox, os.getpid()), daemon=True)
        with signals_held():
            self.process.start()
        log(f"tracking study `{spec.name}` in MLflow at {mask_uri(uri)} (experiment "
            f"`{spec.name}`; logged from a background process)")

    def trial_done(self, trial: FrozenTrial) -> None:
        """A trial was stored: queue its id for the logger (never waits for it)."""
        self.inbox.put(("trial", trial._trial_id))  # noqa: SLF001 — the storage's key
        self.sent += 1
        self._poll()

    def _poll(self) -> list[tuple[str, Any]]:
        got: list[tuple[str, Any]] = []
        while True:
            try:
                message = self.outbox.get_nowait()
            except queue.Empty:
                return got
            got.append(message)
            if message[0] in ("behind", "failed"):
                self._fell_behind(message[1])

    def _fell_behind(self, reason: str) -> None:
        if not self.warned:
            self.warned = True
            self.warn(f"tracking fell behind: MLflow at {mask_uri(self.uri)} did not take the "
                      f"study's runs ({reason}); the study goes on and stores every trial; "
                      f"`gw-tune track --study {self.spec.name} --to URI` logs what is missing")

    def finish(self) -> dict[str, Any] | None:
        """Ask for the final sync, wait for it (at most `FINISH_WAIT` s) and end the logger;
        the sync's counts, or None if it did not complete."""
        done: dict[str, Any] | None = None
        try:
            self.inbox.put(("finish", None))
            start = time.monotonic()
            deadline, told = start + FINISH_WAIT, False
            while done is None and time.monotonic() < deadline and self.process.is_alive():
                try:
                    kind, body = self.outbox.get(timeout=min(0.5, FINISH_WAIT))
                except queue.Empty:
                    continue
                if kind == "left":
                    deadline = min(time.monotonic() + FINISH_WAIT, start + MAX_WAIT)
                    if body >= 20 and not told:
                        told = True
                        self.log(f"tracking: logging the last {body} trial runs to MLflow "
                                 f"(Ctrl-C leaves them to `gw-tune track`)")
                elif kind == "done":
                    done = body
                elif kind in ("behind", "failed"):
                    self._fell_behind(body)
                    if kind == "failed":
                        break
            if done is None and not self.warned:
                self._fell_behind(f"no answer within {FINISH_WAIT:.0f} s at the end")
        finally:
            self.inbox.cancel_join_thread()  # a dead logger must not hold this process's exit
            self.process.join(timeout=1.0)
            if self.process.is_alive():
                self.process.kill()
                self.process.join()
        if done is not None:
            self.log(f"tracking: study `{self.spec.name}` is up to date in MLflow at "
                     f"{mask_uri(self.uri)} ({done['added']} trial runs logged)")
        return done


def _logger_main(uri: str, spec: StudySpec, storage_url: str | None, inbox: Any, outbox: Any,
                 parent: int) -> None:
    """The logger process: trial ids in, runs out; `finish` → one full sync, then exit."""
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, signal.SIG_IGN)  # the parent decides when it ends
    die_with_parent(parent)
    os.nice(LOGGER_NICENESS)
    from tracking._client import BRISK, SENDERS, StudyLog, client, http_settings
    from tuning import load, open_storage

    http_settings(BRISK)
    pending: list[int] = []
    study_log: StudyLog | None = None
    storage: Any = None
    behind, stale, finish = False, False, False
    delay, retry_at = 1.0, 0.0
    while True:
        wait = None if not (pending or finish) else max(0.0, retry_at - time.monotonic())
        try:
            message = inbox.get(timeout=wait)
            while True:
                kind, body = message
                if kind == "trial":
                    pending.append(body)
                else:
                    finish = True
                message = inbox.get_nowait()
        except queue.Empty:
            pass
        if time.monotonic() < retry_at and not finish:
            continue
        try:
            if study_log is None:
                storage = open_storage(storage_url, create=False)
                study_log = StudyLog(client(uri), load(storage, spec.name), spec)
            elif stale:
                study_log.refresh()
            stale = False
            if finish:
                counts = study_log.sync(on_run=lambda left: outbox.put(("left", left)))
                outbox.put(("done", dataclasses.asdict(counts)))
                return
            if pending:  # a few at a time: a `finish` is seen between two turns
                turn = pending[:SENDERS]
                study_log.log_trials([storage.get_trial(trial_id) for trial_id in turn])
                del pending[:len(turn)]
            delay = 1.0
        except Exception as exc:  # noqa: BLE001 — any failure: keep the ids, say so, retry later
            stale = True
            reason = _reason(exc, uri)
            if finish:
                outbox.put(("failed", reason))
                return
            if not behind:
                outbox.put(("behind", reason))
                behind = True
            retry_at = time.monotonic() + delay
            delay = min(2 * delay, MAX_DELAY)


def _reason(exc: BaseException, uri: str) -> str:
    """One short line saying why, with the URI's password (if any) masked."""
    text = " ".join(str(exc).split()) or type(exc).__name__
    masked = mask_uri(uri)
    if masked != uri:
        password = uri.split("://", 1)[1].split("@", 1)[0].split(":", 1)[1]
        text = text.replace(password, "***")
    return f"{type(exc).__name__}: {text[:200]}"
