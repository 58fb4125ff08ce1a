"""Level 0's R2 failures are mostly an R1 made instead, and R1 labels outnumber R2's about 3 to 1 in
the hindsight-labelled random data. Does behaviour cloning with batches balanced over move types
(each type equally likely per row) shift that? One prior data set (CURVES random curves from the
level's start archive, seed [0, LEVEL] as `knot train --prior-curves`; saved to DATA.npz, read back
if it exists); each arm fits a fresh actor (same seed), then skill-eval on the level's 100 shipped
goals (deterministic actions, M = 7). Run from the repository root:
    python results/skills/gcsl/bc_balance.py LEVEL CURVES ARCHIVE DATA.npz WORKERS OUT.json
(ARCHIVE '-' at level 0: the level-0 start archive `knot train` builds, seed 0.)"""
import json, sys
import numpy as np, torch
sys.path.insert(0, ".")
sys.path.insert(0, "results/skills/gcsl")
import rope_sim, prior, sac, skills
from mdp import OBS_BASE_DIM, OBS_POINTS_DIM, ACT_DIM, MOVE_TYPES
from common import CFG as cfg, bc_args, prior_set, shipped_eval

level, n_curves, archive, data_path, workers, out_path = bc_args()
key = f"G{level}"


def fit(O, A, steps, balanced, seed=31):
    agent = sac.SAC(OBS_BASE_DIM, ACT_DIM, cfg, seed=skills.agent_seed(0, key))
    rng = np.random.default_rng(seed)
    types = O[:, OBS_POINTS_DIM:OBS_POINTS_DIM + len(MOVE_TYPES)].argmax(1)
    w = np.ones(len(O))
    if balanced:
        for t in np.unique(types):
            w[types == t] = 1.0 / (types == t).sum()
    w /= w.sum()
    Ot, At = torch.from_numpy(O[:, :OBS_BASE_DIM]), torch.from_numpy(A)
    opt = torch.optim.Adam(agent.actor.parameters(), lr=cfg.actor_lr)
    for _ in range(steps):
        idx = torch.from_numpy(rng.choice(len(O), 256, p=w))
        loss = -prior.log_likelihood(agent.actor, Ot[idx], At[idx]).mean()
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
    return agent, {MOVE_TYPES[t]: int((types == t).sum()) for t in np.unique(types)}


with rope_sim.Pool(workers) as pool:
    O, A = prior_set(pool, level, n_curves, archive, data_path)
    out = {"level": level, "curves": n_curves, "labels": int(len(O)), "arms": []}
    for steps in (1000, 3000):
        for balanced in (False, True):
            agent, counts = fit(O, A, steps, balanced)
            ev = shipped_eval(pool, level, agent)
            row = {"steps": steps, "balanced": balanced, "labels_by_type": counts, "skill_eval": ev["success_rate"],
                   "per_move_type": ev["per_move_type"], "failures": ev["failures"]}
            out["arms"].append(row)
            print(json.dumps({k: row[k] for k in ("steps", "balanced", "labels_by_type", "skill_eval", "per_move_type")}), flush=True)
            json.dump(out, open(out_path, "w"), indent=1)
