# The paper's final parameter set as a single-trial study, on the draws of studies/final.yaml.
name: paper-final
description: The paper's final parameters on the main study's suite, for comparison.
suite:
  envs: all
  draws: 20
  iterations: 500
  seed: 2020
fixed:
  base: paper-final
search: {}
objectives:
  - {metric: MH, direction: maximize}
  - {metric: MWG, direction: minimize}
# No constraint: a comparison study, not a search (its one trial should be reportable).
constraints: {}
