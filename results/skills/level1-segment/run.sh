#!/bin/bash
# Level 1 of partition C: the shipped G1's recipe (results/skills/level1-long/run.sh) with one change,
# --action-space segment: the agent's 4 numbers name a curve relative to the requested move's
# segments (the grabbed link's place along the over segment, an aim point along the under segment,
# how far past it, z_max; mdp.ACTION_SPACES), so that its 20,000 prior curves, its exploring
# episodes and its own actions all aim at the move. Same seed, archive, rewards and SAC settings;
# stopped at 36,000 curves, where the long run's best eval was and where level1-explore/ stopped.
# Then skill-eval of the best G1 on the shipped level-1 goals, against random curves and the inverse
# model. A rerun resumes (same --out). CODE=/path/to/a/checkout runs another checkout's code.
cd "$(dirname "$0")/../../.."
OUT=${OUT:-runs/C-l1-segment}
STEPS=${STEPS:-36000} MAX_TIME=24h EXTRA="--action-space segment" OUT=$OUT results/skills/level1-long/run.sh
RES=${RES:-results/skills/level1-segment}
mkdir -p $RES && cp $OUT/level1/metrics.jsonl $OUT/level1/config.json $RES/
cp $OUT.eval.json $RES/skill-eval.json
