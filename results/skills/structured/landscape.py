"""Is there a learnable signal in a move-relative action space? For each of the level's 100 shipped
skill-eval goals (start, requested move), N curves drawn uniformly in a 4-number *structured* action
space, decoded against the requested move's segments:

    a0 -> the grabbed link: a0 in [-1, 1] read as a position along the over segment (for R1 its one
          segment), so -1 and +1 are its ends;
    a1 -> the aim link: the same along the under segment (for R1, the links of that segment at least
          3 links from the grabbed one);
    a2 -> where past the aim link it lands, along the aim link's normal: -1 is ACROSS_REACH on the
          grabbed link's side, +1 ACROSS_REACH on the far side;
    a3 -> z_max, over Z_RANGE.

This is `mdp.move_aware_action`'s prior with its random draws turned into coordinates. A hit is a
stable curve whose P-data is exactly the move's target. The question is whether hits concentrate in a
region of this space that a policy could learn: for each move type, the 3x3x3x3 grid cell with the
best hit rate is picked on half of the goals (even indices) and its hit rate is read on the other
half (odd indices), and the other way round; against the mean hit rate of the uniform draw. Writes
OUT.json with every curve's action and outcome. Run from the root:
    python results/skills/structured/landscape.py LEVEL N OUT.json"""
import json, sys, time
import numpy as np
sys.path.insert(0, ".")
import rope_sim, skills, mdp
from rope_sim import Curve, N_LINKS, D_RANGE, Z_RANGE


def segment_links(src, move):
    """Links of the over and the under segment of `move` (rho's masks, as mdp.move_aware_action reads them)."""
    rho = mdp.encode_move(move, src.params)
    o = len(mdp.MOVE_TYPES)
    over_m, under_m = rho[o:o + N_LINKS], rho[o + N_LINKS:o + 2 * N_LINKS]
    over = np.flatnonzero(over_m > 0.5)
    under = np.flatnonzero(under_m > 0.5)
    return (over if len(over) else np.flatnonzero(over_m > 0)), (under if len(under) else np.flatnonzero(under_m > 0))


def pick(links, a):
    """a in [-1, 1] -> one of `links` (in rope order), -1 the first, +1 the last."""
    return int(links[int(round((np.clip(a, -1, 1) + 1) / 2 * (len(links) - 1)))])


def decode(points, over, under, a):
    """Structured action a (4,) -> Curve (see the module docstring)."""
    p = np.asarray(points)[:, :2]
    centre = 0.5 * (p[:-1] + p[1:])
    i = pick(over, a[0])
    aim = under
    if i in set(under.tolist()):  # R1: another link of the same segment
        far = under[np.abs(under - i) >= 3]
        aim = far if len(far) else under
    j = pick(aim, a[1])
    t = p[j + 1] - p[j]
    normal = np.array([-t[1], t[0]]) / max(float(np.hypot(*t)), 1e-9)
    if float(normal @ (centre[i] - centre[j])) > 0:
        normal = -normal  # +normal points away from the grabbed link
    d = np.clip(centre[j] - centre[i] + normal * float(a[2]) * mdp.ACROSS_REACH, *D_RANGE)
    z = Z_RANGE[0] + (float(a[3]) + 1) / 2 * (Z_RANGE[1] - Z_RANGE[0])
    return Curve(i, float(d[0]), float(d[1]), float(np.clip(z, *Z_RANGE)))


def cells(acts):
    """3x3x3x3 grid cell index of each action."""
    b = np.clip(((np.asarray(acts) + 1) / 2 * 3).astype(int), 0, 2)
    return b @ np.array([27, 9, 3, 1])


def held_out(rows, mtype):
    """Best cell chosen on one half of the goals, its hit rate on the other half (both ways), pooled."""
    hits, tried = 0, 0
    for pick_half in (0, 1):
        fit = [r for r in rows if r["move_type"] == mtype and r["goal"] % 2 == pick_half]
        test = [r for r in rows if r["move_type"] == mtype and r["goal"] % 2 != pick_half]
        if not fit or not test:
            continue
        h, n = np.zeros(81), np.zeros(81)
        for r in fit:
            c = cells(r["actions"])
            np.add.at(h, c, r["hit"])
            np.add.at(n, c, 1)
        best = int(np.argmax((h + 0.5) / (n + 1)))
        for r in test:
            m = cells(r["actions"]) == best
            hits += int(np.asarray(r["hit"])[m].sum())
            tried += int(m.sum())
    return hits / max(tried, 1), tried


if __name__ == "__main__":
    level, N, out_path = int(sys.argv[1]), int(sys.argv[2]), sys.argv[3]
    goals = skills.load_goals(f"policies/level{level}/goals.npz")
    t0 = time.time()
    rows = []
    with rope_sim.Pool(1) as pool:
        for k, (s, m) in enumerate(goals):
            target = mdp.target_of(s.pdata, m)
            rng = np.random.default_rng([level, 78, k])
            over, under = segment_links(s, m)
            acts = rng.uniform(-1, 1, (N, 4))
            res = pool.run([(s.snapshot, decode(s.points, over, under, a)) for a in acts])
            got = [mdp.crossings(r.points)[0] if r.stable else None for r in res]
            rows.append({"goal": k, "move_type": mdp.move_type(m), "actions": acts.round(4).tolist(),
                         "hit": [int(g == target) for g in got],
                         "lost": [int(g is not None and g.n < s.pdata.n) for g in got]})
            if k % 10 == 9:
                print(k + 1, round(time.time() - t0), flush=True)
    out = {"level": level, "curves_per_goal": N, "goals": len(goals), "seconds": round(time.time() - t0, 1)}
    hit = np.array([r["hit"] for r in rows])
    out["uniform_hit_rate"] = float(hit.mean())
    out["goals_with_a_hit"] = int((hit.sum(1) > 0).sum())
    out["lost_rate"] = float(np.mean([r["lost"] for r in rows]))
    out["per_type"] = {}
    for t in mdp.MOVE_TYPES:
        rs = [r for r in rows if r["move_type"] == t]
        if rs:
            rate, n = held_out(rows, t)
            out["per_type"][t] = {"goals": len(rs), "uniform_hit_rate": float(np.mean([r["hit"] for r in rs])),
                                  "goals_with_a_hit": int(sum(sum(r["hit"]) > 0 for r in rs)),
                                  "best_cell_held_out_hit_rate": rate, "best_cell_held_out_curves": n}
    print(json.dumps(out, indent=1), flush=True)
    out["rows"] = rows
    json.dump(out, open(out_path, "w"))
