"""The main job and the study listings: `gw-tune --study …`, `studies`, `show`."""

from __future__ import annotations

import argparse
import sys
import time

from gw_tune._base import UsageError, command, emit, log, read_storage, study_spec


@command
def cmd_run(args: argparse.Namespace) -> int:
    """Run a study until it holds --trials complete trials, then confirm its pick (the main job)."""
    from tuning import ConfigError, build_sampler, describe, run_study
    from tuning._progress import Progress
    from tuning._run import check_workers, last_failure

    if args.study is None:
        raise UsageError("give a study: gw-tune --study final --trials 200 (or a COMMAND; see --help)")
    if args.trials < 1 or args.workers < 1:
        raise UsageError(f"--trials and --workers must be >= 1, got {args.trials} and {args.workers}")
    spec = study_spec(args)
    try:
        check_workers(args.workers)  # before anything is said about the study
        build_sampler(spec.sampler, 0, spec)
    except ConfigError as exc:
        raise UsageError(str(exc) if str(exc).startswith("--") else f"{spec.path}: {exc}") from None
    try:
        where = describe(args.storage)
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    log(args, f"study `{spec.name}` ({spec.path}, fingerprint {spec.fingerprint}) in {where}")
    wanted = args.trials if spec.search else 1
    if wanted < args.trials:
        log(args, f"study `{spec.name}` searches nothing: one trial is all it needs")
    progress = None if args.quiet else Progress(wanted)
    try:
        result = run_study(spec, storage_url=args.storage, trials=args.trials, workers=args.workers,
                           log=lambda m: log(args, m), progress=progress)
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
    log(args, f"{result.new_complete} new complete trials in {result.elapsed:.1f} s "
        f"(objective {result.objective_time:.1f} s of worker time; "
        f"sampler, storage and start-up ~{max(overhead, 0):.1f} s of wall time)")
    print(f"study `{spec.name}`: {result.complete} complete, {result.failed} failed; "
          f"stored in {where}")
    if result.complete < wanted:
        raise RuntimeError(f"the study stopped at {result.complete} of {wanted} complete trials; "
                           f"last failure: {last_failure(result.study)}")
    if not args.no_confirm:
        from tuning import NothingToConfirm

        try:
            _confirm(args, spec, result.study, blocks=None)
        except NothingToConfirm as exc:  # the search itself is done: say so, and no pick
            log(args, f"no confirmation race: {exc}")
    return 0


def _confirm(args: argparse.Namespace, spec, study, *, blocks: int | None) -> None:
    """Run (or resume) the confirmation race and print its pick."""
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


@command
def cmd_confirm(args: argparse.Namespace) -> int:
    """Run, resume or extend a study's confirmation race and store its pick."""
    from tuning import load
    from tuning._run import stored_spec

    if args.blocks is not None and args.blocks < 1:
        raise UsageError(f"--blocks must be >= 1, got {args.blocks}")
    study = load(read_storage(args), args.study)  # StudyNotFound: one line, exit 1
    try:
        spec = stored_spec(study)
    except ValueError as exc:
        raise RuntimeError(str(exc)) from None
    _confirm(args, spec, study, blocks=args.blocks)
    return 0


@command
def cmd_studies(args: argparse.Namespace) -> int:
    """List the studies in a storage with their trial counts."""
    from tuning import list_studies

    rows = list_studies(read_storage(args))
    emit(args, rows, columns=("study", "complete", "failed", "running", "waiting", "feasible",
                               "fingerprint"))
    return 0


@command
def cmd_show(args: argparse.Namespace) -> int:
    """Summarise one stored study: fingerprint, provenance, counts and the feasible Pareto set."""
    from tuning import load, summary

    study = load(read_storage(args), args.study)  # StudyNotFound: one line, exit 1
    info = summary(study)
    if args.format != "table":
        emit(args, info)
        return 0
    prov = info["provenance"] or {}
    counts = ", ".join(f"{k} {v}" for k, v in info["counts"].items() if v)
    print(f"study        {info['study']}\nfingerprint  {info['fingerprint']}\n"
          f"objectives   {', '.join(f'{m} ({d})' for m, d in zip(info['metrics'] or [], info['directions']))}\n"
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
    return 0
