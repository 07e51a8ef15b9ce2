# The main study: Optuna in place of the paper's one-at-a-time hand tuning.
# The agent's mind is tuned over docs/model.md §8's ranges; the world (h0, tau_d, fatigue) is fixed.
name: final
description: >-
  Maximise mean happiness and minimise mean weighted goodness over the nine environments
  (20 draws, T = 500) with fewer of the 180 runs dying than under the paper's final set, tuning the agent's eleven mind
  parameters.
suite:
  envs: all
  draws: 20          # 180 runs per trial; the noise this leaves is measured at the end of this file
  iterations: 500
  seed: 2020
fixed:
  base: paper-final  # h0 5, tau_d 2, fatigue 0.05: properties of the world, not tuned
search:
  tau_c: {type: float, low: 2.5, high: 4.0}
  tau_r: {type: float, above: tau_c, low: 0.25, high: 2.5}
  attentional_limit: {type: int, low: 1, high: 5}
  stm_capacity: {type: int, low: 1, high: 10}
  ltm_capacity: {type: int, low: 1, high: 10}
  beta_s: {type: float, low: 0.5, high: 3.0}
  beta_l: {type: float, above: beta_s, low: 0.5, high: 4.5, max: 4.99}
  lambda_l: {type: float, low: 0.01, high: 0.5, log: true}
  lambda_m: {type: float, low: 0.01, high: 2.0, log: true}
  lambda_h: {type: float, low: 0.01, high: 2.5, log: true}
  eta: {type: float, low: 0.01, high: 0.2}
objectives:
  - {metric: MH, direction: maximize}
  - {metric: MWG, direction: minimize}
constraints:
  deaths: 8          # of 180 runs (paper-final: 9); see the end of this file for why not 0
sampler:
  name: tpe
  seed: 0
baselines: [paper-final, initial]
selection:
  rule: mh-margin
  margin: 0.05

# Measured noise at this setting (python benchmarks/objective_noise.py --study final --blocks 10):
# paper-final on 10 disjoint blocks of 20 draws gives MH 9.528 ± 0.069, MWG 1.765 ± 0.077 and
# 9.0 ± 2.9 deaths (mean ± standard deviation between blocks). Every trial sees the same 20 draws,
# so differences between trials are less noisy than that; `gw-tune validate` checks the pick on
# fresh draws.
# Why deaths <= 8 and not 0: an early death is mostly decided by the start cell before anything
# is learned. Over 150 random points of this search space (10 draws) the fewest deaths was 4 of
# 90 runs, so `deaths: 0` would leave no feasible trial. 8 of 180 (4.4 %) asks for fewer deaths
# than the paper's final set has on these draws (9); about half of 200 TPE trials meet it, while
# `deaths: 5` left only 5 feasible trials of 200.
