"""Scale-out: two `gw-tune` commands ("hosts") with two workers each on one PostgreSQL study.

    python benchmarks/hosts.py --pg URL [--trials 200] [--json]

Both commands are started at once, as two hosts would be, with a warm environment cache (as
after a host's first run), on a throw-away copy of the final study (deleted afterwards):
`gw-tune --study COPY --trials N --workers 2 --no-confirm --storage URL`. Printed: each
command's exit code and wall time, the COMPLETE trials the study holds (exactly N is the
target), its other trials (surplus ones, stored FAIL, come from the two finishing at once), and
each session's sampler + storage overhead per trial, in wall time and in the parent's CPU time
(the difference it spent waiting: for a core, which the 4 evaluators share here, for the
study's row lock, for the database's round trips), and over each session's last 100 trials (in
the near-free round, the study's trials ~800–1,000: the issue's "at trial 1,000"), and the CPU
time both commands and their evaluators used (PostgreSQL's own not counted).
A second round does the same with the near-free objective (`iterations: 2`, 5 × N trials).
"""

from __future__ import annotations

import argparse
import json
import os
import re
import resource
import subprocess
import sys
import tempfile
import time
import uuid
from collections import Counter
from pathlib import Path

import optuna

REPO = Path(__file__).resolve().parents[1]


def warm_cache(directory: str) -> None:
    """Fill an environment cache for the final study, as a host has after its first run."""
    os.environ["GW_TUNE_ENV_CACHE"] = directory
    from agent import prepare_environments
    from tuning import load_study

    suite = load_study("final").suite
    prepare_environments(suite.envs, seed=suite.seed, draws=range(suite.draws))


def two_hosts(pg: str, trials: int, iterations: int | None) -> dict[str, object]:
    name = f"hosts-{uuid.uuid4().hex[:8]}"
    with tempfile.TemporaryDirectory() as tmp:
        text = (REPO / "studies" / "final.yaml").read_text()
        text = re.sub(r"(?m)^name: .*$", f"name: {name}", text, count=1)
        if iterations is not None:
            text = re.sub(r"(?m)^(  iterations: )\d+", rf"\g<1>{iterations}", text, count=1)
        study = Path(tmp) / "study.yaml"
        study.write_text(text)
        args = [sys.executable, "-m", "gw_tune.cli", "--study", str(study), "--trials",
                str(trials), "--workers", "2", "--no-confirm", "-q", "--storage", pg]
        env = {**os.environ, "PYTHONPATH": str(REPO)}
        start = time.perf_counter()
        before = resource.getrusage(resource.RUSAGE_CHILDREN)
        procs = [subprocess.Popen(args, cwd=tmp, env=env, stdout=subprocess.PIPE,
                                  stderr=subprocess.PIPE, text=True) for _ in range(2)]
        hosts = []
        for p in procs:
            _, err = p.communicate()
            hosts.append({"exit": p.returncode, "wall_s": time.perf_counter() - start,
                          "stderr": err.strip()[-300:]})
        after = resource.getrusage(resource.RUSAGE_CHILDREN)  # both commands, their evaluators
        cpu_s = (after.ru_utime + after.ru_stime) - (before.ru_utime + before.ru_stime)
        wall_s = time.perf_counter() - start
    try:
        stored = optuna.load_study(study_name=name, storage=pg)
        states = Counter(t.state.name for t in stored.trials)
        sessions = [v for k, v in sorted(stored.user_attrs.items()) if k.startswith("session:")]
        overheads = [s.get("overhead_ms_per_trial") for s in sessions]
        cpu = [s.get("overhead_cpu_ms_per_trial") for s in sessions]
        last = [s.get("overhead_ms_last_100") for s in sessions]
    finally:
        optuna.delete_study(study_name=name, storage=pg)
    return {"trials": trials, "iterations": iterations or "final", "hosts": hosts,
            "states": dict(states), "cpu_s": cpu_s, "wall_s": wall_s,
            "overhead_ms_per_trial": overheads,
            "overhead_cpu_ms_per_trial": cpu, "overhead_ms_last_100": last}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--pg", required=True)
    parser.add_argument("--trials", type=int, default=200)
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as cache:
        warm_cache(cache)  # the hosts read it (GW_TUNE_ENV_CACHE, inherited)
        rounds = [two_hosts(args.pg, args.trials, None), two_hosts(args.pg, 5 * args.trials, 2)]
    if args.json:
        print(json.dumps(rounds, indent=2))
        return
    for r in rounds:
        print(f"T = {r['iterations']}, {r['trials']} trials: states {r['states']}; hosts "
              + "; ".join(f"exit {h['exit']} in {h['wall_s']:.1f} s" for h in r["hosts"])
              + "; overhead ms/trial " + ", ".join(f"{o:.1f}" for o in r["overhead_ms_per_trial"])
              + " (CPU " + ", ".join(f"{o:.1f}" for o in r["overhead_cpu_ms_per_trial"])
              + "; each session's last 100 trials "
              + ", ".join(f"{o:.1f}" for o in r["overhead_ms_last_100"]) + ")"
              + f"; both commands and their evaluators used {r['cpu_s']:.1f} s of CPU in "
              + f"{r['wall_s']:.1f} s")
        for h in r["hosts"]:
            if h["exit"]:
                print("   ", h["stderr"])


if __name__ == "__main__":
    main()
