#!/bin/bash
# Level 1, quarter turns as augmentation against the 4x recipe, side by side at equal curves: both
# arms are results/skills/level1-long/run.sh's recipe (the committed level-0 archive, 20,000 prior
# curves, 1,000 BC steps, 50/50 batches, the shipped rewards with -1 for losing a start crossing),
# one core each, seed 0, 60,000 curves; the second adds --augment-rotations. Then skill-eval of both
# on the level's fixed goals (those of its start archive). A rerun resumes (same --out).
# ARMS=rot runs the rotation arm only (its base arm is the shipped G1's run, results/skills/level1-long).
ROOT="$(cd "$(dirname "$0")/../../.." && pwd)"
CODE=${CODE:-$ROOT}
. "$ROOT/.venv/bin/activate"
export PYTHONPATH="$CODE"
cd "$ROOT"
COMMON="--partition C --level 1 --archive results/skills/level0-long/archive.npz --steps 60000 \
  --prior-curves 20000 --bc-steps 1000 --eval-every 6000 --eval-episodes 64 --utd 2 --target-entropy -2 \
  --reward-other -0.25 --reward-stay -0.05 --reward-lost -1 --seed 0 --workers 1 --torch-threads 1 \
  --buffer-capacity 1000000 --max-time ${MAX_TIME:-150m} --quiet --json"
for ARM in ${ARMS:-base rot}; do
  OUT=runs/l1-$ARM
  EXTRA=$([ $ARM = rot ] && echo --augment-rotations)
  python "$CODE/knot.py" train $COMMON $EXTRA --out $OUT $([ -f $OUT/level1/checkpoint.pt ] && echo --resume) \
    >> $OUT.train.json 2>> $OUT.train.err &
done
wait
for ARM in ${ARMS:-base rot}; do
  python "$CODE/knot.py" skill-eval --policies runs/l1-$ARM --level 1 --episodes 100 --executor skills --workers 1 --json \
    > runs/l1-$ARM.eval.json 2> runs/l1-$ARM.eval.err
done
echo done > runs/l1-rot.done
