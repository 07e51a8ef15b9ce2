"""The `gw-tune` command: a thin layer over `agent`, `tuning` and `reports`.

Data goes to stdout, progress and logs to stderr. Exit codes: 0 success, 1 runtime error,
2 usage or configuration error; errors print one `Error: …` line (a traceback only with --debug).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path

from gw_tune import __version__


class UsageError(Exception):
    """Bad arguments or configuration: exit code 2."""


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # one line, exit 2, like every other usage error
        raise UsageError(f"{message} (see `{self.prog} --help`)")


Command = Callable[[argparse.Namespace], int]
_COMMANDS: dict[str, Command] = {}


def command(func: Command) -> Command:
    _COMMANDS[func.__name__.removeprefix("cmd_").replace("_", "-")] = func
    return func


def _log(args: argparse.Namespace, message: str) -> None:
    if not getattr(args, "quiet", False):
        print(message, file=sys.stderr, flush=True)


# ----------------------------------------------------------------------------- simulate

def _load_params(spec: str):
    from agent import Params

    if spec in Params.PRESETS:
        return Params.preset(spec)
    if spec.endswith((".yaml", ".yml")) or Path(spec).exists():
        return Params.from_yaml(spec)
    return Params.preset(spec)  # raises with a suggestion


def _env_list(text: str | None) -> tuple[str, ...]:
    from agent import SUITE
    from agent._environment import parse_name

    if text is None:
        return SUITE
    names = tuple(n.strip() for n in text.split(",") if n.strip())
    if not names:
        raise ValueError("--envs: give at least one environment name")
    for name in names:
        parse_name(name)
    return names


@command
def cmd_simulate(args: argparse.Namespace) -> int:
    """Run a parameter set on the nine-environment suite and print the paper's table."""
    from agent import SUITE_COLUMNS, run_suite
    from reports import paper_table

    try:
        params = _load_params(args.params)
        envs = _env_list(args.envs)
        if args.iterations is not None:
            params = params.replace(iterations=args.iterations)
        if args.draws < 1:
            raise ValueError(f"--draws must be >= 1, got {args.draws}")
        if args.seed < 0:
            raise ValueError(f"--seed must be >= 0, got {args.seed}")
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    _log(args, f"simulating {args.params}: {len(envs)} environments x {args.draws} draws, "
               f"T = {params.iterations}, seed {args.seed}")
    start = time.perf_counter()
    runs = run_suite(params, iterations=params.iterations, draws=args.draws, seed=args.seed,
                     envs=envs)
    _log(args, f"{len(runs)} runs in {time.perf_counter() - start:.2f} s")
    if args.format == "json":
        rows = runs[list(SUITE_COLUMNS)].to_dict(orient="records")
        print(json.dumps([{k: _plain(v) for k, v in row.items()} for row in rows], indent=2))
    elif args.format == "csv":
        print(runs.to_csv(index=False), end="")
    else:
        print(paper_table(runs).to_string(index=False, float_format=lambda x: f"{x:.4f}"))
    return 0


def _plain(value):
    """numpy scalars → Python scalars for JSON."""
    return value.item() if hasattr(value, "item") else value


# ----------------------------------------------------------------------------- parser

def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="gw-tune", description=__doc__.split("\n\n")[0],
                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--version", action="version", version=f"gw-tune {__version__}")
    _add_common(parser)
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)

    p = sub.add_parser("simulate", help=cmd_simulate.__doc__, description=cmd_simulate.__doc__)
    p.add_argument("--params", default="initial", metavar="PRESET|FILE.yaml",
                   help="initial, paper-final, paper-final-literal or a parameter YAML file "
                        "(default: initial)")
    p.add_argument("--iterations", type=int, metavar="T",
                   help="iterations per run (default: the parameter set's own)")
    p.add_argument("--draws", type=int, default=1, metavar="D",
                   help="fresh sets of the nine environments (default: 1)")
    p.add_argument("--seed", type=int, default=0, metavar="S", help="suite seed (default: 0)")
    p.add_argument("--envs", metavar="LIST",
                   help="comma-separated environments (default: all nine, e.g. ES20M5,ES100M5)")
    p.add_argument("--format", choices=("table", "csv", "json"), default="table",
                   help="output format (default: table)")
    _add_common(p)
    return parser


def _add_common(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("-q", "--quiet", action="store_true", default=argparse.SUPPRESS,
                        help="no progress or log lines on stderr")
    parser.add_argument("--debug", action="store_true", default=argparse.SUPPRESS,
                        help="show a traceback on errors")


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    debug = "--debug" in argv
    try:
        args = build_parser().parse_args(argv)
        args.quiet = getattr(args, "quiet", False)
        handler = _COMMANDS.get(args.command) if args.command else _COMMANDS.get("run")
        if handler is None:
            build_parser().print_help(sys.stderr)
            return 2
        return handler(args)
    except UsageError as exc:
        if debug:
            raise
        print(f"Error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("Error: interrupted", file=sys.stderr)
        return 130
    except Exception as exc:  # noqa: BLE001 — the one place that turns failures into exit 1
        if debug:
            raise
        print(f"Error: {type(exc).__name__}: {' '.join(str(exc).split())}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
