"""Speed of the compiled agent and of the environment build, against the issues' targets.

    python benchmarks/agent_speed.py [--iterations 50000] [--repeat 5] [--builds 3] [--json]

Figures (after warm-up, environments already built, best of --repeat):
- agent-steps per second at m = 5 and m = 100 (paper-final with τd = 0, so the agent never dies);
- the per-step cost ratio m = 100 : m = 5;
- one suite pass (9 environments × 1 draw × 500 iterations, paper-final);
- building the nine environments of one draw (a fresh draw each repeat, so nothing is cached);
- the reference (plain Python) step rate, for comparison;
- preparing the final study's 180 environments (9 × 20 draws, as `gw-tune` does before its
  workers fork), each run in a fresh process: cold (an empty on-disk cache), warm (the cache
  those cold runs filled) and with the cache off; min / median / max of --builds runs, with the
  process's CPU seconds and peak RSS, and the CPU seconds other processes used meanwhile.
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

from agent import SUITE, Params, make_environment, run_suite, simulate
from agent._environment import build_environment

TARGETS = {"steps_per_s_m5": 1_000_000, "steps_per_s_m100": 500_000, "cost_ratio_m100_m5": 3.0,
           "suite_pass_ms": 30.0, "build_nine_s": 2.0, "prepare_180_cold_s": 3.0,
           "prepare_180_warm_s": 3.0}

# One fresh process preparing the final study's environments; prints its figures as JSON.
# `others_cpu_s`: CPU seconds the rest of the machine used meanwhile (Linux), since a shared
# machine's load moves the wall time (on 2 cores one busy neighbour takes half of it).
_PREPARE = """
import json, os, resource, time
from agent._environment import prepare_environments
from tuning import load_study

def machine_cpu():
    try:
        with open("/proc/stat") as stat:
            ticks = [int(t) for t in stat.readline().split()[1:]]
    except OSError:
        return float("nan")
    return (sum(ticks) - ticks[3] - ticks[4]) / os.sysconf("SC_CLK_TCK")  # all but idle, iowait

