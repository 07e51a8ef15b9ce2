"""`gw-tune ablate`: the full model against its variants (docs/model.md §10), for one set."""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

from gw_tune._base import UsageError, check_suite_size, command, log

DEFAULT_DRAWS = 10


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The options of `ablate` (the storage and common options are added by the CLI)."""
    from agent import ABLATIONS

    which = parser.add_mutually_exclusive_group(required=True)
    which.add_argument("--params", metavar="PRESET|FILE.yaml",
                       help="the parameter set: initial, paper-final, paper-final-literal or a "
                            "parameter YAML file (gw-tune export writes one)")
    which.add_argument("--study", metavar="NAME",
                       help="a stored study's pick (the confirmation race's, else its selection "
                            "rule's), in the study's environments, T and suite seed")
    parser.add_argument("--trial", type=int, metavar="N",
                        help="with --study: trial N instead of the pick")
    parser.add_argument("--draws", type=int, default=DEFAULT_DRAWS, metavar="N",
                        help=f"draws of the environments (default: {DEFAULT_DRAWS}; at least 2)")
    parser.add_argument("--seed", type=int, metavar="S",
                        help="suite seed (default: 0, or the study's)")
    parser.add_argument("--first-draw", type=int, metavar="D",
                        help="number of the first draw (default: 200000, the held-out draws that "
                             "no search or confirmation race uses)")
    parser.add_argument("--variants", metavar="LIST",
                        help=f"comma-separated variants to compare with the full model (default: "
                             f"all: {','.join(ABLATIONS)})")
    parser.add_argument("--envs", metavar="LIST",
                        help="comma-separated environments (default: the nine, or the study's)")
    parser.add_argument("--iterations", type=int, metavar="T",
                        help="iterations per run (default: the set's own, or the study's)")
    parser.add_argument("--out", metavar="DIR",
                        help="directory for the CSV tables, the figure and index.html (default: "
                             "runs/ablation/SET, or runs/STUDY/ablation)")
    parser.add_argument("--format", choices=("table", "csv", "json"),
                        help="print the summary table in this format instead of writing the "
                             "directory (both when --out is given too)")


@command
def cmd_ablate(args: argparse.Namespace) -> int:
    """Compare the full model with its variants, each with one part off, on the same worlds.

    Each variant (docs/model.md §10) runs on the same draws, environments and agent seeds as the
    full model. Per variant: MH, MWG and the death rate, and the difference to the full model
    paired over draws with its interval; for each metric Holm's correction over the variants
    (intervals: Bonferroni). Writes a directory of CSV tables, a PNG figure and index.html and
    prints its path, or with --format prints the summary table.
    """
    from gw_tune._simulate import _env_list
    from reports import ablate, write_ablation

    params, label, setting = _what(args)
    try:
        variants = _variants(args.variants)
        if args.draws < 2:
            raise ValueError(f"--draws must be >= 2 (a paired interval needs two), "
                             f"got {args.draws}")
        if args.iterations is not None:
            params = params.replace(iterations=args.iterations)
        seed = setting["seed"] if args.seed is None else args.seed
        first = _first_draw(args.first_draw)
        if seed < 0:
            raise ValueError(f"--seed must be >= 0, got {seed}")
        envs = _env_list(args.envs) if args.envs else setting["envs"]
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    check_suite_size(envs, args.draws, seed)
    log(args, f"ablating {label}: full and {len(variants)} variants on {len(envs)} environments x "
        f"{args.draws} draws from {first} (seed {seed}), T = {params.iterations}")
    start = time.perf_counter()
    result = ablate(params, draws=args.draws, seed=seed, first_draw=first, variants=variants,
                    envs=envs, iterations=params.iterations, label=label,
                    log=lambda m: log(args, m))
    log(args, f"{len(result.runs)} runs in {time.perf_counter() - start:.1f} s")
    if args.format is not None:
        _print(result, args.format)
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


def _what(args: argparse.Namespace):
    """(parameter set, its label, defaults for seed, environments and the output directory)."""
    from agent import SUITE

    if args.study is None:
        from gw_tune._simulate import _load_params

        if args.trial is not None:
            raise UsageError("--trial needs --study")
        try:
            params = _load_params(args.params)
        except ValueError as exc:
            raise UsageError(str(exc)) from None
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


def _variants(text: str | None) -> tuple[str, ...]:
    from agent import ABLATIONS
    from reports import check_variants

    if text is None:
        return ABLATIONS
    names = [n.strip() for n in text.split(",") if n.strip()]
    try:
        return check_variants(names)
    except ValueError as exc:
        raise ValueError(f"--variants: {exc}") from None


def _first_draw(value: int | None) -> int:
    from tuning import HOLDOUT_FIRST_DRAW

    if value is None:
        return HOLDOUT_FIRST_DRAW
    if value < 0:
        raise ValueError(f"--first-draw must be >= 0, got {value}")
    return value


def _print(result, fmt: str) -> None:
    from reports import ablation_table

    if fmt == "csv":
        print(result.summary.to_csv(index=False), end="")
    elif fmt == "json":
        print(json.dumps({"set": result.label, "seed": result.seed, "draws": list(result.draws),
                          "envs": list(result.envs), "iterations": result.iterations,
                          "method": result.method(),
                          "summary": _records(result.summary),
                          "differences": _records(result.differences)}, indent=2))
    else:
        print(ablation_table(result).to_string(index=False))
        print(f"\n{result.method()}")


def _records(frame) -> list[dict]:
    """Rows as JSON-ready dicts: NaN becomes null, numpy scalars plain numbers."""
    rows = frame.astype(object).where(frame.notna(), None).to_dict(orient="records")
    return [{k: (v.item() if hasattr(v, "item") else v) for k, v in row.items()} for row in rows]
