"""Does the exported pick beat paper-final on draws no study used? (docs/tuning.md)

For each sampler seed, the README's main job — `gw-tune --study final --trials 200` (search with
its default `--workers auto`, then the confirmation race), in a fresh journal — and then the
race's pick, and for comparison the search's own rule-based pick (what `--no-confirm` exports),
against paper-final on fresh draws, paired over draws with 95 % t intervals. The fresh draws are
numbered from 300,000: no search (0 …), race (100,000 …) or held-out test (200,000 …) uses them.

    python benchmarks/pick_holdout.py                   # seeds 0 1 2, 200 fresh draws
    python benchmarks/pick_holdout.py --extend 1000     # and seed 0's study resumed to 1,000
    python benchmarks/pick_holdout.py --seeds 0 --draws 10 --trials 50 --json
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

import optuna

from reports import validate
from tuning import (
    StudySpec,
    choose,
    load_study,
    parse_study,
    resolve_workers,
    run_race,
    run_study,
    trial_params,
)

FRESH_FIRST_DRAW = 300_000


def one_seed(seed: int, counts: list[int], draws: int, study: str, workers: int,
             keep: Path | None = None) -> list[dict]:
    """The main job for one sampler seed at each trial count in `counts` (ascending), the later
    ones resuming the same study as `--trials N` again would; one row per count."""
    base = load_study(study)
    data = base.to_dict()
    data["sampler"]["seed"] = seed
    data["name"] = f"{base.name}-seed{seed}"
    spec = parse_study(data, source=f"{study} (sampler seed {seed})")
    with tempfile.TemporaryDirectory() as tmp:
        folder = keep or Path(tmp)
        folder.mkdir(parents=True, exist_ok=True)
        storage = str(folder / f"{spec.name}.journal")
        return [one_count(spec, storage, seed, trials, draws, workers) for trials in counts]


def one_count(spec: StudySpec, storage: str, seed: int, trials: int, draws: int,
              workers: int) -> dict:
    t0 = time.perf_counter()
    result = run_study(spec, storage_url=storage, trials=trials, workers=workers)
    t1 = time.perf_counter()
    race, pick = run_race(spec, result.study)
    t2 = time.perf_counter()
    unconfirmed = choose(result.study, spec.selection, confirmed=False)
    row = {"seed": seed, "trials": trials, "search_s": t1 - t0, "confirm_s": t2 - t1,
           "ratio": (t2 - t0) / (t1 - t0), "pick": pick.trial, "confident": pick.confident,
           "race_blocks": race.blocks_run, "unconfirmed": unconfirmed.number}
    for label, trial in (("race", result.study.trials[pick.trial]), ("rule", unconfirmed)):
        check = validate(spec, trial_params(trial), draws=draws, first_draw=FRESH_FIRST_DRAW)
        diff = check.differences.set_index("metric")
        rates = check.death_rates.set_index("set")
        for metric in ("MH", "MWG"):
            r = diff.loc[metric]
            row[f"{label}_{metric}"] = [r.difference, r.ci95_low, r.ci95_high, r.verdict]
        row[f"{label}_deaths"] = int(rates.loc["chosen", "deaths"])
        row["paper_final_deaths"] = int(rates.loc["paper-final", "deaths"])
        row["runs"] = int(rates.loc["chosen", "runs"])
    return row


def _cell(value: list) -> str:
    mean, low, high, verdict = value
    mark = {"better": " ✓", "worse": " ✗"}.get(verdict, "")
    return f"{mean:+.3f} [{low:+.3f}, {high:+.3f}]{mark}"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    parser.add_argument("--trials", type=int, default=200)
    parser.add_argument("--extend", type=int, metavar="N",
                        help="then resume the first seed's study to N trials and test again")
    parser.add_argument("--draws", type=int, default=200, help="fresh draws (default: 200)")
    parser.add_argument("--study", default="final", help="a shipped study's name or a YAML file")
    parser.add_argument("--keep", type=Path, help="keep each seed's journal in this folder")
    parser.add_argument("--workers", default="auto",
                        help="evaluators, as gw-tune's --workers (default: auto, its default)")
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args(argv)
    optuna.logging.set_verbosity(optuna.logging.WARNING)  # not a line per trial
    rows = []
    for seed in args.seeds:
        counts = [args.trials] + ([args.extend] if args.extend and seed == args.seeds[0] else [])
        rows += one_seed(seed, counts, args.draws, args.study, resolve_workers(args.workers),
                         args.keep)
        print(f"seed {seed} done", file=sys.stderr, flush=True)
    if args.json:
        print(json.dumps(rows, indent=2, default=str))
        return 0
    print(f"Fresh: {args.draws} draws x 9 environments; pick − paper-final, paired over draws, "
          f"95 % t interval (✓ better, ✗ worse)\n")
    print("| seed | trials | pick | MH | MWG | deaths pick / paper-final | search | race | "
          "total ÷ search |")
    print("|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        for label, name in (("rule", "search rule (unconfirmed)"), ("race", "race's pick")):
            trial = r["unconfirmed" if label == "rule" else "pick"]
            print(f"| {r['seed']} | {r['trials']} | {name}, trial {trial} | "
                  f"{_cell(r[f'{label}_MH'])} | {_cell(r[f'{label}_MWG'])} | "
                  f"{r[f'{label}_deaths']} / {r['paper_final_deaths']} of {r['runs']} | "
                  + (f"{r['search_s']:.1f} s | {r['confirm_s']:.1f} s | {r['ratio']:.2f} |"
                     if label == "race" else " | | |"))
    return 0


if __name__ == "__main__":
    sys.exit(main())
