"""The last move of Table I, executor by executor. Every 3-crossing goal's runs end at the same
wall: the searches reach its 2-crossing predecessors and then fail the last move (the records'
`reached`). This probe measures that move alone, per curve, on the configurations the searches
themselves reached.

Configurations: each Table I trajectory (results/eval-paper*/runs/SET/*/cap1800s_c8000/gNN_s0) of
the goal is replayed from the straight rope, and its last configuration of a 2-crossing state one
move from the goal (in the full high-level graph) is kept; at most PER_GOAL a goal, the first in path order.
From each, every executor runs BATCHES of its own batches for that move (random and inverse: 6
single curves; shipped skills C: 3 episodes of up to 7 curves), as the planner would call it.
Counted: curves simulated, batches with a hit (a curve reaching the goal), and what each curve's
result was: the goal, another 3-crossing state, the same P-data, another 2-crossing state, fewer
crossings, or unstable. POLICIES=dir probes other skills (a candidate G2) in place of the shipped
ones; EXECUTORS=skills probes only them. Run from the repository root (one rope worker):
    python results/skills/last-move/probe.py SETS BATCHES PER_GOAL OUT.json
e.g. python results/skills/last-move/probe.py 3-medium,3-hard 20 3 results/skills/last-move/probe.json"""
import glob
import json
import os
import sys
import time
from collections import Counter
from pathlib import Path

import numpy as np

sys.path.insert(0, ".")
import evaluate, planner, rope_sim, topology  # noqa: E402
from topology import pdata_from_points  # noqa: E402

sets, BATCHES, PER_GOAL, out_path = sys.argv[1].split(","), int(sys.argv[2]), int(sys.argv[3]), sys.argv[4]
ALL = ("random", "inverse", "skills")
EXECUTORS = tuple(os.environ.get("EXECUTORS", " ".join(ALL)).split())


def configurations(sim, set_name, i, plans):
    """[(Node, goal)]: the last 2-crossing one-move-from-goal configuration of each trajectory."""
    out = []
    for path in sorted(glob.glob(f"results/eval-paper*/runs/{set_name}/*/cap1800s_c8000/g{i:02d}_s0.traj.json")):
        traj = json.load(open(path))
        sim.reset()
        last = None
        for s in traj["steps"]:
            r = sim.execute(rope_sim.Curve.from_list(s["curve"]))
            if not r.stable:
                break
            p = pdata_from_points(r.points)
            nexts = [t for t in plans.succ.get(p, []) if t in plans.goals]
            if p.n == 2 and nexts:
                last = (p, sim.snapshot(), np.asarray(r.points), nexts[0])
        if last is None:
            continue
        p, snap, pts, goal = last
        out.append((planner.Node(p, snap, pts.astype(np.float32), -1, (), 0.0), goal, path))
        if len(out) >= PER_GOAL:
            break
    return out


def kind(p, src, goal):
    if p is None:
        return "unstable"
    if p == goal:
        return "goal"
    if p == src:
        return "stay"
    return {3: "other 3-crossing"}.get(p.n, "other 2-crossing" if p.n == src.n else
                                        ("fewer crossings" if p.n < src.n else "more crossings"))


def main():
    executors = {x: planner.make_executor(x, os.environ.get("POLICIES") if x == "skills" else None) for x in EXECUTORS}
    sim = rope_sim.RopeSim()
    rows, t0 = [], time.time()
    with rope_sim.Pool(1) as pool:
        for set_name in sets:
            goals, _ = evaluate.set_goals(set_name)
            for i, (label, g) in enumerate(goals):
                plans = planner.Plans(g)
                for c, (node, goal, path) in enumerate(configurations(sim, set_name, i, plans)):
                    moves = plans.moves(node.pdata, goal)
                    for x, ex in executors.items():
                        rng = np.random.default_rng([5, i, c, ALL.index(x)])
                        budget = planner.CurveBudget(pool)
                        hits, outcomes = 0, Counter()
                        for _ in range(BATCHES):
                            eps = ex.episodes(node, goal, moves, rng, budget, float("inf"))
                            got = False
                            for e in eps:
                                ps = list(e.pdatas) + ([None] if not e.stable else [])
                                for p in ps:
                                    outcomes[kind(p, node.pdata, goal)] += 1
                                got |= goal in e.pdatas
                            hits += got
                        rows.append(dict(set=set_name, goal=i, label=label, config=c, source=path,
                                         state=node.pdata.compact(), executor=x, batches=BATCHES,
                                         batch_hits=hits, curves=budget.used, outcomes=dict(outcomes)))
                        print(f"{time.time() - t0:6.0f}s {label} c{c} {x:8s} hits {hits:2d}/{BATCHES} "
                              f"curves {budget.used:4d} {dict(outcomes)}", flush=True)
    summary = {}
    for x in EXECUTORS:
        r = [row for row in rows if row["executor"] == x]
        tot = Counter()
        for row in r:
            tot.update(row["outcomes"])
        curves = sum(row["curves"] for row in r)
        summary[x] = dict(configurations=len(r), curves=curves, goal_curves=tot["goal"],
                          goal_per_1000_curves=round(1000 * tot["goal"] / max(curves, 1), 2),
                          batches_with_hit=sum(row["batch_hits"] for row in r), batches=sum(row["batches"] for row in r),
                          configurations_with_hit=sum(row["batch_hits"] > 0 for row in r),
                          outcomes=dict(tot))
    Path(out_path).write_text(json.dumps(dict(sets=sets, batches=BATCHES, per_goal=PER_GOAL, seconds=round(time.time() - t0),
                                              summary=summary, rows=rows), indent=1))
    print(json.dumps(summary, indent=1))


if __name__ == "__main__":
    main()
