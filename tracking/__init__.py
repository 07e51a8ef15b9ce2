"""Experiment tracking in MLflow (the optional `mlflow` extra): studies, trials, races, picks.

`_records` says what is logged (plain dicts, the naming scheme), `_client` sends it through
`MlflowClient`, idempotently, and `_live` does so from a background process while a study runs.
This package sits above `reports` (the pick's exported parameter file comes from there) and
below the CLI; the search loop knows nothing of it beyond a callback per stored trial.
"""

from __future__ import annotations

import importlib.util
import os
from collections.abc import Callable
from pathlib import Path

import optuna

from tracking._client import PATIENT, Counts, StudyLog, client, http_settings
from tracking._live import Tracker, _reason
from tuning import ConfigError, StudySpec, mask_uri

__all__ = ["Counts", "Tracker", "attach_report", "require_mlflow", "sync_study", "tracking_uri"]

OFF = ("off", "none", "")


def require_mlflow() -> None:
    """The `mlflow` extra must be installed (checked without importing it)."""
    if importlib.util.find_spec("mlflow") is None:
        raise ConfigError("tracking to MLflow needs the mlflow extra, which is not installed: "
                          "pip install -e '.[mlflow]'")


def tracking_uri(option: str | None, spec: StudySpec | None = None) -> str | None:
    """Where to log: the command's option (`off` for nowhere), else the study file's
    `tracking.mlflow`, else MLFLOW_TRACKING_URI; None: no tracking."""
    for uri in (option, spec.tracking if spec else None, os.environ.get("MLFLOW_TRACKING_URI")):
        if uri is not None:
            return None if uri.strip().lower() in OFF else uri.strip()
    return None


def sync_study(uri: str, study: optuna.Study, spec: StudySpec) -> Counts:
    """Log a stored study to MLflow at `uri`: what is there already is not sent again."""
    return _open(uri, study, spec).sync()


def attach_report(uri: str, study: optuna.Study, spec: StudySpec, directory: Path) -> str:
    """Sync the study, then attach a report directory to its parent run (as `report/`); the run,
    as `experiment id/run id`."""
    log = _open(uri, study, spec)
    try:
        log.sync()
        log.attach(directory, "report")
    except Exception as exc:  # noqa: BLE001 — one line naming the server, never its password
        raise RuntimeError(f"MLflow at {mask_uri(uri)}: {_reason(exc, uri)}") from None
    return f"{log.experiment}/{log.parent}"


def _open(uri: str, study: optuna.Study, spec: StudySpec) -> StudyLog:
    require_mlflow()
    http_settings(PATIENT)
    try:
        return _Syncing(client(uri), study, spec, uri)
    except Exception as exc:  # noqa: BLE001 — one line naming the server, never its password
        raise RuntimeError(f"cannot log to MLflow at {mask_uri(uri)}: {_reason(exc, uri)}") \
            from None


class _Syncing(StudyLog):
    """A `StudyLog` whose sync turns any failure into one line without the password."""

    def __init__(self, mlflow: object, study: optuna.Study, spec: StudySpec, uri: str) -> None:
        self.uri = uri
        super().__init__(mlflow, study, spec)

    def sync(self, on_run: Callable[[int], None] = lambda _: None) -> Counts:
        try:
            return super().sync(on_run)
        except Exception as exc:  # noqa: BLE001
            raise RuntimeError(f"MLflow at {mask_uri(self.uri)} stopped taking the study's runs "
                               f"({_reason(exc, self.uri)}); run the same command again to log "
                               f"the rest") from None
