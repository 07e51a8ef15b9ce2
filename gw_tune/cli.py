"""The `gw-tune` command: a thin layer over `agent`, `tuning` and `reports`.

Data goes to stdout, progress and logs to stderr. Exit codes: 0 success, 1 runtime error,
2 usage or configuration error; errors print one `Error: …` line (a traceback only with --debug).
The commands live in `_simulate`, `_tuning`, `_reports` and `_ablate`; this module builds the
parser.
"""

from __future__ import annotations

import argparse
import inspect
import sys
from collections.abc import Sequence

from gw_tune import __version__
from gw_tune import _ablate
from gw_tune._base import COMMANDS as _COMMANDS
from gw_tune._base import Command, UsageError
from gw_tune._reports import cmd_compare, cmd_dashboard, cmd_export, cmd_report, cmd_validate
from gw_tune._simulate import cmd_simulate
from gw_tune._tuning import cmd_confirm, cmd_run, cmd_show, cmd_studies  # noqa: F401 — registers `run`

__all__ = ["UsageError", "build_parser", "main"]


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # one line, exit 2, like every other usage error
        raise UsageError(f"{message} (see `{self.prog} --help`)")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="gw-tune", formatter_class=argparse.RawDescriptionHelpFormatter,
                     description="Tune and track the global-workspace agent of Garrido-Merchán, "
                                 "Molina and Mendoza (2020).\nWithout a COMMAND it runs a study: "
                                 "gw-tune --study final --trials 200",
                     epilog="Exit codes: 0 success, 1 runtime error, 2 usage or configuration "
                            "error.\nEach COMMAND has its own --help.")
    parser.add_argument("--version", action="version", version=f"gw-tune {__version__}")
    parser.add_argument("--study", metavar="NAME|FILE.yaml",
                        help="run this study: a shipped name (final, smoke, …) or a YAML file")
    parser.add_argument("--trials", type=int, default=200, metavar="N",
                        help="complete trials the study should hold in total (default: 200)")
    parser.add_argument("--workers", type=int, default=1, metavar="K",
                        help="worker processes on the same storage (default: 1)")
    parser.add_argument("--no-confirm", action="store_true",
                        help="skip the confirmation race after the search (the pick then comes "
                             "from the study's selection rule, unconfirmed)")
    _add_storage(parser)
    _add_common(parser)
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)

    p = sub.add_parser("simulate", help=cmd_simulate.__doc__.split("\n")[0],
                       description=inspect.cleandoc(cmd_simulate.__doc__),
                       formatter_class=argparse.RawDescriptionHelpFormatter)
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

    p = sub.add_parser("ablate", help=_ablate.cmd_ablate.__doc__.split("\n")[0],
                       description=inspect.cleandoc(_ablate.cmd_ablate.__doc__),
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    _ablate.add_arguments(p)
    _add_storage(p)
    _add_common(p)

    p = sub.add_parser("studies", help=cmd_studies.__doc__, description=cmd_studies.__doc__)
    _add_storage(p)
    _add_format(p)
    _add_common(p)

    p = sub.add_parser("show", help=cmd_show.__doc__, description=cmd_show.__doc__)
    _add_study(p)
    _add_storage(p)
    _add_format(p)
    _add_common(p)

    p = sub.add_parser("confirm", help=cmd_confirm.__doc__, description=cmd_confirm.__doc__)
    _add_study(p)
    _add_storage(p)
    p.add_argument("--blocks", type=int, metavar="N",
                   help="the race's budget in blocks (default: the study's `confirm.blocks`; "
                        "more extends a finished race)")
    _add_common(p)

    p = _stored_study_parser(sub, "report", cmd_report)
    p.add_argument("--out", metavar="DIR", help="report directory (default: runs/STUDY/report)")
    _add_common(p)

    p = _stored_study_parser(sub, "validate", cmd_validate)
    p.add_argument("--draws", type=int, default=20, metavar="D",
                   help="held-out draws of the environments (default: 20)")
    p.add_argument("--seed", type=int, metavar="S",
                   help="suite seed of the held-out draws (default: the study's; the held-out "
                        "draws are numbered from 200000 either way)")
    p.add_argument("--format", choices=("table", "json"), default="table",
                   help="output format (default: table)")
    _add_common(p)

    p = sub.add_parser("compare", help=cmd_compare.__doc__, description=cmd_compare.__doc__)
    p.add_argument("--study", action="append", metavar="NAME",
                   help="a stored study to compare (repeat: --study A --study B)")
    p.add_argument("--benchmark", metavar="FILE.yaml",
                   help="run (or resume) a tuner benchmark instead, e.g. studies/benchmark.yaml")
    p.add_argument("--storage", action="append", metavar="URL",
                   help="where the studies are: once for all, or once per --study in the same "
                        "order (journal path or RDB URL; default: runs/gw-tune.journal)")
    p.add_argument("--draws", type=int, default=20, metavar="D",
                   help="held-out draws of each study's suite (default: 20; a benchmark sets "
                        "its own)")
    p.add_argument("--out", metavar="DIR",
                   help="output directory (default: runs/compare, or runs/BENCHMARK)")
    p.add_argument("--format", choices=("table", "csv", "json"),
                   help="print the comparison table in this format instead of writing the directory")
    _add_common(p)

    p = _stored_study_parser(sub, "export", cmd_export)
    p.add_argument("-o", "--output", required=True, metavar="FILE.yaml",
                   help="where to write the parameter file (- for stdout)")
    _add_common(p)

    p = sub.add_parser("dashboard", help=cmd_dashboard.__doc__, description=cmd_dashboard.__doc__)
    _add_study(p)
    _add_storage(p)
    p.add_argument("--port", type=int, default=8080, help="port on 127.0.0.1 (default: 8080)")
    _add_common(p)
    return parser


def _stored_study_parser(sub, name: str, func: Command) -> argparse.ArgumentParser:
    """A subcommand on one stored study and its chosen trial: --study, --storage, --trial."""
    parser = sub.add_parser(name, help=func.__doc__, description=func.__doc__)
    _add_study(parser)
    _add_storage(parser)
    parser.add_argument("--trial", type=int, metavar="N",
                        help="use trial N instead of the confirmation race's pick")
    return parser


def _add_study(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--study", required=True, metavar="NAME",
                        help="the study's name (as in its YAML file's `name`)")


def _add_storage(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--storage", metavar="URL", default=None,
                        help="an Optuna storage: a journal file path or an RDB URL such as "
                             "postgresql+psycopg2://user@host/db (default: runs/gw-tune.journal)")


def _add_format(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--format", choices=("table", "json", "yaml"), default="table",
                        help="output format (default: table)")


def _add_common(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("-q", "--quiet", action="store_true", default=argparse.SUPPRESS,
                        help="no progress or log lines on stderr")
    parser.add_argument("--debug", action="store_true", default=argparse.SUPPRESS,
                        help="show a traceback on errors")


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    debug = "--debug" in argv
    if debug:  # Optuna's own log lines (tracebacks of failed trials included) come back
        import optuna

        import tuning._run  # noqa: F401 — it quietens Optuna on import

        optuna.logging.set_verbosity(optuna.logging.WARNING)
    try:
        args = build_parser().parse_args(argv)
        args.quiet = getattr(args, "quiet", False)
        _one_line_warnings(args.quiet)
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
        if isinstance(exc, _config_error()):  # a bad study file, name or storage, found late
            print(f"Error: {' '.join(str(exc).split())}", file=sys.stderr)
            return 2
        kind = "" if isinstance(exc, (RuntimeError, LookupError, OSError)) else f"{type(exc).__name__}: "
        print(f"Error: {kind}{' '.join(str(exc).split())}", file=sys.stderr)
        return 1


def _one_line_warnings(quiet: bool) -> None:
    """Library warnings (Optuna's out-of-range baseline, …) as one `warning:` line; none with -q."""
    import warnings

    warnings.formatwarning = lambda message, *_args, **_kwargs: f"warning: {message}\n"
    if quiet:
        warnings.simplefilter("ignore")


def _config_error() -> type[Exception] | tuple[()]:
    """tuning's ConfigError, if tuning was imported (only then can one have been raised)."""
    return getattr(sys.modules.get("tuning._spec"), "ConfigError", ())


if __name__ == "__main__":
    sys.exit(main())
