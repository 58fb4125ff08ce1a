#!/bin/bash
# Level 1 of partition C with the move frame (--move-frame: the agent also sees where the move's
# segments lie), otherwise exactly results/skills/level1-long/run.sh's recipe, the shipped G1's:
# the committed level-0 archive, 20,000 prior curves, 1,000 BC steps, 50/50 batches, the shipped
# rewards with -1 for losing a start crossing, seed 0, one rope worker; eval every 6,000 curves on
# the level's 64 fixed goals, so the learning curve lies beside level1-long's at equal curves.
# Then skill-eval on the shipped level-1 goals against random curves and the inverse model.
# A rerun resumes (same --out). CODE=/path/to/a/checkout runs another checkout's code.
ROOT="$(cd "$(dirname "$0")/../../.." && pwd)"
CODE=${CODE:-$ROOT}
. "$ROOT/.venv/bin/activate"
export PYTHONPATH="$CODE"
cd "$CODE"  # python -m runs the knot.py of the current folder
OUT=${OUT:-$ROOT/runs/C-l1-frame}
python -m knot train --partition C --level 1 --archive $ROOT/results/skills/level0-long/archive.npz \
  --steps ${STEPS:-60000} --prior-curves 20000 --bc-steps 1000 --eval-every 6000 --eval-episodes 64 --utd 2 \
  --target-entropy -2 --reward-other -0.25 --reward-stay -0.05 --reward-lost -1 --move-frame \
  --seed 0 --workers 1 --torch-threads 1 --max-time ${MAX_TIME:-120m} --quiet --json --out $OUT \
  $([ -f $OUT/level1/checkpoint.pt ] && echo --resume) >> $OUT.train.json 2>> $OUT.train.err
rm -rf $OUT-policies && python -m knot export-policies $OUT $OUT-policies > /dev/null
cp $ROOT/policies/level1/goals.npz $OUT-policies/level1/
python -m knot skill-eval --policies $OUT-policies --level 1 --episodes 100 --executor all --workers 1 --json \
  > $OUT.eval.json 2> $OUT.eval.err
echo done > $OUT.done
