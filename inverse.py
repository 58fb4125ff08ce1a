"""TWISTED's single-step inverse model (its "S2A" baseline): curve ~ f(points, current P-data, goal
P-data), for transitions that add one crossing.

  * `collect_inverse_data`: random curves from a growing set of configurations; every stable result
    that adds exactly one crossing is a sample.
  * `train_inverse`: supervised training (a categorical link head and, per link, a Gaussian over
    (dx, dy, z_max)), with the samples' images under the rope's symmetries.
  * `save_inverse` / `load_inverse`: the checkpoint file; `sample_curves`: a batch of curves from it.
"""
from __future__ import annotations

import math
import time
from pathlib import Path

import numpy as np

import topology
import util
from mdp import action_to_curve, curve_to_action, observe
from rope_sim import N_LINKS, N_POINTS, Z_RANGE, Curve, Pool, RopeSim, random_curve
from topology import PData, pdata_from_points

INVERSE_FORMAT = "knot-inverse/1"
ENC_MAX_CROSSINGS = 8  # the P-data encoding holds up to 8 crossings (TWISTED's held 3)
_ENC_SLOTS = 2 * ENC_MAX_CROSSINGS
ENC_DIM = _ENC_SLOTS * (3 + _ENC_SLOTS)  # per passage: present, over(+1)/under(-1), sign, partner one-hot
INVERSE_IN_DIM = N_POINTS * 3 + 2 * ENC_DIM


# ---------------------------------------------------------------------------------------------
# inputs and targets
# ---------------------------------------------------------------------------------------------
def encode_pdata(p: PData) -> np.ndarray:
    """A fixed-length encoding of a diagram with up to ENC_MAX_CROSSINGS crossings."""
    if p.n > ENC_MAX_CROSSINGS:
        raise ValueError(f"the inverse model encodes up to {ENC_MAX_CROSSINGS} crossings, got {p.n}")
    enc = np.zeros((_ENC_SLOTS, 3 + _ENC_SLOTS), dtype=np.float32)
    for i, (over, partner, sign) in enumerate(p.passages):
        enc[i, 0] = 1.0
        enc[i, 1] = 1.0 if over else -1.0
        enc[i, 2] = sign
        enc[i, 3 + partner - 1] = 1.0
    return enc.reshape(-1)


def _curve_to_target(c: Curve) -> tuple[int, np.ndarray]:
    """-> (link, (dx, dy, z_max) scaled to [-1, 1]) with the skills' action map."""
    return c.link, curve_to_action(c)[1:]


def _target_to_curve(link: int, a: np.ndarray) -> Curve:
    a0 = curve_to_action(Curve(int(link), 0.0, 0.0, Z_RANGE[0]))[0]  # the centre of the link's share
    return action_to_curve(np.concatenate([[a0], np.asarray(a, dtype=np.float64)]))


def inverse_input(points: np.ndarray, src: PData, goal: PData) -> np.ndarray:
    return np.concatenate([observe(points), encode_pdata(src), encode_pdata(goal)]).astype(np.float32)


# ---------------------------------------------------------------------------------------------
# the network
# ---------------------------------------------------------------------------------------------
def _inverse_net(hidden: int = 256, layers: int = 3):
    """An MLP: input -> 21 link logits, and per link a Gaussian (mean, log-std) over (dx, dy, z)."""
    import torch.nn as nn

    dims = [INVERSE_IN_DIM] + [hidden] * layers
    mods = []
    for a, b in zip(dims[:-1], dims[1:]):
        mods += [nn.Linear(a, b), nn.ReLU()]
    mods.append(nn.Linear(dims[-1], N_LINKS * 7))
    return nn.Sequential(*mods)


def _inverse_heads(out):
    logits = out[:, :N_LINKS]
    rest = out[:, N_LINKS:].reshape(-1, N_LINKS, 6)
    return logits, rest[..., :3], rest[..., 3:].clamp(-5.0, 1.0)


