"""How long the command line takes to answer, start-up included, against the issue's targets.

    python benchmarks/cli_latency.py [--repeat 5] [--trials 1000] [--journal FILE] [--json]

Each command runs as a shell runs it (a fresh process, the `gw-tune` script beside this Python),
--repeat times; printed: min / median / max wall seconds:
- `gw-tune --help` (target ≤ 0.3 s);
- `gw-tune --study nosuch`, a one-line configuration error, exit 2 (target ≤ 0.5 s);
- `gw-tune studies` and `gw-tune show --study S` on a journal of --trials complete trials of the
  final study (target ≤ 1 s each). The journal is made first, with the near-free objective of
  `benchmarks/trial_overhead.py` (`iterations: 2`; each trial still stores its 180 runs' metrics),
  in a temporary directory, unless --journal names one (made there if it does not exist, kept).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

TARGETS = {"help": 0.3, "config_error": 0.5, "studies": 1.0, "show": 1.0}


def gw_tune() -> list[str]:
    """The installed `gw-tune` script beside this interpreter, else `python -m gw_tune.cli`."""
    script = Path(sys.executable).with_name("gw-tune")
    return [str(script)] if script.exists() else [sys.executable, "-m", "gw_tune.cli"]


def timed(args: list[str], cwd: str, expect: int) -> float:
    start = time.perf_counter()
    done = subprocess.run([*gw_tune(), *args], cwd=cwd, capture_output=True, text=True)
    wall = time.perf_counter() - start
    if done.returncode != expect:
        raise SystemExit(f"gw-tune {' '.join(args)}: exit {done.returncode}, expected {expect}:"
                         f" {done.stderr[-500:]}")
    return wall


def make_journal(path: Path, trials: int) -> str:
    """A journal holding `trials` complete trials of the near-free final study; its name."""
    from trial_overhead import near_free  # benchmarks/, beside this script

    from tuning import run_study

    spec = near_free("latency")
    if not path.exists():
        import optuna

        optuna.logging.set_verbosity(optuna.logging.WARNING)
        run_study(spec, storage_url=str(path), trials=trials)
    return spec.name


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--repeat", type=int, default=5)
    parser.add_argument("--trials", type=int, default=1000,
                        help="complete trials in the journal `studies` and `show` read")
    parser.add_argument("--journal", help="journal file to read (made there if missing; kept)")
    parser.add_argument("--json", action="store_true", help="print the figures as JSON")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        journal = Path(args.journal).resolve() if args.journal else Path(tmp) / "latency.journal"
        name = make_journal(journal, args.trials)
        commands = {"help": (["--help"], 0), "config_error": (["--study", "nosuch"], 2),
                    "studies": (["studies", "--storage", str(journal)], 0),
                    "show": (["show", "--study", name, "--storage", str(journal)], 0)}
        times: dict[str, list[float]] = {key: [] for key in commands}
        for _ in range(args.repeat):  # interleaved: each command sees the machine's phases
            for key, (words, expect) in commands.items():
                times[key].append(timed(words, tmp, expect))
        size_mb = journal.stat().st_size / 1e6
        runs = journal.with_name(journal.name + ".runs")  # the trials' per-run bytes, beside it
        runs_mb = runs.stat().st_size / 1e6 if runs.exists() else 0.0
    figures = {key: {"min_s": min(t), "median_s": statistics.median(t), "max_s": max(t)}
               for key, t in times.items()}
    result = {"repeat": args.repeat, "trials": args.trials, "journal_mb": size_mb,
              "run_file_mb": runs_mb,
              "figures": figures, "targets": TARGETS, "cpus": os.cpu_count()}
    if args.json:
        print(json.dumps(result, indent=2))
        return
    print(f"journal: {args.trials} trials, {size_mb:.1f} MB (its run file {runs_mb:.1f} MB); "
          f"{args.repeat} runs each")
    for key, row in figures.items():
        ok = "ok" if row["median_s"] <= TARGETS[key] else "MISSED"
        print(f"{key:>13}: min {row['min_s']:.3f}  median {row['median_s']:.3f}  "
              f"max {row['max_s']:.3f} s   target <= {TARGETS[key]} s  {ok}")


if __name__ == "__main__":
    main()
