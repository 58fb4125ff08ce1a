"""How often does a move-aware curve proposal perform the requested move, against uniform random
curves? For each of the level's 100 shipped skill-eval goals (start, requested move), N curves from
the start under each proposal; a hit is a stable curve whose P-data is exactly the move's target.

The proposal ("segments"): grab a link of the move's over segment (for R1, its one segment) and
carry it to where a link of the under segment lies, plus a Gaussian offset of SIGMA metres; z_max
uniform. It knows only which links the move names (rho's masks) and where the rope lies (eta),
never the outcome: a prior over curves, not a demonstration. "move-aware" is `mdp.move_aware_action`
without its uniform share: the over segment's rope end half the time, where it holds one, and the
target pushed on past the under segment, away from the grabbed link, along its normal. (At commit 6d4d842
it pushed to either side, and reach_l1.json and reach_l2.json were written so; reach_l1_far.json
came from a script-local 'far' arm that did what move-aware does now.) Run from the root:
    python results/skills/proposal/reach.py LEVEL N SIGMA OUT.json [random,segments,move-aware]"""
import json, sys, time
import numpy as np
sys.path.insert(0, ".")
import rope_sim, skills, mdp
from rope_sim import Curve, N_LINKS, D_RANGE, Z_RANGE


def segment_links(src, move):
    """Links of the over and the under segment of `move` on the rope whose passages are `params`."""
    rho = mdp.encode_move(move, src.params)
    o = len(mdp.MOVE_TYPES)
    over = np.flatnonzero(rho[o:o + N_LINKS] > 0.5)
    under = np.flatnonzero(rho[o + N_LINKS:o + 2 * N_LINKS] > 0.5)
    if len(over) == 0:
        over = np.flatnonzero(rho[o:o + N_LINKS] > 0)
    if len(under) == 0:
        under = np.flatnonzero(rho[o + N_LINKS:o + 2 * N_LINKS] > 0)
    return over, under


def segment_curve(points, over, under, rng, sigma):
    """'segments': a link of the over segment to a link of the under segment, plus N(0, sigma)."""
    p = np.asarray(points)[:, :2]
    centre = 0.5 * (p[:-1] + p[1:])
    i, j = int(rng.choice(over)), int(rng.choice(under))
    d = centre[j] - centre[i] + rng.normal(0.0, sigma, 2)
    d = np.clip(d, *D_RANGE)
    return Curve(i, float(d[0]), float(d[1]), float(rng.uniform(*Z_RANGE)))


PROPOSALS = {"segments": segment_curve}


level, N, sigma, out_path = int(sys.argv[1]), int(sys.argv[2]), float(sys.argv[3]), sys.argv[4]
NAMES = sys.argv[5].split(",") if len(sys.argv) > 5 else ["random", "segments"]
goals = skills.load_goals(f"policies/level{level}/goals.npz")
t0 = time.time()
rows = []
with rope_sim.Pool(1) as pool:
    for k, (s, m) in enumerate(goals):
        target = mdp.target_of(s.pdata, m)
        legal = mdp.successor_moves(s.pdata)
        row = {"goal": k, "move_type": mdp.move_type(m)}
        for name in NAMES:
            rng = np.random.default_rng([level, 77, k])
            if name == "random":
                curves = [mdp.action_to_curve(a) for a in rng.uniform(-1, 1, (N, mdp.ACT_DIM))]
            elif name == "move-aware":  # what training explores with, never uniform here
                obs = mdp.make_obs(s.points, m, s.params)
                curves = [mdp.action_to_curve(mdp.move_aware_action(obs, rng, 0.0, sigma)) for _ in range(N)]
            else:
                over, under = segment_links(s, m)
                curves = [PROPOSALS[name](s.points, over, under, rng, sigma) for _ in range(N)]
            res = pool.run([(s.snapshot, c) for c in curves])
            got = [mdp.crossings(r.points)[0] if r.stable else None for r in res]
            row[name] = {"hits": sum(g == target for g in got),
                         "any_move": sum(g is not None and g in legal for g in got),
                         "lost": sum(g is not None and g.n < s.pdata.n for g in got)}
        rows.append(row)
        if k % 10 == 9:
            print(k + 1, round(time.time() - t0), flush=True)
out = {"level": level, "curves_per_goal": N, "sigma": sigma, "goals": len(goals), "seconds": time.time() - t0}
for name in NAMES:
    h = np.array([r[name]["hits"] for r in rows])
    out[name] = {"mean_hit_rate": float(h.mean() / N), "goals_with_a_hit": int((h > 0).sum()),
                 "lost_rate": float(np.mean([r[name]["lost"] for r in rows]) / N),
                 "per_type": {t: float(np.mean([r[name]["hits"] / N for r in rows if r["move_type"] == t]))
                              for t in mdp.MOVE_TYPES if any(r["move_type"] == t for r in rows)}}
out["rows"] = rows
json.dump(out, open(out_path, "w"), indent=1)
print({k: v for k, v in out.items() if k != "rows"})
