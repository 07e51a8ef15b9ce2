"""The `gw-tune` command: a thin layer over `agent`, `tuning` and `reports`.

Data goes to stdout, progress and logs to stderr. Exit codes: 0 success, 1 runtime error,
2 usage or configuration error; errors print one `Error: …` line (a traceback only with --debug).
"""

from __future__ import annotations

import argparse
import inspect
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
    """Run a parameter set on the nine-environment suite and print the paper's table.

    table: one row per environment (means over the draws; deaths counted) and a MEAN row;
    csv and json: one row per (draw, environment) run.
    """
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


# ----------------------------------------------------------------------------- tuning

def _spec(args: argparse.Namespace):
    from tuning import load_study

    try:
        return load_study(args.study)
    except ValueError as exc:
        raise UsageError(str(exc)) from None


def _storage(args: argparse.Namespace):
    """The storage of a command that only reads: it must exist already."""
    from tuning import open_storage

    try:
        return open_storage(args.storage, create=False)
    except ValueError as exc:
        raise UsageError(str(exc)) from None


@command
def cmd_run(args: argparse.Namespace) -> int:
    """Run a study until it holds --trials complete trials (the main job)."""
    from tuning import ConfigError, build_sampler, describe, run_study
    from tuning._progress import Progress
    from tuning._run import last_failure

    if args.study is None:
        raise UsageError("give a study: gw-tune --study final --trials 200 (or a COMMAND; see --help)")
    if args.trials < 1 or args.workers < 1:
        raise UsageError(f"--trials and --workers must be >= 1, got {args.trials} and {args.workers}")
    spec = _spec(args)
    try:
        build_sampler(spec.sampler, 0)
    except ConfigError as exc:
        raise UsageError(f"{spec.path}: {exc}") from None
    _log(args, f"study `{spec.name}` ({spec.path}, fingerprint {spec.fingerprint}) in "
               f"{describe(args.storage)}")
    wanted = args.trials if spec.search else 1
    if wanted < args.trials:
        _log(args, f"study `{spec.name}` searches nothing: one trial is all it needs")
    progress = None if args.quiet else Progress(wanted)
    try:
        result = run_study(spec, storage_url=args.storage, trials=args.trials, workers=args.workers,
                           log=lambda m: _log(args, m), progress=progress)
    except ConfigError as exc:
        raise UsageError(str(exc)) from None
    except KeyboardInterrupt:
        print("Error: interrupted; the study is stored: run the same command to continue",
              file=sys.stderr)
        return 130
    if progress is not None and result.new_complete:
        progress(result.study, time.perf_counter() - result.elapsed,
                 result.complete - result.new_complete, force=True)
    overhead = result.elapsed - result.objective_time / max(args.workers, 1)
    _log(args, f"{result.new_complete} new complete trials in {result.elapsed:.1f} s "
               f"(objective {result.objective_time:.1f} s of worker time; "
               f"sampler, storage and start-up ~{max(overhead, 0):.1f} s of wall time)")
    print(f"study `{spec.name}`: {result.complete} complete, {result.failed} failed; "
          f"stored in {describe(args.storage)}")
    if result.complete < wanted:
        raise RuntimeError(f"the study stopped at {result.complete} of {wanted} complete trials; "
                           f"last failure: {last_failure(result.study)}")
    return 0


@command
def cmd_studies(args: argparse.Namespace) -> int:
    """List the studies in a storage with their trial counts."""
    from tuning import list_studies

    rows = list_studies(_storage(args))
    _emit(args, rows, columns=("study", "complete", "failed", "running", "waiting", "feasible",
                               "fingerprint"))
    return 0


@command
def cmd_show(args: argparse.Namespace) -> int:
    """Summarise one stored study: fingerprint, provenance, counts and the feasible Pareto set."""
    from tuning import StudyNotFound, load, summary

    try:
        study = load(_storage(args), args.study)
    except StudyNotFound as exc:
        raise RuntimeError(exc.args[0]) from None
    info = summary(study)
    if args.format != "table":
        _emit(args, info)
        return 0
    prov = info["provenance"] or {}
    counts = ", ".join(f"{k} {v}" for k, v in info["counts"].items() if v)
    print(f"study        {info['study']}\nfingerprint  {info['fingerprint']}\n"
          f"objectives   {', '.join(f'{m} ({d})' for m, d in zip(info['metrics'] or [], info['directions']))}\n"
          f"trials       {counts}\n"
          f"created      {prov.get('date')} on {prov.get('host')} by gw-tune {prov.get('gw_tune')} "
          f"(commit {prov.get('git_commit')}, Python {prov.get('python')})\n"
          f"sessions     {len(info['sessions'])}")
    print("\nfeasible Pareto set:")
    if not info["pareto"]:
        print("  (none)")
    for row in info["pareto"]:
        values = ", ".join(f"{k} {v:.4f}" for k, v in row.items()
                           if k in (info["metrics"] or []) and v is not None)
        tag = f" [{row['baseline']}]" if row["baseline"] else ""
        print(f"  trial {row['trial']}{tag}: {values}, deaths {row['deaths']:.0f}")
    return 0


def _emit(args: argparse.Namespace, data, columns: tuple[str, ...] | None = None) -> None:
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


# ----------------------------------------------------------------------------- reports

def _stored(args: argparse.Namespace):
    """(study, its stored spec, the chosen trial) for report, validate and export."""
    from reports import choose
    from tuning import StudyNotFound, load
    from tuning._run import stored_spec

    try:
        study = load(_storage(args), args.study)
    except StudyNotFound as exc:
        raise RuntimeError(exc.args[0]) from None
    try:
        spec = stored_spec(study)
    except ValueError as exc:
        raise RuntimeError(str(exc)) from None
    return study, spec, choose(study, spec.selection, args.trial)


