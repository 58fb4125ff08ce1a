#!/bin/bash
# Level 2 of partition C with the shipped G1's recipe (results/skills/level1-long/run.sh): it starts
# from the committed 2-crossing states that the G1 run harvested (level1-long/archive-2crossings.npz);
# 20,000 prior curves, 1,000 BC steps, SAC with 50/50 batches, the shipped rewards with -1 for losing
# a start crossing, seed 0, one rope worker; stopped by --max-time. Then skill-eval of the new G2
# against random curves and the inverse model, on its own start archive's goals and on the goals the
# shipped G2 is measured on (policies/level2/goals.npz). A rerun resumes (same --out).
# CODE=/path/to/a/checkout runs another checkout's code.
ROOT="$(cd "$(dirname "$0")/../../.." && pwd)"
CODE=${CODE:-$ROOT}
. "$ROOT/.venv/bin/activate"
export PYTHONPATH="$CODE"
cd "$ROOT"
K="python $CODE/knot.py"
OUT=${OUT:-runs/C-l2-long}
$K train --partition C --level 2 --archive results/skills/level1-long/archive-2crossings.npz \
  --steps 150000 --prior-curves 20000 --bc-steps 1000 --eval-every 6000 --eval-episodes 64 --utd 2 \
  --target-entropy -2 --reward-other -0.25 --reward-stay -0.05 --reward-lost -1 \
  --seed 0 --workers 1 --torch-threads 1 --max-time ${MAX_TIME:-80m} --quiet --json --out $OUT \
  $([ -f $OUT/level2/checkpoint.pt ] && echo --resume) >> $OUT.train.json 2>> $OUT.train.err
rm -rf $OUT-policies && $K export-policies $OUT $OUT-policies > /dev/null   # goals from its start archive
$K skill-eval --policies $OUT-policies --level 2 --episodes 100 --executor all --workers 1 --json \
  > $OUT.eval.json 2> $OUT.eval.err
cp policies/level2/goals.npz $OUT-policies/level2/goals.npz   # the shipped G2's goals
$K skill-eval --policies $OUT-policies --level 2 --episodes 100 --executor skills --workers 1 --json \
  > $OUT.eval-shipped-goals.json 2>> $OUT.eval.err
echo done > $OUT.done