def _inverse_loss(net, x, link, a):
    """Mean negative log-likelihood: categorical link + Gaussian (dx, dy, z) under that link's head."""
    import torch
    import torch.nn.functional as F

    logits, mu, log_std = _inverse_heads(net(x))
    idx = torch.arange(len(link))
    mu, log_std = mu[idx, link], log_std[idx, link]
    nll_a = (0.5 * ((a - mu) / log_std.exp()) ** 2 + log_std + 0.5 * math.log(2 * math.pi)).sum(-1)
    return (F.cross_entropy(logits, link, reduction="none") + nll_a).mean()


def episode_policy(net, rngs):
    """The inverse model as an `mdp.run_episodes` policy: one curve per step, sampled for the move's
    target from the rope the observation shows; episode i draws from its own generator rngs[i]."""
    import mdp

    def policy(obs, srcs, moves, idx=None):
        idx = range(len(obs)) if idx is None else idx
        out = []
        for o, src, m, i in zip(obs, srcs, moves, idx):
            pts = mdp.unscale_eta(o[:mdp.OBS_POINTS_DIM])
            out.append(mdp.curve_to_action(sample_curves(net, pts, src, mdp.target_of(src, m), 1, rngs[i])[0]))
        return np.stack(out).astype(np.float32)

    policy.uses_index = True
    return policy


def sample_curves(net, points, src: PData, goal: PData, k: int, rng: np.random.Generator) -> list[Curve]:
    """k curves from the model for the move src -> goal from the configuration `points`."""
    import torch

    from sac import exact_forward

    x = torch.tensor(inverse_input(points, src, goal)).double().unsqueeze(0).repeat(k, 1)
    g = torch.Generator().manual_seed(int(rng.integers(2**62)))
    with torch.no_grad():  # in float64: the same curves on any CPU (sac.exact_forward)
        logits, mu, log_std = _inverse_heads(exact_forward(net, x))
        link = torch.multinomial(torch.softmax(logits, -1), 1, generator=g).squeeze(1)
        idx = torch.arange(k)
        a = mu[idx, link] + log_std[idx, link].exp() * torch.randn(k, 3, generator=g, dtype=torch.float64)
    return [_target_to_curve(int(l), ai) for l, ai in zip(link.tolist(), a.float().numpy())]


# ---------------------------------------------------------------------------------------------
# data
# ---------------------------------------------------------------------------------------------
def collect_inverse_data(n_samples: int, pool: Pool, seed: int = 0, max_src_crossings: int = 3,
                         batch: int | None = None, keep_same_prob: float = 0.2, level_cap: int = 3000,
                         log=None, log_every_s: float = 15.0, progress=None) -> dict:
    """Random curves from a growing set of configurations; every stable result that adds exactly one
    crossing is a sample (source points, source P-data, result P-data, curve). Results with up to
    `max_src_crossings` crossings become sources in turn (chains 0 -> 1 -> 2 -> 3 -> 4), and a share
    of the results that keep their crossing count too (bent ropes cross more easily).
    Source levels are drawn uniformly, so the crossing counts are balanced.
    `progress(samples, curves_tried)` is called after every batch."""
    rng = np.random.default_rng(seed)
    sim = RopeSim(pool.cfg)
    snap = sim.reset()
    root_pts = sim.points()
    levels: dict[int, list] = {0: [(snap, root_pts, pdata_from_points(root_pts))]}
    batch = batch or 4 * pool.workers
    pts, srcs, dsts, curves = [], [], [], []
    tried = 0
    t0 = time.monotonic()
    next_log = t0 + log_every_s
    while len(curves) < n_samples:
        ks = sorted(levels)
        jobs, meta = [], []
        for _ in range(batch):
            lvl = levels[ks[int(rng.integers(len(ks)))]]
            src = lvl[int(rng.integers(len(lvl)))]
            c = random_curve(rng)
            jobs.append((src[0], c))
            meta.append((src, c))
        tried += len(jobs)
        for (src, c), r in zip(meta, pool.run(jobs)):
            if not r.stable:
                continue
            p = pdata_from_points(r.points)
            n0 = src[2].n
            keep = p.n == n0 + 1 or (p.n == n0 and rng.random() < keep_same_prob)
            if p.n == n0 + 1 and len(curves) < n_samples:
                pts.append(np.asarray(src[1], dtype=np.float32))
                srcs.append(str(src[2]))
                dsts.append(str(p))
                curves.append(c.to_list())
            if keep and p.n <= max_src_crossings:
                lvl = levels.setdefault(p.n, [])
                item = (r.snapshot, r.points, p)
                if len(lvl) < level_cap:
                    lvl.append(item)
                else:
                    lvl[int(rng.integers(len(lvl)))] = item
        if progress is not None:
            progress(len(curves), tried)
        if log is not None and time.monotonic() >= next_log:
            next_log = time.monotonic() + log_every_s
            log(f"{time.monotonic() - t0:6.0f}s  curves {tried}  samples {len(curves)}/{n_samples}  "
                f"sources by crossings { {k: len(v) for k, v in sorted(levels.items())} }")
    return {"points": np.stack(pts), "src": np.array(srcs), "dst": np.array(dsts),
            "curves": np.array(curves, dtype=np.float64), "curves_tried": np.array(tried)}


