"""How reachable is each skill-eval goal by one curve? For each of the level's 100 shipped goals
(start, requested move), N uniform random curves from the start: how many perform exactly the
requested move, how many any legal move, how many lose a crossing. Beside it, whether the shipped
skill (deterministic, M = 7) solves the goal. Run from the root:
    python results/skills/multimodal/reach.py LEVEL N OUT.json"""
import json, sys, time
import numpy as np
sys.path.insert(0, ".")
import rope_sim, skills, mdp
level, N, out_path = int(sys.argv[1]), int(sys.argv[2]), sys.argv[3]
R = mdp.Rewards(1.0, -0.05, -0.25, -1.0)
goals = skills.load_goals(f"policies/level{level}/goals.npz")
sk = skills.Skills.load("policies")
t0 = time.time()
with rope_sim.Pool(1) as pool:
    eps = mdp.run_episodes(pool, [g[0] for g in goals], [g[1] for g in goals], sk.policy(True), 7, rewards=R)
    rows = []
    for i, (s, m) in enumerate(goals):
        rng = np.random.default_rng([level, 99, i])
        target = mdp.target_of(s.pdata, m)
        legal = mdp.successor_moves(s.pdata)
        res = pool.run([(s.snapshot, mdp.action_to_curve(a)) for a in rng.uniform(-1, 1, (N, mdp.ACT_DIM))])
        got = [mdp.crossings(r.points)[0] if r.stable else None for r in res]
        rows.append({"goal": i, "move_type": mdp.move_type(m), "src": s.pdata.compact(), "hits": sum(g == target for g in got),
                     "any_move": sum(g is not None and g in legal for g in got),
                     "lost": sum(g is not None and g.n < s.pdata.n for g in got), "skill_solved": bool(eps[i].success)})
        if i % 10 == 9:
            print(i + 1, round(time.time() - t0), flush=True)
hits = np.array([r["hits"] for r in rows])
solved = np.array([r["skill_solved"] for r in rows])
out = {"level": level, "curves_per_goal": N, "goals": len(goals), "seconds": time.time() - t0,
       "goals_with_no_hit": int((hits == 0).sum()), "mean_hit_rate": float(hits.mean() / N),
       "median_hits": float(np.median(hits)), "skill_success": float(solved.mean()),
       "skill_success_where_hits_0": float(solved[hits == 0].mean()) if (hits == 0).any() else None,
       "skill_success_where_hits_pos": float(solved[hits > 0].mean()) if (hits > 0).any() else None,
       "per_type": {t: {"goals": int(sum(r["move_type"] == t for r in rows)),
                        "mean_hit_rate": float(np.mean([r["hits"] / N for r in rows if r["move_type"] == t])),
                        "no_hit": int(sum(r["hits"] == 0 for r in rows if r["move_type"] == t))} for t in mdp.MOVE_TYPES},
       "rows": rows}
json.dump(out, open(out_path, "w"), indent=1)
print({k: v for k, v in out.items() if k != "rows"})
