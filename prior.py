"""Prior data: random-curve transitions from a level's start configurations, labelled in
hindsight, a behaviour-cloning warm start of the actor on them, and RLPD-style mixed sampling.

  * `collect(pool, sample, n_curves, ...)` runs `n_curves` single random curves from start
    configurations drawn by `sample(n, rng) -> [(mdp.Start, move)]` (train passes
    `archive.sample_goals` on the level's start archive, so each curve also carries a randomly
    chosen legal move). Every result is labelled with every legal move from its source that yields
    the state it reached (`mdp.successor_moves(src)[achieved]`): those are the *successes*
    (reward goal, terminal). The curve's own random move gives the rest of the data, with the
    MDP's own reward (stay: bootstrapped; another change: terminal), so that the critic also sees
    what does not work. Every curve is also stored under the rope's symmetries
    (`mdp.transform_episode`). Deterministic under `seed` (the pool executes curves bit for bit).
  * `bc_warm_start(agent, obs, act, ...)`: the actor's tanh-Gaussian fitted to the successes by
    maximum likelihood (GCSL / behaviour cloning). Maximum likelihood rather than an MSE on the
    mean, because it also fits log_std: SAC needs a stochastic policy whose spread covers the
    successful curves (an MSE leaves the std at its random initial value).
  * `MixedBuffer(online, prior, ratio)`: what SAC samples from; each batch holds round(ratio *
    batch) prior transitions and the rest online (RLPD's symmetric sampling, Ball et al. 2023).
  * `for_run(run_dir, pool, sample, args, fresh)`: a run's prior data (`collect_args` for a
    TrainConfig), kept in the run folder so that a resumed run reads it back; the trainer
    (train.py, when TrainConfig.prior_curves > 0) builds its batches and warm start from it.

Imports only modules below train (mdp, rope_sim, sac, util): train imports this module.
"""
from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import time
import zipfile
from pathlib import Path
from dataclasses import dataclass, field

import numpy as np

import mdp
import sac
import util
from mdp import ACT_DIM, OBS_DIM, Rewards, agent_key, episode_transitions, her_copies


@dataclass
class PriorData:
    """What `collect` returns. transitions[key] = (obs, act, rew, next_obs, terminal) arrays;
    successes[key] = (obs, act) of the transitions that performed their (hindsight) move;
    reached = [(pdata, snapshot, points)] of every stable, settled result (for the archive)."""

    transitions: dict = field(default_factory=dict)
    successes: dict = field(default_factory=dict)
    reached: list = field(default_factory=list)
    curves: int = 0
    invalid: int = 0
    success_curves: int = 0  # curves whose result is one legal move from their source
    goal_curves: int = 0  # curves whose result is the move they were run for
    by_type: dict = field(default_factory=dict)  # move type -> success labels (symmetric copies included)
    labels: list = field(default_factory=list)  # (src, move, achieved) of every success label, in order

    def buffers(self, seed: int = 0) -> dict:
        """One sac.ReplayBuffer per agent key, holding exactly its prior transitions."""
        out = {}
        for i, (k, tr) in enumerate(sorted(self.transitions.items())):
            b = sac.ReplayBuffer(OBS_DIM, tr[1].shape[1] if len(tr[1]) else ACT_DIM, max(len(tr[0]), 1),
                                 seed=seed * 1000 + 97 + i)
            b.add(*tr)
            out[k] = b
        return out


def labelled_episodes(e: mdp.Episode, augment: bool = True) -> list:
    """A one-curve episode and (augment) its symmetric images; invalid ones dropped."""
    if e.outcome == "invalid" or not e.actions:
        return []
    return mdp.with_images(e) if augment else [e]


