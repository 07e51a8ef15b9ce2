# The paper's final parameter set as a single-trial study, on the draws of studies/final.yaml.
name: paper-final
description: The paper's final parameters on the main study's suite, for comparison.
suite:
  envs: all
  draws: 10
  iterations: 500
  seed: 2020
fixed:
  base: paper-final
search: {}
objectives:
  - {metric: MH, direction: maximize}
  - {metric: MWG, direction: minimize}
constraints:
  deaths: 0
