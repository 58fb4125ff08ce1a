"""Does repositioning open a requested move that no single curve makes? For each level-1 goal on
which the landscape run (landscape_l1.json) found no hit in 192 curves, two arms of 192 uniform
segment-space curves each (landscape.decode's decoding):
  * 'direct': 192 more curves from the goal's own start, with fresh seeds (the control: a goal whose
    rate is low but not zero shows hits here too);
  * 'reposition': up to K uniform segment-space curves from the start that keep its P-data (a
    'stay': the rope moved, the topology did not), then 192 / K curves from each such configuration.
A hit is a stable curve whose P-data is the move's target. Writes OUT.json. Run from the root:
    python results/skills/structured/reposition.py K OUT.json"""
import json, sys, time
from pathlib import Path
import numpy as np
sys.path.insert(0, ".")
sys.path.insert(0, str(Path(__file__).parent))
import rope_sim, skills, mdp
from landscape import segment_links, decode

N = 192
K, out_path = int(sys.argv[1]), sys.argv[2]
goals = skills.load_goals("policies/level1/goals.npz")
land = json.load(open(Path(__file__).parent / "landscape_l1.json"))
cold = [r["goal"] for r in land["rows"] if sum(r["hit"]) == 0]
t0 = time.time()
rows = []


def hits(pool, snap, pts, s, m, target, rng, n):
    over, under = segment_links(s, m)  # from this configuration's own passages
    res = pool.run([(snap, decode(pts, over, under, a)) for a in rng.uniform(-1, 1, (n, 4))])
    return sum(r.stable and mdp.crossings(r.points)[0] == target for r in res)


with rope_sim.Pool(1) as pool:
    for k in cold:
        s, m = goals[k]
        target = mdp.target_of(s.pdata, m)
        rng = np.random.default_rng([1, 79, k])
        direct = hits(pool, s.snapshot, s.points, s, m, target, rng, N)
        over, under = segment_links(s, m)
        first = pool.run([(s.snapshot, decode(s.points, over, under, a)) for a in rng.uniform(-1, 1, (4 * K, 4))])
        stays = [r for r in first if r.stable and mdp.crossings(r.points)[0] == s.pdata][:K]
        rep = 0
        for r in stays:
            st = mdp.Start(r.snapshot, r.points)
            rep += hits(pool, r.snapshot, r.points, st, m, target, rng, N // max(len(stays), 1))
        rows.append({"goal": k, "move_type": mdp.move_type(m), "direct": int(direct), "stays": len(stays),
                     "reposition": int(rep), "reposition_curves": (N // max(len(stays), 1)) * len(stays)})
        if len(rows) % 10 == 0:
            print(len(rows), round(time.time() - t0), flush=True)
out = {"goals": len(cold), "K": K, "curves_per_arm": N, "seconds": round(time.time() - t0, 1),
       "goals_with_a_direct_hit": sum(r["direct"] > 0 for r in rows),
       "goals_with_a_reposition_hit": sum(r["reposition"] > 0 for r in rows),
       "direct_hit_rate": sum(r["direct"] for r in rows) / (N * len(rows)),
       "reposition_hit_rate": sum(r["reposition"] for r in rows) / max(sum(r["reposition_curves"] for r in rows), 1),
       "rows": rows}
print(json.dumps({k: v for k, v in out.items() if k != "rows"}, indent=1))
json.dump(out, open(out_path, "w"), indent=1)
