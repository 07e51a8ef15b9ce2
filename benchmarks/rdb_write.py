"""One finished trial written to PostgreSQL: the two-statement write against the ORM one.

    python benchmarks/rdb_write.py --pg URL [--writes 250] [--json]

A complete trial of the final study (with `iterations: 2`, its 180 per-run metric rows as stored:
~27 KB of JSON) is written `--writes` times by each of `tuning.storages._rdb.BulkRDBStorage`'s two
writers in turn — `_insert` (PostgreSQL: the study's lock, then one statement) and `_insert_orm`
(the eight-statement ORM write other databases use) — into a throw-away study (deleted afterwards),
by one process. Printed per writer: the median wall and CPU time of a write and how long it held
the study's row lock (from the lock's return to the commit's), with the 10th and 90th percentiles,
over all but the first 20 writes of each. """

from __future__ import annotations

import argparse
import json
import statistics
import tempfile
import time
import uuid
from pathlib import Path
from typing import Any

import optuna
from optuna.storages._rdb.storage import _create_scoped_session
from optuna.study import StudyDirection
from optuna.trial import FrozenTrial, TrialState
from trial_overhead import near_free

from tuning import open_storage, run_study

WARM_UP = 20


def a_trial() -> FrozenTrial:
    """A complete, non-baseline trial of the near-free final study, as the search stores it."""
    spec = near_free("rdb-write")
    with tempfile.TemporaryDirectory() as tmp:
        url = str(Path(tmp) / "t.journal")
        run_study(spec, storage_url=url, trials=3)
        trials = optuna.load_study(study_name=spec.name, storage=open_storage(url)).trials
    return next(t for t in trials if t.state == TrialState.COMPLETE and "baseline" not in
                t.user_attrs)


def measure(url: str, writes: int) -> dict[str, dict[str, float]]:
    template = a_trial()
    storage: Any = open_storage(url)  # gw-tune's RDB storage (tuning.storages._rdb.BulkRDBStorage)
    study = storage.create_new_study([StudyDirection.MAXIMIZE, StudyDirection.MINIMIZE],
                                     f"rdb-write-{uuid.uuid4().hex[:8]}")
    locked: list[float] = []
    lock_study = storage._lock_study  # noqa: SLF001

    def timed_lock(*args: Any) -> None:
        lock_study(*args)
        locked.append(time.perf_counter())

    storage._lock_study = timed_lock  # type: ignore[method-assign]  # noqa: SLF001
    times: dict[str, dict[str, list[float]]] = {
        name: {"wall": [], "cpu": [], "lock": []} for name in ("two statements", "ORM")}
    try:
        for i in range(writes):
            for name, write in (("two statements", storage._insert),  # noqa: SLF001
                                ("ORM", storage._insert_orm)):  # noqa: SLF001
                wall, cpu = time.perf_counter(), time.process_time()
                with _create_scoped_session(storage.scoped_session) as session:
                    write(session, study, template)
                end = time.perf_counter()
                if i >= WARM_UP:
                    times[name]["wall"].append(end - wall)
                    times[name]["cpu"].append(time.process_time() - cpu)
                    times[name]["lock"].append(end - locked[-1])
    finally:
        storage.delete_study(study)
    return {name: {f"{k}_ms_{q}": 1000 * v for k, xs in parts.items()
                   for q, v in zip(("p10", "median", "p90"), _spread(xs), strict=True)}
            for name, parts in times.items()}


def _spread(xs: list[float]) -> tuple[float, float, float]:
    deciles = statistics.quantiles(xs, n=10)
    return deciles[0], statistics.median(xs), deciles[-1]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--pg", required=True)
    parser.add_argument("--writes", type=int, default=250)
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    rows = measure(args.pg, args.writes)
    if args.json:
        print(json.dumps(rows, indent=2))
        return
    for name, r in rows.items():
        print(f"{name:>15}: write {r['wall_ms_median']:.2f} ms (CPU {r['cpu_ms_median']:.2f}), "
              f"lock held {r['lock_ms_median']:.2f} ms "
              f"(10-90 %: {r['lock_ms_p10']:.2f}-{r['lock_ms_p90']:.2f})")


if __name__ == "__main__":
    main()
