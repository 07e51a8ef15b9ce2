"""Wall time of `gw-tune --study final --trials 200` from a fresh storage, and where it goes.

    python benchmarks/tuning_speed.py [--study final] [--trials 200] [--json]

Runs the study three times on fresh temporary storages (journal with 2 workers, journal with 1,
SQLite with 1) and prints, for each: wall time, environment building, objective time (summed
over workers), the rest per trial (sampler + storage), and the speed-up of 2 workers over 1.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path

from agent import clear_cache
from tuning import load_study, run_study


def measure(study: str, trials: int, workers: int, storage: str) -> dict[str, float]:
    clear_cache()  # every run builds its environments, as a first run would:
    spec = load_study(study)
    with tempfile.TemporaryDirectory() as tmp, _environment_cache(Path(tmp) / "envs"):  # cold
        url = f"sqlite:///{Path(tmp) / 's.db'}" if storage == "sqlite" else str(Path(tmp) / "s.journal")
        built = []
        start = time.perf_counter()
        result = run_study(spec, storage_url=url, trials=trials, workers=workers,
                           log=lambda m: built.append((time.perf_counter(), m)))
        wall = time.perf_counter() - start
    build = next((t - start for t, m in built if m.startswith("built")), 0.0)
    busy = (wall - build) * workers  # worker-seconds after the environments exist
    return {"workers": workers, "storage": storage, "trials": result.new_complete, "wall_s": wall,
            "build_s": build, "objective_s": result.objective_time,
            "overhead_ms_per_trial": 1000 * (busy - result.objective_time) / result.new_complete}


@contextlib.contextmanager
def _environment_cache(path: Path) -> Iterator[None]:
    """The on-disk environment cache at `path` (empty: nothing built before) while inside."""
    previous = os.environ.get("GW_TUNE_ENV_CACHE")
    os.environ["GW_TUNE_ENV_CACHE"] = str(path)
    try:
        yield
    finally:
        if previous is None:
            del os.environ["GW_TUNE_ENV_CACHE"]
        else:
            os.environ["GW_TUNE_ENV_CACHE"] = previous


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--study", default="final")
    parser.add_argument("--trials", type=int, default=200)
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    import optuna

    optuna.logging.set_verbosity(optuna.logging.WARNING)  # not a log line per trial
    rows = [measure(args.study, args.trials, w, s) for w, s in ((2, "journal"), (1, "journal"),
                                                                (1, "sqlite"))]
    speedup = rows[1]["wall_s"] / rows[0]["wall_s"]
    if args.json:
        print(json.dumps({"runs": rows, "speedup_2_over_1": speedup}, indent=2))
        return
    print(f"{'workers':>7} {'storage':>8} {'trials':>6} {'wall s':>7} {'build s':>7} "
          f"{'objective s':>11} {'other ms/trial':>14}")
    for r in rows:
        print(f"{r['workers']:>7} {r['storage']:>8} {r['trials']:>6} {r['wall_s']:>7.1f} "
              f"{r['build_s']:>7.1f} {r['objective_s']:>11.1f} {r['overhead_ms_per_trial']:>14.1f}")
    print(f"speed-up of 2 workers over 1 (journal): {speedup:.2f}x")


if __name__ == "__main__":
    main()
