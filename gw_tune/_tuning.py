"""The main job and the study listings: `gw-tune [run] --study …`, `confirm`, `studies`, `show`."""

from __future__ import annotations

import argparse
import sys
import time
from typing import Any

from gw_tune._base import command, emit, log, read_storage, text_table, usage_error


@command
def cmd_run(args: argparse.Namespace) -> int:
    """Run a study until it holds --trials complete trials, then confirm its pick (the main job)."""
    from tuning import load_study, resolve_workers

    if args.study is None:
        raise usage_error("give a study: gw-tune --study final --trials 200 "
                          "(or a COMMAND; see --help)")
    spec = load_study(args.study)
    workers = resolve_workers(args.workers)
    tracker = _tracker(args, spec)
    try:
        return _run(args, spec, workers, tracker)
    finally:
        if tracker is not None:
            tracker.finish()


def _tracker(args: argparse.Namespace, spec: Any) -> Any:
    """The background MLflow logger of `--track`, the study's `tracking.mlflow` or
    MLFLOW_TRACKING_URI (None: no tracking)."""
    uri = _track_uri(getattr(args, "track", None), spec)
    if uri is None:
        return None
    from tracking import Tracker

    return Tracker(uri, spec, args.storage, warn=lambda m: log(args, f"warning: {m}"),
                   log=lambda m: log(args, m))


def _track_uri(option: str | None, spec: Any = None) -> str | None:
    """Where to track (None: nowhere); the mlflow extra must be there if anywhere."""
    import os

    if option is None and getattr(spec, "tracking", None) is None \
            and not os.environ.get("MLFLOW_TRACKING_URI"):
        return None  # no tracking asked for: the tracking package is not even imported
    from tracking import require_mlflow, tracking_uri

    uri = tracking_uri(option, spec)
    if uri is not None:
        require_mlflow()
    return uri


def _run(args: argparse.Namespace, spec: Any, workers: int, tracker: Any) -> int:
    from tuning import NothingToConfirm, Progress, describe, run_study, trial_target

    progress = None if args.quiet else Progress(trial_target(spec, args.trials))
    try:
        result = run_study(spec, storage_url=args.storage, trials=args.trials, workers=workers,
                           log=lambda m: log(args, m), progress=progress,
                           on_trial=tracker.trial_done if tracker is not None else None)
    except KeyboardInterrupt as exc:  # its text: the evaluators killed as stuck, if any
        killed = f"; {exc}" if str(exc) else ""
        print(f"Error: interrupted{killed}; the study is stored: run the same command to continue",
              file=sys.stderr)
        return 130
    if progress is not None and result.new_complete:
        progress(result.study, time.perf_counter() - result.elapsed,
                 result.complete - result.new_complete, force=True)
    overhead = result.elapsed - result.objective_time / workers
    log(args, f"{result.new_complete} new complete trials in {result.elapsed:.1f} s "
        f"(objective {result.objective_time:.1f} s of worker time; "
        f"sampler, storage and start-up ~{max(overhead, 0):.1f} s of wall time)")
    surplus = f", {result.surplus} surplus (not needed)" if result.surplus else ""
    print(f"study `{spec.name}`: {result.complete} complete, {result.failed} failed{surplus}; "
          f"stored in {describe(args.storage)}")
    if result.complete < result.target:
        raise RuntimeError(f"the study stopped at {result.complete} of {result.target} complete "
                           f"trials; last failure: {result.last_failure}")
    if not args.no_confirm:
        try:
            pick = _confirm(args, spec, result.study, blocks=None)
        except NothingToConfirm as exc:  # the search itself is done: say so, and no pick
            log(args, f"no confirmation race: {exc}")
            return 0
        _held_out(args, spec, result.study, pick.trial)
    return 0


def _held_out(args: argparse.Namespace, spec: Any, study: Any, trial: int) -> None:
    """The pick's held-out test against paper-final (stored), and its headline."""
    from reports import held_out_test

    start = time.perf_counter()
    try:
        test = held_out_test(study, spec, trial, log=lambda m: log(args, m))
    except KeyboardInterrupt:
        print("Error: interrupted during the held-out test; the study and its pick are stored: "
              "run the same command to continue", file=sys.stderr)
        raise SystemExit(130) from None
    log(args, f"held-out test: {len(test.draws)} draws, {time.perf_counter() - start:.1f} s")
    print(test.headline())


