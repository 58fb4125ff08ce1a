#!/usr/bin/env bash
# The benchmarks of two checkouts (the code before and after a change), interleaved in one run so
# that both see the same load: two rounds of `knot bench sim`, `topology` and `sac`, each side in
# turn, the JSON outputs into OUTDIR. Uses the python on PATH (an activated venv).
# usage: results/bench/restructure/run.sh BEFORE AFTER OUTDIR
set -eu
case "${1:-}" in -h|--help|"") sed -n '2,5p' "$0" | cut -c3-; exit 0;; esac
BEFORE=$(cd "$1" && pwd); AFTER=$(cd "$2" && pwd); mkdir -p "$3"; O=$(cd "$3" && pwd)
for round in 1 2; do
  for side in before after; do
    if [ $side = before ]; then SRC=$BEFORE; else SRC=$AFTER; fi
    cd "$SRC"
    K="python $SRC/knot.py"
    $K bench sim --json > $O/sim-$side-$round.json 2>$O/sim-$side-$round.err
    $K bench topology --json > $O/topo-$side-$round.json 2>$O/topo-$side-$round.err
    $K bench sac --steps 200 --seeds 0 --update-rounds 12 --json > $O/sac-$side-$round.json 2>$O/sac-$side-$round.err
  done
done
