#!/bin/bash
# level 0 of partition C with the prior-data recipe at a larger budget (the candidate shipped G0):
# 30,000 prior curves (hindsight-labelled random curves), 3,000 BC steps, then SAC with 50/50 batches,
# 90,000 curves in all; then skill-eval on the level's 100 fixed goals. Rerun resumes (same --out).
# usage: results/skills/level0-long/run.sh (OUT=, MAXTIME= override); uses the knot on PATH.
case "${1:-}" in -h|--help) sed -n '2,5p' "$0" | cut -c3-; exit 0;; esac
cd "$(dirname "$0")/../../.."
OUT=${OUT:-runs/C-long}
knot train --partition C --level 0 --steps 90000 --prior-curves 30000 --bc-steps 3000 \
  --eval-every 6000 --eval-episodes 64 --utd 2 --target-entropy -2 --reward-other -0.25 --reward-stay -0.05 \
  --seed 0 --workers 2 --torch-threads 1 --max-time ${MAXTIME:-85m} --quiet --json --out $OUT $([ -f $OUT/level0/checkpoint.pt ] && echo --resume) \
  > $OUT.train.json 2> $OUT.train.err
knot skill-eval --policies $OUT --level 0 --episodes 100 --executor all --workers 2 --json > $OUT.eval.json 2> $OUT.eval.err
echo done > $OUT.done