def collect(pool, sample, n_curves: int, rewards: Rewards, partition: str, seed, *, augment: bool = True,
            her: bool = True, batch: int = 64, policy=None, action_space: str = "curve") -> PriorData:
    """`n_curves` random curves, one per start drawn by `sample(n, rng)`, labelled (see the module
    docstring). `seed` (an int or a list of ints) fixes the starts, the moves and the curves.
    `policy(rngs) -> mdp.Policy` replaces the random curves by a policy's (one generator per curve,
    as `mdp.random_policy` takes), for rounds of goal-conditioned supervised learning. The actions
    are read in `action_space` (mdp.ACTION_SPACES)."""
    if n_curves < 0:
        raise ValueError(f"n_curves={n_curves} must be >= 0")
    seed = list(np.atleast_1d(seed).astype(int))
    rng = np.random.default_rng(seed + [13])
    acc: dict = {}  # key -> lists of transition arrays
    succ: dict = {}
    data = PriorData()
    while data.curves < n_curves:
        b = min(batch, n_curves - data.curves)
        goals = sample(b, rng)
        rngs = [np.random.default_rng(seed + [14, data.curves + i]) for i in range(b)]
        pol = policy(rngs) if policy else mdp.random_policy(rngs, mdp.act_dim(action_space))
        eps = mdp.run_episodes(pool, [g[0] for g in goals], [g[1] for g in goals], pol, 1, rewards=rewards,
                               spaces=lambda s, m: action_space)
        data.curves += b
        for e in eps:
            if e.outcome == "invalid":
                data.invalid += 1
                continue
            if e.ok[0]:
                data.reached.append((e.pdatas[0], e.snapshots[0], e.points[0]))
            if mdp.successor_moves(e.src).get(e.achieved):
                data.success_curves += 1
            data.goal_curves += bool(e.success)
            for f in labelled_episodes(e, augment):
                lab = [(f.move, episode_transitions(f, rewards))]
                if her:
                    lab += her_copies(f, rewards)
                for m, tr in lab:  # each label goes to the agent serving its move, as train.Trainer._store does
                    key = agent_key(partition, f.src, m)
                    acc.setdefault(key, []).append(tr)
                    if m != f.move or f.success:
                        succ.setdefault(key, []).append((tr[0][0], tr[1][0]))
                        data.labels.append((f.src, m, f.achieved))
                        t = mdp.move_type(m)
                        data.by_type[t] = data.by_type.get(t, 0) + 1
    for key, trs in acc.items():
        data.transitions[key] = tuple(np.concatenate([t[i] for t in trs]).astype(np.float32) for i in range(5))
    for key, pairs in succ.items():
        data.successes[key] = (np.stack([p[0] for p in pairs]).astype(np.float32),
                               np.stack([p[1] for p in pairs]).astype(np.float32))
    return data


# ---------------------------------------------------------------------------------------------
# the warm start: behaviour cloning of the successes
# ---------------------------------------------------------------------------------------------

_EDGE = 0.999  # actions are clipped to +-_EDGE before atanh (a uniform curve can lie on the box's edge)


def log_likelihood(actor, obs, act):
    """log pi(a|s) per row of the actor's tanh-Gaussian (torch tensors in, a tensor out)."""
    import torch

    a = torch.clamp(act, -_EDGE, _EDGE)
    u = torch.atanh(a)
    mean, log_std = actor(obs)
    z = (u - mean) * torch.exp(-log_std)
    logn = (-0.5 * z.square() - log_std).sum(-1) - 0.5 * math.log(2 * math.pi) * u.shape[-1]
    return logn - torch.log1p(-a.square()).sum(-1)


def bc_warm_start(agent: sac.SAC, obs: np.ndarray, act: np.ndarray, steps: int, batch: int = 256,
                  lr: float = 1e-3, seed: int = 0, holdout: float = 0.1) -> dict:
    """Fit agent.actor to (obs, act) by maximum likelihood for `steps` Adam steps of `batch` rows
    (its own optimiser: SAC's optimiser state is left alone). A `holdout` share is kept out of the
    fit and scored. Returns {'examples', 'loglik_train_before/after', 'loglik_holdout_before/after',
    'entropy_proxy_after' (mean log_std summed over action dims), 'seconds'}."""
    import torch

    t0 = time.time()
    n = len(obs)
    rng = np.random.default_rng(seed)
    perm = rng.permutation(n)
    n_hold = int(round(holdout * n)) if n >= 10 else 0
    hold, fit = perm[:n_hold], perm[n_hold:]
    O, A = torch.from_numpy(np.ascontiguousarray(obs, np.float32)), torch.from_numpy(np.ascontiguousarray(act, np.float32))

    def score(idx):
        if len(idx) == 0:
            return float("nan")
        with torch.no_grad():
            return float(log_likelihood(agent.actor, O[idx], A[idx]).mean())

    info = {"examples": int(n), "fit": int(len(fit)), "holdout": int(len(hold)),
            "loglik_train_before": score(fit), "loglik_holdout_before": score(hold)}
    opt = torch.optim.Adam(agent.actor.parameters(), lr=lr)
    for _ in range(steps if len(fit) else 0):
        idx = torch.from_numpy(fit[rng.integers(0, len(fit), size=min(batch, len(fit)))])
        loss = -log_likelihood(agent.actor, O[idx], A[idx]).mean()
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
    with torch.no_grad():
        log_std = agent.actor(O[torch.from_numpy(fit[:4096])])[1] if len(fit) else torch.zeros(1, agent.act_dim)
    info.update(loglik_train_after=score(fit), loglik_holdout_after=score(hold),
                mean_log_std_after=float(log_std.sum(-1).mean()), steps=int(steps), seconds=time.time() - t0)
    return info


# ---------------------------------------------------------------------------------------------
# RLPD sampling: every batch half prior, half online
# ---------------------------------------------------------------------------------------------


