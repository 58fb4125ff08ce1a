"""Behaviour cloning at a level with regularisers aimed at generalising across start
configurations (memorize.py: the plain fit solves 40 % of its own training starts, 4 % of new
ones). One prior data set (the recipe's first stage: CURVES random curves from the archive, seed
[0, LEVEL], as `knot train --prior-curves`), saved to DATA.npz (read back if it exists); each
variant fits a fresh actor (same seed) and runs skill-eval on the level's 100 shipped goals
(deterministic actions, M = 7). Variants: weight decay (AdamW), Gaussian noise on the rope's point
inputs (in the observation's scaled units), and both. Run from the repository root:
    python results/skills/gcsl/bc_regular.py LEVEL CURVES ARCHIVE DATA.npz WORKERS OUT.json"""
import json, os, sys, time
import numpy as np, torch
sys.path.insert(0, ".")
import rope_sim, train, prior, sac, skills, mdp
from mdp import OBS_BASE_DIM, OBS_POINTS_DIM, ACT_DIM

torch.set_num_threads(1)
level, n_curves, archive, data_path, workers, out_path = (int(sys.argv[1]), int(sys.argv[2]), sys.argv[3],
                                                          sys.argv[4], int(sys.argv[5]), sys.argv[6])
R = mdp.Rewards(1.0, -0.05, -0.25, -1.0)
key = f"G{level}"
cfg = sac.SACConfig()


def fit(O, A, steps, wd, noise, seed=31):
    agent = sac.SAC(OBS_BASE_DIM, ACT_DIM, cfg, seed=skills.agent_seed(0, key))
    rng = np.random.default_rng(seed)
    g = torch.Generator().manual_seed(seed)
    perm = rng.permutation(len(O))
    hold, fit_i = perm[: len(O) // 10], perm[len(O) // 10:]
    Ot, At = torch.from_numpy(O[:, :OBS_BASE_DIM]), torch.from_numpy(A)
    opt = torch.optim.AdamW(agent.actor.parameters(), lr=cfg.actor_lr, weight_decay=wd)
    for _ in range(steps):
        idx = torch.from_numpy(fit_i[rng.integers(0, len(fit_i), 256)])
        o = Ot[idx]
        if noise > 0:
            o = o.clone()
            o[:, :OBS_POINTS_DIM] += noise * torch.randn(len(o), OBS_POINTS_DIM, generator=g)
        loss = -prior.log_likelihood(agent.actor, o, At[idx]).mean()
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
    with torch.no_grad():
        ho = float(prior.log_likelihood(agent.actor, Ot[hold], At[hold]).mean())
    return agent, ho


with rope_sim.Pool(workers) as pool:
    if os.path.exists(data_path):
        z = np.load(data_path)
        O, A = z["obs"], z["act"]
    else:
        arch = train.Archive.load(archive)
        data = prior.collect(pool, lambda n, rng: train.sample_goals(arch, "C", level, n, rng), n_curves, R, "C", [0, level])
        O, A = data.successes[key]
        np.savez_compressed(data_path, obs=O, act=A)
    goals = skills.load_goals(f"policies/level{level}/goals.npz")
    out = {"level": level, "curves": n_curves, "labels": int(len(O)), "variants": []}
    for steps, wd, noise in [(1000, 0, 0), (1000, 0.01, 0), (1000, 0.1, 0), (1000, 0, 0.02), (1000, 0, 0.05),
                             (3000, 0, 0.05), (3000, 0.1, 0.05), (1000, 0, 0.1)]:
        t = time.time()
        agent, ho = fit(O, A, steps, wd, noise)
        ev = skills.evaluate_goals(pool, goals, skills.Skills({key: agent}, "C", M=7, rewards=R).policy(True), 7, R, "C")
        row = {"steps": steps, "weight_decay": wd, "noise": noise, "loglik_holdout": ho, "skill_eval": ev["success_rate"],
               "per_move_type": ev["per_move_type"], "seconds": round(time.time() - t, 1)}
        out["variants"].append(row)
        print(json.dumps(row), flush=True)
        json.dump(out, open(out_path, "w"), indent=1)
