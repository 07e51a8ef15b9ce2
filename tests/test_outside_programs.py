"""Tests that need an outside program skip without it, with how to get it; under CI they fail."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from tests.conftest import missing

ROOT = Path(__file__).resolve().parents[1]
NEEDS_OUTSIDE = ["tests/reports/test_browser.py",
                 "tests/tuning/test_workers.py::test_three_workers[postgresql]"]


@pytest.mark.parametrize("ci", ["", "false"])
def test_missing_skips_outside_ci(monkeypatch, ci):
    monkeypatch.setenv("CI", ci)
    with pytest.raises(pytest.skip.Exception, match=r"needs a thing; apt-get install thing"):
        missing("a thing", "apt-get install thing")


@pytest.mark.parametrize("ci", ["true", "TRUE", "1"])
def test_missing_fails_under_ci(monkeypatch, ci):
    monkeypatch.setenv("CI", ci)
    with pytest.raises(pytest.fail.Exception, match=r"needs a thing.*CI=true requires it"):
        missing("a thing", "apt-get install thing")


def run_without_outside_programs(ci: str | None) -> subprocess.CompletedProcess:
    """pytest on the tests that need Chromium or PostgreSQL, with neither reachable."""
    env = {k: v for k, v in os.environ.items() if k != "CI"}
    env["PATH"] = str(Path(sys.executable).parent)  # no chromium, no chromedriver
    env["GW_TUNE_TEST_PG"] = "postgresql+psycopg2://postgres@127.0.0.1:1/test"  # nothing listens
    if ci is not None:
        env["CI"] = ci
    return subprocess.run([sys.executable, "-m", "pytest", "-q", "-rsfE", "-p", "no:cacheprovider",
                           *NEEDS_OUTSIDE], cwd=ROOT, env=env, capture_output=True, text=True,
                          timeout=300)


def browser_tests() -> int:
    """How many tests tests/reports/test_browser.py holds (each needs the browser)."""
    run = subprocess.run([sys.executable, "-m", "pytest", "-q", "--collect-only", "-p",
                          "no:cacheprovider", NEEDS_OUTSIDE[0]], cwd=ROOT, capture_output=True,
                         text=True, timeout=300)
    return sum(1 for line in run.stdout.splitlines() if "::" in line)


@pytest.mark.slow
def test_without_browser_or_server_the_tests_skip_and_say_how_to_get_them():
    run = run_without_outside_programs(ci=None)
    assert run.returncode == 0, run.stdout + run.stderr
    assert f"{browser_tests() + 1} skipped" in run.stdout and "passed" not in run.stdout
    assert "apt-get install chromium chromium-driver" in run.stdout
    assert "apt-get install postgresql" in run.stdout


@pytest.mark.slow
def test_under_ci_a_missing_browser_or_server_fails():
    run = run_without_outside_programs(ci="true")
    assert run.returncode == 1, run.stdout + run.stderr
    assert "skipped" not in run.stdout
    # the browser check runs in a fixture: errors
    assert f"1 failed, {browser_tests()} errors" in run.stdout
