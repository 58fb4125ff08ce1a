"""Is behaviour cloning at level 1 limited by a unimodal actor? The shipped actor is one tanh-Gaussian:
fitted to hindsight successes that reach one move in several distinct ways (grasp another link of
the segment, pass on the other side), its mean can fall between them and perform none. Two
multimodal heads, fitted by maximum likelihood on the same saved prior data (collect_prior.py):
  link:  a categorical over the 21 links, and per link a Gaussian over (dx, dy, z_max);
         act = the most likely link and its mean (the mode of the biggest component);
  mdn:   a mixture of K Gaussians over the 4 action numbers; act = the biggest component's mean.
Each is scored by skill-eval on the level's 100 shipped goals (deterministic actions, M = 7), beside
the shipped tanh-Gaussian fitted the same way (prior.bc_warm_start). Run from the root:
    python results/skills/multimodal/bc_multimodal.py LEVEL DATA.npz [STEPS,...]
Writes results/skills/multimodal/bc_multimodal_l{LEVEL}.json."""
import json, math, sys, time
import numpy as np, torch
from torch import nn
sys.path.insert(0, ".")
import rope_sim, prior, sac, skills, mdp
from mdp import OBS_BASE_DIM, OBS_DIM, ACT_DIM, N_LINKS
torch.set_num_threads(1)
level, path = int(sys.argv[1]), sys.argv[2]
STEPS = [int(s) for s in sys.argv[3].split(",")] if len(sys.argv) > 3 else [1000, 3000]
R = mdp.Rewards(1.0, -0.05, -0.25, -1.0)
key = f"G{level}"
K = 8
LOG2PI = math.log(2 * math.pi)


def links_of(a0):
    return np.clip(np.floor((np.clip(a0, -1, 1) + 1.0) / 2.0 * N_LINKS), 0, N_LINKS - 1).astype(int)


def trunk(dim):
    layers, d = [], dim
    for _ in range(3):
        layers += [nn.Linear(d, 256), nn.LayerNorm(256), nn.ReLU()]
        d = 256
    return nn.Sequential(*layers)


def gauss_ll(x, mu, log_std):  # summed over the last axis
    return (-0.5 * ((x - mu) / log_std.exp()) ** 2 - log_std - 0.5 * LOG2PI).sum(-1)


class LinkHead(nn.Module):
    def __init__(self, dim):
        super().__init__()
        self.body, self.logits, self.mu, self.log_std = trunk(dim), nn.Linear(256, N_LINKS), nn.Linear(256, N_LINKS * 3), nn.Linear(256, N_LINKS * 3)

    def forward(self, o):
        h = self.body(o)
        return self.logits(h), self.mu(h).view(-1, N_LINKS, 3), self.log_std(h).view(-1, N_LINKS, 3).clamp(-5, 1)

    def loglik(self, o, a):
        logits, mu, ls = self(o)
        link = torch.from_numpy(links_of(a[:, 0].numpy()))
        i = torch.arange(len(o))
        return torch.log_softmax(logits, -1)[i, link] + gauss_ll(a[:, 1:], mu[i, link], ls[i, link])

    def act(self, o):
        logits, mu, _ = self(o)
        link = logits.argmax(-1)
        a = torch.empty(len(o), ACT_DIM)
        a[:, 0] = (link.float() + 0.5) / N_LINKS * 2 - 1
        a[:, 1:] = mu[torch.arange(len(o)), link]
        return a.clamp(-1, 1)


class MDN(nn.Module):
    def __init__(self, dim):
        super().__init__()
        self.body, self.logits, self.mu, self.log_std = trunk(dim), nn.Linear(256, K), nn.Linear(256, K * ACT_DIM), nn.Linear(256, K * ACT_DIM)

    def forward(self, o):
        h = self.body(o)
        return self.logits(h), self.mu(h).view(-1, K, ACT_DIM), self.log_std(h).view(-1, K, ACT_DIM).clamp(-5, 1)

    def loglik(self, o, a):
        logits, mu, ls = self(o)
        return torch.logsumexp(torch.log_softmax(logits, -1) + gauss_ll(a[:, None], mu, ls), -1)

    def act(self, o):
        logits, mu, _ = self(o)
        return mu[torch.arange(len(o)), logits.argmax(-1)].clamp(-1, 1)


def fit(model, O, A, steps, seed=31, batch=256, lr=1e-3, holdout=0.1):
    rng = np.random.default_rng(seed)
    perm = rng.permutation(len(O))
    nh = int(round(holdout * len(O)))
    hold, tr = perm[:nh], perm[nh:]
    opt = torch.optim.Adam(model.parameters(), lr=lr)
    for _ in range(steps):
        idx = torch.from_numpy(tr[rng.integers(0, len(tr), size=batch)])
        loss = -model.loglik(O[idx], A[idx]).mean()
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
    with torch.no_grad():
        return {"loglik_train": float(model.loglik(O[tr[:4096]], A[tr[:4096]]).mean()),
                "loglik_holdout": float(model.loglik(O[hold], A[hold]).mean()), "examples": int(len(O))}


d = np.load(path)
O, A = torch.from_numpy(d["obs"].astype(np.float32)), torch.from_numpy(d["act"].astype(np.float32))
goals = skills.load_goals(f"policies/level{level}/goals.npz")
out_path = f"results/skills/multimodal/bc_multimodal_l{level}.json"
out = {"level": level, "data": path, "examples": int(len(O)), "goals": len(goals), "K": K, "runs": {}}
cfg = sac.SACConfig()
with rope_sim.Pool(1) as pool:
    for steps in STEPS:
        for name, dim in (("tanh-gaussian", OBS_BASE_DIM), ("link", OBS_BASE_DIM), ("mdn", OBS_BASE_DIM), ("link+frame", OBS_DIM)):
            torch.manual_seed(0)
            t0 = time.time()
            if name == "tanh-gaussian":
                agent = sac.SAC(dim, ACT_DIM, cfg, seed=skills.agent_seed(0, key))
                info = prior.bc_warm_start(agent, d["obs"][:, :dim], d["act"], steps, cfg.batch_size, cfg.actor_lr, seed=31)
                act = lambda o, agent=agent: agent.act(o, deterministic=True).reshape(len(o), ACT_DIM)
            else:
                model = (LinkHead if name.startswith("link") else MDN)(dim)
                info = fit(model, O[:, :dim], A, steps)
                model.eval()

                def act(o, model=model, dim=dim):
                    with torch.no_grad():
                        return model.act(torch.from_numpy(np.asarray(o, np.float32)[:, :dim])).numpy()
            fit_s = time.time() - t0
            pol = lambda obs, srcs, moves, act=act, dim=dim: act(np.asarray(obs, np.float32)[:, :dim])
            res = skills.evaluate_goals(pool, goals, pol, 7, R, "C")
            out["runs"][f"{name}_{steps}"] = {"fit": info, "fit_seconds": fit_s, "success_rate": res["success_rate"],
                                             "per_move_type": res["per_move_type"], "seconds": time.time() - t0}
            print(name, steps, {k: round(v, 2) for k, v in info.items() if isinstance(v, float)}, res["success_rate"],
                  res["per_move_type"], round(time.time() - t0), flush=True)
            json.dump(out, open(out_path, "w"), indent=1)
