"""Fixtures for the tuning tests: small study files, temporary storages, the CLI in-process."""

from __future__ import annotations

import os
import subprocess
import sys
import time
import uuid
from pathlib import Path

import optuna
import pytest
import sqlalchemy
import yaml

from tests.conftest import missing
from tuning._hold import HOLD_VARIABLE

PG_URL = os.environ.get("GW_TUNE_TEST_PG", "postgresql+psycopg2://postgres@127.0.0.1:5432/test")

TINY = {
    "name": "tiny",
    "description": "two small environments, short runs",
    "suite": {"envs": ["ES20M5", "ES20M20"], "draws": 2, "iterations": 40, "seed": 3},
    "fixed": {"base": "paper-final"},
    "search": {
        "tau_c": {"type": "float", "low": 2.5, "high": 4.0},
        "tau_r": {"type": "float", "above": "tau_c", "low": 0.25, "high": 2.5},
        "attentional_limit": {"type": "int", "low": 1, "high": 5},
        "lambda_h": {"type": "float", "low": 0.01, "high": 2.5, "log": True},
    },
    "objectives": [{"metric": "MH", "direction": "maximize"},
                   {"metric": "MWG", "direction": "minimize"}],
    "constraints": {"deaths": 0},
    "sampler": {"name": "tpe", "seed": 3, "options": {"n_startup_trials": 3}},
    "baselines": ["paper-final", "initial"],
}


@pytest.fixture
def made_names() -> list[str]:
    """The study names this test wrote (so a shared database loses only those)."""
    return []


@pytest.fixture
def write_study(tmp_path: Path, made_names: list[str]):
    """write_study(**changes) → path of a YAML study file (TINY with top-level keys replaced)."""

    def write(name: str | None = None, **changes) -> Path:
        data = {**TINY, **changes, "name": name or f"tiny-{uuid.uuid4().hex[:8]}"}
        path = tmp_path / f"{data['name']}.yaml"
        path.write_text(yaml.safe_dump(data, sort_keys=False))
        made_names.append(data["name"])
        return path

    return write


@pytest.fixture
def journal(tmp_path: Path) -> str:
    return str(tmp_path / "studies.journal")


def gw_tune_subprocess(*args: str, cwd: Path, **kwargs) -> subprocess.Popen:
    """gw-tune in its own process (for kill and multi-process tests)."""
    return subprocess.Popen([sys.executable, "-m", "gw_tune.cli", *map(str, args)], cwd=cwd,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, **kwargs)


def held(phase: str, where: Path) -> tuple[dict[str, str], Path]:
    """The environment of a run that holds at `phase` (`tuning._hold`, test-only), and the file
    it creates when it gets there: wait for the file, act, delete it to let the run go on."""
    file = where / f"hold-{phase}-{uuid.uuid4().hex[:8]}"
    return {**os.environ, HOLD_VARIABLE: f"{phase}:{file}"}, file


def wait_for(condition, proc: subprocess.Popen, timeout: float = 120.0, what: str = "") -> None:
    """Poll `condition` until it holds, while `proc` runs."""
    deadline = time.monotonic() + timeout
    while not condition():
        assert proc.poll() is None, f"gw-tune ended before {what}: {proc.communicate()}"
        assert time.monotonic() < deadline, f"timed out waiting for {what}"
        time.sleep(0.02)


def _connect(url: str) -> tuple[optuna.storages.RDBStorage | None, str]:
    """The storage at `url`, or None and the first line of why not."""
    try:
        return optuna.storages.RDBStorage(url), ""
    except ImportError:
        return None, "psycopg2 is not installed: pip install -e '.[postgres]'"
    except sqlalchemy.exc.OperationalError as exc:
        return None, str(exc.orig or exc).strip().splitlines()[0]


@pytest.fixture
def pg_url(made_names: list[str]):
    """The PostgreSQL test database; the studies this test wrote (`write_study`) are deleted
    afterwards, and only those: other people's tests share the database at the same time."""
    storage, problem = _connect(PG_URL)
    if storage is None:
        missing(f"a PostgreSQL server at {PG_URL} ({problem})",
                "on Debian: apt-get install postgresql, and a database `test` that user `postgres` "
                "reaches from 127.0.0.1 without a password; or set GW_TUNE_TEST_PG to another URL")
    before = {s.study_name for s in storage.get_all_studies()}
    yield PG_URL
    for s in storage.get_all_studies():
        if s.study_name in made_names and s.study_name not in before:
            try:
                optuna.delete_study(study_name=s.study_name, storage=storage)
            except KeyError:  # deleted meanwhile by another test process on the same database
                pass
    storage.remove_session()
    storage.engine.dispose()
