"""Every option of every command is documented in its --help."""

from __future__ import annotations

import argparse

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
