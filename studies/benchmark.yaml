# The tuner benchmark: the paper's one-at-a-time procedure (oat) against Optuna's samplers at
# equal budget, on the main study's problem (gw-tune compare --benchmark studies/benchmark.yaml;
# keys: docs/benchmark.md). Measured outcome and timing: docs/benchmark.md.
name: bench
description: >-
  The paper's one-at-a-time procedure against Optuna's samplers at equal budget on the final
  study's problem; every pick confirmed by the same race and tested on the same 200 held-out draws.
study: final
samplers: [oat, random, tpe, nsga2, gp]   # gp only where PyTorch is installed
seeds: 5
checkpoints: [25, 50, 100]   # complete trials, the two baselines included
holdout_draws: 200   # as the main command's held-out test: it detects differences of ~0.06-0.08
options:
  nsga2: {population_size: 20}   # the default 50 would leave 100 trials at two generations
# A cheaper race than final's (30 candidates, up to 10 blocks of 10 draws: up to 28,800 runs, 160
# trials' worth), the same for every sampler: 12 candidates, up to 5 blocks of 10 draws, halving
# to 3 finalists (up to 6,300 runs). That, and 100 trials rather than 200, is the size that keeps
# the shipped benchmark near a quarter of an hour on 2 cores (measured: docs/benchmark.md).
confirm:
  candidates: 12
  block: 10
  blocks: 5
