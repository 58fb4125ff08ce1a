# sweeps/partitions.yaml: the paper's central comparison, partitions G / A / C / AC x 5 seeds
# (20 trials). Sized for about 45 minutes on this 2-core machine: 2 trials at a time (1 CPU each),
# 10 rounds of at most about 4.5 minutes (level 0, at most 110 s of training plus its closing skill
# evaluation, then the evaluation: 5 goals x 1 seed x at most 20 s). For the paper's comparison at a
# real budget, raise levels/steps/max_time (about 2 hours: levels [0, 1], 3500 steps, 200 s, 10 goals).
# Run it with:   knot sweep sweeps/partitions.yaml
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
name: partitions
description: partitions G, A, C, AC x 5 seeds at the same training budget (the paper's Table I question)
grid:
  partition: [G, A, C, AC]
  seed: [0, 1, 2, 3, 4]
  reward_goal: 1.0
  reward_stay: 0.0
  reward_other: -1.0
  M: 7
train:
  levels: [0]
  steps: 2000           # real curves per level: ~100 s at ~20 curves/s (1 core, SAC 2x256, UTD 2)
  max_time: 110s        # cap per level on a busy machine (the trial then has fewer steps: see the table)
  eval_every: 1000      # training's own skill evaluation: at mid-level and at the end
  eval_episodes: 32
eval:
  set: 3-easy
  goals: 5
  seeds: [0]
  cap: 20s
resources:
  cpu: 1
