"""A one-step success model on random curves, and a skill that acts by it: P(move m happens | eta,
rho(m), action), fitted by logistic regression on every (curve, legal move of its source) pair of
collect.py's data (label: the curve reached m's target); the skill draws K uniform candidate
actions and runs the one the model rates highest. Scored by skill-eval on the level's shipped goals.
Run from the root:
    python results/skills/q-select/success_model.py LEVEL OUT.json DATA.npz [DATA.npz ...]"""
import json, sys, time
from functools import lru_cache
import numpy as np, torch, torch.nn as nn
sys.path.insert(0, ".")
import rope_sim, skills, mdp, topology
from mdp import ACT_DIM, OBS_POINTS_DIM, RHO_DIM
torch.set_num_threads(1)
level, out_path, paths = int(sys.argv[1]), sys.argv[2], sys.argv[3:]
STEPS = int(__import__("os").environ.get("STEPS", 20000))
K = int(__import__("os").environ.get("K", 2048))
R = mdp.Rewards(1.0, -0.05, -0.25, -1.0)
t0 = time.time()


@lru_cache(maxsize=None)
def moves_targets(s):
    """The source's moves as arrays: targets, over and under segment indices, and rho without masks."""
    p = topology.parse_pdata(s)
    ms = mdp.moves_of(p)
    tg = [mdp.target_of(p, m).compact() for m in ms]
    over = np.array([getattr(m, "over_idx", getattr(m, "idx", 0)) for m in ms])
    under = np.array([getattr(m, "under_idx", getattr(m, "idx", 0)) for m in ms])
    const = np.stack([mdp.encode_move(m, np.arange(1, 2 * p.n + 1, dtype=float) * 20 / (2 * p.n + 1)) for m in ms])
    const[:, O:O + 2 * mdp.N_LINKS] = 0.0
    return ms, tg, over, under, const


O = len(mdp.MOVE_TYPES)


def rhos(s, params):
    ms, tg, over, under, const = moves_targets(s)
    seg = np.stack([mdp.link_mask(*mdp.segment_span(k, params)) for k in range(len(params) + 1)])
    r = const.copy()
    r[:, O:O + mdp.N_LINKS] = seg[over]
    r[:, O + mdp.N_LINKS:O + 2 * mdp.N_LINKS] = seg[under]
    return r


ETA, ACT, IMG, RHO, Y = [], [], [], [], []
n_img = 0
for path in paths:
    d = dict(np.load(path))
    for i in range(len(d["eta"])):
        s, g = str(d["src"][i]), str(d["got"][i])
        r = rhos(s, d["params"][i])
        if i < 20:  # the fast path agrees with encode_move
            ms = moves_targets(s)[0]
            assert np.array_equal(r, np.stack([mdp.encode_move(m, d["params"][i]) for m in ms])), (s, i)
        RHO.append(r)
        Y.append(np.array([t == g for t in moves_targets(s)[1]]))
        IMG.append(np.full(len(r), n_img + i))
    ETA.append(d["eta"]); ACT.append(d["act"]); n_img += len(d["eta"])
RHO, Y, IMG = np.concatenate(RHO), np.concatenate(Y), np.concatenate(IMG)
ETA, ACT = torch.from_numpy(np.concatenate(ETA)), torch.from_numpy(np.concatenate(ACT))
IMG, RHO, Y = torch.from_numpy(IMG), torch.from_numpy(RHO.astype(np.float32)), torch.from_numpy(Y.astype(np.float32))
print("pairs", len(Y), "positives", int(Y.sum()), "images", n_img, round(time.time() - t0), "s", flush=True)
rng = np.random.default_rng(0)
hold_img = rng.random(n_img) < 0.1
hold = torch.from_numpy(hold_img)[IMG]
pos = torch.nonzero((Y > 0) & ~hold).squeeze(1)
allfit = torch.nonzero(~hold).squeeze(1)
net = nn.Sequential(nn.Linear(OBS_POINTS_DIM + RHO_DIM + ACT_DIM, 256), nn.LayerNorm(256), nn.ReLU(),
                    nn.Linear(256, 256), nn.LayerNorm(256), nn.ReLU(), nn.Linear(256, 256), nn.LayerNorm(256), nn.ReLU(),
                    nn.Linear(256, 1))
