"""Sending a study to an MLflow tracking server through `MlflowClient`, idempotently.

`StudyLog` holds one study's experiment and parent run and the child runs already there (found by
their tags, `_records`); `log_trial` adds or completes one trial's run (create_run, one
log_batch, set_terminated) and `sync` brings the whole stored study up to date: every finished
trial, the confirmation race and the pick. Whatever is there already is not sent again, so the
background logger, a resumed study and `gw-tune track` can all call it.
"""

from __future__ import annotations

import dataclasses
import json
import os
import threading
from collections.abc import Callable, Iterable
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

import optuna
from optuna.trial import FrozenTrial, TrialState

from reports import export_document
from tracking import _records as rec
from tuning import StudySpec, load_race, race_table, stored_pick

FINISHED = (TrialState.COMPLETE, TrialState.FAIL)
PATIENT = {"MLFLOW_HTTP_REQUEST_MAX_RETRIES": "2", "MLFLOW_HTTP_REQUEST_BACKOFF_FACTOR": "1",
           "MLFLOW_HTTP_REQUEST_TIMEOUT": "30"}
"""HTTP settings of `gw-tune track` (a user's own environment overrides them): MLflow's defaults
retry for minutes against a server that is down."""
BRISK = {"MLFLOW_HTTP_REQUEST_MAX_RETRIES": "0", "MLFLOW_HTTP_REQUEST_TIMEOUT": "10"}
"""The background logger's: it retries on its own, without holding the study's end up."""
SENDERS = 4
"""Runs sent at the same time (threads of the logging process or of `gw-tune track`)."""
LIMITS = {"metrics": 800, "params": 100, "tags": 100}  # MLflow's per-log_batch limits (1000 in all)


@dataclasses.dataclass
class Counts:
    """What one sync did: runs created, runs completed (created earlier, batch missing), runs
    already there, duplicates removed, and whether the race and the pick were (re)logged."""

    added: int = 0
    completed: int = 0
    present: int = 0
    duplicates: int = 0
    race: bool = False
    pick: bool = False


QUIET = {"MLFLOW_SUPPRESS_PRINTING_URL_TO_STDOUT": "true"}  # stdout is for gw-tune's data


def http_settings(settings: dict[str, str]) -> None:
    for key, value in {**QUIET, **settings}.items():
        os.environ.setdefault(key, value)


def client(uri: str) -> Any:
    from mlflow.tracking import MlflowClient

    return MlflowClient(tracking_uri=uri)


