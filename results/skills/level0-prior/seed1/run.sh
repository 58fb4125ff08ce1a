#!/bin/bash
cd /work/main && . .venv/bin/activate
COMMON="--partition C --level 0 --steps 24000 --eval-every 3000 --eval-episodes 64 --utd 2 --target-entropy -2 --reward-other -0.25 --reward-stay -0.05 --seed 1 --workers 1 --torch-threads 1 --max-time 40m --quiet --json"
knot train $COMMON --out runs/l0-prior-s1 --prior-curves 10000 --bc-steps 1000 > runs/l0-prior-s1.out 2> runs/l0-prior-s1.err
knot skill-eval --policies runs/l0-prior-s1 --level 0 --episodes 100 --executor both --json > runs/eval-prior-s1.out 2>&1
knot train $COMMON --out runs/l0-base-s1 > runs/l0-base-s1.out 2> runs/l0-base-s1.err
knot skill-eval --policies runs/l0-base-s1 --level 0 --episodes 100 --executor both --json > runs/eval-base-s1.out 2>&1
echo done > runs/seed1.done
