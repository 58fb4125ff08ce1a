#!/bin/bash
# The last part of run.sh on its own (overhand and figure8 at 5 seeds, random, inverse, skills), so
# that a second core can work on it while run.sh goes through the test sets; the two never run the
# same (goal, seed, executor): whichever records a run first, the other skips it. Same budget,
# flags and output folder as run.sh; CODE as there.
set -u
ROOT="$(cd "$(dirname "$0")/../.." && pwd)"
CODE=${CODE:-$ROOT}
. "$ROOT/.venv/bin/activate"
export PYTHONPATH="$CODE"
OUT="$ROOT/results/eval-paper"
E="python -m knot eval --max-curves paper --parallel 1 --workers 1 --quiet --json --out $OUT"
cd "$CODE"
for S in overhand figure8; do
  for X in random inverse skills; do
    $E --set $S --executor $X --seeds 0,7,42,101,324 >> "$OUT/log-named.jsonl" 2>> "$OUT/log-named.err"
  done
done
echo done > "$OUT/run-named.done"
