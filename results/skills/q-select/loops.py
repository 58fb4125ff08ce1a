"""What random curves do from level-1 starts, by the size of the start's loop (links between its two
passages), on collect.py's data. Run from the root:
    python results/skills/q-select/loops.py DATA.npz OUT.json"""
import json, sys
from functools import lru_cache
import numpy as np
sys.path.insert(0, ".")
import mdp, topology
d = dict(np.load(sys.argv[1]))


@lru_cache(None)
def targets(s):
    p = topology.parse_pdata(s)
    return {mdp.target_of(p, m).compact() for m in mdp.moves_of(p)}


loop = np.abs(d["params"][:, 1] - d["params"][:, 0])
src, got = d["src"].astype(str), d["got"].astype(str)
legal = np.array([g in targets(s) for s, g in zip(src, got)])
lost, same = got == "", got == src
out = []
for a, b in zip([0, 3, 5, 7, 9, 11, 13, 15], [3, 5, 7, 9, 11, 13, 15, 21]):
    m = (loop >= a) & (loop < b)
    row = {"loop_links": [a, b], "share_of_starts": float(m.mean()), "legal_move": float(legal[m].mean()),
           "lost_the_crossing": float(lost[m].mean()), "unchanged": float(same[m].mean())}
    out.append(row)
    print(row)
json.dump({"data": sys.argv[1], "images": int(len(loop)), "by_loop": out}, open(sys.argv[2], "w"), indent=1)