class StudyLog:
    """One study in one MLflow tracking store: its experiment, parent run and trial runs."""

    def __init__(self, mlflow: Any, study: optuna.Study, spec: StudySpec) -> None:
        self.mlflow, self.study, self.spec = mlflow, study, spec
        self.key = rec.study_id(study)
        self.experiment = self._experiment()
        self.parent = self._parent()
        self.runs: dict[int, Any] = {}
        """Trial number → its MLflow run (the run info and data as last read)."""
        self.counts = Counts()
        self.lock = threading.Lock()  # `log_trials` sends from several threads
        self.refresh()

    # ----------------------------------------------------------------------------- finding

    def _experiment(self) -> str:
        found = self.mlflow.get_experiment_by_name(self.spec.name)
        if found is None:
            return str(self.mlflow.create_experiment(self.spec.name,
                                                     tags={rec.KIND: "gw-tune study"}))
        if found.lifecycle_stage == "deleted":
            self.mlflow.restore_experiment(found.experiment_id)
        return str(found.experiment_id)

    def _search(self, kind: str) -> list[Any]:
        runs: list[Any] = []
        token = None
        while True:
            page = self.mlflow.search_runs(
                [self.experiment], max_results=1000, page_token=token,
                filter_string=f"tags.`{rec.STUDY_ID}` = '{self.key}' and tags.`{rec.KIND}` = "
                              f"'{kind}'", order_by=["attributes.start_time ASC"])
            runs.extend(page)
            token = page.token
            if not token:
                return runs

    def _parent(self) -> str:
        found = self._search("study")
        if found:
            return str(found[0].info.run_id)
        record = rec.study_record(self.study, self.spec)
        run = self.mlflow.create_run(self.experiment, run_name=record.name, tags=record.tags)
        self._batch(run.info.run_id, record)
        return str(run.info.run_id)

    def refresh(self) -> None:
        """Read which trials have a run (after a failure, what reached the server is unknown).
        Two runs of one trial (a create whose answer was lost, then sent again): the later
        ones are deleted."""
        self.runs = {}
        for run in self._search("trial"):
            number = int(run.data.tags[rec.TRIAL])
            if number in self.runs:
                self.mlflow.delete_run(run.info.run_id)
                self.counts.duplicates += 1
            else:
                self.runs[number] = run

    # ----------------------------------------------------------------------------- sending

    def _batch(self, run_id: str, record: rec.RunRecord, *, params: bool = True) -> None:
        """The record's metrics, params and tags in one log_batch (several only past MLflow's
        limits: the `logged` mark then goes in the last one, so a batch cut short lacks it)."""
        from mlflow.entities import Metric, Param, RunTag

        stamp = record.end_ms or record.start_ms or 0
        metrics = [Metric(k, v, stamp, 0) for k, v in record.metrics.items()]
        sent_params = [Param(k, v) for k, v in record.params.items()] if params else []
        tags = [RunTag(k, v) for k, v in record.tags.items() if k != rec.LOGGED]
        tags += [RunTag(rec.LOGGED, record.tags[rec.LOGGED])] if rec.LOGGED in record.tags else []
        while metrics or sent_params or tags:
            self.mlflow.log_batch(run_id, metrics=metrics[:LIMITS["metrics"]],
                                  params=sent_params[:LIMITS["params"]],
                                  tags=tags[:LIMITS["tags"]])
            metrics, sent_params, tags = (metrics[LIMITS["metrics"]:],
                                          sent_params[LIMITS["params"]:], tags[LIMITS["tags"]:])

    def log_trial(self, trial: FrozenTrial) -> None:
        """Create, or complete, the run of a finished trial; nothing if it is complete."""
        if trial.state not in FINISHED:
            return
        record = rec.trial_record(self.key, self.spec, trial)
        existing = self.runs.get(trial.number)
        if existing is not None and existing.data.tags.get(rec.LOGGED) \
                and existing.info.status == record.status:
            with self.lock:
                self.counts.present += 1
            return
        if existing is None:
            run = self.mlflow.create_run(
                self.experiment, start_time=record.start_ms, run_name=record.name,
                tags={rec.STUDY_ID: record.tags[rec.STUDY_ID], rec.KIND: "trial",
                      rec.TRIAL: record.tags[rec.TRIAL], rec.PARENT: self.parent})
            run_id = run.info.run_id
            self.runs[trial.number] = run
            with self.lock:
                self.counts.added += 1
        else:
            run_id = existing.info.run_id
            with self.lock:
                self.counts.completed += 1
        # A param once logged cannot change: a run completed later skips those it holds.
        held = existing.data.params if existing is not None else {}
        record.params = {k: v for k, v in record.params.items() if k not in held}
        self._batch(run_id, record)
        self.mlflow.set_terminated(run_id, status=record.status, end_time=record.end_ms)
        self.runs[trial.number] = self.mlflow.get_run(run_id) if existing is not None else run

    def log_trials(self, trials: list[FrozenTrial],
                   on_run: Callable[[int], None] = lambda _: None) -> None:
        """`log_trial` for each, `SENDERS` at a time (each run is three round trips, most of
        them waiting for the server); `on_run` is told how many are left after each one. The
        first failure stops it, once the runs under way have ended."""
        pool = ThreadPoolExecutor(SENDERS, thread_name_prefix="gw-tune-mlflow")
        try:
            for left, _ in enumerate(pool.map(self.log_trial, trials)):
                on_run(len(trials) - left - 1)
        finally:
            pool.shutdown(wait=True, cancel_futures=True)

    def sync(self, on_run: Callable[[int], None] = lambda _: None) -> Counts:
        """Everything the stored study holds: its finished trials, race and pick; `on_run` is
        told how many trials are left after each one."""
        self.log_trials(self.study.get_trials(deepcopy=False, states=FINISHED), on_run)
        self.log_race_and_pick()
        self.mlflow.set_terminated(self.parent, status="FINISHED")
        return self.counts

    def log_race_and_pick(self) -> None:
        pick = stored_pick(self.study)
        if pick is None:
            return
        parent = self.mlflow.get_run(self.parent)
        race = load_race(self.study, self.spec, pick.race)
        mark = f"{pick.race}:{pick.blocks}"
        if race is not None and parent.data.tags.get(rec.RACE_LOGGED) != mark:
            table = race_table(self.spec, self.study, race)
            for number, (metrics, tags) in rec.race_metrics(table, self.spec).items():
                run = self.runs.get(number)
                if run is not None:
                    self._batch(run.info.run_id, rec.RunRecord(
                        "", {**tags, "race.id": pick.race}, metrics=metrics), params=False)
            self.mlflow.log_text(self.parent, table.to_csv(index=False), "confirmation/race.csv")
            self._batch(self.parent, rec.RunRecord("", {
                rec.RACE_LOGGED: mark, "race.id": pick.race, "race.blocks": str(pick.blocks),
                "race.draws": str(pick.draws), "race.candidates": str(len(table))}), params=False)
            self.counts.race = True
        holdout = rec.holdout_of(self.study, pick.trial)
        mark = f"{pick.race}:{pick.trial}:{bool(holdout)}"
        if parent.data.tags.get(rec.PICK_LOGGED) == mark:
            return
        for number, run in self.runs.items():  # an earlier pick loses its tag
            if number != pick.trial and run.data.tags.get(rec.PICK):
                self.mlflow.delete_tag(run.info.run_id, rec.PICK)
        if pick.trial in self.runs:
            self.mlflow.set_tag(self.runs[pick.trial].info.run_id, rec.PICK, "true")
        trial = self.study.get_trials(deepcopy=False)[pick.trial]
        self.mlflow.log_text(self.parent, export_document(self.study, trial),
                             f"pick/trial-{pick.trial}.yaml")
        tags = {"pick.trial": str(pick.trial), "pick.reason": pick.reason[:5000],
                "pick.confident": str(pick.confident).lower()}
        if holdout:
            self.mlflow.log_text(self.parent, json.dumps(holdout, indent=2, default=str),
                                 f"pick/holdout-trial-{pick.trial}.json")
            if holdout.get("headline"):
                tags["holdout.headline"] = str(holdout["headline"])[:5000]
        self._batch(self.parent, rec.RunRecord("", {**tags, rec.PICK_LOGGED: mark}),
                    params=False)
        self.counts.pick = True

    def attach(self, directory: Path, artifact_path: str) -> None:
        """A directory (the report) as artifacts of the parent run."""
        self.mlflow.log_artifacts(self.parent, str(directory), artifact_path)

    def run_url(self, uri: str) -> str | None:
        """The parent run's page in MLflow's UI (for an http tracking URI)."""
        if not uri.startswith(("http://", "https://")):
            return None
        return f"{uri.rstrip('/')}/#/experiments/{self.experiment}/runs/{self.parent}"


def _chunks(items: list[Any], size: int) -> Iterable[list[Any]]:
    for start in range(0, len(items), size):
        yield items[start:start + size]

