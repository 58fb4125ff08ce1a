#!/bin/bash
# Level 0 of partition AC (one agent per move type: G0_R1, G0_R2) against the shipped G0's partition C
# (one agent for both), everything else the shipped G0's recipe and seed (results/skills/level0-long/
# run.sh): G0's R2 failures are mostly an R1 made instead, so does an agent of its own help R2?
# Compared at equal curves with the C run's committed learning curve; then skill-eval on the same
# 100 goals. Rerun resumes (same --out).
cd "$(dirname "$0")/../../.." && . .venv/bin/activate
OUT=${OUT:-runs/AC-l0}
knot train --partition AC --level 0 --steps ${STEPS:-54000} --prior-curves 30000 --bc-steps 3000 \
  --eval-every 6000 --eval-episodes 64 --utd 2 --target-entropy -2 --reward-other -0.25 --reward-stay -0.05 \
  --seed 0 --workers 2 --torch-threads 1 --max-time ${MAXTIME:-85m} --quiet --json --out $OUT $([ -f $OUT/level0/checkpoint.pt ] && echo --resume) \
  > $OUT.train.json 2> $OUT.train.err
knot skill-eval --policies $OUT --level 0 --episodes 100 --executor all --workers 2 --json > $OUT.eval.json 2> $OUT.eval.err
echo done > $OUT.done
