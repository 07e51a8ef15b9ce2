# The main study: Optuna in place of the paper's one-at-a-time hand tuning.
# The agent's mind is tuned over MODEL.md §8's ranges; the world (h0, tau_d, fatigue) stays fixed.
name: final
description: >-
  Maximise mean happiness and minimise mean weighted goodness over the nine environments,
  with no deaths allowed, tuning the agent's eleven mind parameters.
suite:
  envs: all
  draws: 20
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
  deaths: 8
sampler:
  name: tpe
  seed: 0
baselines: [paper-final, initial]
selection:
  rule: mh-margin
  margin: 0.05
