"""What every gw-tune command shares: the registry, usage errors, logging, storage and output."""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Callable


class UsageError(Exception):
    """Bad arguments or configuration: exit code 2."""


Command = Callable[[argparse.Namespace], int]
COMMANDS: dict[str, Command] = {}


def command(func: Command) -> Command:
    """Register `cmd_NAME` as the subcommand NAME (`cmd_run` runs when no subcommand is given)."""
    COMMANDS[func.__name__.removeprefix("cmd_").replace("_", "-")] = func
    return func


def log(args: argparse.Namespace, message: str) -> None:
    """A progress or log line on stderr, unless -q."""
    if not getattr(args, "quiet", False):
        print(message, file=sys.stderr, flush=True)


def study_spec(args: argparse.Namespace):
    """The study file that --study names, parsed (config errors are usage errors)."""
    from tuning import load_study

    try:
        return load_study(args.study)
    except ValueError as exc:
        raise UsageError(str(exc)) from None


def check_suite_size(envs, draws: int, seed: int) -> None:
    """--draws, --envs and --seed within the limits a study file must keep (memory included)."""
    from tuning._limits import check_suite

    check_suite(envs, draws, seed, lambda key, rule: UsageError(f"{key}: {rule}"), prefix="--")


_ARGS = object()


def read_storage(args: argparse.Namespace, url: str | None | object = _ARGS):
    """The storage of a command that only reads (--storage, or `url`): it must exist already."""
    from tuning import open_storage

    try:
        return open_storage(args.storage if url is _ARGS else url, create=False)
    except ValueError as exc:
        raise UsageError(str(exc)) from None


def emit(args: argparse.Namespace, data, columns: tuple[str, ...] | None = None) -> None:
    """Print `data` as --format asks: json, yaml, or a table (rows of dicts)."""
    import pandas as pd
    import yaml

    if args.format == "json":
        print(json.dumps(data, indent=2, default=str))
    elif args.format == "yaml":
        print(yaml.safe_dump(json.loads(json.dumps(data, default=str)), sort_keys=False), end="")
    elif not data:
        print("(no studies)")
    else:
        print(pd.DataFrame(data, columns=list(columns) if columns else None).to_string(index=False))
