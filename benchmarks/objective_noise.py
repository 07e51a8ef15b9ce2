"""How noisy is one trial's objective? Evaluate one parameter set on disjoint blocks of draws.

    python benchmarks/objective_noise.py --study final --blocks 10

Prints, for each objective and the death count, the mean and the standard deviation between blocks
(each block = the study's `draws` fresh draws): the noise a single trial's values carry.
"""

from __future__ import annotations

import argparse
import json

import pandas as pd

from agent import Params, run_suite
from tuning import aggregate, load_study


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--study", default="final")
    parser.add_argument("--params", default="paper-final", help="preset to evaluate")
    parser.add_argument("--blocks", type=int, default=10)
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    spec = load_study(args.study)
    params = Params.preset(args.params).replace(iterations=spec.suite.iterations)
    rows = []
    for block in range(args.blocks):
        runs = run_suite(params, iterations=spec.suite.iterations, draws=spec.suite.draws,
                         seed=spec.suite.seed + 1000 + block, envs=spec.suite.envs)
        rows.append(aggregate(runs))
    table = pd.DataFrame(rows)[[o.metric for o in spec.objectives] + ["deaths"]]
    result = {"study": spec.name, "params": args.params, "draws_per_block": spec.suite.draws,
              "blocks": args.blocks, "mean": table.mean().round(4).to_dict(),
              "sd_between_blocks": table.std().round(4).to_dict()}
    print(json.dumps(result, indent=2) if args.json else
          f"{spec.name}: {args.params}, {args.blocks} blocks of {spec.suite.draws} draws\n"
          f"{table.agg(['mean', 'std']).round(4).to_string()}")


if __name__ == "__main__":
    main()
