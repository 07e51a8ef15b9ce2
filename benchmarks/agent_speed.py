"""Speed of the compiled agent, against the targets of the agent issue.

    python benchmarks/agent_speed.py [--iterations 50000] [--repeat 5] [--json]

Figures (after warm-up, environments already built, best of --repeat):
- agent-steps per second at m = 5 and m = 100 (paper-final with τd = 0, so the agent never dies);
- the per-step cost ratio m = 100 : m = 5;
- one suite pass (9 environments × 1 draw × 500 iterations, paper-final);
- building the nine environments of one draw (a fresh draw each repeat, so nothing is cached);
- the reference (plain Python) step rate, for comparison.
"""

from __future__ import annotations

import argparse
import json
import time

from agent import SUITE, Params, make_environment, run_suite, simulate
from agent._environment import build_environment

TARGETS = {"steps_per_s_m5": 1_000_000, "steps_per_s_m100": 500_000, "cost_ratio_m100_m5": 3.0,
           "suite_pass_ms": 30.0, "build_nine_s": 2.0}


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

    if args.json:
        print(json.dumps({"figures": figures, "targets": TARGETS}, indent=2))
        return
    rows = [("agent-steps/s, m = 5", "steps_per_s_m5", ">=", "{:,.0f}"),
            ("agent-steps/s, m = 100", "steps_per_s_m100", ">=", "{:,.0f}"),
            ("per-step cost m=100 / m=5", "cost_ratio_m100_m5", "<=", "{:.2f}"),
            ("suite pass 9 x 1 x 500 (ms)", "suite_pass_ms", "<=", "{:.1f}"),
            ("build nine environments (s)", "build_nine_s", "<=", "{:.2f}")]
    for label, key, op, fmt in rows:
        value, target = figures[key], TARGETS[key]
        ok = value >= target if op == ">=" else value <= target
        print(f"{label:30s} {fmt.format(value):>12s}   target {op} {fmt.format(target):>10s}   "
              f"{'ok' if ok else 'MISSED'}")
    print(f"{'reference (Python) steps/s, m = 5':30s} {figures['reference_steps_per_s_m5']:>12,.0f}")


def _build_nine(draw: int) -> None:
    for name in SUITE:
        build_environment(name, seed=99, draw=draw)


if __name__ == "__main__":
    main()
