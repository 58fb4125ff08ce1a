"""How noisy is the random-curve baseline of `knot skill-eval`? The level's 100 shipped goals, M = 7,
uniform random curves with the generators [EVAL_SEED, k, i] for k = 1 .. DRAWS (k = 1 is what
`knot skill-eval --executor random` uses). Run from the root:
    python results/skills/random-noise/draws.py DRAWS OUT.json"""
import json, sys
import numpy as np
sys.path.insert(0, ".")
import mdp, rope_sim, skills

draws, out_path = int(sys.argv[1]), sys.argv[2]
sk = skills.Skills.load("policies")
out = {"draws": draws, "levels": {}}
with rope_sim.Pool(1) as pool:
    for level in (0, 1, 2):
        goals = skills.load_goals(f"policies/level{level}/goals.npz")
        rates = []
        for k in range(1, draws + 1):
            pol = mdp.random_policy([np.random.default_rng([skills.EVAL_SEED, k, i]) for i in range(len(goals))])
            rates.append(skills.evaluate_goals(pool, goals, pol, sk.M, sk.rewards, "C")["success_rate"])
        out["levels"][level] = {"rates": rates, "mean": float(np.mean(rates))}
        print(level, rates, round(float(np.mean(rates)), 3), flush=True)
json.dump(out, open(out_path, "w"), indent=1)