def _symmetric_copies(points, src: PData, dst: PData, c: Curve):
    """The sample and its images under the rope's exact symmetries: reversal (link i <-> 20 - i,
    rotated 180° about z) and the mirror y -> -y. An image is kept only if the diagram read from its
    points is the transformed diagram (so the labels stay right whatever the conventions)."""
    pts = np.asarray(points, dtype=np.float64)
    rev = pts[::-1] * np.array([-1.0, -1.0, 1.0])
    mir = pts * np.array([1.0, -1.0, 1.0])
    cands = [(pts, src, dst, c),
             (rev, topology.reverse(src), topology.reverse(dst), c.mirrored()),
             (mir, topology.mirror(src), topology.mirror(dst), Curve(c.link, c.dx, -c.dy, c.z_max))]
    cands.append((rev * np.array([1.0, -1.0, 1.0]), topology.mirror(cands[1][1]), topology.mirror(cands[1][2]),
                  Curve(cands[1][3].link, cands[1][3].dx, -cands[1][3].dy, c.z_max)))
    return [cands[0]] + [x for x in cands[1:] if pdata_from_points(x[0]) == x[1]]



# ---------------------------------------------------------------------------------------------
# training and the checkpoint file
# ---------------------------------------------------------------------------------------------
def _tensors(data: dict, idx, augment: bool) -> tuple:
    """(inputs, links, scaled (dx, dy, z)) of the samples `idx` and, with `augment`, their images."""
    import torch

    xs, links, acts = [], [], []
    for i in idx:
        src, dst = topology.parse_pdata(str(data["src"][i])), topology.parse_pdata(str(data["dst"][i]))
        c = Curve.from_list([int(data["curves"][i][0])] + [float(v) for v in data["curves"][i][1:]])
        copies = _symmetric_copies(data["points"][i], src, dst, c) if augment else [(data["points"][i], src, dst, c)]
        for p, s, d, cc in copies:
            xs.append(inverse_input(p, s, d))
            link, a = _curve_to_target(cc)
            links.append(link)
            acts.append(a)
    return torch.tensor(np.stack(xs)), torch.tensor(links), torch.tensor(np.stack(acts))


def _fit(net, train, val, seed, epochs, batch, lr, patience, log) -> tuple[dict, float, int]:
    """Adam on the training rows with early stopping on the validation loss.
    Returns (the best state dict, its validation loss, epochs run)."""
    import torch

    opt = torch.optim.Adam(net.parameters(), lr=lr)
    xt, lt, at = train
    xv, lv, av = val
    best, best_state, since = math.inf, None, 0
    g = torch.Generator().manual_seed(seed)
    for epoch in range(epochs):
        net.train()
        perm = torch.randperm(len(xt), generator=g)
        for k in range(0, len(xt), batch):
            b = perm[k : k + batch]
            loss = _inverse_loss(net, xt[b], lt[b], at[b])
            opt.zero_grad()
            loss.backward()
            opt.step()
        net.eval()
        with torch.no_grad():
            val_loss = float(_inverse_loss(net, xv, lv, av))
        if val_loss < best - 1e-4:
            best, since = val_loss, 0
            best_state = {k: v.detach().clone() for k, v in net.state_dict().items()}
        else:
            since += 1
        if log is not None and epoch % 10 == 0:
            log(f"epoch {epoch:4d}  train {loss.item():.3f}  val {val_loss:.3f}  best {best:.3f}")
        if since >= patience:
            break
    return best_state, best, epoch + 1


