"""The `gw-tune` command: a thin layer over `agent`, `tuning` and `reports`.

Data goes to stdout, progress and logs to stderr. Exit codes: 0 success, 1 runtime error,
2 usage or configuration error (the libraries' `ConfigError`); errors print one `Error: …` line
(a traceback only with --debug). The commands live in `_simulate`, `_tuning` and `_reports`; this
module builds the parser, each shared option defined once below.
"""

from __future__ import annotations

import argparse
import inspect
import sys
from collections.abc import Sequence

from gw_tune import __version__
from gw_tune._base import COMMANDS as _COMMANDS
from gw_tune._base import Command, usage_error
from gw_tune._reports import cmd_dashboard, cmd_export, cmd_report, cmd_validate
from gw_tune._simulate import cmd_simulate
from gw_tune._tuning import cmd_confirm, cmd_run, cmd_show, cmd_studies

__all__ = ["build_parser", "main"]


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # type: ignore[override]  # one line, exit 2
        raise usage_error(f"{message} (see `{self.prog} --help`)")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="gw-tune", formatter_class=argparse.RawDescriptionHelpFormatter,
                     description="Tune and track the global-workspace agent of Garrido-Merchán, "
                                 "Molina and Mendoza (2020).\nWithout a COMMAND it runs a study, "
                                 "as `run` does: gw-tune --study final --trials 200",
                     epilog="Exit codes: 0 success, 1 runtime error, 2 usage or configuration "
                            "error.\nEach COMMAND has its own --help.")
    parser.add_argument("--version", action="version", version=f"gw-tune {__version__}")
    _add_run_options(parser)
    _add_storage(parser)
    _add_common(parser)
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)

    p = _subcommand(sub, "run", cmd_run)
    _add_run_options(p, defaults=False)  # the top level's defaults hold
    _add_storage(p)

    p = _subcommand(sub, "simulate", cmd_simulate)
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
    _add_format(p, csv=True)

    p = _subcommand(sub, "studies", cmd_studies)
    _add_storage(p)
    _add_format(p, csv=True)

    p = _subcommand(sub, "show", cmd_show)
    _add_stored_study(p)
    _add_format(p)

    p = _subcommand(sub, "confirm", cmd_confirm)
    _add_stored_study(p)
    p.add_argument("--blocks", type=int, metavar="N",
                   help="the race's budget in blocks (default: the study's `confirm.blocks`; "
                        "more extends a finished race)")

    p = _subcommand(sub, "report", cmd_report)
    _add_stored_study(p, trial=True)
    p.add_argument("--out", metavar="DIR", help="report directory (default: runs/STUDY/report)")

    p = _subcommand(sub, "validate", cmd_validate)
    _add_stored_study(p, trial=True)
    p.add_argument("--draws", type=int, default=20, metavar="D",
                   help="held-out draws of the environments (default: 20)")
    p.add_argument("--seed", type=int, metavar="S",
                   help="suite seed of the held-out draws (default: the study's; the held-out "
                        "draws are numbered from 200000 either way)")
    _add_format(p)

    p = _subcommand(sub, "export", cmd_export)
    _add_stored_study(p, trial=True)
    p.add_argument("-o", "--output", required=True, metavar="FILE.yaml",
                   help="where to write the parameter file (- for stdout)")

    p = _subcommand(sub, "dashboard", cmd_dashboard)
    _add_stored_study(p)
    p.add_argument("--port", type=int, default=8080, help="port on 127.0.0.1 (default: 8080)")
    return parser


# ----------------------------------------------------------------------------- the shared options

def _subcommand(sub: argparse._SubParsersAction, name: str, func: Command) -> argparse.ArgumentParser:
    """The parser of command `name`: its help from `func`'s docstring, -q and --debug."""
    doc = inspect.cleandoc(func.__doc__ or "")
    parser = sub.add_parser(name, help=doc.split("\n")[0], description=doc,
                            formatter_class=argparse.RawDescriptionHelpFormatter)
    _add_common(parser)
    return parser


