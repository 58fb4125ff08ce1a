"""Behaviour cloning alone, at several step counts, on one prior data set (single random curves from the
level's start archive, labelled in hindsight): holdout log-likelihood and skill-eval success on the
level's 100 fixed goals. Run from the repository root: python results/skills/bc-steps/bc_steps.py LEVEL CURVES
(level 1 reads the stand-in start archive that results/skills/level1-lost/run.sh writes)."""
import copy, json, sys, time
import numpy as np, torch
sys.path.insert(0, ".")
import rope_sim, train, prior, sac, skills, mdp
from mdp import OBS_DIM, ACT_DIM
from evaluate import GOAL_SET_SIZE
torch.set_num_threads(1)
level, n_curves = int(sys.argv[1]), int(sys.argv[2])
R = mdp.Rewards(1.0, -0.05, -0.25)
out = {}
with rope_sim.Pool(2) as pool:
    arch = train.level0_archive(pool, 48, seed=0, cap=200) if level == 0 else train.Archive.load("runs/standin/level1_archive.npz")
    goals = train.eval_goals(arch, "C", level, GOAL_SET_SIZE)
    t = time.time()
    data = prior.collect(pool, lambda n, rng: train.sample_goals(arch, "C", level, n, rng), n_curves, R, "C", [0, level])
    print("collected", n_curves, time.time() - t, data.by_type, flush=True)
    key = f"G{level}"
    o, a = data.successes[key]
    cfg = sac.SACConfig()
    for name, steps in [("bc1000", 1000), ("bc100", 100), ("bc300", 300), ("bc3000", 3000)]:
        agent = sac.SAC(OBS_DIM, ACT_DIM, cfg, seed=skills.agent_seed(0, key))
        info = prior.bc_warm_start(agent, o, a, steps, cfg.batch_size, cfg.actor_lr, seed=31)
        sk = skills.Skills({key: agent}, "C", M=7, rewards=R)
        res = skills.evaluate_goals(pool, goals, sk.policy(True), 7, R, "C")
        out[name] = {"bc": info, "success_rate": res["success_rate"], "per_move_type": res["per_move_type"]}
        print(name, round(info["loglik_holdout_after"], 2), round(info["loglik_train_after"], 2), res["success_rate"], res["per_move_type"], flush=True)
json.dump(out, open(f"results/skills/bc-steps/bc_l{level}_{n_curves}.json", "w"), indent=1)
