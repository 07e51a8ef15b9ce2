"""`gw-tune simulate`: a parameter set on the suite, in the paper's table layout."""

from __future__ import annotations

import argparse
import time

from gw_tune._base import command, emit, comma_list, log


@command
def cmd_simulate(args: argparse.Namespace) -> int:
    """Run a parameter set on the nine-environment suite and print the paper's table.

    table: one row per environment (means over the draws; deaths counted) and a MEAN row;
    csv, json and yaml: one row per (draw, environment) run.
    """
    from agent import SUITE, SUITE_COLUMNS, Params, run_suite
    from reports import paper_table
    from tuning import check_options

    params = Params.load(args.params)
    if args.iterations is not None:
        params = params.replace(iterations=args.iterations)
    envs = comma_list(args.envs, SUITE)
    check_options(envs, args.draws, args.seed)
    log(args, f"simulating {args.params}: {len(envs)} environments x {args.draws} draws, "
        f"T = {params.iterations}, seed {args.seed}")
    start = time.perf_counter()
    runs = run_suite(params, iterations=params.iterations, draws=args.draws, seed=args.seed,
                     envs=envs)
    log(args, f"{len(runs)} runs in {time.perf_counter() - start:.2f} s")
    emit(args, runs[list(SUITE_COLUMNS)].to_dict(orient="records"),
         lambda: print(paper_table(runs).to_string(index=False, float_format=lambda x: f"{x:.4f}")))
    return 0