def _add_run_options(parser: argparse.ArgumentParser, *, defaults: bool = True) -> None:
    """The main job's options, at the top level (with their defaults) and under `run` (without,
    so that `gw-tune --trials 5 run --study x` keeps the 5)."""
    def default(value: object) -> object:
        return value if defaults else argparse.SUPPRESS

    parser.add_argument("--study", metavar="NAME|FILE.yaml", default=default(None),
                        help="the study file to run: a shipped study's name (final, smoke, …) or "
                             "a path to a YAML file. (The other commands' --study is the name the "
                             "study is stored under: the file's `name`.)")
    parser.add_argument("--trials", type=int, default=default(200), metavar="N",
                        help="complete trials the study should hold in total (default: 200)")
    parser.add_argument("--workers", type=int, default=default(1), metavar="K",
                        help="worker processes on the same storage (default: 1)")
    parser.add_argument("--no-confirm", action="store_true", default=default(False),
                        help="skip the confirmation race after the search (the pick then comes "
                             "from the study's selection rule, unconfirmed)")


def _add_stored_study(parser: argparse.ArgumentParser, *, trial: bool = False) -> None:
    """A command on one stored study: --study NAME and --storage (and --trial, with `trial`)."""
    parser.add_argument("--study", required=True, metavar="NAME",
                        help="a stored study's name: the `name` in its study file, as "
                             "`gw-tune studies` lists it (not a file)")
    _add_storage(parser)
    if trial:
        parser.add_argument("--trial", type=int, metavar="N",
                            help="use trial N instead of the confirmation race's pick")


def _add_storage(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--storage", metavar="URL", default=argparse.SUPPRESS,
                        help="an Optuna storage: a journal file path or an RDB URL such as "
                             "postgresql+psycopg2://user@host/db (default: runs/gw-tune.journal)")


def _add_format(parser: argparse.ArgumentParser, *, csv: bool = False) -> None:
    """--format: json and yaml print the command's data, table its own layout; csv, for the
    commands whose data is one table."""
    choices = ("table", "csv", "json", "yaml") if csv else ("table", "json", "yaml")
    parser.add_argument("--format", choices=choices, default="table",
                        help=f"output format: {', '.join(choices)} (default: table)")


def _add_common(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("-q", "--quiet", action="store_true", default=argparse.SUPPRESS,
                        help="no progress or log lines on stderr")
    parser.add_argument("--debug", action="store_true", default=argparse.SUPPRESS,
                        help="show a traceback on errors")


# ----------------------------------------------------------------------------- running a command

def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    debug = "--debug" in argv
    try:
        args = build_parser().parse_args(argv)
        args.quiet = getattr(args, "quiet", False)
        args.storage = getattr(args, "storage", None)
        _library_output(args.quiet, debug)
        return _COMMANDS[args.command or "run"](args)
    except KeyboardInterrupt:
        print("Error: interrupted", file=sys.stderr)
        return 130
    except Exception as exc:  # noqa: BLE001 — the one place that turns failures into exit codes
        if debug:
            raise
        config = isinstance(exc, _config_error())  # bad input: an option, a file, a name
        kind = "" if config or isinstance(exc, (RuntimeError, LookupError, OSError)) \
            else f"{type(exc).__name__}: "
        print(f"Error: {kind}{' '.join(str(exc).split())}", file=sys.stderr)
        return 2 if config else 1


def _config_error() -> type[Exception] | tuple[()]:
    """The libraries' ConfigError, if they were imported (only then can one have been raised)."""
    return getattr(sys.modules.get("agent"), "ConfigError", ())


def _library_output(quiet: bool, debug: bool) -> None:
    """What the libraries may print, for this process and the workers it forks.

    Optuna logs each failed trial with a traceback at WARNING; gw-tune prints one line per failure
    instead, so Optuna logs errors only (`--debug` turns its warnings back on). Library warnings
    (Optuna's out-of-range baseline, …) print as one `warning:` line; none with -q; Optuna's
    ExperimentalWarning for features gw-tune relies on, never.
    """
    import warnings

    import optuna

    optuna.logging.set_verbosity(optuna.logging.WARNING if debug else optuna.logging.ERROR)
    warnings.formatwarning = lambda message, *_args, **_kwargs: f"warning: {message}\n"
    warnings.filterwarnings("ignore", category=optuna.exceptions.ExperimentalWarning)
    if quiet:
        warnings.simplefilter("ignore")


if __name__ == "__main__":
    sys.exit(main())