torch.manual_seed(0)
for mod in net:
    if isinstance(mod, nn.Linear):
        mod.reset_parameters()
opt = torch.optim.Adam(net.parameters(), lr=1e-3)


def logits(idx):
    i = IMG[idx]
    return net(torch.cat([ETA[i], RHO[idx], ACT[i]], 1)).squeeze(1)


g = torch.Generator().manual_seed(1)
for step in range(STEPS):
    b = torch.cat([pos[torch.randint(len(pos), (256,), generator=g)], allfit[torch.randint(len(allfit), (256,), generator=g)]])
    loss = nn.functional.binary_cross_entropy_with_logits(logits(b), Y[b])
    opt.zero_grad(); loss.backward(); opt.step()
    if step % 5000 == 0 or step == STEPS - 1:
        print(step, float(loss.detach()), round(time.time() - t0), flush=True)


@torch.no_grad()
def ranking():
    """On held-out images: per positive pair, the fraction of the same image's negative pairs scored
    above it (0 = the true move ranks first among the source's moves)."""
    hi = torch.nonzero(hold).squeeze(1)
    s = torch.cat([logits(hi[j:j + 65536]) for j in range(0, len(hi), 65536)])
    img, y = IMG[hi], Y[hi]
    ranks = []
    for k in torch.nonzero(y > 0).squeeze(1).tolist():
        same = (img == img[k]) & (y == 0)
        ranks.append(float((s[same] > s[k]).float().mean()))
    return float(np.mean(ranks)) if ranks else float("nan")


rk = ranking()
print("holdout: mean rank of the true move among the source's moves", round(rk, 3), flush=True)
net.eval()
arng = np.random.default_rng(5)


CEM = int(__import__("os").environ.get("CEM", 0))


@torch.no_grad()
def pol(obs, srcs, moves):
    """K uniform candidates; then CEM rounds: K candidates around the best tenth (mean, std per dim)."""
    o = torch.as_tensor(np.asarray(obs, np.float32))
    B = len(o)
    c = torch.as_tensor(arng.uniform(-1, 1, (B, K, ACT_DIM)), dtype=torch.float32)
    x0 = o[:, None, :OBS_POINTS_DIM + RHO_DIM].expand(B, K, -1)

    def score(c):
        return net(torch.cat([x0, c], 2).reshape(B * K, -1)).reshape(B, K)

    s = score(c)
    for _ in range(CEM):
        top = c[torch.arange(B)[:, None], s.topk(K // 10, 1).indices]
        mu, sd = top.mean(1, keepdim=True), top.std(1, keepdim=True).clamp_min(0.02)
        c2 = (mu + sd * torch.as_tensor(arng.standard_normal((B, K, ACT_DIM)), dtype=torch.float32)).clamp(-1, 1)
        c2[:, 0] = c[torch.arange(B), s.argmax(1)]  # keep the best so far
        c, s = c2, score(c2)
    return c[torch.arange(B), s.argmax(1)].numpy()


goals = skills.load_goals(f"policies/level{level}/goals.npz")
with rope_sim.Pool(1) as pool:
    res = skills.evaluate_goals(pool, goals, pol, 7, R, "C")
res.update(cem=CEM, data=paths, pairs=int(len(Y)), positives=int(Y.sum()), images=n_img, steps=STEPS, K=K, holdout_rank=rk,
           seconds=time.time() - t0)
print(json.dumps({k: res[k] for k in ("success_rate", "per_move_type", "failures", "curves", "seconds")}), flush=True)
json.dump(res, open(out_path, "w"), indent=1)
torch.save(net.state_dict(), out_path.replace(".json", ".pt"))
