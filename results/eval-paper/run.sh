#!/bin/bash
# Table I at the paper-equivalent curve budget (`--max-curves paper` = 8,000 curves, the set's own
# 30-minute cap behind it), one run at a time (one rope worker). Set by set, seed 0 of the five sets
# first, then seed 7, then overhand and figure8 at all 5 seeds; within a set, the random and inverse
# baselines, then the shipped skills, so that each set's three columns are side by side as soon as
# it is done. Records land in results/eval-paper/ as each run finishes; a rerun resumes (a run
# already recorded under the same budget and policies is skipped). PARALLEL=2 runs two at a time.
# CODE=/path/to/a/checkout runs another checkout's code (so that editing this one does not touch it).
# PART=sets runs only the test sets, PART=named only overhand and figure8 (default: both, in turn), so
# that a second core can take the named knots beside the sets; a run one of them has recorded, the
# other skips. EXECUTORS="random inverse" runs only those columns (default: all three), so that the
# baselines, which no new skills change, can go first.
set -u
ROOT="$(cd "$(dirname "$0")/../.." && pwd)"
CODE=${CODE:-$ROOT}
. "$ROOT/.venv/bin/activate"
export PYTHONPATH="$CODE"
OUT="$ROOT/results/eval-paper"
E="python -m knot eval --max-curves paper --parallel ${PARALLEL:-1} --workers 1 --quiet --json --out $OUT"
cd "$CODE"
PART=${PART:-all}
[ "$PART" = named ] || for SEEDS in 0 7; do
  for S in 3-easy 3-medium 3-hard 3-eval 4-eval; do
    for X in ${EXECUTORS:-random inverse skills}; do
      $E --set $S --executor $X --seeds $SEEDS >> "$OUT/log.jsonl" 2>> "$OUT/log.err"
    done
  done
done
[ "$PART" = sets ] || for S in overhand figure8; do
  for X in ${EXECUTORS:-random inverse skills}; do
    $E --set $S --executor $X --seeds 0,7,42,101,324 >> "$OUT/log.jsonl" 2>> "$OUT/log.err"
  done
done
echo done > "$OUT/run-$PART.done"
