"""Behaviour cloning alone, with and without the move frame (mdp.move_frame), on one prior data set:
single random curves from the level's start archive, labelled in hindsight (the prior-data recipe's
first stage). Each arm fits the same fresh actor (same seed) for the same steps; then skill-eval on
the level's 100 shipped goals (policies/levelK/goals.npz). Run from the repository root:
    python results/skills/move-frame/bc_ab.py LEVEL CURVES ARCHIVE [SAVE.npz]
Writes results/skills/move-frame/bc_l{LEVEL}_{CURVES}.json."""
import json, sys, time
import numpy as np, torch
sys.path.insert(0, ".")
import rope_sim, train, prior, sac, skills, mdp
from mdp import OBS_BASE_DIM, OBS_DIM, ACT_DIM
torch.set_num_threads(1)
level, n_curves, archive = int(sys.argv[1]), int(sys.argv[2]), sys.argv[3]
R = mdp.Rewards(1.0, -0.05, -0.25, -1.0)
key = f"G{level}"
goals = skills.load_goals(f"policies/level{level}/goals.npz")
out = {"level": level, "curves": n_curves, "archive": archive, "goals": len(goals)}
with rope_sim.Pool(1) as pool:
    arch = train.Archive.load(archive)
    t = time.time()
    data = prior.collect(pool, lambda n, rng: train.sample_goals(arch, "C", level, n, rng), n_curves, R, "C", [0, level])
    out["collect_seconds"], out["success_labels"] = time.time() - t, data.by_type
    print("collected", n_curves, round(time.time() - t), data.by_type, flush=True)
    o, a = data.successes[key]
    if len(sys.argv) > 4:  # keep the labelled successes for offline variants
        np.savez_compressed(sys.argv[4], obs=o, act=a)
    cfg = sac.SACConfig()
    for steps in (1000, 3000):
        for arm, dim in (("base", OBS_BASE_DIM), ("frame", OBS_DIM)):
            agent = sac.SAC(dim, ACT_DIM, cfg, seed=skills.agent_seed(0, key))
            info = prior.bc_warm_start(agent, o[:, :dim], a, steps, cfg.batch_size, cfg.actor_lr, seed=31)
            sk = skills.Skills({key: agent}, "C", M=7, rewards=R)
            res = skills.evaluate_goals(pool, goals, sk.policy(True), 7, R, "C")
            out[f"{arm}_bc{steps}"] = {"bc": info, "success_rate": res["success_rate"], "per_move_type": res["per_move_type"]}
            print(arm, steps, round(info["loglik_holdout_after"], 2), round(info["loglik_train_after"], 2),
                  res["success_rate"], res["per_move_type"], flush=True)
            json.dump(out, open(f"results/skills/move-frame/bc_l{level}_{n_curves}.json", "w"), indent=1)
