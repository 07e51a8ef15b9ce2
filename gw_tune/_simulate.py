"""`gw-tune simulate`: a parameter set on the suite, in the paper's table layout."""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

from gw_tune._base import UsageError, check_suite_size, command, log


def _load_params(spec: str):
    from agent import Params

    if spec in Params.PRESETS:
        return Params.preset(spec)
    if spec.endswith((".yaml", ".yml")) or Path(spec).exists():
        return Params.from_yaml(spec)
    return Params.preset(spec)  # raises with a suggestion


def _env_list(text: str | None) -> tuple[str, ...]:
    from agent import SUITE, parse_name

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
    check_suite_size(envs, args.draws, args.seed)
    log(args, f"simulating {args.params}: {len(envs)} environments x {args.draws} draws, "
        f"T = {params.iterations}, seed {args.seed}")
    start = time.perf_counter()
    runs = run_suite(params, iterations=params.iterations, draws=args.draws, seed=args.seed,
                     envs=envs)
    log(args, f"{len(runs)} runs in {time.perf_counter() - start:.2f} s")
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
