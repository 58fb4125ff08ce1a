#!/bin/bash
# Level 1 of partition C: the shipped G1's recipe (results/skills/level1-long/run.sh) with one change,
# --explore move-aware: its 20,000 prior curves, its first random steps and its 20 % exploring
# episodes carry a link of the requested move's over segment across its under segment (a quarter
# stay uniform). Same seed, archive, rewards and SAC settings; stopped at 36,000 curves, where the
# long run's best eval was. Then skill-eval of the best G1 on the shipped level-1 goals, against
# random curves and the inverse model. A rerun resumes (same --out).
# It runs level1-long/run.sh with STEPS, EXTRA and a wall cap it never reaches. CODE=/path/to/a/checkout
# runs another checkout's code; OUT= and RES= name the run folder and the
# committed results folder (default: the either-side move-aware version of 6d4d842, run from it).
cd "$(dirname "$0")/../../.."
OUT=${OUT:-runs/C-l1-explore}
STEPS=36000 MAX_TIME=24h EXTRA="--explore move-aware" OUT=$OUT results/skills/level1-long/run.sh
RES=${RES:-results/skills/level1-explore}
mkdir -p $RES && cp $OUT/level1/metrics.jsonl $OUT/level1/config.json $RES/
cp $OUT.eval.json $RES/skill-eval.json
