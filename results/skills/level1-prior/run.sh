#!/bin/bash
# level 1, both arms from the same start archive (the prior arm's level-0 archive, seed 0), in parallel
cd /work/main && . .venv/bin/activate
COMMON="--partition C --level 1 --steps 24000 --eval-every 3000 --eval-episodes 64 --utd 2 --target-entropy -2 --reward-other -0.25 --reward-stay -0.05 --seed 0 --workers 1 --torch-threads 1 --max-time 40m --quiet --json --archive runs/l0-prior/level0/archive.npz"
knot train $COMMON --out runs/l1-base > runs/l1-base.out 2> runs/l1-base.err &
knot train $COMMON --out runs/l1-prior --prior-curves 10000 --bc-steps 1000 > runs/l1-prior.out 2> runs/l1-prior.err &
wait
for a in base prior; do
  knot skill-eval --policies runs/l1-$a --level 1 --episodes 100 --executor all --workers 2 --json > runs/eval-l1-$a.out 2>&1
done
echo done > runs/level1.done
