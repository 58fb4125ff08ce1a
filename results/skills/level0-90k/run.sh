#!/bin/bash
# The shipped G0's recipe and seed (results/skills/level0-long/run.sh) run to its full 90,000 curves
# (the shipped G0 was the same run stopped by its wall cap at 54,378), alone on the 2 cores except
# for a Table I evaluation at nice 19; then its best actor exported here with the level's goals, so
# that `knot skill-eval --policies results/skills/level0-90k/policies --level 0` checks it. Not shipped.
cd "$(dirname "$0")/../../.." && . .venv/bin/activate
MAXTIME=150m OUT=runs/C-long results/skills/level0-long/run.sh
knot export-policies runs/C-long results/skills/level0-90k/policies --force
