"""Behaviour cloning at a level with regularisers aimed at generalising across start
configurations (memorize.py: the plain fit solves 40 % of its own training starts, 4 % of new
ones). One prior data set (the recipe's first stage: CURVES random curves from the archive, seed
[0, LEVEL], as `knot train --prior-curves`), saved to DATA.npz (read back if it exists); each
variant fits a fresh actor (same seed) and runs skill-eval on the level's 100 shipped goals
(deterministic actions, M = 7). Variants: weight decay (AdamW), Gaussian noise on the rope's point
inputs (in the observation's scaled units), and both. Run from the repository root:
    python results/skills/gcsl/bc_regular.py LEVEL CURVES ARCHIVE DATA.npz WORKERS OUT.json"""
import json, sys, time
import numpy as np, torch
sys.path.insert(0, ".")
sys.path.insert(0, "results/skills/gcsl")
import rope_sim, prior, sac, skills
from mdp import OBS_BASE_DIM, OBS_POINTS_DIM, ACT_DIM
from common import CFG as cfg, bc_args, prior_set, shipped_eval

level, n_curves, archive, data_path, workers, out_path = bc_args()
key = f"G{level}"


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
    O, A = prior_set(pool, level, n_curves, archive, data_path)
    out = {"level": level, "curves": n_curves, "labels": int(len(O)), "variants": []}
    for steps, wd, noise in [(1000, 0, 0), (1000, 0.01, 0), (1000, 0.1, 0), (1000, 0, 0.02), (1000, 0, 0.05),
                             (3000, 0, 0.05), (3000, 0.1, 0.05), (1000, 0, 0.1)]:
        t = time.time()
        agent, ho = fit(O, A, steps, wd, noise)
        ev = shipped_eval(pool, level, agent)
        row = {"steps": steps, "weight_decay": wd, "noise": noise, "loglik_holdout": ho, "skill_eval": ev["success_rate"],
               "per_move_type": ev["per_move_type"], "seconds": round(time.time() - t, 1)}
        out["variants"].append(row)
        print(json.dumps(row), flush=True)
        json.dump(out, open(out_path, "w"), indent=1)