class MixedBuffer:
    """Looks like a sac.ReplayBuffer to `SAC.update`: `sample(B)` draws round(ratio * B) rows from
    `prior` and the rest from `online` (all from `prior` while `online` is empty)."""

    def __init__(self, online: sac.ReplayBuffer, prior: sac.ReplayBuffer, ratio: float = 0.5):
        if not 0.0 <= ratio <= 1.0:
            raise ValueError(f"prior_ratio={ratio} must be in [0, 1]")
        self.online, self.prior, self.ratio = online, prior, float(ratio)
        self._out: dict = {}

    def __len__(self) -> int:
        return len(self.online) + len(self.prior)

    def sample(self, batch_size: int) -> tuple:
        k = int(round(self.ratio * batch_size))
        if len(self.online) == 0 or k >= batch_size:
            return self.prior.sample(batch_size)
        if k <= 0 or len(self.prior) == 0:
            return self.online.sample(batch_size)
        out = self._out.get(batch_size)
        if out is None:
            out = self._out[batch_size] = tuple(
                np.empty((batch_size, *x.shape[1:]), np.float32) for x in self.online.sample(1))
        for src, dst in ((self.prior.sample(k), slice(0, k)), (self.online.sample(batch_size - k), slice(k, batch_size))):
            for x, o in zip(src, out):
                o[dst] = x
        return out


# ---------------------------------------------------------------------------------------------
# a run's prior data, kept in its folder
# ---------------------------------------------------------------------------------------------


# A resumed run needs the same prior transitions again; collecting them costs as much as the first
# time, so the run folder keeps them. Only the transitions and the summary are kept: the archive
# offers and the warm start happen on a fresh run only.
CACHE = "prior.npz"


def collect_args(cfg, partition: str, seed: int, level: int) -> dict:
    """`collect`'s arguments (after pool, sample) for a run of TrainConfig `cfg`."""
    args = dict(n_curves=cfg.prior_curves, rewards=cfg.rewards, partition=partition, seed=[seed, level],
                augment=cfg.augment, her=cfg.her, batch=max(cfg.n_envs, 64))
    if cfg.action_space != "curve":  # absent for the curve space
        args["action_space"] = cfg.action_space
    return args


def _cache_ident(run_dir, args: dict) -> str:
    """What the prior data depends on: `collect`'s arguments, and the start archive."""
    start = Path(run_dir) / "archive_start.npz"
    digest = hashlib.sha256(util.read_bytes(start, "knot archive", 2**31)).hexdigest() if start.is_file() else ""
    # v2: observations of eta ++ rho only (v1 caches also held a 12-number move frame)
    return json.dumps({"format": "knot-prior-v2", **args, "rewards": dataclasses.astuple(args["rewards"]),
                       "start": digest}, sort_keys=True)


def save_cache(path, ident: str, data: PriorData) -> None:
    """The transitions and summary of `data` in one .npz (written atomically)."""
    arrays = {f"t{j}_{i}": x for i, (k, tr) in enumerate(sorted(data.transitions.items())) for j, x in enumerate(tr)}
    meta = {"ident": ident, "keys": sorted(data.transitions), "curves": data.curves, "invalid": data.invalid,
            "success_curves": data.success_curves, "by_type": data.by_type}
    util.save_npz(path, meta=np.asarray(json.dumps(meta)), **arrays)


def load_cache(path, ident: str) -> PriorData | None:
    """The PriorData `save_cache` wrote, if `path` holds one made with the same `ident`; else None
    (missing, damaged or other settings: the caller collects again)."""
    try:
        z = util.load_npz(path, "prior cache")
        meta = json.loads(str(z["meta"]))
        if meta.get("ident") != ident:
            return None
        data = PriorData(curves=int(meta["curves"]), invalid=int(meta["invalid"]),
                         success_curves=int(meta["success_curves"]), by_type=dict(meta["by_type"]))
        for i, k in enumerate(meta["keys"]):
            data.transitions[k] = tuple(np.asarray(z[f"t{j}_{i}"], dtype=np.float32) for j in range(5))
    except (OSError, ValueError, KeyError, TypeError, EOFError, zipfile.BadZipFile):
        return None
    return data


def for_run(run_dir, pool, sample, args: dict, fresh: bool) -> tuple[PriorData, dict]:
    """A run's prior data and its summary for metrics.jsonl: collected (`collect(pool, sample,
    **args)`) and kept in RUN_DIR/prior.npz, or, for a resumed run (not `fresh`), read back from
    it (without it, collected again: same seed, same data)."""
    t0 = time.time()
    cache, ident = Path(run_dir) / CACHE, _cache_ident(run_dir, args)
    data = None if fresh else load_cache(cache, ident)
    cached = data is not None
    if data is None:
        data = collect(pool, sample, **args)
        save_cache(cache, ident, data)
    info = {"curves": data.curves, "invalid": data.invalid, "success_curves": data.success_curves,
            "success_labels": data.by_type, "transitions": {k: len(v[0]) for k, v in data.transitions.items()},
            "collect_seconds": time.time() - t0, "fresh": bool(fresh), "cached": cached, "bc": {}}
    return data, info
