"""The `gw-tune` command: a thin layer over `agent`, `tuning` and `reports`.

Data goes to stdout, progress and logs to stderr. Exit codes: 0 success, 1 runtime error,
2 usage or configuration error (the libraries' `ConfigError`); errors print one `Error: …` line
(a traceback only with --debug). The commands live in `_simulate`, `_tuning`, `_reports` and
`_ablate`; this module builds the parser from the options of `_options`, each defined once.
"""

from __future__ import annotations

import argparse
import inspect
import sys
from collections.abc import Sequence

from gw_tune import __version__
from gw_tune import _options as options
from gw_tune._ablate import cmd_ablate
from gw_tune._base import COMMANDS as _COMMANDS
from gw_tune._base import Command, UsageError, usage_error
from gw_tune._reports import cmd_compare, cmd_dashboard, cmd_export, cmd_report, cmd_validate
from gw_tune._simulate import cmd_simulate
from gw_tune._tuning import cmd_confirm, cmd_run, cmd_show, cmd_studies, cmd_track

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
    options.add_run_options(parser)
    options.add_common(parser)
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)

    p = _subcommand(sub, "run", cmd_run)
    options.add_run_options(p, defaults=False)  # the top level's defaults hold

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
    options.add_format(p, csv=True)

    _ablate_parser(_subcommand(sub, "ablate", cmd_ablate))

    p = _subcommand(sub, "studies", cmd_studies)
    options.add_storage(p)
    options.add_format(p, csv=True)

    p = _subcommand(sub, "show", cmd_show)
    options.add_stored_study(p)
    options.add_format(p)

    p = _subcommand(sub, "confirm", cmd_confirm)
    options.add_stored_study(p)
    p.add_argument("--blocks", type=int, metavar="N",
                   help="the race's budget in blocks (default: the study's `confirm.blocks`; "
                        "more extends a finished race)")

    p = _subcommand(sub, "report", cmd_report)
    options.add_stored_study(p, trial=True)
    p.add_argument("--out", metavar="DIR", help="report directory (default: runs/STUDY/report)")
    p.add_argument("--track", metavar="URI",
                   help="also log the study to the MLflow tracking server at URI and attach the "
                        "report directory to its run (needs pip install -e '.[mlflow]')")

    p = _subcommand(sub, "track", cmd_track)
    options.add_stored_study(p)
    p.add_argument("--to", metavar="URI",
                   help="the MLflow tracking URI, e.g. http://127.0.0.1:5000 (default: "
                        "MLFLOW_TRACKING_URI)")

    p = _subcommand(sub, "validate", cmd_validate)
    options.add_stored_study(p, trial=True)
    p.add_argument("--draws", type=int, default=200, metavar="D",  # reports.DEFAULT_DRAWS
                   help="held-out draws of the environments (default: 200; the test is "
                        "stored in the study and read back the next time)")
    p.add_argument("--seed", type=int, metavar="S",
                   help="suite seed of the held-out draws (default: the study's; the held-out "
                        "draws are numbered from 200000 either way)")
    options.add_format(p)

    p = _subcommand(sub, "compare", cmd_compare)
    p.add_argument("--study", action="append", metavar="NAME",
                   help=f"{options.STORED_STUDY}; repeat it: --study A --study B")
    p.add_argument("--benchmark", metavar="FILE.yaml",
                   help="run (or resume) a tuner benchmark instead, e.g. studies/benchmark.yaml")
    options.add_storage(p, many=True)
    p.add_argument("--draws", type=int, default=200, metavar="D",  # reports.DEFAULT_DRAWS
                   help="held-out draws of each study's suite (default: 200; a test the study "
                        "holds is read back; a benchmark sets its own)")
    p.add_argument("--out", metavar="DIR",
                   help="output directory (default: runs/compare, or runs/BENCHMARK)")
    options.add_format(p, csv=True, instead_of="the comparison table")

    p = _subcommand(sub, "export", cmd_export)
    options.add_stored_study(p, trial=True)
    p.add_argument("-o", "--output", required=True, metavar="FILE.yaml",
                   help="where to write the parameter file (- for stdout)")

    p = _subcommand(sub, "dashboard", cmd_dashboard)
    options.add_stored_study(p)
    p.add_argument("--port", type=int, default=8080, help="port on 127.0.0.1 (default: 8080)")
    return parser


def _subcommand(sub: argparse._SubParsersAction, name: str,
                func: Command) -> argparse.ArgumentParser:
    """The parser of command `name`: its help from `func`'s docstring, -q and --debug."""
    doc = inspect.cleandoc(func.__doc__ or "")
    parser = sub.add_parser(name, help=doc.split("\n")[0], description=doc,
                            formatter_class=argparse.RawDescriptionHelpFormatter)
    options.add_common(parser)
    return parser


