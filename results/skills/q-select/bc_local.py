"""Behaviour cloning with the action's displacement in the grasped link's own frame (along the
link, in rope order, and across it) instead of the table's, on bc_ab.py's saved prior successes;
scored by skill-eval on the level's shipped goals, beside the shipped (table-frame) form.
Run from the root:  python results/skills/q-select/bc_local.py LEVEL DATA.npz OUT.json"""
import json, sys, time
import numpy as np, torch
sys.path.insert(0, ".")
import rope_sim, prior, sac, skills, mdp
from mdp import OBS_BASE_DIM, OBS_DIM, ACT_DIM, N_POINTS
torch.set_num_threads(1)
level, path, out_path = int(sys.argv[1]), sys.argv[2], sys.argv[3]
R = mdp.Rewards(1.0, -0.05, -0.25, -1.0)
S = 2 ** -0.5  # a rotated unit box fits in [-1, 1] after this


def frames(obs, a0):
    p = obs[:, :mdp.OBS_POINTS_DIM].reshape(-1, N_POINTS, 3)[:, :, :2]
    k = np.clip(np.floor((np.clip(a0, -1, 1) + 1.0) / 2.0 * mdp.N_LINKS), 0, mdp.N_LINKS - 1).astype(int)
    d = p[np.arange(len(p)), k + 1] - p[np.arange(len(p)), k]
    return d / np.maximum(np.linalg.norm(d, axis=1, keepdims=True), 1e-9)


def to_local(obs, act):
    d = frames(obs, act[:, 0])
    t = act.copy()
    t[:, 1] = (act[:, 1] * d[:, 0] + act[:, 2] * d[:, 1]) * S
    t[:, 2] = (-act[:, 1] * d[:, 1] + act[:, 2] * d[:, 0]) * S
    return t


def to_table(obs, t):
    d = frames(obs, t[:, 0])
    a = t.copy()
    a[:, 1] = np.clip((t[:, 1] * d[:, 0] - t[:, 2] * d[:, 1]) / S, -1, 1)
    a[:, 2] = np.clip((t[:, 1] * d[:, 1] + t[:, 2] * d[:, 0]) / S, -1, 1)
    return a


d = np.load(path)
O, A = d["obs"], d["act"]
assert np.allclose(to_table(O, to_local(O, A))[:, 1:3], np.clip(A[:, 1:3], -1, 1), atol=1e-5)
goals = skills.load_goals(f"policies/level{level}/goals.npz")
cfg = sac.SACConfig()
out = {"level": level, "data": path, "examples": int(len(O))}
with rope_sim.Pool(1) as pool:
    for name, dim, local in (("table", OBS_BASE_DIM, False), ("local", OBS_BASE_DIM, True), ("local+frame", OBS_DIM, True)):
        agent = sac.SAC(dim, ACT_DIM, cfg, seed=skills.agent_seed(0, f"G{level}"))
        info = prior.bc_warm_start(agent, O[:, :dim], to_local(O, A) if local else A, 1000, cfg.batch_size, cfg.actor_lr, seed=31)

        def pol(obs, srcs, moves, agent=agent, dim=dim, local=local):
            a = agent.act(np.asarray(obs, np.float32)[:, :dim], deterministic=True).reshape(len(obs), ACT_DIM)
            return to_table(obs, a) if local else a

        res = skills.evaluate_goals(pool, goals, pol, 7, R, "C")
        out[name] = {"bc": info, "success_rate": res["success_rate"], "per_move_type": res["per_move_type"], "failures": res["failures"]}
        print(name, round(info["loglik_holdout_after"], 2), res["success_rate"], res["per_move_type"], flush=True)
        json.dump(out, open(out_path, "w"), indent=1)
