"""`gw-tune ablate`: the full model against its variants (docs/model.md §10), for one set."""

from __future__ import annotations

import argparse
import time
from pathlib import Path
from typing import Any

from gw_tune._base import comma_list, command, emit, log, records, usage_error

DEFAULT_DRAWS = 10


@command
def cmd_ablate(args: argparse.Namespace) -> int:
    """Compare the full model with its variants, each with one part off, on the same worlds.

    Each variant (docs/model.md §10) runs on the same draws, environments and agent seeds as the
    full model. Per variant: MH, MWG and the death rate, and the difference to the full model
    paired over draws with its interval; for each metric Holm's correction over the variants
    (intervals: Bonferroni). Writes a directory of CSV tables, a PNG figure and index.html and
    prints its path, or with --format prints the summary table.
    """
    from agent import ABLATIONS, variant_flags
    from reports import ablate, write_ablation
    from tuning import HOLDOUT_FIRST_DRAW

    params, label, setting = _what(args)
    if args.iterations is not None:
        params = params.replace(iterations=args.iterations)
    variants = ABLATIONS if args.variants is None else comma_list(args.variants, ())
    for name in variants:  # a bad name is one line, before any log line
        variant_flags(name)
    seed = setting["seed"] if args.seed is None else args.seed
    first = HOLDOUT_FIRST_DRAW if args.first_draw is None else args.first_draw
    envs = comma_list(args.envs, setting["envs"])
    log(args, f"ablating {label}: full and {len(variants)} variants on {len(envs)} environments x "
        f"{args.draws} draws from {first} (seed {seed}), T = {params.iterations}")
    start = time.perf_counter()
    result = ablate(params, draws=args.draws, seed=seed, first_draw=first, variants=variants,
                    envs=envs, iterations=params.iterations, label=label,
                    log=lambda m: log(args, m))  # ConfigError for bad variants and sizes, exit 2
    log(args, f"{len(result.runs)} runs in {time.perf_counter() - start:.1f} s")
    if args.format is not None:
        _print(args, result)
    if args.format is None or args.out is not None:
        out = Path(args.out) if args.out else setting["out"]
        try:
            write_ablation(result, out)
        except OSError as exc:
            raise RuntimeError(f"cannot write the ablation to {out}: "
                               f"{exc.strerror or exc}") from None
        index = str((out / "index.html").resolve())
        if args.format is None:
            print(index)
        else:  # stdout holds the table
            log(args, f"written: {index}")
    return 0


def _what(args: argparse.Namespace) -> tuple[Any, str, dict[str, Any]]:
    """(parameter set, its label, defaults for seed, environments and the output directory)."""
    from agent import SUITE, Params

    if args.study is None:
        if args.trial is not None:
            raise usage_error("--trial needs --study")
        params = Params.load(args.params)
        name = Path(args.params).stem if args.params not in params.PRESETS else args.params
        return params, args.params, {"seed": 0, "envs": SUITE,
                                     "out": Path("runs") / "ablation" / name}
    from gw_tune._reports import _stored
    from tuning import trial_params

    study, spec, chosen = _stored(args)
    params = trial_params(chosen).replace(iterations=spec.suite.iterations)
    how = "trial" if args.trial is not None else "pick"
    return params, f"study {study.study_name}, {how} (trial {chosen.number})", {
        "seed": spec.suite.seed, "envs": spec.suite.envs,
        "out": Path("runs") / study.study_name / "ablation"}


def _print(args: argparse.Namespace, result: Any) -> None:
    from reports import ablation_table

    def table() -> None:
        print(ablation_table(result).to_string(index=False))
        print(f"\n{result.method()}")

    emit(args, {"set": result.label, "seed": result.seed, "draws": list(result.draws),
                "envs": list(result.envs), "iterations": result.iterations,
                "method": result.method(), "summary": records(result.summary),
                "differences": records(result.differences)},
         table, rows=result.summary)
