# sweeps/smoke.yaml: 2 tiny trials (partitions G and C, seed 0) that exercise the whole path
# (Ray Tune, knot train with a learning curve of 2 points, knot skill-eval, knot eval, the tables,
# the CSV, the results folder) in well under a minute of compute. Budget per trial: 120 training
# curves, 4 skill-eval episodes, 1 eval run of at most 5 s. Used by tests/test_sweeps.py; the
# numbers it produces mean nothing.
#
# Schema (sweeps/runner.py has the full list):
#   grid:      axes partition, seed, reward_goal, reward_stay, reward_other, M (TrainConfig's names),
#              or rewards (named reward settings); each one value or a non-empty list; trials = their
#              cartesian product
#   train:     steps (per level, or a list with one per level), levels, single_run (partitions that
#              train once on the last level for the sum of the steps), workers, max_time, and any
#              other train.TrainConfig field except the grid's
#   sac:       overrides of sac.SACConfig's defaults (its field names)
#   eval:      set (one or a list), seeds, cap, max_curves (int or paper), goals (first N of each
#              set), executor (skills or random), workers, skill_episodes (knot skill-eval, per level)
#   resources: cpu per trial
# Write floats with a dot (1.0e-3): YAML 1.1 reads 1e-3 as a string.
# Results: the run folder (--out, default runs/sweeps/NAME/: checkpoints, never committed) and the
# results folder (--results RESULTS, default OUT/results; RESULTS/NAME/: one file per finished trial,
# table.md, success.png; committed in results/sweeps/NAME/). A rerun of the same command skips every
# trial recorded in either.
name: smoke
description: two tiny trials for the tests
grid:
  partition: [G, C]
  seed: 0
train:
  steps: 120
  levels: [0]
  n_envs: 4
  random_steps: 48
  level0_variants: 8
  eval_every: 60
  eval_episodes: 8
  checkpoint_every: 100000
  save_buffers: false
sac:
  hidden: [32, 32]
  batch_size: 32
  learning_starts: 48
eval:
  set: 3-easy
  goals: 1
  seeds: [0]
  cap: 5s
  skill_episodes: 4
resources:
  cpu: 1
