"""The README's main command timed against the floor measured in the same run (issue targets 1, 2).

    python benchmarks/tuning_speed.py [--repeat 5] [--trials 200] [--pg URL] [--json]

Each repeat, in a fresh directory, runs `gw-tune --study final --trials 200 --no-confirm` (the
search: the confirmation race is budgeted on its own) as a shell would, start-up included:
- `first`: as on a fresh install: empty numba and environment caches (NUMBA_CACHE_DIR and
  GW_TUNE_ENV_CACHE point at new directories), default workers (`auto`);
- `warm`: again on a fresh storage, both caches filled by `first`;
- `journal-2`, `postgresql-2` (with --pg): `--workers 2` on a fresh journal and on a fresh
  PostgreSQL study, warm;
- the floor: the warm run's parameter sets evaluated again, one after another in one process,
  divided by the usable cores, plus the warm run's environment preparation — what the search
  would cost with a free sampler and storage and perfect parallelism (the issue's floor);
- `parallel-floor`: the same sets evaluated by one forked process per usable core at once, plus
  the preparation — the machine's own parallel throughput (two simulations running at once are
  each slower than one alone on a machine whose two cores share caches or a physical core).
Figures: min / median / max over the repeats of wall seconds, wall ÷ floor, and the sampler +
storage overhead per trial each run stored in its session record.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing
import os
import re
import statistics
import subprocess
import sys
import tempfile
import time
import uuid
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
GW_TUNE = [sys.executable, "-m", "gw_tune.cli"]


def run(args: list[str], cwd: Path, env: dict[str, str]) -> dict[str, float]:
    """One command: its wall time, environment preparation and stored overhead per trial."""
    start = time.perf_counter()
    proc = subprocess.run([*GW_TUNE, *args], cwd=cwd, env=env, capture_output=True, text=True)
    wall = time.perf_counter() - start
    if proc.returncode != 0:
        raise SystemExit(f"{' '.join(args)} failed: {proc.stderr[-2000:]}")
    ready = re.search(r"environments ready in ([\d.]+) s", proc.stderr)
    return {"wall_s": wall, "prepare_s": float(ready.group(1)) if ready else float("nan")}


def session_overhead(storage: str, name: str = "final") -> float:
    """The overhead per trial (ms) the newest session of the study recorded."""
    from tuning import open_storage

    study = __import__("optuna").load_study(study_name=name, storage=open_storage(storage))
    sessions = [v for k, v in sorted(study.user_attrs.items()) if k.startswith("session:")]
    return float(sessions[-1].get("overhead_ms_per_trial", float("nan")))


def floor(storage: str, prepare_s: float) -> tuple[float, float]:
    """Seconds to evaluate the stored trials' sets one after another, ÷ cores, + preparation;
    and to evaluate them in one process per core at once, + preparation."""
    import optuna

    from agent import usable_cores
    from tuning import evaluate, load_study, open_storage, trial_params

    spec = load_study("final")
    trials = optuna.load_study(study_name=spec.name, storage=open_storage(storage)).get_trials(
        deepcopy=False, states=(optuna.trial.TrialState.COMPLETE,))
    from agent import prepare_environments, warm_up

    prepare_environments(spec.suite.envs, seed=spec.suite.seed, draws=range(spec.suite.draws))
    warm_up()
    sets = [trial_params(t) for t in trials]
    cores = usable_cores()
    start = time.perf_counter()
    for params in sets:
        evaluate(spec, params)
    sequential = (time.perf_counter() - start) / cores + prepare_s
    with multiprocessing.get_context("fork").Pool(cores) as pool:  # copies the environments
        start = time.perf_counter()
        pool.starmap(_evaluate, [(spec, p) for p in sets], chunksize=8)
        parallel = time.perf_counter() - start + prepare_s
    return sequential, parallel


def _evaluate(spec: object, params: object) -> None:
    """`tuning.evaluate` with nothing sent back (the pool's parent only waits)."""
    from tuning import evaluate

    evaluate(spec, params)  # type: ignore[arg-type]


def repeat_once(trials: int, pg: str | None) -> dict[str, dict[str, float]]:
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        env = {**os.environ, "PYTHONPATH": str(REPO), "NUMBA_CACHE_DIR": str(root / "numba"),
               "GW_TUNE_ENV_CACHE": str(root / "envs")}
        os.environ["GW_TUNE_ENV_CACHE"] = env["GW_TUNE_ENV_CACHE"]  # the floor reads them too
        base = ["--study", "final", "--trials", str(trials), "--no-confirm"]
        out: dict[str, dict[str, float]] = {}
        for label, extra in (("first", []), ("warm", []), ("journal-2", ["--workers", "2"])):
            storage = str(root / f"{label}.journal")
            out[label] = run([*base, *extra, "--storage", storage], root, env)
            out[label]["overhead_ms"] = session_overhead(storage)
            if label == "warm":
                sequential, parallel = floor(storage, out[label]["prepare_s"])
                out["floor"], out["parallel-floor"] = {"wall_s": sequential}, {"wall_s": parallel}
        if pg:
            name = f"final-bench-{uuid.uuid4().hex[:8]}"
            study = root / "final-pg.yaml"
            text = (REPO / "studies" / "final.yaml").read_text()
            study.write_text(re.sub(r"(?m)^name: .*$", f"name: {name}", text, count=1))
            args = ["--study", str(study), "--trials", str(trials), "--no-confirm"]
            try:
                out["postgresql-2"] = run([*args, "--workers", "2", "--storage", pg], root, env)
                out["postgresql-2"]["overhead_ms"] = session_overhead(pg, name)
            finally:
                import optuna

                optuna.delete_study(study_name=name, storage=pg)
        for row in out.values():
            row["ratio_to_floor"] = row["wall_s"] / out["floor"]["wall_s"]
            row["ratio_to_parallel_floor"] = row["wall_s"] / out["parallel-floor"]["wall_s"]
        return out


def summary(values: list[float]) -> dict[str, float]:
    return {"min": min(values), "median": statistics.median(values), "max": max(values)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--repeat", type=int, default=5)
    parser.add_argument("--trials", type=int, default=200)
    parser.add_argument("--pg", help="a PostgreSQL URL (a throw-away study is made and deleted)")
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    runs = [repeat_once(args.trials, args.pg) for _ in range(args.repeat)]
    figures = {label: {key: summary([r[label][key] for r in runs]) for key in runs[0][label]}
               for label in runs[0]}
    if "postgresql-2" in figures:
        ratios = [r["postgresql-2"]["wall_s"] / r["journal-2"]["wall_s"] for r in runs]
        figures["postgresql_over_journal"] = {"wall": summary(ratios)}
    if args.json:
        print(json.dumps({"runs": runs, "figures": figures}, indent=2))
        return
    for label, keys in figures.items():
        for key, s in keys.items():
            print(f"{label:>24} {key:>14}: min {s['min']:8.2f}  median {s['median']:8.2f}  "
                  f"max {s['max']:8.2f}")


if __name__ == "__main__":
    main()
