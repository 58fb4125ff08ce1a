# sweeps/rewards.yaml: the reward-design question, for partition C (the paper's best) x 3 training
# seeds: the paper's rewards (+1 reaching the move's target / 0 for a curve that changes nothing /
# -1 for any other change) against the shipped skills' (+1 / -0.05 / -0.25), and the shipped ones
# with a distinct -1 for a change that loses crossings of the start (reward_lost: under the shipped
# rewards, undoing the start costs -0.25, less than seven curves that change nothing). 9 trials.
#
# Budget per trial: the same as partitions.yaml, whose header has the figures measured 2026-12-21 on
# its trial G seed 0 (1.7 h on one core: 1,960 s of training at 12.3 curves/s, 4,252 s for the 40 eval
# runs of at most 2,500 curves); 9 trials ~ 16 core-hours, ~8 h on both cores. At this budget the
# default recipe's skills do not learn (G: 3 % on skill-eval), so the sweep waits for issue 13's recipe.
# Run it with:   knot sweep rewards --results results/sweeps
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
name: rewards
description: the paper's rewards (+1/0/-1), the shipped ones (+1/-0.05/-0.25), and the shipped ones with -1 for losing a start crossing; partition C, 3 seeds
grid:
  partition: C
  seed: [0, 1, 2]
  rewards:
    paper: {reward_goal: 1.0, reward_stay: 0.0, reward_other: -1.0}
    shipped: {reward_goal: 1.0, reward_stay: -0.05, reward_other: -0.25}
    lost: {reward_goal: 1.0, reward_stay: -0.05, reward_other: -0.25, reward_lost: -1.0}
  M: 7
train:
  levels: [0, 1, 2]
  steps: [8000, 8000, 8000]   # 24,000 curves a trial (12.3 curves/s measured 2026-12-21)
  max_time: 45m               # wall cap per level, only against a stuck machine (a level: ~11 min measured)
  eval_every: 2000
  eval_episodes: 64
eval:
  set: [3-medium, 3-hard]
  seeds: [0, 7]
  max_curves: 2500            # curve budget per run (or `paper`: 8,000)
  cap: 30m
  skill_episodes: 100
resources:
  cpu: 1
