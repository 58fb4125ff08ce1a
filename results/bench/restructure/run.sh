#!/bin/bash
. /work/main/.venv/bin/activate
O=/tmp/base/bench; mkdir -p $O
for round in 1 2; do
for side in before after; do
  if [ $side = before ]; then cd /tmp/before; K="python /tmp/before/knot.py"; else cd /work/main; K="python /work/main/knot.py"; fi
  $K bench sim --json > $O/sim-$side-$round.out 2>$O/sim-$side-$round.err
  $K bench topology --json > $O/topo-$side-$round.out 2>$O/topo-$side-$round.err
  $K bench sac --steps 200 --seeds 0 --update-rounds 12 --json > $O/sac-$side-$round.out 2>$O/sac-$side-$round.err
done
done
echo done > $O/done
