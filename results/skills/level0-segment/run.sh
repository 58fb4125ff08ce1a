#!/bin/bash
# Level 0 of partition C: the shipped G0's recipe (results/skills/level0-long/run.sh: 30,000 prior
# curves, 3,000 BC steps, SAC with 50/50 batches, UTD 2, target entropy -2, stay -0.05, other -0.25,
# seed 0) with one change, --action-space segment (mdp.ACTION_SPACES), on one rope worker, stopped
# at 42,000 curves (the long run's evals at 36,000 and 42,000 curves are the comparison). Then
# skill-eval of the best G0 on the shipped level-0 goals against random curves and the inverse
# model. A rerun resumes (same --out). CODE=/path/to/a/checkout runs another checkout's code.
ROOT="$(cd "$(dirname "$0")/../../.." && pwd)"
CODE=${CODE:-$ROOT}
. "$ROOT/.venv/bin/activate"
export PYTHONPATH="$CODE"
cd "$ROOT"
OUT=${OUT:-runs/C-l0-segment}
RES=${RES:-results/skills/level0-segment}
python "$CODE/knot.py" train --partition C --level 0 --steps ${STEPS:-42000} --prior-curves 30000 --bc-steps 3000 \
  --eval-every 6000 --eval-episodes 64 --utd 2 --target-entropy -2 --reward-other -0.25 --reward-stay -0.05 \
  --action-space segment --seed 0 --workers 1 --torch-threads 1 --max-time 24h --quiet --json --out $OUT \
  $([ -f $OUT/level0/checkpoint.pt ] && echo --resume) >> $OUT.train.json 2>> $OUT.train.err
rm -rf $OUT-policies && python "$CODE/knot.py" export-policies $OUT $OUT-policies > /dev/null
cp policies/level0/goals.npz $OUT-policies/level0/
python "$CODE/knot.py" skill-eval --policies $OUT-policies --level 0 --episodes 100 --executor all --workers 1 --json \
  > $OUT.eval.json 2> $OUT.eval.err
mkdir -p $RES && cp $OUT/level0/metrics.jsonl $OUT/level0/config.json $RES/ && cp $OUT.eval.json $RES/skill-eval.json
echo done > $OUT.done
