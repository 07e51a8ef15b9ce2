"""Shared test helpers: the gw-tune CLI run in-process."""

from __future__ import annotations

import pytest

from gw_tune.cli import main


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
