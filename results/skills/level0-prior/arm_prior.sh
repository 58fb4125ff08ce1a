#!/bin/bash
# the prior arm, then the skill-evals of both arms (one heavy process at a time)
set -e
cd /work/main && . .venv/bin/activate
COMMON="--partition C --level 0 --steps 24000 --eval-every 3000 --eval-episodes 64 --utd 2 --target-entropy -2 --reward-other -0.25 --reward-stay -0.05 --seed 0 --workers 1 --torch-threads 1 --max-time 40m --quiet --json"
/usr/bin/time -v knot train $COMMON --out runs/l0-prior --prior-curves 10000 --bc-steps 1000 > runs/l0-prior.out 2> runs/l0-prior.err
# the BC-only actor (before any SAC update), as a policies folder
mkdir -p runs/l0-prior-bc/level0/best
cp runs/l0-prior/level0/config.json runs/l0-prior/level0/archive_start.npz runs/l0-prior-bc/level0/
cp runs/l0-prior/level0/bc/G0.pt runs/l0-prior-bc/level0/best/G0.pt
for arm in base prior; do
  knot skill-eval --policies runs/l0-$arm --level 0 --episodes 100 --executor both --json > runs/eval-$arm-best.out
done
knot skill-eval --policies runs/l0-prior-bc --level 0 --episodes 100 --executor skills --json > runs/eval-prior-bc.out
for arm in base prior; do
  knot skill-eval --policies runs/l0-$arm --level 0 --episodes 100 --executor skills --which last --json > runs/eval-$arm-last.out
done
echo done
