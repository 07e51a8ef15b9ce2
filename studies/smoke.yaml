# A tiny study for tests and a first look: three environments, one draw, short runs.
name: smoke
description: Tiny two-objective study over four parameters, for tests.
suite:
  envs: [ES20M5, ES20M20, ES100M5]
  draws: 1
  iterations: 60
  seed: 7
fixed:
  base: paper-final
search:
  tau_c: {type: float, low: 2.5, high: 4.0}
  tau_r: {type: float, above: tau_c, low: 0.25, high: 2.5}
  attentional_limit: {type: int, low: 1, high: 5}
  lambda_h: {type: float, low: 0.01, high: 2.5, log: true}
objectives:
  - {metric: MH, direction: maximize}
  - {metric: MWG, direction: minimize}
constraints:
  deaths: 1
sampler:
  name: tpe
  seed: 0
  options: {n_startup_trials: 4}
baselines: [paper-final]
confirm:             # a tiny race: 4 search trials and the baseline, up to 3 blocks of 2 draws
  candidates: 4
  block: 2
  blocks: 3