@command
def cmd_report(args: argparse.Namespace) -> int:
    """Write a study's report directory (CSV tables, PNG plots, index.html) and print its path."""
    from reports._report import write_report

    study, spec, chosen = _stored(args)
    out = Path(args.out) if args.out else Path("runs") / study.study_name / "report"
    _log(args, f"report on study `{study.study_name}`, chosen trial {chosen.number}, into {out}")
    try:
        report = write_report(study, spec, chosen, out, trial_override=args.trial,
                              log=lambda m: _log(args, m))
    except OSError as exc:
        raise RuntimeError(f"cannot write the report to {out}: {exc.strerror or exc}") from None
    for note in report.notes:
        _log(args, f"note: {note}")
    print((report.directory / "index.html").resolve())
    return 0


@command
def cmd_validate(args: argparse.Namespace) -> int:
    """Re-run the chosen set and the paper's sets on fresh draws the study never used."""
    import pandas as pd

    from agent import Params
    from reports._validate import validate
    from tuning._objective import ATTR_PARAMS

    if args.draws < 2:
        raise UsageError(f"--draws must be >= 2 (a confidence interval needs two), got {args.draws}")
    study, spec, chosen = _stored(args)
    result = validate(spec, Params(**chosen.user_attrs[ATTR_PARAMS]), draws=args.draws, seed=args.seed)
    _log(args, f"study `{study.study_name}`, trial {chosen.number}: draws {result.draws[0]}-"
               f"{result.draws[-1]} of seed {result.seed} (the study used draws 0-"
               f"{spec.suite.draws - 1} of seed {spec.suite.seed})")
    if args.format == "json":
        print(json.dumps({"study": study.study_name, "trial": chosen.number, "seed": result.seed,
                          "draws": list(result.draws),
                          "per_draw": result.per_draw.to_dict(orient="records"),
                          "differences": result.differences.to_dict(orient="records")}, indent=2))
        return 0
    with pd.option_context("display.width", 200, "display.max_columns", 20):
        print(result.per_draw.to_string(index=False, float_format=lambda x: f"{x:.4f}"))
        print("\nchosen − paper-final, paired over draws (95 % CI):")
        print(result.differences.to_string(index=False, float_format=lambda x: f"{x:.4f}"))
    return 0


@command
def cmd_export(args: argparse.Namespace) -> int:
    """Write the chosen parameter set (with its provenance) as a YAML file."""
    from reports import export_document

    study, _, chosen = _stored(args)
    text = export_document(study, chosen)
    if args.output == "-":
        print(text, end="")
        return 0
    try:
        Path(args.output).write_text(text)
    except OSError as exc:
        raise RuntimeError(f"cannot write {args.output}: {exc.strerror or exc}") from None
    _log(args, f"trial {chosen.number} of study `{study.study_name}` written to {args.output}")
    return 0


@command
def cmd_dashboard(args: argparse.Namespace) -> int:
    """Serve optuna-dashboard on the study's storage at 127.0.0.1 (Ctrl-C stops it)."""
    from wsgiref.simple_server import WSGIRequestHandler, make_server

    import optuna_dashboard

    from tuning import StudyNotFound, load

    if not 0 < args.port < 65536:
        raise UsageError(f"--port must be between 1 and 65535, got {args.port}")
    storage = _storage(args)
    try:
        study_id = load(storage, args.study)._study_id
    except StudyNotFound as exc:
        raise RuntimeError(exc.args[0]) from None

    class Quiet(WSGIRequestHandler):
        def log_message(self, *_args) -> None:  # no access log on stderr
            pass

    try:
        server = make_server("127.0.0.1", args.port, optuna_dashboard.wsgi(storage), handler_class=Quiet)
    except OSError as exc:
        raise RuntimeError(f"cannot listen on 127.0.0.1:{args.port}: {exc.strerror or exc}") from None
    print(f"http://127.0.0.1:{args.port}/dashboard/studies/{study_id}", flush=True)
    _log(args, "optuna-dashboard ignores Optuna 5 constraints (its Pareto view includes infeasible "
               "trials): the report is the authoritative view")
    try:
        server.serve_forever()
    except KeyboardInterrupt:
        pass
    finally:
        server.server_close()
    return 0


# ----------------------------------------------------------------------------- parser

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

    p = sub.add_parser("studies", help=cmd_studies.__doc__, description=cmd_studies.__doc__)
    _add_storage(p)
    _add_format(p)
    _add_common(p)

    p = sub.add_parser("show", help=cmd_show.__doc__, description=cmd_show.__doc__)
    _add_study(p)
    _add_storage(p)
    _add_format(p)
    _add_common(p)

    p = _stored_study_parser(sub, "report", cmd_report)
    p.add_argument("--out", metavar="DIR", help="report directory (default: runs/STUDY/report)")
    _add_common(p)

    p = _stored_study_parser(sub, "validate", cmd_validate)
    p.add_argument("--draws", type=int, default=5, metavar="D",
                   help="fresh draws of the environments (default: 5, as the paper's results_eval)")
    p.add_argument("--seed", type=int, metavar="S",
                   help="suite seed of the fresh draws (default: the study's, after its draws)")
    p.add_argument("--format", choices=("table", "json"), default="table",
                   help="output format (default: table)")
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
                        help="use trial N instead of the study's selection rule")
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
        kind = "" if isinstance(exc, (RuntimeError, LookupError, OSError)) else f"{type(exc).__name__}: "
        print(f"Error: {kind}{' '.join(str(exc).split())}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
