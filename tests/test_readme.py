"""The README's commands stay true: CI runs its test command verbatim; its gw-tune lines parse."""

from __future__ import annotations

import re
import shlex
from pathlib import Path

import pytest

from gw_tune.cli import build_parser

ROOT = Path(__file__).resolve().parents[1]
README = (ROOT / "README.md").read_text()


def fenced_commands() -> list[str]:
    blocks = re.findall(r"```bash\n(.*?)```", README, flags=re.S)
    return [line.split("#")[0].strip()
            for block in blocks for line in block.splitlines() if line.strip()]


def test_quick_start_has_two_commands_and_ci_runs_the_test_one():
    quick = README.split("## Quick start", 1)[1].split("\n## ", 1)[0]
    setup, tests = re.findall(r"```bash\n(.*?)\n```", quick, flags=re.S)
    assert "--study final --trials 200" in setup and "pip install" in setup
    assert "pytest" in tests
    ci = (ROOT / ".ci" / "run").read_text().splitlines()
    assert tests.strip() in [line.strip() for line in ci], \
        ".ci/run must run the README's test command"


@pytest.mark.parametrize("line", [c for c in fenced_commands() if "gw-tune" in c])
def test_every_gw_tune_command_in_the_readme_parses(line):
    for part in line.split("&&"):
        words = shlex.split(part)
        if not any(w.endswith("gw-tune") for w in words):
            continue
        args = words[next(i for i, w in enumerate(words) if w.endswith("gw-tune")) + 1:]
        build_parser().parse_args(args)  # raises (exit 2) on an unknown option
