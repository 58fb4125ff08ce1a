"""Skill-eval of uniform actions in each action space, no learning: what the exploring prior alone
reaches on a level's 100 shipped goals (M = 7, the shipped rewards), for comparison with the trained
skills. 'curve' is `knot skill-eval --executor random`; 'segment' draws its uniform actions in the
segment space (mdp.ACTION_SPACES), i.e. curves aimed at the requested move. Run from the root:
    python results/skills/level1-segment/prior_eval.py LEVEL OUT.json"""
import json, sys
import numpy as np
sys.path.insert(0, ".")
import mdp, rope_sim, skills

level, out_path = int(sys.argv[1]), sys.argv[2]
goals = skills.load_goals(f"policies/level{level}/goals.npz")
sk = skills.Skills.load("policies")
out = {"level": level, "goals": len(goals)}
with rope_sim.Pool(1) as pool:
    for space in mdp.ACTION_SPACES:
        pol = mdp.random_policy([np.random.default_rng([skills.EVAL_SEED, 2, i]) for i in range(len(goals))])
        r = skills.evaluate_goals(pool, goals, pol, sk.M, sk.rewards, "C", spaces=lambda s, m: space)
        out[space] = {k: r[k] for k in ("success_rate", "per_move_type", "failures", "curves")}
        print(space, r["success_rate"], r["per_move_type"], flush=True)
json.dump(out, open(out_path, "w"), indent=1)
