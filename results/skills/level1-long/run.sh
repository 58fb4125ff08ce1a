#!/bin/bash
# level 1 of partition C with the prior-data recipe at a larger budget (the candidate shipped G1),
# on one core beside the Table I baselines: it starts from the committed level-0 archive that the
# shipped G0 harvested; 20,000 prior curves (hindsight-labelled random curves from those starts),
# 1,000 BC steps, then SAC with 50/50 batches; the shipped rewards with a distinct -1 for a change
# that loses crossings of the start; stopped by --max-time. Then skill-eval on the shipped level-1
# goals, against random curves and the inverse model. A rerun resumes (same --out).
# CODE=/path/to/a/checkout runs another checkout's code; STEPS=, MAX_TIME= and EXTRA= (more train
# options) let a variant of the recipe run through this script.
# usage: results/skills/level1-long/run.sh; uses the python on PATH (an activated venv).
case "${1:-}" in -h|--help) sed -n '2,10p' "$0" | cut -c3-; exit 0;; esac
ROOT="$(cd "$(dirname "$0")/../../.." && pwd)"
CODE=${CODE:-$ROOT}
export PYTHONPATH="$CODE"
cd "$ROOT"
OUT=${OUT:-runs/C-l1-long}
python "$CODE/knot.py" train --partition C --level 1 --archive results/skills/level0-long/archive.npz \
  --steps ${STEPS:-150000} --prior-curves 20000 --bc-steps 1000 --eval-every 6000 --eval-episodes 64 --utd 2 \
  --target-entropy -2 --reward-other -0.25 --reward-stay -0.05 --reward-lost -1 ${EXTRA:-} \
  --seed 0 --workers 1 --torch-threads 1 --max-time ${MAX_TIME:-135m} --quiet --json --out $OUT \
  $([ -f $OUT/level1/checkpoint.pt ] && echo --resume) >> $OUT.train.json 2>> $OUT.train.err
# skill-eval on the shipped level-1 goals (those the shipped G1 is measured on): the new G1 exported
# into a policies folder beside them
rm -rf $OUT-policies && python "$CODE/knot.py" export-policies $OUT $OUT-policies > /dev/null
cp policies/level1/goals.npz $OUT-policies/level1/
python "$CODE/knot.py" skill-eval --policies $OUT-policies --level 1 --episodes 100 --executor all --workers 1 --json \
  > $OUT.eval.json 2> $OUT.eval.err
echo done > $OUT.done
