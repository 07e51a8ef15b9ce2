# The paper's initial parameter set as a single-trial study (docs/model.md §6; the paper's Table
# initial_param_eval).
name: initial
description: The paper's initial parameters on the suite, T = 100, for comparison.
suite:
  envs: all
  draws: 20
  iterations: 100
  seed: 2020
fixed:
  base: initial
search: {}
objectives:
  - {metric: MH, direction: maximize}
  - {metric: MWG, direction: minimize}
# No constraint: a comparison study, not a search (its one trial should be reportable).
constraints: {}
