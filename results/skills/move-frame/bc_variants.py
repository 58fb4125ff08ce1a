"""Offline variants of behaviour cloning on one saved prior data set (bc_ab.py's SAVE.npz: the
hindsight successes' observations, with the move frame, and actions), each scored by skill-eval on
the level's 100 shipped goals. The variants: the observation without / with the move frame, and the
action as a displacement (the shipped one: the grasped link moves by dx, dy) or as a target
position (the grasped link is moved to tx, ty in the observation's centred frame; converted back to
a displacement from the grasped link's current centre before the curve runs). Run from the root:
    python results/skills/move-frame/bc_variants.py LEVEL DATA.npz
Writes results/skills/move-frame/variants_l{LEVEL}.json."""
import json, sys, time
import numpy as np, torch
sys.path.insert(0, ".")
import rope_sim, prior, sac, skills, mdp
from mdp import OBS_BASE_DIM, OBS_DIM, ACT_DIM, N_POINTS, XY_SCALE
torch.set_num_threads(1)
level, path = int(sys.argv[1]), sys.argv[2]
R = mdp.Rewards(1.0, -0.05, -0.25, -1.0)
key = f"G{level}"
T_SCALE = 4.0  # target positions in the network's xy units / 4 -> about [-1, 1]
D_HALF = 0.5  # metres: a1, a2 = +-1 is dx, dy = +-0.5 m


def link_centres(obs):
    p = obs[:, :mdp.OBS_POINTS_DIM].reshape(-1, N_POINTS, 3)[:, :, :2]
    return 0.5 * (p[:, :-1] + p[:, 1:])  # (B, 21, 2), scaled units


def links_of(a0):
    return np.clip(np.floor((np.clip(a0, -1, 1) + 1.0) / 2.0 * mdp.N_LINKS), 0, mdp.N_LINKS - 1).astype(int)


def to_target(obs, act):
    c = link_centres(obs)[np.arange(len(obs)), links_of(act[:, 0])]
    t = act.copy()
    t[:, 1:3] = np.clip((c + act[:, 1:3] * D_HALF / XY_SCALE) / T_SCALE, -0.999, 0.999)
    return t


def to_displacement(obs, t):
    c = link_centres(obs)[np.arange(len(obs)), links_of(t[:, 0])]
    a = t.copy()
    a[:, 1:3] = np.clip((t[:, 1:3] * T_SCALE - c) * XY_SCALE / D_HALF, -1.0, 1.0)
    return a


d = np.load(path)
O, A = d["obs"], d["act"]
goals = skills.load_goals(f"policies/level{level}/goals.npz")
out = {"level": level, "data": path, "examples": int(len(O)), "goals": len(goals)}
cfg = sac.SACConfig()
variants = [("base", OBS_BASE_DIM, False, 1000), ("frame", OBS_DIM, False, 1000),
            ("base+target", OBS_BASE_DIM, True, 1000), ("frame+target", OBS_DIM, True, 1000),
            ("frame+target", OBS_DIM, True, 300), ("frame+target", OBS_DIM, True, 3000)]
with rope_sim.Pool(1) as pool:
    for name, dim, target, steps in variants:
        agent = sac.SAC(dim, ACT_DIM, cfg, seed=skills.agent_seed(0, key))
        labels = to_target(O, A) if target else A
        info = prior.bc_warm_start(agent, O[:, :dim], labels, steps, cfg.batch_size, cfg.actor_lr, seed=31)

        def pol(obs, srcs, moves, agent=agent, dim=dim, target=target):
            a = agent.act(np.asarray(obs, np.float32)[:, :dim], deterministic=True).reshape(len(obs), ACT_DIM)
            return to_displacement(obs, a) if target else a

        t0 = time.time()
        res = skills.evaluate_goals(pool, goals, pol, 7, R, "C")
        out[f"{name}_bc{steps}"] = {"bc": info, "success_rate": res["success_rate"], "per_move_type": res["per_move_type"],
                                    "seconds": time.time() - t0}
        print(name, steps, round(info["loglik_holdout_after"], 2), round(info["loglik_train_after"], 2),
              res["success_rate"], res["per_move_type"], flush=True)
        json.dump(out, open(f"results/skills/move-frame/variants_l{level}.json", "w"), indent=1)
