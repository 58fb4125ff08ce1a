#!/bin/bash
# Level 1 of partition C: the shipped G1's recipe (results/skills/level1-long/run.sh) with one change,
# --explore move-aware: its 20,000 prior curves, its first random steps and its 20 % exploring
# episodes carry a link of the requested move's over segment across its under segment (a quarter
# stay uniform). Same seed, archive, rewards and SAC settings; stopped at 36,000 curves, where the
# long run's best eval was. Then skill-eval of the best G1 on the shipped level-1 goals, against
# random curves and the inverse model. A rerun resumes (same --out).
# CODE=/path/to/a/checkout runs another checkout's code; OUT= and RES= name the run folder and the
# committed results folder (default: the either-side move-aware version of 6d4d842, run from it).
ROOT="$(cd "$(dirname "$0")/../../.." && pwd)"
CODE=${CODE:-$ROOT}
. "$ROOT/.venv/bin/activate"
export PYTHONPATH="$CODE"
cd "$ROOT"
OUT=${OUT:-runs/C-l1-explore}
python "$CODE/knot.py" train --partition C --level 1 --archive results/skills/level0-long/archive.npz \
  --steps 36000 --prior-curves 20000 --bc-steps 1000 --eval-every 6000 --eval-episodes 64 --utd 2 \
  --target-entropy -2 --reward-other -0.25 --reward-stay -0.05 --reward-lost -1 --explore move-aware \
  --seed 0 --workers 1 --torch-threads 1 --quiet --json --out $OUT \
  $([ -f $OUT/level1/checkpoint.pt ] && echo --resume) >> $OUT.train.json 2>> $OUT.train.err
rm -rf $OUT-policies && python "$CODE/knot.py" export-policies $OUT $OUT-policies > /dev/null
cp policies/level1/goals.npz $OUT-policies/level1/
python "$CODE/knot.py" skill-eval --policies $OUT-policies --level 1 --episodes 100 --executor all --workers 1 --json \
  > $OUT.eval.json 2> $OUT.eval.err
RES=${RES:-results/skills/level1-explore}
mkdir -p $RES && cp $OUT/level1/metrics.jsonl $OUT/level1/config.json $RES/
cp $OUT.eval.json $RES/skill-eval.json
echo done > $OUT.done
