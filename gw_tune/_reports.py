"""Commands on a stored study's chosen trial: `report`, `validate`, `export`, `dashboard`."""

from __future__ import annotations

import argparse
import contextlib
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from gw_tune._base import command, emit, log, read_storage, records, usage_error


def _stored(args: argparse.Namespace) -> tuple[Any, Any, Any]:
    """(study, its stored spec, the chosen trial) for report, validate, export and ablate."""
    from tuning import choice_text, choose

    study, spec = _stored_study(args, args.study, args.storage)
    chosen = choose(study, spec.selection, args.trial)
    log(args, f"trial {chosen.number}: {choice_text(study, spec, args.trial)}")
    return study, spec, chosen


def _stored_study(args: argparse.Namespace, name: str, url: str | None) -> tuple[Any, Any]:
    """(study, its stored spec) of study `name` in the storage at `url`."""
    from tuning import load, snapshot, stored_spec

    study = load(read_storage(args, url), name)  # StudyNotFound: one line, exit 1
    return snapshot(study), stored_spec(study)  # NotAGwTuneStudy: one line, exit 1


@command
def cmd_report(args: argparse.Namespace) -> int:
    """Write a study's report directory (CSV tables, PNG plots, index.html) and print its path."""
    from reports import write_report

    study, spec, chosen = _stored(args)
    out = Path(args.out) if args.out else Path("runs") / study.study_name / "report"
    log(args, f"report on study `{study.study_name}`, chosen trial {chosen.number}, into {out}")
    try:
        report = write_report(study, spec, chosen, out, trial_override=args.trial,
                              log=lambda m: log(args, m))
    except OSError as exc:
        raise RuntimeError(f"cannot write the report to {out}: {exc.strerror or exc}") from None
    for note in report.notes:
        log(args, f"note: {note}")
    if args.track:
        from gw_tune._tuning import _track_uri
        from tracking import attach_report
        from tuning import mask_uri

        uri = _track_uri(args.track)
        if uri is not None:
            run = attach_report(uri, study, spec, report.directory)
            log(args, f"report attached to the study's MLflow run {run} at {mask_uri(uri)}")
    print((report.directory / "index.html").resolve())
    return 0


@command
def cmd_validate(args: argparse.Namespace) -> int:
    """Re-run the chosen set and the paper's sets on fresh draws the study never used."""
    from reports import check_draws, held_out_test

    study, spec, chosen = _stored(args)
    check_draws(args.draws)
    result = held_out_test(study, spec, chosen.number, draws=args.draws, seed=args.seed,
                           log=lambda m: log(args, m))
    log(args, f"study `{study.study_name}`, trial {chosen.number}: held-out draws "
        f"{result.draws[0]}-{result.draws[-1]} of seed {result.seed} (the search used draws 0-"
        f"{spec.suite.draws - 1}, the confirmation race draws from 100000)")
    emit(args, {"study": study.study_name, "trial": chosen.number, "seed": result.seed,
                "draws": list(result.draws),
                "per_draw": result.per_draw.to_dict(orient="records"),
                "differences": result.differences.to_dict(orient="records"),
                "death_rates": result.death_rates.to_dict(orient="records"),
                "sentence": result.sentence, "headline": result.headline()},
         lambda: _validation_table(result), rows=result.per_draw)
    return 0


def _validation_table(result: Any) -> None:
    import pandas as pd

    with pd.option_context("display.width", 200, "display.max_columns", 20):
        print("chosen − paper-final, paired over draws (two-sided t-test, 95 % CI; detectable: "
              "the difference these draws find at 80 % power; per draw: --format csv):")
        print(result.differences.to_string(index=False, float_format=lambda x: f"{x:.4f}"))
        print("\ndeath rates (exact 95 % CI):")
        print(result.death_rates.to_string(index=False, float_format=lambda x: f"{x:.4f}"))
    print(f"\n{result.sentence}\n\n{result.headline()}")


@command
def cmd_compare(args: argparse.Namespace) -> int:
    """Put stored studies side by side (each one's pick tested on held-out draws against
    paper-final), or run a tuner benchmark with --benchmark."""
    from reports import CompareEntry, check_draws, compare, comparison_labels, write_comparison
    from tuning import describe

    if args.benchmark:
        return _benchmark(args)
    if not args.study:
        raise usage_error("give the studies to compare: --study A --study B, or --benchmark "
                          "FILE.yaml (see --help)")
    check_draws(args.draws)  # before the studies are looked up
    urls = args.storage or [None]
    if len(urls) == 1:
        urls = urls * len(args.study)
    if len(urls) != len(args.study):
        raise usage_error(f"give one --storage for every study, or one for all: got {len(urls)} "
                          f"for {len(args.study)} studies")
    loaded = [_stored_study(args, name, url) for name, url in zip(args.study, urls, strict=True)]
    wheres = [describe(url) for url in urls]
    entries = [CompareEntry(label, study, spec, where) for label, (study, spec), where
               in zip(comparison_labels(args.study, wheres), loaded, wheres, strict=True)]
    result = compare(entries, draws=args.draws, log=lambda m: log(args, m))
    if args.format:
        _print_table(args, result.table)
        return 0
    out = Path(args.out) if args.out else Path("runs") / "compare"
    try:
        write_comparison(result, out)
    except OSError as exc:
        raise RuntimeError(f"cannot write the comparison to {out}: {exc.strerror or exc}") from None
    print((out / "index.html").resolve())
    return 0


