"""Every option of every command is documented in its --help."""

from __future__ import annotations

import argparse
import subprocess
import sys

import pytest

from gw_tune.cli import _COMMANDS, build_parser


def subparsers(parser: argparse.ArgumentParser) -> dict[str, argparse.ArgumentParser]:
    action = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return dict(action.choices)


def test_every_command_is_registered_and_has_a_parser():
    assert set(subparsers(build_parser())) | {"run"} == set(_COMMANDS)


@pytest.mark.parametrize("name", ["gw-tune", *sorted(subparsers(build_parser()))])
def test_every_option_has_help(name, capsys):
    parser = build_parser() if name == "gw-tune" else subparsers(build_parser())[name]
    for action in parser._actions:
        if action.option_strings:
            assert action.help, f"{name} {action.option_strings} has no help text"
    with pytest.raises(SystemExit) as exit_info:
        parser.parse_args(["--help"])
    assert exit_info.value.code == 0
    text = capsys.readouterr().out
    for action in parser._actions:
        for option in action.option_strings:
            assert option in text


def test_the_cli_names_the_ablations_without_importing_the_model():
    from agent import ABLATIONS
    from gw_tune._options import ABLATIONS as NAMED

    assert NAMED == ABLATIONS


HEAVY = ("optuna", "pandas", "matplotlib", "numba", "scipy", "sqlalchemy", "agent", "tuning",
         "reports")


@pytest.mark.parametrize("argv, code", [(["--help"], 0), (["ablate", "--help"], 0),
                                        (["--study", "nosuch"], 2), (["--trails", "5"], 2)])
def test_help_and_a_usage_error_import_no_library(argv, code):
    """`--help` and a one-line usage error answer at once: they import none of the libraries
    (timed by benchmarks/cli_latency.py, not here)."""
    script = ("import sys\nfrom gw_tune.cli import main\ntry:\n    code = main(sys.argv[1:])\n"
              "except SystemExit as exc:\n    code = exc.code\n"
              f"heavy = sorted(m for m in {HEAVY!r} if m in sys.modules)\n"
              "print(code, *heavy, file=sys.stderr)")
    done = subprocess.run([sys.executable, "-c", script, *argv], capture_output=True, text=True)
    assert done.stderr.strip().splitlines()[-1] == str(code)
