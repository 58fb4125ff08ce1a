"""Behaviour cloning alone on the first 1/8, 1/4, 1/2 and all of one saved prior data set (bc_ab.py's
SAVE.npz, rows in collection order), 1,000 steps, without the move frame: does skill-eval success
on the level's 100 shipped goals grow with the prior data? Run from the repository root:
    python results/skills/move-frame/bc_scaling.py LEVEL DATA.npz
Writes results/skills/move-frame/scaling_l{LEVEL}.json."""
import json, sys
import numpy as np, torch
sys.path.insert(0, ".")
import rope_sim, prior, sac, skills, mdp
from mdp import OBS_BASE_DIM, ACT_DIM
torch.set_num_threads(1)
level, path = int(sys.argv[1]), sys.argv[2]
R = mdp.Rewards(1.0, -0.05, -0.25, -1.0)
key = f"G{level}"
d = np.load(path)
O, A = d["obs"][:, :OBS_BASE_DIM], d["act"]
goals = skills.load_goals(f"policies/level{level}/goals.npz")
out = {"level": level, "data": path, "examples": int(len(O)), "goals": len(goals)}
cfg = sac.SACConfig()
with rope_sim.Pool(1) as pool:
    for frac in (8, 4, 2, 1):
        n = len(O) // frac
        agent = sac.SAC(OBS_BASE_DIM, ACT_DIM, cfg, seed=skills.agent_seed(0, key))
        info = prior.bc_warm_start(agent, O[:n], A[:n], 1000, cfg.batch_size, cfg.actor_lr, seed=31)
        sk = skills.Skills({key: agent}, "C", M=7, rewards=R)
        res = skills.evaluate_goals(pool, goals, sk.policy(True), 7, R, "C")
        out[f"1/{frac}"] = {"examples": n, "bc": info, "success_rate": res["success_rate"], "per_move_type": res["per_move_type"]}
        print(f"1/{frac}", n, round(info["loglik_holdout_after"], 2), res["success_rate"], res["per_move_type"], flush=True)
        json.dump(out, open(f"results/skills/move-frame/scaling_l{level}.json", "w"), indent=1)
