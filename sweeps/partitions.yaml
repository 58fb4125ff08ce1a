# sweeps/partitions.yaml: the paper's central comparison (Table I): partitions G / A / C / AC at the
# same number of training curves per trial, x 3 training seeds (12 trials; adding seeds 3 and 4 to the
# grid later keeps every finished trial, whose key does not depend on the grid's other values).
#
# Budget per trial (the sizes below; measured 2026-12-21 on the trial G seed 0, commit 57176d1, one
# trial at a time on one core with `taskset -c 1 knot sweep sweeps/partitions.yaml`, a Table I run on
# the other core; its record is results/sweeps/partitions/trials/G_s0_*.json):
#   training  24,000 curves for every partition, covering every move up to 3 crossings (sources 0..2):
#             C and AC spread them over curriculum levels 0, 1, 2 (8,000 each, each level starting
#             from the archive the previous one harvested); G and A train once on level 2 (sources
#             0..2, from level 0's start) for all 24,000 (train.single_run).
#             Measured: G's 24,017 curves took 1,960 s (12.3 curves/s). The recipe is the default one
#             (no prior data, the paper's rewards): issue 13's prior recipe is not the default.
#   skill-eval  100 episodes per trained level (C, AC: 3 levels; G, A: 1), <= 7 curves each: 24 s for G.
#   eval      3-medium and 3-hard (10 goals each) x planner seeds 0 and 7 = 40 runs, each stopped at
#             max_curves = 2,500 curves (evaluate.ONE_PROCESS_CURVES: one reference process for the
#             paper's 30 minutes; `paper` = 8,000 curves, the reference loop's 30 minutes); a solved
#             run stops early. Measured: 4,252 s for G's 40 runs (106 s a run).
#   => G's trial took 6,236 s (1.7 h). 12 trials ~ 21 core-hours, ~10.5 h on both cores; at
#      `max_curves: paper` the eval would take ~3x as long (~4.5 h a trial, ~55 core-hours).
# Against the paper's compute: 24,000 training curves are 1.2 % of one of its agents' 2M steps (0.4 % of
# C's three agents); 2,500 curves a run are 31 % of the paper-equivalent 8,000.
# At this budget the skills do not learn: G reached 3 % on skill-eval and solved 3 of its 40 eval runs
# (random curves, at 2,500 curves: 3-medium 1/10, 3-hard 1/10 at seed 0), so the sweep would compare
# untrained skills. It waits for a recipe that learns at a budget a sweep can afford (issue 13).
# The paper's Table I, 3-medium (30 min): G 28 %, A 28 %, C 44 %, AC 26 %; results/sweeps/partitions/
# table.md puts it beside ours. Run it with:   knot sweep partitions --results results/sweeps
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
name: partitions
description: partitions G, A, C, AC x 3 seeds, 24,000 training curves per trial (the paper's Table I question)
grid:
  partition: [G, A, C, AC]
  seed: [0, 1, 2]
  reward_goal: 1.0
  reward_stay: 0.0
  reward_other: -1.0
  M: 7
train:
  levels: [0, 1, 2]
  steps: [8000, 8000, 8000]   # 24,000 curves a trial (G: 1,960 s at 12.3 curves/s, measured 2026-12-21)
  single_run: [G, A]          # G and A: one run on level 2 (sources 0..2) for the 24,000 curves
  max_time: 45m               # wall cap per level (a single run: 2h15m), only against a stuck machine: at the
                              # measured 12 curves/s a level's 8,000 curves take ~11 min
  eval_every: 2000            # the learning curve: a skill evaluation every 2,000 curves
  eval_episodes: 64
eval:
  set: [3-medium, 3-hard]
  seeds: [0, 7]
  max_curves: 2500            # curve budget per run (or `paper`: 8,000); G's 40 runs: 4,252 s
  cap: 30m                    # the paper's wall cap; the curve budget binds first
  skill_episodes: 100
resources:
  cpu: 1
