#!/bin/bash
# usage: run_before.sh SRC OUTDIR
SRC=$1; O=$2; mkdir -p $O
. /work/main/.venv/bin/activate
cd $SRC
K="python $SRC/knot.py"
$K tie --target overhand --executor random --budget 5m --seed 0 --workers 1 --out $O/tie-random --json > $O/tie-random.out 2>$O/tie-random.err
$K tie --target overhand --executor skills --budget 5m --seed 0 --workers 2 --out $O/tie-skills --json > $O/tie-skills.out 2>$O/tie-skills.err
$K train --partition C --level 0 --steps 2000 --seed 0 --workers 1 --quiet --json --out $O/train > $O/train.out 2>$O/train.err
echo finished > $O/done
