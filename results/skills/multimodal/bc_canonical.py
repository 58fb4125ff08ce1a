"""Behaviour cloning in the move's own frame: every observation is turned and shifted so that the
move's over segment (an R1's one segment) has its centroid at the origin and runs along +x, and the
action's displacement is turned the same way (scaled by 1/sqrt(2) so that it stays in [-1, 1]);
acting turns it back. The same move made at another place or heading of the table then looks the
same to the actor, which the table-frame actor has to learn from ~1,800 distinct successful curves.
Fitted on collect_prior.py's saved prior data, scored by skill-eval on the level's 100 shipped goals
beside the table frame. Run from the root:
    python results/skills/multimodal/bc_canonical.py LEVEL DATA.npz [STEPS,...]
Writes results/skills/multimodal/bc_canonical_l{LEVEL}.json."""
import json, sys, time
import numpy as np, torch
sys.path.insert(0, ".")
import rope_sim, prior, sac, skills, mdp
from mdp import OBS_BASE_DIM, OBS_DIM, OBS_POINTS_DIM, ACT_DIM, N_POINTS
torch.set_num_threads(1)
level, path = int(sys.argv[1]), sys.argv[2]
STEPS = [int(s) for s in sys.argv[3].split(",")] if len(sys.argv) > 3 else [300, 1000]
R = mdp.Rewards(1.0, -0.05, -0.25, -1.0)
key = f"G{level}"
S = 2 ** -0.5


def frames(obs):  # the over segment's centroid (B, 2) and unit direction (B, 2), from the move frame
    f = obs[:, OBS_BASE_DIM:OBS_DIM]
    return f[:, 1:3], f[:, 3:5]


def canon_obs(obs):
    obs = np.asarray(obs, np.float32)
    c, d = frames(obs)
    p = obs[:, :OBS_POINTS_DIM].reshape(-1, N_POINTS, 3).copy()
    xy = p[:, :, :2] - c[:, None]
    p[:, :, 0] = xy[..., 0] * d[:, None, 0] + xy[..., 1] * d[:, None, 1]  # along the segment
    p[:, :, 1] = -xy[..., 0] * d[:, None, 1] + xy[..., 1] * d[:, None, 0]  # across it
    out = obs.copy()
    out[:, :OBS_POINTS_DIM] = p.reshape(len(obs), -1)
    rho = out[:, OBS_POINTS_DIM:OBS_BASE_DIM]
    out[:, OBS_BASE_DIM:OBS_DIM] = np.stack([mdp.move_frame(e, r) for e, r in zip(out[:, :OBS_POINTS_DIM], rho)])
    return out


def canon_act(obs, act):
    _, d = frames(np.asarray(obs, np.float32))
    a = act.copy()
    a[:, 1] = S * (act[:, 1] * d[:, 0] + act[:, 2] * d[:, 1])
    a[:, 2] = S * (-act[:, 1] * d[:, 1] + act[:, 2] * d[:, 0])
    return a


def table_act(obs, a):
    _, d = frames(np.asarray(obs, np.float32))
    t = a.copy()
    u, v = a[:, 1] / S, a[:, 2] / S
    t[:, 1] = u * d[:, 0] - v * d[:, 1]
    t[:, 2] = u * d[:, 1] + v * d[:, 0]
    return np.clip(t, -1.0, 1.0)


d = np.load(path)
O, A = d["obs"].astype(np.float32), d["act"].astype(np.float32)
assert np.allclose(table_act(O, canon_act(O, A)), np.clip(A, -1, 1), atol=1e-5)
CO, CA = canon_obs(O), canon_act(O, A)
goals = skills.load_goals(f"policies/level{level}/goals.npz")
out_path = f"results/skills/multimodal/bc_canonical_l{level}.json"
out = {"level": level, "data": path, "examples": int(len(O)), "goals": len(goals), "runs": {}}
cfg = sac.SACConfig()
with rope_sim.Pool(1) as pool:
    for steps in STEPS:
        for name, dim, canon in (("table", OBS_BASE_DIM, False), ("canonical", OBS_BASE_DIM, True), ("canonical+frame", OBS_DIM, True)):
            t0 = time.time()
            agent = sac.SAC(dim, ACT_DIM, cfg, seed=skills.agent_seed(0, key))
            info = prior.bc_warm_start(agent, (CO if canon else O)[:, :dim], CA if canon else A, steps, cfg.batch_size, cfg.actor_lr, seed=31)

            def pol(obs, srcs, moves, agent=agent, dim=dim, canon=canon):
                o = np.asarray(obs, np.float32)
                a = agent.act((canon_obs(o) if canon else o)[:, :dim], deterministic=True).reshape(len(o), ACT_DIM)
                return table_act(o, a) if canon else a

            res = skills.evaluate_goals(pool, goals, pol, 7, R, "C")
            out["runs"][f"{name}_{steps}"] = {"bc": info, "success_rate": res["success_rate"],
                                             "per_move_type": res["per_move_type"], "failures": res.get("failures"),
                                             "seconds": time.time() - t0}
            print(name, steps, round(info["loglik_holdout_after"], 2), round(info["loglik_train_after"], 2),
                  res["success_rate"], res["per_move_type"], round(time.time() - t0), flush=True)
            json.dump(out, open(out_path, "w"), indent=1)
