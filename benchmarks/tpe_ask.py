"""One TPE ask, ours against Optuna's, as the study grows (the sampler part of issue target 2).

    python benchmarks/tpe_ask.py [--trials 1000] [--at 100 200 500 1000] [--calls 80] [--json]

Runs the final study with `iterations: 2` (a near-free objective) to --trials on a throw-away
journal, then for each --at size n copies its first n trials into two in-memory studies, one with
Optuna's `TPESampler` and one with that study's sampler (`tuning.build_sampler` of its TPE: the
subclass in `tuning/samplers/_tpe.py`; both multivariate, seed 0; the final study's own first 200
trials are GP's), checks that they sample the same parameters,
and times `sample_relative` on each, the calls interleaved so that both see the same phases of a
noisy machine. Prints min / median ms (with --json: as JSON, by trials).
"""

from __future__ import annotations

import argparse
import json
import statistics
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import optuna
from trial_overhead import near_free  # benchmarks/, beside this script

from tuning import build_sampler, open_storage, run_study


def _stored_trials(trials: int) -> tuple[list[optuna.trial.FrozenTrial], list]:
    spec = near_free("tpe-ask")
    with tempfile.TemporaryDirectory() as tmp:
        url = str(Path(tmp) / "t.journal")
        run_study(spec, storage_url=url, trials=trials)
        study = optuna.load_study(study_name=spec.name, storage=open_storage(url))
        return study.get_trials(deepcopy=False), study.directions


def _ask(trials: list, directions: list, sampler: optuna.samplers.BaseSampler) -> Callable:
    study = optuna.create_study(directions=directions, sampler=sampler)
    study.add_trials(trials)
    trial = study.ask()._cached_frozen_trial  # noqa: SLF001
    space = sampler.infer_relative_search_space(study, trial)
    return lambda: sampler.sample_relative(study, trial, space)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--trials", type=int, default=1000)
    parser.add_argument("--at", type=int, nargs="+", default=[100, 200, 500, 1000])
    parser.add_argument("--calls", type=int, default=80)
    parser.add_argument("--json", action="store_true", help="print the figures as JSON")
    args = parser.parse_args()
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    stored, directions = _stored_trials(max(args.trials, *args.at))
    rows: dict[str, dict[str, dict[str, float]]] = {}
    tpe = near_free("tpe-ask").sampler
    for n in args.at:
        theirs = _ask(stored[:n], directions, optuna.samplers.TPESampler(multivariate=True, seed=0))
        ours = _ask(stored[:n], directions, build_sampler(tpe, 0))
        assert theirs() == ours(), "the two samplers disagree"
        times: dict[str, list[float]] = {"optuna": [], "ours": []}
        for _ in range(args.calls):
            for name, ask in (("optuna", theirs), ("ours", ours)):
                start = time.perf_counter()
                ask()
                times[name].append(1000 * (time.perf_counter() - start))
        rows[str(n)] = {name: {"min_ms": min(t), "median_ms": statistics.median(t)}
                        for name, t in times.items()}
        if not args.json:
            print(f"{n:>5} trials: " + " | ".join(
                f"{name} {r['min_ms']:6.2f} / {r['median_ms']:6.2f} ms"
                for name, r in rows[str(n)].items()))
    if args.json:
        print(json.dumps({"calls": args.calls, "trials": rows}, indent=2))


if __name__ == "__main__":
    main()
