"""Sampler + storage overhead per trial as a study grows (issue target 2).

    python benchmarks/trial_overhead.py [--trials 1000] [--pg URL] [--json]

The final study with `iterations: 2` (a near-free objective: 180 runs of 2 steps) run to
--trials in one process on a fresh journal file and, with --pg, on a fresh PostgreSQL study
(deleted afterwards). Overhead is what the search loop measures for each trial it stores: its
time outside the evaluation — the sampler's ask, reading other processes' trials, the one write
of the finished trial, progress (`tuning._search.Search.overheads`). Printed as the mean over
trials 1–100 and over the last 100, and their ratio.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import statistics
import tempfile
import uuid
from pathlib import Path

from tuning import load_study, run_study


def measure(storage: str, trials: int) -> dict[str, float]:
    spec = load_study("final")
    spec = dataclasses.replace(spec, name=f"overhead-{uuid.uuid4().hex[:8]}",
                               suite=dataclasses.replace(spec.suite, iterations=2))
    try:
        result = run_study(spec, storage_url=storage, trials=trials)
    finally:
        if storage.startswith("postgresql"):
            import optuna

            optuna.delete_study(study_name=spec.name, storage=storage)
    ms = [1000 * x for x in result.overheads]
    first, last = statistics.mean(ms[:100]), statistics.mean(ms[-100:])
    return {"trials": len(ms), "first_100_ms": first, "last_100_ms": last,
            "last_over_first": last / first, "wall_s": result.elapsed}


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
        print(f"{name:>10}: trials 1-100 {r['first_100_ms']:6.1f} ms, last 100 "
              f"{r['last_100_ms']:6.1f} ms (x{r['last_over_first']:.2f}), wall {r['wall_s']:.0f} s")


if __name__ == "__main__":
    main()
