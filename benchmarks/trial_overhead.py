"""Sampler + storage overhead per trial as a study grows (issue target 2).

    python benchmarks/trial_overhead.py [--trials 1000] [--pg URL] [--json]

The final study with `iterations: 2` (a near-free objective: 180 runs of 2 steps) and TPE run to
--trials in one process on a fresh journal file and, with --pg, on a fresh PostgreSQL study
(deleted afterwards). Overhead is what the search loop measures for each trial it stores: its
time outside the evaluation — the sampler's ask, reading other processes' trials, the one write
of the finished trial, progress (`tuning.search._search.Search.overheads`) — and its two parts, the
sampler's ask and the rest (the storage). Printed as means over trials 1–100, over trials
51–150 (around trial 100: the first hundred include the start-up trials TPE samples at random,
at no cost) and over the last 100, and the last one's ratio to each.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import statistics
import tempfile
import uuid
from pathlib import Path

from tuning import StudySpec, load_study, run_study


def near_free(name: str) -> StudySpec:
    """The final study with `iterations: 2`: 180 runs of 2 steps, a near-free objective, and
    multivariate TPE throughout. The final study's own sampler asks GP for its first 200 trials,
    whose cost (seconds an ask, by GP's design) would hide the sampler and storage overhead this
    series follows; tuning_speed.py measures the study as it is."""
    spec = load_study("final")
    # fixed.iterations too: a stored study's file must read back (its T agrees with the suite's)
    return dataclasses.replace(spec, name=name, suite=dataclasses.replace(spec.suite, iterations=2),
                               fixed=spec.fixed.replace(iterations=2),
                               sampler=type(spec.sampler)(name="tpe", seed=spec.sampler.seed))


def measure(storage: str, trials: int) -> dict[str, float]:
    spec = near_free(f"overhead-{uuid.uuid4().hex[:8]}")
    try:
        result = run_study(spec, storage_url=storage, trials=trials)
    finally:
        if storage.startswith("postgresql"):
            import optuna

            optuna.delete_study(study_name=spec.name, storage=storage)
    total = [1000 * x for x in result.overheads]
    sampler = [1000 * x for x in result.samplings]
    storage = [t - s for t, s in zip(total, sampler, strict=True)]
    out: dict[str, float] = {"trials": len(total), "wall_s": result.elapsed}
    for part, ms in (("total", total), ("sampler", sampler), ("storage", storage)):
        first, last = statistics.mean(ms[:100]), statistics.mean(ms[-100:])
        around = statistics.mean(ms[50:150])
        out.update({f"{part}_first_100_ms": first, f"{part}_around_100_ms": around,
                    f"{part}_last_100_ms": last, f"{part}_last_over_first": last / first,
                    f"{part}_last_over_around": last / around})
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--trials", type=int, default=1000)
    parser.add_argument("--pg", help="a PostgreSQL URL (a throw-away study is made and deleted)")
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    import optuna

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    rows = {}
    with tempfile.TemporaryDirectory() as tmp:
        rows["journal"] = measure(str(Path(tmp) / "o.journal"), args.trials)
    if args.pg:
        rows["postgresql"] = measure(args.pg, args.trials)
    if args.json:
        print(json.dumps(rows, indent=2))
        return
    for name, r in rows.items():
        for part in ("total", "sampler", "storage"):
            print(f"{name:>10} {part:>8}: trials 1-100 {r[f'{part}_first_100_ms']:6.1f} ms, "
                  f"51-150 {r[f'{part}_around_100_ms']:6.1f} ms, "
                  f"last 100 {r[f'{part}_last_100_ms']:6.1f} ms "
                  f"(x{r[f'{part}_last_over_first']:.2f}, x{r[f'{part}_last_over_around']:.2f})")
        print(f"{name:>10}: wall {r['wall_s']:.0f} s for {r['trials']:.0f} trials")


if __name__ == "__main__":
    main()
