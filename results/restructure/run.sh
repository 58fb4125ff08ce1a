#!/usr/bin/env bash
# The seeded runs that show a change of the code left behaviour alone: a tie with random curves
# (1 worker), a tie with the shipped skills (2 workers) and 2,000 training steps, all at seed 0,
# run with the code of checkout SRC into OUTDIR. Run it for the code before and after a change,
# then compare the two folders with compare.py. Uses the python on PATH (an activated venv).
# usage: results/restructure/run.sh SRC OUTDIR
set -eu
case "${1:-}" in -h|--help|"") sed -n '2,6p' "$0" | cut -c3-; exit 0;; esac
SRC=$(cd "$1" && pwd); mkdir -p "$2"; O=$(cd "$2" && pwd)
cd "$SRC"
K="python $SRC/knot.py"
$K tie --target overhand --executor random --budget 5m --seed 0 --workers 1 --out $O/tie-random --json > $O/tie-random.out 2>$O/tie-random.err
$K tie --target overhand --executor skills --budget 5m --seed 0 --workers 2 --out $O/tie-skills --json > $O/tie-skills.out 2>$O/tie-skills.err
$K train --partition C --level 0 --steps 2000 --seed 0 --workers 1 --quiet --json --out $O/train > $O/train.out 2>$O/train.err
