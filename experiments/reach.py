"""How often does one uniform random curve make the requested move? For each of a level's 100
shipped skill-eval goals (start configuration, requested move), N uniform curves from the start:
how many perform exactly the requested move, how many any legal move, how many lose a crossing;
beside it, whether the shipped skill (deterministic, M curves) solves the goal.

    python -m experiments.reach LEVEL N OUT.json [--policies policies] [--smoke]"""
import argparse
import time

import numpy as np

import mdp
import rope_sim
import skill_eval
import skills
import util


def reach(level: int, n: int, policies: str = "policies", goals: int | None = None) -> dict:
    """The per-goal counts and their summary (a JSON-ready dict)."""
    sk = skills.Skills.load(policies)
    gs = skill_eval.load_goals(f"{policies}/level{level}/goals.npz")[:goals]
    t0 = time.time()
    with rope_sim.Pool(1) as pool:
        eps = mdp.run_episodes(pool, [g[0] for g in gs], [g[1] for g in gs], sk.policy(True), sk.M, rewards=sk.rewards)
        rows = []
        for i, (s, m) in enumerate(gs):
            rng = np.random.default_rng([level, 99, i])
            target, legal = mdp.target_of(s.pdata, m), mdp.successor_moves(s.pdata)
            res = pool.run([(s.snapshot, mdp.action_to_curve(a)) for a in rng.uniform(-1, 1, (n, mdp.ACT_DIM))])
            got = [mdp.crossings(r.points)[0] if r.stable else None for r in res]
            rows.append({"goal": i, "move_type": mdp.move_type(m), "src": s.pdata.compact(),
                         "hits": sum(g == target for g in got), "any_move": sum(g is not None and g in legal for g in got),
                         "lost": sum(g is not None and g.n < s.pdata.n for g in got), "skill_solved": bool(eps[i].success)})
    hits = np.array([r["hits"] for r in rows])
    solved = np.array([r["skill_solved"] for r in rows])
    return {"level": level, "curves_per_goal": n, "goals": len(gs), "seconds": time.time() - t0,
            "goals_with_no_hit": int((hits == 0).sum()), "mean_hit_rate": float(hits.mean() / n),
            "median_hits": float(np.median(hits)), "skill_success": float(solved.mean()),
            "skill_success_where_hits_0": float(solved[hits == 0].mean()) if (hits == 0).any() else None,
            "skill_success_where_hits_pos": float(solved[hits > 0].mean()) if (hits > 0).any() else None,
            "per_type": {t: {"goals": sum(r["move_type"] == t for r in rows),
                             "mean_hit_rate": float(np.mean([r["hits"] / n for r in rows if r["move_type"] == t] or [0])),
                             "no_hit": sum(r["hits"] == 0 for r in rows if r["move_type"] == t)} for t in mdp.MOVE_TYPES},
            "rows": rows}


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(prog="python -m experiments.reach", description=__doc__.split("\n\n")[0])
    ap.add_argument("level", type=int, choices=(0, 1, 2))
    ap.add_argument("n", type=int, help="uniform curves per goal (RESULTS.md: 128)")
    ap.add_argument("out", help="the JSON file to write")
    ap.add_argument("--policies", default="policies")
    ap.add_argument("--smoke", action="store_true", help="the first 2 goals only")
    a = ap.parse_args(argv)
    if a.n < 1:
        ap.error(f"n: {a.n} is not a positive number of curves")
    out = reach(a.level, a.n, a.policies, goals=2 if a.smoke else None)
    util.write_json(a.out, out)
    print({k: v for k, v in out.items() if k != "rows"})


if __name__ == "__main__":
    main()
