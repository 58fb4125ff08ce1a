#!/bin/bash
# level 1, both arms from the same start archive (the stand-in archive harvested by random curves,
# which the shipped level-1 goals come from), side by side: the prior recipe, and the prior recipe
# with a distinct reward (-1) for a change that loses crossings of the start. 24,000 curves each.
cd "$(dirname "$0")/../../.." && . .venv/bin/activate
mkdir -p runs/standin
[ -f runs/standin/level1_archive.npz ] || python -c "
import rope_sim, evaluate
with rope_sim.Pool(2) as pool:
    evaluate.random_start_archive(pool, 1, seed=0, curves=2000).save('runs/standin/level1_archive.npz')"
COMMON="--partition C --level 1 --steps 24000 --eval-every 3000 --eval-episodes 64 --utd 2 --target-entropy -2 \
  --reward-other -0.25 --reward-stay -0.05 --seed 0 --workers 1 --torch-threads 1 --max-time 60m --quiet --json \
  --archive runs/standin/level1_archive.npz --prior-curves 10000 --bc-steps 1000"
knot train $COMMON --out runs/l1-prior > runs/l1-prior.out 2> runs/l1-prior.err &
knot train $COMMON --out runs/l1-lost --reward-lost -1 > runs/l1-lost.out 2> runs/l1-lost.err &
wait
for a in prior lost; do
  knot skill-eval --policies runs/l1-$a --level 1 --episodes 100 --executor all --workers 2 --json > runs/eval-l1-$a.out 2> runs/eval-l1-$a.err
done
echo done > runs/l1-lost.done
