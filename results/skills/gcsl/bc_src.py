"""Does the actor lack the start's own crossings? At level >= 1 the observation holds the rope's 22
points and the requested move (rho), but not the diagram the rope is in: which links pass over or
under at the existing crossings, and with what sign, is left for the network to infer from the
points' heights and directions. This fits behaviour cloning on one saved prior data set (DATA.npz
from bc_regular.py) with and without per-link features of the source diagram (for each of the 21
links, the summed signs of the over passages on it, and of the under passages: 42 numbers, computed
from the observation's own points by topology), then runs skill-eval on the level's 100 shipped
goals (deterministic actions, M = 7). Run from the repository root:
    python results/skills/gcsl/bc_src.py LEVEL DATA.npz WORKERS OUT.json"""
import json, sys, time
import numpy as np, torch
sys.path.insert(0, ".")
sys.path.insert(0, "results/skills/gcsl")
import rope_sim, prior, sac, skills, mdp
from mdp import OBS_BASE_DIM, OBS_POINTS_DIM, ACT_DIM, N_LINKS
from common import CFG as cfg, R, shipped_eval

torch.set_num_threads(1)
level, data_path, workers, out_path = int(sys.argv[1]), sys.argv[2], int(sys.argv[3]), sys.argv[4]
key = f"G{level}"
SRC_DIM = 2 * N_LINKS


def src_features(obs_row):
    p, params = mdp.crossings(mdp.unscale_eta(obs_row[:OBS_POINTS_DIM]))
    f = np.zeros(SRC_DIM, np.float32)
    for (over, _, sign), t in zip(p.passages, params):
        f[(0 if over else N_LINKS) + min(int(t), N_LINKS - 1)] += sign
    return f


def with_src(obs):
    obs = np.asarray(obs, np.float32)
    return np.concatenate([obs[:, :OBS_BASE_DIM], np.stack([src_features(o) for o in obs])], 1)


class SrcPolicy:
    def __init__(self, agent):
        self.agent = agent

    def __call__(self, obs, srcs, moves):
        return self.agent.act(with_src(obs), deterministic=True).reshape(len(obs), ACT_DIM)


z = np.load(data_path)
O, A = z["obs"], z["act"]
t = time.time()
OS = with_src(O)
out = {"level": level, "labels": int(len(O)), "features_seconds": round(time.time() - t, 1), "arms": []}
goals = skills.load_goals(f"policies/level{level}/goals.npz")  # for the source-diagram arm, whose policy adds its inputs
with rope_sim.Pool(workers) as pool:
    for arm, X in (("base", O[:, :OBS_BASE_DIM]), ("source diagram", OS)):
        for steps in (1000, 3000):
            agent = sac.SAC(X.shape[1], ACT_DIM, cfg, seed=skills.agent_seed(0, key))
            info = prior.bc_warm_start(agent, X, A, steps, cfg.batch_size, cfg.actor_lr, seed=31)
            ev = shipped_eval(pool, level, agent) if arm == "base" else skills.evaluate_goals(pool, goals, SrcPolicy(agent), 7, R, "C")
            row = {"arm": arm, "steps": steps, "loglik_holdout": info["loglik_holdout_after"],
                   "loglik_train": info["loglik_train_after"], "skill_eval": ev["success_rate"],
                   "per_move_type": ev["per_move_type"], "failures": ev["failures"]}
            out["arms"].append(row)
            print(json.dumps({k: row[k] for k in ("arm", "steps", "loglik_holdout", "skill_eval", "per_move_type")}), flush=True)
            json.dump(out, open(out_path, "w"), indent=1)