def _benchmark(args: argparse.Namespace) -> int:
    """`compare --benchmark FILE.yaml`: run or resume the tuner benchmark; write or print it."""
    import sys
    import time

    from reports import analyse_benchmark, benchmark_held_out, write_benchmark
    from tuning import describe, load_benchmark, run_benchmark

    if args.study:
        raise usage_error("--benchmark runs its own studies: give --study or --benchmark, not both")
    if args.storage and len(args.storage) > 1:
        raise usage_error("--benchmark keeps its studies in one storage: give --storage once")
    url = args.storage[0] if args.storage else None
    bench = load_benchmark(args.benchmark)
    where = describe(url)
    for sampler in bench.skipped:
        log(args, f"{sampler} is left out: it needs PyTorch (pip install -e '.[gp]')")
    log(args, f"benchmark `{bench.name}` ({args.benchmark}): {len(bench.studies())} studies in "
        f"{where}")
    start = time.perf_counter()
    try:
        found = run_benchmark(bench, url, held_out=benchmark_held_out,
                              log=lambda m: log(args, m))
    except KeyboardInterrupt:
        print("Error: interrupted; what finished is stored: run the same command to continue",
              file=sys.stderr)
        return 130
    result = analyse_benchmark(bench, found)
    seconds = time.perf_counter() - start
    log(args, f"benchmark `{bench.name}`: {seconds:.1f} s")
    if args.format:
        _print_table(args, result.table)
        return 0
    out = Path(args.out) if args.out else Path("runs") / bench.name
    try:
        write_benchmark(bench, result, out, seconds)
    except OSError as exc:
        raise RuntimeError(f"cannot write the benchmark to {out}: {exc.strerror or exc}") from None
    print((out / "index.html").resolve())
    return 0


def _print_table(args: argparse.Namespace, table: Any) -> None:
    """A comparison table on stdout: csv, json or yaml records (full precision, NaN as null), or
    one column per study (table)."""
    import pandas as pd

    def transposed() -> None:
        with pd.option_context("display.width", 250, "display.max_columns", 50,
                               "display.max_rows", 200, "display.max_colwidth", 60):
            print(table.set_index(table.columns[0]).T.to_string(
                float_format=lambda x: f"{x:.4f}"))

    emit(args, records(table), transposed, rows=table)


@command
def cmd_export(args: argparse.Namespace) -> int:
    """Write the chosen parameter set (with its provenance) as a YAML file."""
    from reports import export_document, write_export

    study, _, chosen = _stored(args)
    text = export_document(study, chosen)
    if args.output == "-":
        print(text, end="")
        return 0
    try:
        write_export(Path(args.output), text)  # RefusedOutput: a ConfigError, exit 2
    except OSError as exc:
        raise RuntimeError(f"cannot write {args.output}: {exc.strerror or exc}") from None
    log(args, f"trial {chosen.number} of study `{study.study_name}` written to {args.output}")
    return 0


@command
def cmd_dashboard(args: argparse.Namespace) -> int:
    """Serve optuna-dashboard on the study's storage at 127.0.0.1 (Ctrl-C stops it)."""
    try:
        import optuna_dashboard
    except ImportError:
        raise usage_error("`gw-tune dashboard` needs the `dashboard` extra (optuna-dashboard): "
                          "pip install -e '.[dashboard]'") from None

    from gw_tune._dashboard import serve
    from tuning import load

    if not 0 < args.port < 65536:
        raise usage_error(f"--port must be between 1 and 65535, got {args.port}")
    storage = read_storage(args)
    study_id = load(storage, args.study)._study_id  # StudyNotFound: one line, exit 1
    try:
        server = serve(optuna_dashboard.wsgi(storage), args.port)
    except OSError as exc:
        raise RuntimeError(f"cannot listen on 127.0.0.1:{args.port}: "
                           f"{exc.strerror or exc}") from None
    print(f"http://127.0.0.1:{args.port}/dashboard/studies/{study_id}", flush=True)
    log(args, "optuna-dashboard ignores Optuna 5 constraints (its Pareto view includes infeasible "
        "trials): the report is the authoritative view")
    try:
        with _stopped_by_signals(server):
            server.serve_forever()
    except KeyboardInterrupt:
        pass
    finally:
        server.server_close()
    return 0


@contextlib.contextmanager
def _stopped_by_signals(server: Any) -> Iterator[None]:
    """Ctrl-C and SIGTERM stop the server once its request is answered: wsgiref's handler
    swallows whatever a request raises, KeyboardInterrupt too, so a signal that raises one
    mid-request was lost (and the server kept serving)."""
    import signal
    import threading

    def stop(_signum: int, _frame: object) -> None:
        threading.Thread(target=server.shutdown, daemon=True).start()  # not from this thread

    previous = {sig: signal.signal(sig, stop) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
