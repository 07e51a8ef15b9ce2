"""What every gw-tune command shares: the registry, logging, the stored-study storage and output.

The commands check only what is theirs (an option missing, a port); the libraries validate the
rest and raise `ConfigError` (exit 2) for bad input, other errors for what goes wrong at run time
(exit 1); `cli.main` maps them, and exits 2 for its own `usage_error`s too.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Callable
from typing import Any

Command = Callable[[argparse.Namespace], int]
COMMANDS: dict[str, Command] = {}


def command(func: Command) -> Command:
    """Register `cmd_NAME` as the subcommand NAME (`cmd_run` also runs when none is given)."""
    COMMANDS[func.__name__.removeprefix("cmd_").replace("_", "-")] = func
    return func


class UsageError(Exception):
    """A usage error of the command itself; exits 2 like the libraries' ConfigError (a class of
    its own, so that raising one imports no library: `gw-tune --study nosuch` answers at once)."""


def usage_error(message: str) -> Exception:
    return UsageError(message)


def log(args: argparse.Namespace, message: str) -> None:
    """A progress or log line on stderr, unless -q."""
    if not getattr(args, "quiet", False):
        print(message, file=sys.stderr, flush=True)


def read_storage(args: argparse.Namespace, *urls: str | None) -> Any:
    """The storage of a command that only reads (--storage, or the one `urls` gives): it must
    exist already."""
    from tuning import open_storage

    return open_storage(urls[0] if urls else args.storage, create=False)


def comma_list(text: str | None, default: tuple[str, ...]) -> tuple[str, ...]:
    """The names of a comma-separated option (--envs, --variants), or `default` without one;
    the library checks them."""
    if text is None:
        return default
    return tuple(name.strip() for name in text.split(",") if name.strip())


def emit(args: argparse.Namespace, data: Any, table: Callable[[], None], rows: Any = None) -> None:
    """Print `data` as --format asks: json or yaml; csv of `rows` (a DataFrame or rows of dicts;
    default: `data`); or `table()`, the command's own layout."""
    if args.format == "json":
        print(json.dumps(data, indent=2, default=_plain))
    elif args.format == "yaml":
        import yaml

        print(yaml.safe_dump(json.loads(json.dumps(data, default=_plain)), sort_keys=False), end="")
    elif args.format == "csv":
        import pandas as pd

        print(pd.DataFrame(data if rows is None else rows).to_csv(index=False), end="")
    else:
        table()


def text_table(rows: list[dict[str, Any]], columns: list[str]) -> str:
    """Rows as a plain table, every column right-aligned under its name (as pandas'
    `to_string(index=False)` prints them), without importing pandas."""
    cells = [[str(row.get(c)) for c in columns] for row in rows]
    numeric = [all(isinstance(row.get(c), (int, float)) for row in rows) for c in columns]
    widths = [max(len(c), *(len(r[i]) for r in cells)) + numeric[i]  # numbers: a sign's room
              for i, c in enumerate(columns)]
    return "\n".join(" ".join(v.rjust(w) for v, w in zip(r, widths, strict=True))
                     for r in [columns, *cells])


def records(frame: Any) -> list[dict[str, Any]]:
    """A DataFrame's rows as JSON-ready dicts: NaN becomes null, numpy scalars plain numbers."""
    rows = frame.astype(object).where(frame.notna(), None).to_dict(orient="records")
    return [{k: _plain(v) if hasattr(v, "item") else v for k, v in row.items()} for row in rows]


def _plain(value: Any) -> Any:
    """numpy scalars → Python scalars for JSON; anything else as text."""
    return value.item() if hasattr(value, "item") else str(value)