def _confirm(args: argparse.Namespace, spec: Any, study: Any, *, blocks: int | None) -> Any:
    """Run (or resume) the confirmation race, print its pick and return it."""
    from tuning import run_race

    start = time.perf_counter()
    try:
        race, pick = run_race(spec, study, blocks=blocks, log=lambda m: log(args, m))
    except KeyboardInterrupt:
        print("Error: interrupted; the finished confirmation blocks are stored: run the same "
              "command to continue", file=sys.stderr)
        raise SystemExit(130) from None
    log(args, f"confirmation: {race.blocks_run} block(s), {pick.draws} draws, "
        f"{time.perf_counter() - start:.1f} s")
    caveat = "" if pick.confident else " — NOT confidently within the constraints"
    print(f"pick: trial {pick.trial} of study `{spec.name}` ({pick.reason}){caveat}")
    return pick


@command
def cmd_confirm(args: argparse.Namespace) -> int:
    """Run, resume or extend a stored study's confirmation race and store its pick."""
    from tuning import load, stored_spec

    study = load(read_storage(args), args.study)  # StudyNotFound: one line, exit 1
    _confirm(args, stored_spec(study), study, blocks=args.blocks)
    return 0


@command
def cmd_studies(args: argparse.Namespace) -> int:
    """List the studies in a storage with their trial counts."""
    from tuning import list_studies

    rows = list_studies(read_storage(args))
    columns = ["study", "complete", "failed", "running", "waiting", "feasible", "fingerprint"]
    shown = [{**row, "fingerprint": row["fingerprint"] or "- (not gw-tune's)"} for row in rows]
    emit(args, rows, lambda: print(text_table(shown, columns) if rows else "(no studies)"))
    return 0


@command
def cmd_show(args: argparse.Namespace) -> int:
    """Summarise one stored study: fingerprint, provenance, counts and the feasible Pareto set."""
    from tuning import load, stored_spec, summary

    study = load(read_storage(args), args.study)  # StudyNotFound: one line, exit 1
    stored_spec(study)  # NotAGwTuneStudy (made by plain Optuna): one line, exit 1
    info = summary(study)
    emit(args, info, lambda: _show_table(info))
    return 0


def _show_table(info: dict[str, Any]) -> None:
    prov = info["provenance"] or {}
    counts = ", ".join(f"{k} {v}" for k, v in info["counts"].items() if v)
    objectives = ", ".join(f"{m} ({d})" for m, d in zip(info["metrics"] or [], info["directions"],
                                                         strict=False))
    if info.get("headline"):
        print(f"{info['headline']}\n")
    print(f"study        {info['study']}\nfingerprint  {info['fingerprint']}\n"
          f"objectives   {objectives}\n"
          f"trials       {counts}\n"
          f"created      {prov.get('date')} on {prov.get('host')} by gw-tune {prov.get('gw_tune')} "
          f"(commit {prov.get('git_commit')}, Python {prov.get('python')})\n"
          f"sessions     {len(info['sessions'])}")
    pick = info.get("pick")
    if pick:
        caveat = "" if pick["confident"] else " — NOT confidently within the constraints"
        print(f"pick         trial {pick['trial']} (confirmation race {pick['race']}, "
              f"{pick['blocks']} block(s), {pick['draws']} draws: {pick['reason']}){caveat}")
    else:
        print("pick         none confirmed yet (gw-tune confirm --study NAME runs the race)")
    print("\nfeasible Pareto set (search draws; feasible = not confidently over a constraint):")
    if not info["pareto"]:
        print("  (none)")
    for row in info["pareto"]:
        values = ", ".join(f"{k} {v:.4f}" for k, v in row.items()
                           if k in (info["metrics"] or []) and v is not None)
        tag = f" [{row['baseline']}]" if row["baseline"] else ""
        print(f"  trial {row['trial']}{tag}: {values}, deaths {row['deaths']:.0f}")


@command
def cmd_track(args: argparse.Namespace) -> int:
    """Log a stored study to MLflow (trials, race, pick): what is there already is not sent
    again, so it also completes a logging that fell behind."""
    from tracking import sync_study
    from tuning import load, mask_uri, stored_spec

    uri = _track_uri(args.to)
    if uri is None:
        raise usage_error("give the MLflow tracking URI: --to http://127.0.0.1:5000 (or set "
                          "MLFLOW_TRACKING_URI)")
    study = load(read_storage(args), args.study)  # StudyNotFound: one line, exit 1
    counts = sync_study(uri, study, stored_spec(study))
    done = [f"{counts.added} trial runs added", f"{counts.completed} completed",
            f"{counts.present} already there"]
    if counts.duplicates:
        done.append(f"{counts.duplicates} duplicates removed")
    if counts.race or counts.pick:
        done.append("race and pick logged" if counts.race and counts.pick else
                    "race logged" if counts.race else "pick logged")
    print(f"study `{study.study_name}` in MLflow at {mask_uri(uri)} (experiment "
          f"`{study.study_name}`): {', '.join(done)}")
    return 0