suite = load_study("final").suite
start, cpu, machine = time.perf_counter(), time.process_time(), machine_cpu()
prepare_environments(suite.envs, seed=suite.seed, draws=range(suite.draws))
wall, cpu, machine = time.perf_counter() - start, time.process_time() - cpu, machine_cpu() - machine
print(json.dumps({"wall_s": wall, "cpu_s": cpu, "others_cpu_s": max(0.0, machine - cpu),
                  "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024}))
"""


def best_of(repeat: int, func) -> float:
    times = []
    for _ in range(repeat):
        start = time.perf_counter()
        func()
        times.append(time.perf_counter() - start)
    return min(times)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--iterations", type=int, default=50_000)
    parser.add_argument("--repeat", type=int, default=5)
    parser.add_argument("--builds", type=int, default=3,
                        help="runs of each 180-environment figure (cold, warm, off)")
    parser.add_argument("--json", action="store_true", help="print the figures as JSON")
    args = parser.parse_args()

    immortal = Params.preset("paper-final").replace(tau_d=0.0)
    figures: dict[str, float] = {}
    for label, name in (("m5", "ES100M5"), ("m100", "ES100M100")):
        env = make_environment(name, seed=0)
        simulate(env, immortal, seed=0, iterations=100)  # warm-up
        seconds = best_of(args.repeat, lambda env=env: simulate(env, immortal, seed=1,
                                                                iterations=args.iterations))
        figures[f"steps_per_s_{label}"] = args.iterations / seconds
    figures["cost_ratio_m100_m5"] = figures["steps_per_s_m5"] / figures["steps_per_s_m100"]

    final = Params.preset("paper-final")
    for name in SUITE:
        make_environment(name, seed=0)
    run_suite(final, iterations=500, draws=1)
    figures["suite_pass_ms"] = 1000 * best_of(args.repeat, lambda: run_suite(final, iterations=500,
                                                                              draws=1))
    draws = iter(range(1000, 1000 + args.repeat))  # fresh draws: nothing cached
    figures["build_nine_s"] = best_of(args.repeat, lambda: _build_nine(next(draws)))

    env = make_environment("ES20M5", seed=0)
    steps = 2000
    seconds = best_of(2, lambda: simulate(env, immortal, seed=1, iterations=steps, reference=True))
    figures["reference_steps_per_s_m5"] = steps / seconds

    prepared = prepare_figures(args.builds)
    figures |= {f"prepare_180_{mode}_s": prepared[mode]["median_wall_s"] for mode in prepared}

    if args.json:
        print(json.dumps({"figures": figures, "prepare_180": prepared, "targets": TARGETS},
                         indent=2))
        return
    rows = [("agent-steps/s, m = 5", "steps_per_s_m5", ">=", "{:,.0f}"),
            ("agent-steps/s, m = 100", "steps_per_s_m100", ">=", "{:,.0f}"),
            ("per-step cost m=100 / m=5", "cost_ratio_m100_m5", "<=", "{:.2f}"),
            ("suite pass 9 x 1 x 500 (ms)", "suite_pass_ms", "<=", "{:.1f}"),
            ("build nine environments (s)", "build_nine_s", "<=", "{:.2f}"),
            ("prepare 180, cold cache (s)", "prepare_180_cold_s", "<=", "{:.2f}"),
            ("prepare 180, warm cache (s)", "prepare_180_warm_s", "<=", "{:.2f}")]
    for label, key, op, fmt in rows:
        value, target = figures[key], TARGETS[key]
        ok = value >= target if op == ">=" else value <= target
        print(f"{label:30s} {fmt.format(value):>12s}   target {op} {fmt.format(target):>10s}   "
              f"{'ok' if ok else 'MISSED'}")
    print(f"{'reference (Python) steps/s, m = 5':30s} {figures['reference_steps_per_s_m5']:>12,.0f}")
    print("prepare the final study's 180 environments, fresh processes "
          f"({args.builds} runs each; median is the figure above):")
    for mode, row in prepared.items():
        print(f"  {mode:5s} wall min/median/max {row['min_wall_s']:.2f} / "
              f"{row['median_wall_s']:.2f} / {row['max_wall_s']:.2f} s, CPU {row['median_cpu_s']:.1f}"
              f" s, peak RSS {row['peak_rss_mb']:.0f} MB; other processes meanwhile "
              f"{row['median_others_cpu_s']:.1f} CPU-s")


def prepare_figures(runs: int) -> dict[str, dict[str, float]]:
    """Cold, warm and off runs of `_PREPARE`, interleaved so that load from other processes on the
    machine spreads over all three; a cold run gets an empty cache directory, a warm one the
    directory of the cold run before it."""
    samples: dict[str, list[dict[str, float]]] = {"cold": [], "warm": [], "off": []}
    for _ in range(runs):
        with tempfile.TemporaryDirectory(prefix="gw-tune-bench-envs-") as cache:
            for mode, value in (("cold", cache), ("warm", cache), ("off", "off")):
                samples[mode].append(_prepare_once(value))
    return {mode: _summary(rows) for mode, rows in samples.items()}


def _prepare_once(cache: str) -> dict[str, float]:
    env = os.environ | {"GW_TUNE_ENV_CACHE": cache}
    done = subprocess.run([sys.executable, "-c", _PREPARE], env=env, check=True,
                          capture_output=True, text=True)
    return json.loads(done.stdout)


def _summary(rows: list[dict[str, float]]) -> dict[str, float]:
    walls = [r["wall_s"] for r in rows]
    return {"min_wall_s": min(walls), "median_wall_s": statistics.median(walls),
            "max_wall_s": max(walls), "median_cpu_s": statistics.median(r["cpu_s"] for r in rows),
            "median_others_cpu_s": statistics.median(r["others_cpu_s"] for r in rows),
            "peak_rss_mb": max(r["peak_rss_mb"] for r in rows), "runs": rows}


def _build_nine(draw: int) -> None:
    for name in SUITE:
        build_environment(name, seed=99, draw=draw)


if __name__ == "__main__":
    main()
