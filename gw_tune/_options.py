"""The options several commands share, each defined once; `cli.build_parser` puts them together.

`--study` means two things: the main job (`gw-tune [run] --study …`) takes a study *file* (a
shipped name or a YAML path), every other command the *name* a study is stored under.
"""

from __future__ import annotations

import argparse

ABLATIONS = ("no-stm", "no-ltm", "no-memory", "no-attention-learning", "no-workspace-learning",
             "no-bottleneck", "no-feeling", "random-walk")
"""agent.ABLATIONS, for `ablate --help` without importing the model (tests/test_help.py holds
the two equal)."""

STORED_STUDY = ("a stored study's name: the `name` in its study file, as `gw-tune studies` lists "
                "it (not a file)")


def add_run_options(parser: argparse.ArgumentParser, *, defaults: bool = True) -> None:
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
    parser.add_argument("--workers", default=default("auto"), metavar="K|auto",
                        help="processes that evaluate trials (default: auto, one per usable "
                             "core); the same seed and K give the same trials")
    parser.add_argument("--no-confirm", action="store_true", default=default(False),
                        help="skip the confirmation race after the search (the pick then comes "
                             "from the study's selection rule, unconfirmed)")
    parser.add_argument("--track", metavar="URI", default=default(None),
                        help="log the study to the MLflow tracking server at URI as it runs "
                             "(default: the study file's `tracking.mlflow`, else "
                             "MLFLOW_TRACKING_URI; `off`: no tracking; needs pip install -e "
                             "'.[mlflow]')")
    add_storage(parser)


def add_stored_study(parser: argparse.ArgumentParser, *, trial: bool = False) -> None:
    """A command on one stored study: --study NAME and --storage (and --trial, with `trial`)."""
    parser.add_argument("--study", required=True, metavar="NAME", help=STORED_STUDY)
    add_storage(parser)
    if trial:
        add_trial(parser)


def add_trial(parser: argparse.ArgumentParser | argparse._ArgumentGroup) -> None:
    parser.add_argument("--trial", type=int, metavar="N",
                        help="use trial N instead of the confirmation race's pick")


def add_storage(parser: argparse.ArgumentParser, *, many: bool = False) -> None:
    """--storage URL (the journal file by default); with `many`, once per study or once for all."""
    where = ("an Optuna storage: a journal file path or an RDB URL such as "
             "postgresql+psycopg2://user@host/db (default: runs/gw-tune.journal)")
    if many:
        parser.add_argument("--storage", action="append", metavar="URL", default=argparse.SUPPRESS,
                            help=f"{where}; once for all studies, or once per --study in the "
                                 f"same order")
    else:
        parser.add_argument("--storage", metavar="URL", default=argparse.SUPPRESS, help=where)


def add_format(parser: argparse.ArgumentParser, *, csv: bool = False,
               instead_of: str | None = None) -> None:
    """--format: json and yaml print the command's data, table its own layout, csv (for commands
    whose data is one table) the table's rows. With `instead_of`, a command that writes a
    directory prints this instead (none by default)."""
    choices = ("table", "csv", "json", "yaml") if csv else ("table", "json", "yaml")
    if instead_of is None:
        parser.add_argument("--format", choices=choices, default="table",
                            help=f"output format: {', '.join(choices)} (default: table)")
    else:
        parser.add_argument("--format", choices=choices, default=None,
                            help=f"print {instead_of} in this format ({', '.join(choices)}) "
                                 f"instead of writing the directory")


def add_common(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("-q", "--quiet", action="store_true", default=argparse.SUPPRESS,
                        help="no progress or log lines on stderr")
    parser.add_argument("--debug", action="store_true", default=argparse.SUPPRESS,
                        help="show a traceback on errors")
