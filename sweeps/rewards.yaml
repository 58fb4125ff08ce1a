# sweeps/rewards.yaml: the reward-design question. The penalty for any other topology change
# (-1, -0.1, 0) x the penalty for a curve that changes nothing (0, -0.05), for partition C
# (the paper's best) x 2 seeds: 12 trials, the same per-trial budget as partitions.yaml
# (at most about 70 minutes on this 2-core machine). Run it with:   knot sweep sweeps/rewards.yaml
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
name: rewards
description: other-change penalty x no-change penalty, partition C, 2 seeds
grid:
  partition: C
  seed: [0, 1]
  reward_goal: 1.0
  reward_other: [-1.0, -0.1, 0.0]
  reward_stay: [0.0, -0.05]
  M: 7
train:
  levels: [0, 1]
  steps: 3500
  max_time: 200s
  eval_every: 1750
  eval_episodes: 32
eval:
  set: 3-easy
  seeds: [0]
  cap: 20s
resources:
  cpu: 1
