"""Acting by the critic: each step, N candidate actions (the actor's mean, samples of the actor,
uniform random ones), the one with the highest min-over-heads Q runs. Scored by skill-eval on the
level's shipped goals. Run from the root:
    python results/skills/q-select/qsel.py LEVEL AGENT.pt N_ACTOR N_UNIFORM [OUT.json]"""
import json, sys, time
import numpy as np, torch
sys.path.insert(0, ".")
import rope_sim, sac, skills, mdp
from mdp import ACT_DIM
torch.set_num_threads(1)
level, path, n_act, n_uni = int(sys.argv[1]), sys.argv[2], int(sys.argv[3]), int(sys.argv[4])
R = mdp.Rewards(1.0, -0.05, -0.25, -1.0)
agent = sac.SAC.load(path)
gen = torch.Generator().manual_seed(5)
rng = np.random.default_rng(5)


@torch.no_grad()
def pol(obs, srcs, moves):
    o = torch.as_tensor(np.asarray(obs, np.float32)[:, :agent.obs_dim])
    B = len(o)
    mean = torch.tanh(agent.actor(o)[0])[:, None]
    cands = [mean]
    if n_act:
        oo = o.repeat_interleave(n_act, 0)
        cands.append(agent.actor.sample(oo, gen)[0].reshape(B, n_act, ACT_DIM))
    if n_uni:
        cands.append(torch.as_tensor(rng.uniform(-1, 1, (B, n_uni, ACT_DIM)), dtype=torch.float32))
    c = torch.cat(cands, 1)
    K = c.shape[1]
    q = agent.critic(o.repeat_interleave(K, 0), c.reshape(B * K, ACT_DIM)).amin(0).reshape(B, K)
    return c[torch.arange(B), q.argmax(1)].numpy()


goals = skills.load_goals(f"policies/level{level}/goals.npz")
t0 = time.time()
with rope_sim.Pool(1) as pool:
    res = skills.evaluate_goals(pool, goals, pol, 7, R, "C")
res["seconds"] = time.time() - t0
res.update(agent=path, n_actor=n_act, n_uniform=n_uni)
print(json.dumps({k: res[k] for k in ("success_rate", "per_move_type", "failures", "curves", "seconds")}))
if len(sys.argv) > 5:
    json.dump(res, open(sys.argv[5], "w"), indent=1)