def _ablate_parser(parser: argparse.ArgumentParser) -> None:
    from gw_tune._ablate import DEFAULT_DRAWS

    which = parser.add_mutually_exclusive_group(required=True)
    which.add_argument("--params", metavar="PRESET|FILE.yaml",
                       help="the parameter set: initial, paper-final, paper-final-literal or a "
                            "parameter YAML file (gw-tune export writes one)")
    which.add_argument("--study", metavar="NAME",
                       help=f"{options.STORED_STUDY}; the set is its pick (the confirmation "
                            f"race's, else its selection rule's), in the study's environments, T "
                            f"and suite seed")
    options.add_storage(parser)
    options.add_trial(parser)
    parser.add_argument("--draws", type=int, default=DEFAULT_DRAWS, metavar="N",
                        help=f"draws of the environments (default: {DEFAULT_DRAWS}; at least 2)")
    parser.add_argument("--seed", type=int, metavar="S",
                        help="suite seed (default: 0, or the study's)")
    parser.add_argument("--first-draw", type=int, metavar="D",
                        help="number of the first draw (default: 200000, the held-out draws that "
                             "no search or confirmation race uses)")
    parser.add_argument("--variants", metavar="LIST",
                        help=f"comma-separated variants to compare with the full model (default: "
                             f"all: {','.join(options.ABLATIONS)})")
    parser.add_argument("--envs", metavar="LIST",
                        help="comma-separated environments (default: the nine, or the study's)")
    parser.add_argument("--iterations", type=int, metavar="T",
                        help="iterations per run (default: the set's own, or the study's)")
    parser.add_argument("--out", metavar="DIR",
                        help="directory for the CSV tables, the figure and index.html (default: "
                             "runs/ablation/SET, or runs/STUDY/ablation; with --format, both)")
    options.add_format(parser, csv=True, instead_of="the summary table")


# ----------------------------------------------------------------------------- running a command

def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    debug = "--debug" in argv
    args = None
    try:
        _terminate_as_interrupt()
        args = build_parser().parse_args(argv)
        args.quiet = getattr(args, "quiet", False)
        args.storage = getattr(args, "storage", None)
        if (args.command or "run") == "run":
            _check_study_file(args.study)  # before any library is imported: a typo answers at once
        _library_output(args.quiet, debug)
        code = _COMMANDS[args.command or "run"](args)
        sys.stdout.flush()  # a closed stdout fails here, not in the interpreter's exit
        return code
    except KeyboardInterrupt:
        print("Error: interrupted", file=sys.stderr)
        return 130
    except Exception as exc:  # noqa: BLE001 — the one place that turns failures into exit codes
        if isinstance(exc, BrokenPipeError) and _stdout_closed():
            return 0  # the reader closed stdout (`gw-tune show … | head -1`): it has what it wanted
        if debug:
            raise
        config = isinstance(exc, (UsageError, *_config_error()))  # bad input: option, file, name
        kind = "" if config or isinstance(exc, (RuntimeError, LookupError, OSError)) \
            else f"{type(exc).__name__}: "
        message = (None if config else _lost_database(exc, args)) or \
            f"{kind}{' '.join(str(exc).split())}"
        print(f"Error: {_hidden(message)}", file=sys.stderr)
        return 2 if config else 1


def _lost_database(exc: Exception, args: argparse.Namespace | None) -> str | None:
    """The line for a database connection lost while a command ran (the storage's own errors
    name neither the database nor the cause), or None; `tuning` is loaded if a storage was
    opened."""
    tuning = sys.modules.get("tuning")
    reason = tuning.connection_lost(exc) if tuning is not None else None
    if tuning is None or reason is None:
        return None
    url = getattr(args, "storage", None)
    where = f" {tuning.describe(url)}" if isinstance(url, str) else ""
    return (f"lost the connection to the database{where} ({reason}); what is stored is kept: "
            f"once the database is back, run the same command to continue")


def _terminate_as_interrupt() -> None:
    """SIGTERM (`kill`, `timeout`, systemd) means what Ctrl-C means, in every phase of every
    command: KeyboardInterrupt, so each phase stops as it does on Ctrl-C (the run's record
    ended, one line, exit 130). Forked children die of it as before: `tuning` resets the handler
    in them (its `PARENT_ONLY` mark), and a child that kept it re-sends the signal to itself at
    its default. Main thread only, where Python runs signal handlers."""
    import os
    import signal
    import threading

    if threading.current_thread() is not threading.main_thread():
        return
    parent = os.getpid()

    def interrupt(signum: int, _frame: object) -> None:
        if os.getpid() != parent:
            signal.signal(signum, signal.SIG_DFL)
            os.kill(os.getpid(), signum)
            return
        raise KeyboardInterrupt

    interrupt.gw_tune_parent_only = True  # type: ignore[attr-defined]  # tuning.PARENT_ONLY
    signal.signal(signal.SIGTERM, interrupt)


def _stdout_closed() -> bool:
    """stdout is a pipe whose reader has gone; then it is pointed at /dev/null, so that the exit's
    flush of what is buffered fails no more."""
    import os
    import select

    try:
        poll = select.poll()
        poll.register(sys.stdout.fileno(), select.POLLOUT)
        closed = any(events & select.POLLERR for _, events in poll.poll(0))
    except (OSError, ValueError, AttributeError):  # not a file (captured), or closed
        return False
    if closed:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        os.close(devnull)
    return closed


def _hidden(message: str) -> str:
    """An error message with the password of any URL in it hidden (a driver's error may quote
    the URL; imported only then, to keep usage errors fast)."""
    if "://" not in message:
        return message
    from tuning import hide_passwords

    return hide_passwords(message)


def _config_error() -> tuple[type[Exception], ...]:
    """The libraries' ConfigError, if they were imported (only then can one have been raised)."""
    error = getattr(sys.modules.get("agent"), "ConfigError", None)
    return (error,) if error else ()


def _check_study_file(study: str | None) -> None:
    """The main job's study file must exist (a shipped name or a path); the library parses it."""
    import studies

    if study is None:
        raise usage_error("give a study: gw-tune --study final --trials 200 (or a COMMAND; see "
                          "--help)")
    try:
        studies.find(study)
    except studies.UnknownStudy as exc:
        raise usage_error(str(exc)) from None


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
