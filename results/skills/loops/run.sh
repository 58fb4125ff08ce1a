#!/bin/bash
# Learning per curve of training's two loops (issue 36): G0 with the shipped level-0 recipe, without its
# prior data, trained to the same 10,000 curves with the sequential loop (--staleness 0) and the
# overlapped one (--staleness 1), seeds 0 and 1; then skill-eval of each last actor on the level's 100
# fixed goals. A rerun resumes (runs/loops/; finished arms are skipped). Uses the knot on PATH.
# usage: results/skills/loops/run.sh (STEPS=, SEEDS=, RUNS= override)
case "${1:-}" in -h|--help) sed -n '2,6p' "$0" | cut -c3-; exit 0;; esac
set -e
cd "$(dirname "$0")/../../.."
HERE=results/skills/loops RUNS=${RUNS:-runs/loops} STEPS=${STEPS:-10000}
for seed in ${SEEDS:-0 1}; do
  for st in 0 1; do
    arm=staleness$st-seed$seed out=$RUNS/$arm
    [ -f $HERE/skill-eval-$arm.json ] && continue
    knot train --config recipes/skills-C-level0.yaml --prior-curves 0 --bc-steps 0 --steps $STEPS --eval-every 0 \
      --staleness $st --seed $seed --workers 2 --quiet --json --out $out \
      $([ -f $out/level0/checkpoint.pt ] && echo --resume) | tail -1 > $HERE/train-$arm.json
    cp $out/level0/metrics.jsonl $HERE/metrics-$arm.jsonl
    knot skill-eval --policies $out --level 0 --episodes 100 --which last --workers 2 --json | tail -1 > $HERE/skill-eval-$arm.json.part
    mv $HERE/skill-eval-$arm.json.part $HERE/skill-eval-$arm.json
  done
done