def train_inverse(data: dict, seed: int = 0, epochs: int = 300, batch: int = 256, lr: float = 1e-3,
                  hidden: int = 256, layers: int = 3, val_frac: float = 0.1, patience: int = 30,
                  augment: bool = True, log=None) -> tuple[dict, dict]:
    """Supervised training of the inverse model on `collect_inverse_data` output. The validation
    split is by sample (its symmetric images stay with it). Returns (checkpoint dict, info)."""
    import torch

    torch.manual_seed(seed)
    rng = np.random.default_rng(seed)
    n = len(data["curves"])
    if n < 10:
        raise ValueError(f"need at least 10 samples to train, got {n}")
    if epochs < 1:
        raise ValueError(f"epochs={epochs} must be >= 1")
    order = rng.permutation(n)
    n_val = max(1, int(round(val_frac * n)))
    val = _tensors(data, order[:n_val], augment)
    train = _tensors(data, order[n_val:], augment)
    net = _inverse_net(hidden, layers)
    best_state, best, epochs_run = _fit(net, train, val, seed, epochs, batch, lr, patience, log)
    net.load_state_dict(best_state)
    with torch.no_grad():  # the link head alone, against a uniform choice of link (ln 21)
        val_link = float(torch.nn.functional.cross_entropy(_inverse_heads(net(val[0]))[0], val[1]))
    rows = {"samples": n, "train_rows": len(train[0])}
    ckpt = {"format": INVERSE_FORMAT, "hidden": hidden, "layers": layers, "enc_max_crossings": ENC_MAX_CROSSINGS,
            "state_dict": best_state, "val_loss": best, **rows, "epochs": epochs_run}
    return ckpt, {"val_loss": best, "val_link_nll": val_link, "uniform_link_nll": math.log(N_LINKS),
                  **rows, "val_rows": len(val[0]), "epochs": epochs_run}


def save_inverse(ckpt: dict, path) -> None:
    """Write a `train_inverse` checkpoint (atomically) where `load_inverse` reads it."""
    util.save_torch(ckpt, path)


def load_inverse(path):
    """-> (torch module in eval mode, checkpoint dict). ValueError for a missing, corrupt or foreign file."""
    import torch

    path = Path(path)
    if not path.exists():
        raise ValueError(f"no inverse model at {path}: train one with `knot train-inverse --out DIR`")
    ckpt = util.torch_load(path, "inverse-model checkpoint")  # never runs pickled code
    if not isinstance(ckpt, dict) or ckpt.get("format") != INVERSE_FORMAT:
        raise ValueError(f"{path} is not a {INVERSE_FORMAT} checkpoint")
    if ckpt.get("enc_max_crossings") != ENC_MAX_CROSSINGS:
        raise ValueError(f"{path} encodes up to {ckpt.get('enc_max_crossings')} crossings, this code {ENC_MAX_CROSSINGS}")
    for key, hi in (("hidden", 4096), ("layers", 16)):
        v = ckpt.get(key)
        if isinstance(v, bool) or not isinstance(v, int) or not 1 <= v <= hi:
            raise ValueError(f"{path}: damaged {INVERSE_FORMAT} checkpoint ({key} {v!r} is not an integer in [1, {hi}])")
    net = _inverse_net(ckpt["hidden"], ckpt["layers"])
    try:
        net.load_state_dict(ckpt["state_dict"])
    except (KeyError, TypeError, RuntimeError, AttributeError) as e:
        msg = " ".join(str(e).split())[:200]
        raise ValueError(f"{path}: damaged {INVERSE_FORMAT} checkpoint ({type(e).__name__}: {msg})") from None
    bad = [k for k, v in net.state_dict().items() if not torch.isfinite(v).all()]
    if bad:
        raise ValueError(f"{path}: damaged {INVERSE_FORMAT} checkpoint (NaN or infinite weights in {bad[0]})")
    net.eval()
    return net, ckpt
