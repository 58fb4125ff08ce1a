#!/usr/bin/env bash
# Table I of the reference search (the paper's loop) at the paper's budget in curves (`--max-curves
# paper` = 8,000 curves a run, the set's 30-minute cap behind it): every test set at seeds 0 and 7
# and the named knots at seeds 0, 7, 42, 101 and 324, each (goal, seed) with the shipped skills,
# random curves and the inverse model in turn, one rope worker a run. Records, table.md, table.json and the anytime plots land in OUT
# (default: this folder). A rerun resumes: runs already recorded are skipped, so on the committed
# records it simulates no curve and only rewrites the tables (about a minute). SEARCH=evidence or
# SEARCH=scored runs the same table under that search, beside the reference search's records;
# EXECUTOR=aimed (or skills, random, inverse) runs one executor instead of the paper's three.
# usage: results/eval-paper/run.sh [--help]   (OUT=DIR, PARALLEL=K: K runs at a time, SETS="3-easy ...", SEARCH, EXECUTOR)
set -euo pipefail
case "${1:-}" in -h|--help) sed -n '2,10p' "$0" | cut -c3-; exit 0;; esac
cd "$(dirname "$0")/../.."
OUT=${OUT:-results/eval-paper}
E="python -m knot eval --search ${SEARCH:-reference} --executor ${EXECUTOR:-all} --max-curves paper --parallel ${PARALLEL:-1} --workers 1 --quiet --json --out $OUT"
for S in ${SETS:-3-easy 3-medium 3-hard 3-eval 4-eval overhand figure8}; do
  case $S in overhand|figure8) SEEDS=0,7,42,101,324;; *) SEEDS=0,7;; esac
  $E --set "$S" --seeds $SEEDS > /dev/null
done
echo "Table I: $OUT/table.md"
