# sweeps/smoke.yaml: 2 tiny trials (partitions G and C, seed 0) that exercise the whole path
# (Ray Tune, knot train, knot eval, the table and the CSV) in well under a minute of compute.
# Used by tests/test_sweeps.py; the numbers it produces mean nothing.
#
# Schema (sweeps/runner.py has the full list):
#   grid:      axes partition, seed, reward_goal, reward_stay, reward_other, M (TrainConfig's names);
#              each one value or a non-empty list; trials = their cartesian product
#   train:     steps (per level, or a list with one per level), levels, workers, max_time, and any
#              other train.TrainConfig field except the grid's
#   sac:       overrides of sac.SACConfig's defaults (its field names)
#   eval:      set, seeds, cap, goals (first N of the set), executor (skills or random), workers
#   resources: cpu per trial
# Write floats with a dot (1.0e-3): YAML 1.1 reads 1e-3 as a string.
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
  eval_every: 0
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
resources:
  cpu: 1
