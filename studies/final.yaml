# The main study: Optuna in place of the paper's one-at-a-time hand tuning.
# The agent's mind is tuned over docs/model.md §8's ranges; the world (h0, tau_d, fatigue) is fixed.
name: final
description: >-
  Maximise mean happiness and minimise mean weighted goodness over the nine environments
  (20 draws, T = 500) with at most 10 % of the runs dying, tuning the agent's eleven mind
  parameters; the pick is confirmed against the paper's final set on fresh draws.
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
  death_rate: 0.10   # judged with 95 % confidence; see the end of this file for why 10 %
sampler:
  name: gp            # Optuna's GPSampler: the pick's measured lead (why: the end of this file)
  until: 200          # GP for the first 200 trials, multivariate TPE after (GP's asks slow down)
  seed: 0
baselines: [paper-final, initial]
selection:            # only for a study whose confirmation race was skipped (--no-confirm)
  rule: mh-margin
  margin: 0.05
confirm:
  candidates: 30      # from the whole study, ranked by their paired score on the search draws
  block: 10           # 90 runs per candidate per block
  blocks: 10          # up to 100 draws: a difference of 0.05 needs about that many to be seen
  finalists: 3        # halving from block 2 on: 31 → 16 → 8 → 4 → 3, then to the budget
  confidence: 0.95
  reference: paper-final

# Measured noise at this setting (python benchmarks/objective_noise.py --study final --blocks 10):
# paper-final on 10 disjoint blocks of 20 draws gives MH 9.528 ± 0.069, MWG 1.765 ± 0.077 and
# 9.0 ± 2.9 deaths (mean ± standard deviation between blocks). Every trial sees the same 20 draws,
# so differences between trials are less noisy than that; `gw-tune validate` checks the pick on
# fresh draws.
# Why a 10 % death rate: an early death is mostly decided by the start cell before anything is
# learned, so every set dies in a few per cent of runs (paper-final: 15 of 270 confirmation runs,
# 5.6 %; the paper's initial set about 10 %), and a set's observed deaths on 180 runs are mostly
# luck (sd about 2.9). The race counts a set as within the limit only when the one-sided 95 %
# Clopper-Pearson upper bound of its pooled rate is: with the 270 runs of 30 confirmation draws
# that needs 18 deaths or fewer (6.7 %) for a 10 % limit, while a 5 % limit would need 7 or
# fewer (2.6 %), which only the sets tuned for MH alone reach. The search drops a trial only when its 180 runs put
# the rate confidently above 10 % (26 or more deaths), so sets that were unlucky on the search
# draws stay in. (With the earlier `deaths <= 8` the search avoided the low-MWG region, where
# sets die about as often as paper-final, and found no set better than it in both objectives.)
# Why GP: with each search, the main command for sampler seeds 0-2 and the pick tested against
# paper-final on 200 fresh draws (docs/tuning.md, "Samplers"): multivariate TPE's picks beat it in
# both objectives for 1 seed of 3, TPE with `aim: {beat: paper-final}` for none, and TPE's studies
# hold no set that does by much (re-running all 31 race candidates of one on 200 fresh draws:
# none better than +0.05 MH / -0.04 MWG). GP's studies hold many (one re-run: all 30 candidates
# +0.08 to +0.14 MH, 27 of them lower in MWG), so its picks are better in both: the current table
# is in docs/performance.md ("Picks on fresh draws"). GP's asks grow slower with the study, so it
# hands over to TPE after trial 200 (`until`); a longer run keeps GP's trials and the race takes
# its candidates from the whole study.
