"""Shared test helpers: the gw-tune CLI run in-process; outside programs that tests need; the
session's own environment cache."""

from __future__ import annotations

import os
import signal
from typing import NoReturn

import pytest

from gw_tune.cli import main

# A shell without job control starts a background command (`pytest &`, a CI step run that way)
# with SIGINT ignored, and an ignored signal stays ignored across exec: every gw-tune the Ctrl-C
# tests start would ignore theirs. A handler here (not inherited) gives the children the default.
if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
    signal.signal(signal.SIGINT, signal.default_int_handler)


def in_ci() -> bool:
    """True under CI, which sets `CI=true` (GitHub, GitLab and most others do)."""
    return os.environ.get("CI", "").strip().lower() in ("true", "1", "yes")


def missing(what: str, how: str) -> NoReturn:
    """A test's outside program is absent: skip the test with how to get it; under CI, fail it."""
    reason = f"needs {what}; {how}"
    if in_ci():
        pytest.fail(f"{reason}; CI=true requires it", pytrace=False)
    pytest.skip(reason)


def one_line_error(err: str) -> str:
    """The single `Error: …` line of stderr (and no traceback)."""
    lines = [line for line in err.splitlines() if line.startswith("Error:")]
    assert len(lines) == 1 and "Traceback" not in err, err
    return lines[0]


@pytest.fixture
def cli(capsys):
    """cli(*args) → (exit code, stdout, stderr) of gw-tune run in this process."""

    def run(*args) -> tuple[int, str, str]:
        code = main([str(a) for a in args])
        out, err = capsys.readouterr()
        return code, out, err

    return run


@pytest.fixture(autouse=True, scope="session")
def environment_cache(tmp_path_factory):
    """One on-disk environment cache for the session (and the processes it starts), never the
    working tree's runs/envs; the path, for tests that look inside it."""
    path = tmp_path_factory.mktemp("env-cache")
    previous = os.environ.get("GW_TUNE_ENV_CACHE")
    os.environ["GW_TUNE_ENV_CACHE"] = str(path)
    yield path
    if previous is None:
        os.environ.pop("GW_TUNE_ENV_CACHE", None)
    else:
        os.environ["GW_TUNE_ENV_CACHE"] = previous
