"""How the shipped skills should sample inside the planner. The skills executor runs a batch of K
episodes per planned move from one configuration and needs one of them to succeed; skill-eval
scores one deterministic episode. For each temperature tau the actor's action is
tanh(mean + tau * std * eps) (tau = 1: the policy's own sample, as the executor does today;
tau = 0: its mean, every episode alike), K episodes of up to M = 7 curves per goal on the level's
100 shipped goals, each episode with its own generator. Reports the per-episode success and the
share of goals where at least one of the K succeeded; and for batches of the first j <= K episodes,
the goals solved per curve spent. Run from the repository root:
    python results/skills/temperature/best_of_k.py LEVEL K TAUS WORKERS OUT.json   (TAUS: 0,0.1,0.3,1)"""
import json, sys, time
import numpy as np, torch
sys.path.insert(0, ".")
import rope_sim, skills, mdp
from mdp import ACT_DIM

torch.set_num_threads(1)
level, K, taus, workers, out_path = int(sys.argv[1]), int(sys.argv[2]), [float(x) for x in sys.argv[3].split(",")], \
    int(sys.argv[4]), sys.argv[5]
sk = skills.Skills.load("policies")
goals = skills.load_goals(f"policies/level{level}/goals.npz")


def tempered(tau, rngs):
    def pol(obs, srcs, moves, idx=None):
        idx = range(len(obs)) if idx is None else idx
        obs = np.asarray(obs, np.float32)
        keys = [sk.key_for(s, m) for s, m in zip(srcs, moves)]
        out = np.empty((len(obs), ACT_DIM), np.float32)
        for k in set(keys):
            rows = [i for i, kk in enumerate(keys) if kk == k]
            a = sk.agents[k]
            with torch.no_grad():
                mean, log_std = a.actor(torch.from_numpy(obs[rows, :a.obs_dim]))
            mean, std = mean.numpy(), np.exp(log_std.numpy())
            for j, r in enumerate(rows):
                out[r] = np.tanh(mean[j] + tau * std[j] * rngs[idx[r]].standard_normal(ACT_DIM))
        return out
    pol.uses_index = True
    return pol


out = {"level": level, "K": K, "goals": len(goals), "taus": []}
with rope_sim.Pool(workers) as pool:
    for tau in taus:
        t = time.time()
        k = 1 if tau == 0 else K
        batch = [g for g in goals for _ in range(k)]
        rngs = [np.random.default_rng([11, level, i]) for i in range(len(batch))]
        eps = []
        for b in range(0, len(batch), 64):
            chunk = batch[b:b + 64]
            base = tempered(tau, rngs)
            pol = lambda o, s, m, idx=None, _b=b, _base=base: _base(o, s, m, idx=[_b + i for i in idx])
            pol.uses_index = True
            eps += mdp.run_episodes(pool, [g[0] for g in chunk], [g[1] for g in chunk], pol, 7, rewards=sk.rewards)
        succ = np.array([e.success for e in eps]).reshape(len(goals), k)
        ncurves = np.array([len(e.actions) + (e.outcome == "invalid") for e in eps]).reshape(len(goals), k)
        types = [mdp.move_type(g[1]) for g in goals]
        # the first j episodes of each goal as a batch of j: share of goals solved, curves a batch
        # spent, and goals solved per curve (what a curve budget buys)
        prefix = {j: {"any": float(succ[:, :j].any(1).mean()), "curves_per_batch": float(ncurves[:, :j].sum(1).mean()),
                      "solved_per_curve": float(succ[:, :j].any(1).mean() / ncurves[:, :j].sum(1).mean())}
                  for j in (1, 2, 3, 4, 6, 8, 12) if j <= k}
        row = {"tau": tau, "episodes": len(eps), "episode_success": float(succ.mean()),
               "any_of_k": float(succ.any(1).mean()),
               "any_of_k_per_type": {t: float(succ.any(1)[[x == t for x in types]].mean()) for t in sorted(set(types))},
               "curves": int(sum(len(e.actions) for e in eps)), "batches": prefix, "seconds": round(time.time() - t, 1)}
        out["taus"].append(row)
        print(json.dumps(row), flush=True)
        json.dump(out, open(out_path, "w"), indent=1)
