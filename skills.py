"""Skills: the goal-conditioned rope MDP and its training (DESIGN §5).

A *skill* is a SAC policy pi(eta(q), rho(A)) -> curve that executes one Reidemeister-type move A
(R1 / R2 / Cross, with its parameters) on the rope, in an episode of up to M curves.

Pieces, top to bottom:
  * `observe(points)` -> eta: the 22 rope points, centred so the middle link's xy is at the origin.
  * `encode_move(move, params, n)` -> rho(A): fixed length `RHO_DIM` (one-hot type | over mask |
    under mask | sign, left, over_before_under), masks computed from the *current* passage positions,
    0 for parameters a move does not have.
  * `action_to_curve(a)`: 4 numbers in [-1, 1] -> `rope_sim.Curve` (equal link shares).
  * `step_outcome(...)`: the reward and termination rule (+1 goal, 0 stay, -1 other change;
    time-out at M is truncation, not termination).
  * `her_copies(...)`: hindsight relabelling to every move that yields the achieved legal successor.
  * `transform_episode(e, sym)`: the episode under the rope's mirror / reversal symmetries (data
    augmentation: every curve is stored 4 times, each with its hindsight copies).
  * `agent_key(partition, src, move)`: THE partition mapping (G, A, C, AC).
  * `Archive`: reachable configurations keyed by P-data, capped per state, saved atomically.
  * `run_episodes(pool, starts, moves, policy, M, rng)`: a batch of episodes in lockstep on a
    `rope_sim.Pool` (the policy sees a batch of observations per step). The planner reuses it.
  * `RopeEnv`: the same MDP as a `gymnasium.Env` (one rope, in-process) for other libraries.
  * `train(...)`, `skill_eval(...)`, `Skills.load(dir)`: training with curriculum, evaluation and
    the loader of trained skills.

Run folder layout (`train(out=DIR, level=K)` writes `DIR/level{K}/`):
  config.json          the run's settings (partition, level, seed, TrainConfig, SACConfig)
  archive_start.npz    the archive the level started from (the fixed eval goals are drawn from it)
  archive.npz          everything reached so far (the next level's start)
  best/<agent>.pt      best agent by the fixed evaluation set; last/<agent>.pt the latest
  checkpoint.pt        full training state for --resume (agents, optimisers, buffers, counters, rng)
  metrics.jsonl        one JSON object per line: kind "train" (progress) or "eval"
"""
from __future__ import annotations

import dataclasses
import json
import math
import os
import signal
import time
from collections import deque
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path
from typing import Callable, Sequence

import numpy as np

import rope_sim
import topology
from rope_sim import N_LINKS, N_POINTS, Curve

# ---------------------------------------------------------------------------------------------
# observation, move encoding, action
# ---------------------------------------------------------------------------------------------

MOVE_TYPES = ("R1", "R2", "Cross")
OBS_POINTS_DIM = N_POINTS * 3  # 66
# rho layout: [one-hot type (3) | over mask (21) | under mask (21) | sign, left, over_before_under, under_left (4)]
N_PARAMS = 4
RHO_DIM = len(MOVE_TYPES) + 2 * N_LINKS + N_PARAMS  # 49
OBS_DIM = OBS_POINTS_DIM + RHO_DIM  # 115
ACT_DIM = 4
MID_LINK = N_LINKS // 2


def observe(points: np.ndarray) -> np.ndarray:
    """eta(q): the 22 points (flattened, 66 floats), shifted in xy so the middle link's centre is at
    the origin (z kept). Translation-invariant: the skill does not care where the rope lies."""
    p = np.asarray(points, dtype=np.float64).reshape(N_POINTS, 3)
    centre = 0.5 * (p[MID_LINK, :2] + p[MID_LINK + 1, :2])
    q = p.copy()
    q[:, :2] -= centre
    return q.reshape(-1).astype(np.float32)


def move_type(move) -> str:
    name = type(move).__name__
    if name not in MOVE_TYPES:
        raise ValueError(f"unknown move type {name!r}")
    return name


def segment_span(k: int, params: Sequence[float]) -> tuple[float, float]:
    """Rope segment k (between passage k-1 and k in rope order, 0-based; segment 0 starts at the
    link-0 end) as an interval of link coordinates [a, b] within [0, N_LINKS]."""
    params = np.sort(np.asarray(params, dtype=np.float64))
    m = len(params)
    if not 0 <= k <= m:
        raise ValueError(f"segment index {k} out of range 0..{m}")
    a = 0.0 if k == 0 else float(params[k - 1])
    b = float(N_LINKS) if k == m else float(params[k])
    return a, b


def link_mask(a: float, b: float) -> np.ndarray:
    """Fraction of each link (link i spans link coordinates [i, i+1]) that lies in [a, b].
    A zero-length segment still marks the link it sits on (so every segment has a non-empty mask)."""
    i = np.arange(N_LINKS, dtype=np.float64)
    cov = np.clip(np.minimum(b, i + 1.0) - np.maximum(a, i), 0.0, 1.0)
    if cov.sum() <= 0.0:
        cov[min(int(math.floor(a)), N_LINKS - 1)] = 1.0
    return cov.astype(np.float32)


def _pm(x) -> float:
    return 1.0 if (x is True or (not isinstance(x, bool) and x > 0)) else -1.0


def encode_move(move, params: Sequence[float], n_crossings: int | None = None) -> np.ndarray:
    """rho(A), length RHO_DIM, for `move` applied to a rope whose passages lie at link coordinates
    `params` (rope order, from `topology.passage_params`; 2n of them for n crossings).

    R1(idx, sign, left): both masks = segment idx; sign, left as +-1.
    R2(over_idx, under_idx, left, over_before_under, under_left): over mask, under mask; left, order and
    under_left as +-1 (under_left None -> 0).
    Cross(over_idx, under_idx, sign): over mask, under mask; sign as +-1.
    Parameters a move lacks are 0 (never -1, which is a legitimate value)."""
    params = np.asarray(params, dtype=np.float64).reshape(-1)
    if n_crossings is not None and len(params) != 2 * n_crossings:
        raise ValueError(f"{len(params)} passage positions for {n_crossings} crossings (need {2 * n_crossings})")
    t = move_type(move)
    out = np.zeros(RHO_DIM, dtype=np.float32)
    out[MOVE_TYPES.index(t)] = 1.0
    o_over = len(MOVE_TYPES)
    o_under = o_over + N_LINKS
    o_par = o_under + N_LINKS
    if t == "R1":
        m = link_mask(*segment_span(move.idx, params))
        out[o_over:o_under] = m
        out[o_under:o_par] = m
        out[o_par + 0] = _pm(move.sign)
        out[o_par + 1] = _pm(move.left)
    elif t == "R2":
        out[o_over:o_under] = link_mask(*segment_span(move.over_idx, params))
        out[o_under:o_par] = link_mask(*segment_span(move.under_idx, params))
        out[o_par + 1] = _pm(move.left)
        out[o_par + 2] = _pm(move.over_before_under)
        ul = getattr(move, "under_left", None)
        out[o_par + 3] = 0.0 if ul is None else _pm(ul)
    else:  # Cross
        out[o_over:o_under] = link_mask(*segment_span(move.over_idx, params))
        out[o_under:o_par] = link_mask(*segment_span(move.under_idx, params))
        out[o_par + 0] = _pm(move.sign)
    return out


# The network sees eta in units that put the rope's coordinates near [-1, 1]: xy / 0.25 m and the
# height above a resting link as (z - radius) / 0.02 m (0 on the table, 1 per link diameter).
XY_SCALE = 0.25
Z_REST = 0.01
Z_SCALE = 0.02


def scale_eta(eta: np.ndarray) -> np.ndarray:
    """eta (66, metres) -> the network's units (see XY_SCALE, Z_REST, Z_SCALE)."""
    q = np.asarray(eta, dtype=np.float32).reshape(N_POINTS, 3).copy()
    q[:, :2] /= XY_SCALE
    q[:, 2] = (q[:, 2] - Z_REST) / Z_SCALE
    return q.reshape(-1)


def make_obs(points: np.ndarray, move, params: Sequence[float]) -> np.ndarray:
    """The policy input (OBS_DIM float32): scale_eta(observe(points)) ++ encode_move(move, params)."""
    return np.concatenate([scale_eta(observe(points)), encode_move(move, params)])


def action_to_curve(a: np.ndarray) -> Curve:
    """4 numbers in [-1, 1] -> Curve. a0 -> link floor((a0+1)/2*21) clipped to 0..20 (equal shares),
    a1 -> dx, a2 -> dy (affine onto [-0.5, 0.5] m), a3 -> z_max (affine onto [1e-4, 0.07] m).
    A uniform action in [-1, 1]^4 gives exactly `rope_sim.random_curve`'s distribution."""
    a = np.clip(np.asarray(a, dtype=np.float64).reshape(-1), -1.0, 1.0)
    if a.shape != (ACT_DIM,) or not np.isfinite(a).all():
        raise ValueError(f"an action is {ACT_DIM} finite numbers, got {a!r}")
    link = int(np.clip(math.floor((a[0] + 1.0) / 2.0 * N_LINKS), 0, N_LINKS - 1))
    dlo, dhi = rope_sim.D_RANGE
    zlo, zhi = rope_sim.Z_RANGE
    dx = dlo + (a[1] + 1.0) / 2.0 * (dhi - dlo)
    dy = dlo + (a[2] + 1.0) / 2.0 * (dhi - dlo)
    z = zlo + (a[3] + 1.0) / 2.0 * (zhi - zlo)
    return Curve(link, float(np.clip(dx, dlo, dhi)), float(np.clip(dy, dlo, dhi)), float(np.clip(z, zlo, zhi)))


def curve_to_action(c: Curve) -> np.ndarray:
    """The inverse of `action_to_curve` (link -> the centre of its share)."""
    dlo, dhi = rope_sim.D_RANGE
    zlo, zhi = rope_sim.Z_RANGE
    return np.array(
        [
            (c.link + 0.5) / N_LINKS * 2.0 - 1.0,
            (c.dx - dlo) / (dhi - dlo) * 2.0 - 1.0,
            (c.dy - dlo) / (dhi - dlo) * 2.0 - 1.0,
            (c.z_max - zlo) / (zhi - zlo) * 2.0 - 1.0,
        ],
        dtype=np.float32,
    )


# ---------------------------------------------------------------------------------------------
# topology glue
# ---------------------------------------------------------------------------------------------


def crossings(points: np.ndarray):
    """(PData, passage positions along the rope in link coordinates) of 22 points."""
    if hasattr(topology, "crossings_from_points"):
        p, params = topology.crossings_from_points(points)
    else:
        p = topology.pdata_from_points(points)
        params = topology.passage_params(points)
    return p, np.asarray(params, dtype=np.float64).reshape(-1)


@lru_cache(maxsize=65536)
def _successors(src) -> tuple:
    return tuple(topology.successors(src))


def successor_moves(src) -> dict:
    """{successor P-data: [moves from src that yield it]} (cached)."""
    out: dict = {}
    for m, d in _successors(src):
        out.setdefault(d, []).append(m)
    return out


def moves_of(src) -> list:
    """All legal moves from src, in topology's order."""
    return [m for m, _ in _successors(src)]


def target_of(src, move):
    for m, d in _successors(src):
        if m == move:
            return d
    return topology.apply_move(src, move)


def move_to_list(move) -> list:
    """JSON form: [type, *fields]."""
    return [move_type(move)] + [getattr(move, f.name) for f in dataclasses.fields(move)]


def move_from_list(values) -> object:
    t, *rest = values
    if t not in MOVE_TYPES:
        raise ValueError(f"unknown move type {t!r}")
    cls = getattr(topology, t)
    kinds = [f.name for f in dataclasses.fields(cls)]
    args = []
    for name, v in zip(kinds, rest):
        if name in ("left", "over_before_under", "under_left"):
            args.append(None if v is None else bool(v))
        else:
            args.append(int(v))
    return cls(*args)


def pdata_key(p) -> str:
    """A one-line, parseable name of a P-data (the compact form; 'S0' shown for the unknot)."""
    return p.compact() if hasattr(p, "compact") else str(p).replace("\n", "_")


def parse_key(text: str):
    return topology.parse_pdata(text)


# ---------------------------------------------------------------------------------------------
# rewards and termination
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Rewards:
    """Reward values of the skill MDP (a sweep varies them)."""

    goal: float = 1.0  # reached the move's target state
    stay: float = 0.0  # topology unchanged
    other: float = -1.0  # any other topology change


def step_outcome(src, target, achieved, t: int, M: int, rewards: Rewards = Rewards()):
    """The rule of one step. `t` = curves executed so far in the episode (1..M).
    Returns (reward, terminated, truncated, outcome) with outcome 'goal', 'stay', 'timeout' or 'other'.
    Time-out (stay at t == M) is truncation: the learner bootstraps from it."""
    if achieved == target:
        return rewards.goal, True, False, "goal"
    if achieved == src:
        if t >= M:
            return rewards.stay, False, True, "timeout"
        return rewards.stay, False, False, "stay"
    return rewards.other, True, False, "other"


# ---------------------------------------------------------------------------------------------
# partitions and levels
# ---------------------------------------------------------------------------------------------

PARTITIONS = ("G", "A", "C", "AC")


def agent_key(partition: str, src, move) -> str:
    """THE partition mapping of a transition S -A-> S' to an agent:
    G -> 'G'; A -> move type ('R1', 'R2', 'Cross'); C -> 'G{n(S)}'; AC -> 'G{n(S)}_{type}'."""
    by_type = partition in ("A", "AC")
    by_cross = partition in ("C", "AC")
    if partition not in PARTITIONS:
        raise ValueError(f"unknown partition {partition!r} (use one of {', '.join(PARTITIONS)})")
    parts = []
    if by_cross:
        parts.append(f"G{src.n}")
    if by_type:
        parts.append(move_type(move))
    return "_".join(parts) if parts else "G"


def level_sources(partition: str, level: int) -> tuple[int, int]:
    """Crossing numbers of the source states a level trains on (inclusive range).
    C / AC: exactly `level` (curriculum); G / A: 0..level (one run, sources appear as reached)."""
    if partition not in PARTITIONS:
        raise ValueError(f"unknown partition {partition!r} (use one of {', '.join(PARTITIONS)})")
    if level < 0:
        raise ValueError(f"level={level} must be >= 0")
    return (level, level) if partition in ("C", "AC") else (0, level)


# ---------------------------------------------------------------------------------------------
# hindsight relabelling
# ---------------------------------------------------------------------------------------------


def her_moves(src, move, achieved) -> list:
    """The moves an episode (src, move) that ended in `achieved` is relabelled to: every move from src
    that yields `achieved` (except `move` itself), if `achieved` is a legal successor; else none."""
    return [m for m in successor_moves(src).get(achieved, []) if m != move]


# ---------------------------------------------------------------------------------------------
# the archive of reachable configurations
# ---------------------------------------------------------------------------------------------


class Archive:
    """Reachable configurations keyed by P-data, at most `cap` per state (reservoir sampling, so the
    kept set stays a uniform sample of everything offered). Saved atomically as one .npz."""

    def __init__(self, cap: int = 200, seed: int = 0):
        if cap < 1:
            raise ValueError(f"cap={cap} must be >= 1")
        self.cap = int(cap)
        self._rng = np.random.default_rng(seed)
        self._snaps: dict = {}  # PData -> list of snapshots
        self._points: dict = {}  # PData -> list of (22,3) points
        self._seen: dict = {}  # PData -> number offered

    def add(self, p, snapshot: np.ndarray, points: np.ndarray) -> bool:
        """Offer a configuration of state p; returns True if it was stored."""
        snaps = self._snaps.setdefault(p, [])
        pts = self._points.setdefault(p, [])
        seen = self._seen.get(p, 0) + 1
        self._seen[p] = seen
        s = np.asarray(snapshot, dtype=np.float64).copy()
        q = np.asarray(points, dtype=np.float64).reshape(N_POINTS, 3).copy()
        if len(snaps) < self.cap:
            snaps.append(s)
            pts.append(q)
            return True
        j = int(self._rng.integers(0, seen))
        if j < self.cap:
            snaps[j] = s
            pts[j] = q
            return True
        return False

    def states(self, lo: int = 0, hi: int | None = None) -> list:
        """States with at least one configuration and lo <= crossings <= hi, in a stable order."""
        out = [p for p, s in self._snaps.items() if s and p.n >= lo and (hi is None or p.n <= hi)]
        return sorted(out, key=lambda p: (p.n, pdata_key(p)))

    def count(self, p) -> int:
        return len(self._snaps.get(p, []))

    def __len__(self) -> int:
        return sum(len(v) for v in self._snaps.values())

    def __contains__(self, p) -> bool:
        return self.count(p) > 0

    def get(self, p, i: int):
        return self._snaps[p][i], self._points[p][i]

    def sample(self, p, rng: np.random.Generator):
        """(snapshot, points) uniformly among the stored configurations of p."""
        n = self.count(p)
        if n == 0:
            raise KeyError(f"no configuration of state {pdata_key(p)!r} in the archive")
        return self.get(p, int(rng.integers(0, n)))

    def summary(self) -> dict:
        """{'configurations', 'states', 'by_crossings': {n: {'states', 'configurations'}},
        'per_state': {compact pdata: configurations}}."""
        by: dict = {}
        per = {}
        for p in self.states():
            c = self.count(p)
            d = by.setdefault(str(p.n), {"states": 0, "configurations": 0})
            d["states"] += 1
            d["configurations"] += c
            per[pdata_key(p) or "S0"] = c
        return {"configurations": len(self), "states": len(per), "cap": self.cap, "by_crossings": by, "per_state": per}

    def save(self, path) -> None:
        """Atomic write (tmp + os.replace) of an .npz holding snapshots, points, state keys and counts."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        states = self.states()
        keys = [pdata_key(p) for p in states]
        snaps, pts, idx = [], [], []
        for k, p in enumerate(states):
            snaps += self._snaps[p]
            pts += self._points[p]
            idx += [k] * len(self._snaps[p])
        dim = len(snaps[0]) if snaps else 0
        tmp = path.with_name(path.name + f".tmp{os.getpid()}")
        with open(tmp, "wb") as f:
            np.savez(
                f,
                snapshots=np.asarray(snaps, dtype=np.float64).reshape(-1, dim),
                points=np.asarray(pts, dtype=np.float64).reshape(-1, N_POINTS, 3),
                state_index=np.asarray(idx, dtype=np.int64),
                states=np.asarray(keys, dtype=str),
                seen=np.asarray([self._seen.get(p, 0) for p in states], dtype=np.int64),
                cap=np.asarray(self.cap),
            )
        os.replace(tmp, path)

    @classmethod
    def load(cls, path, seed: int = 0) -> "Archive":
        path = Path(path)
        if not path.is_file():
            raise ValueError(f"no archive at {path}")
        try:
            with np.load(path, allow_pickle=False) as z:
                a = cls(cap=int(z["cap"]), seed=seed)
                keys = [str(k) for k in z["states"]]
                states = [parse_key(k) for k in keys]
                snaps, pts, idx, seen = z["snapshots"], z["points"], z["state_index"], z["seen"]
        except (OSError, KeyError, ValueError) as e:
            raise ValueError(f"{path} is not a knot archive ({e})") from None
        for p in states:
            a._snaps[p] = []
            a._points[p] = []
        for s, q, k in zip(snaps, pts, idx):
            p = states[int(k)]
            a._snaps[p].append(np.array(s))
            a._points[p].append(np.array(q))
        for p, s in zip(states, seen):
            a._seen[p] = int(s)
        return a


# ---------------------------------------------------------------------------------------------
# batched episodes on the pool
# ---------------------------------------------------------------------------------------------


@dataclass
class Start:
    """Where an episode starts: a snapshot, its 22 points and its P-data (computed if omitted)."""

    snapshot: np.ndarray
    points: np.ndarray
    pdata: object = None
    params: np.ndarray | None = None

    def __post_init__(self):
        if self.pdata is None or self.params is None:
            p, params = crossings(self.points)
            if self.pdata is None:
                self.pdata = p
            self.params = params


@dataclass
class Episode:
    """One skill episode. Per step j: obs[j] (before the curve), actions[j], curves[j], rewards[j],
    and the state after it: pdatas[j], params[j] (passage positions), points[j], snapshots[j], ok[j]."""

    src: object
    move: object
    target: object
    start: Start
    obs: list = field(default_factory=list)
    actions: list = field(default_factory=list)
    curves: list = field(default_factory=list)
    rewards: list = field(default_factory=list)
    pdatas: list = field(default_factory=list)
    params: list = field(default_factory=list)
    points: list = field(default_factory=list)
    snapshots: list = field(default_factory=list)
    ok: list = field(default_factory=list)
    outcome: str = "running"  # 'goal', 'other', 'timeout' or 'invalid' (an unstable curve: discard)
    steps: int = 0  # simulator steps spent

    @property
    def success(self) -> bool:
        return self.outcome == "goal"

    @property
    def achieved(self):
        return self.pdatas[-1] if self.pdatas else self.src

    @property
    def done(self) -> bool:
        return self.outcome != "running"


Policy = Callable[[np.ndarray, list, list], np.ndarray]


def random_policy(rngs) -> Policy:
    """The random executor as a policy: uniform actions (= uniform random curves); episode i draws
    from its own generator rngs[i], so results do not depend on how episodes are batched."""
    rngs = list(rngs)

    def policy(obs, srcs, moves, idx=None):
        idx = range(len(obs)) if idx is None else idx
        return np.stack([rngs[i].uniform(-1.0, 1.0, ACT_DIM) for i in idx]).astype(np.float32)

    policy.uses_index = True
    return policy


def run_episodes(
    pool,
    starts: Sequence[Start],
    moves: Sequence,
    policy: Policy,
    M: int = 7,
    rng: np.random.Generator | None = None,
    rewards: Rewards = Rewards(),
) -> list[Episode]:
    """Run len(starts) episodes in lockstep on `pool` (rope_sim.Pool or anything with
    .run([(snapshot, curve)]) -> [CurveResult]): at each step the policy gets the observations of all
    running episodes as one batch, `policy(obs (B, OBS_DIM), srcs, moves) -> actions (B, 4)`, and the
    pool executes the B curves. policy=None uses uniform random actions from `rng`.
    An episode ends on any topology change or after M curves; an unstable curve ends it as 'invalid'.
    Returns the episodes in order, each with every intermediate state (for trees, HER, archives)."""
    if len(starts) != len(moves):
        raise ValueError(f"{len(starts)} starts but {len(moves)} moves")
    if M < 1:
        raise ValueError(f"M={M} must be >= 1")
    if policy is None:
        rng = rng if rng is not None else np.random.default_rng()
        policy = random_policy([rng] * len(starts))
    eps = []
    for s, m in zip(starts, moves):
        if not isinstance(s, Start):
            s = Start(*s)
        eps.append(Episode(src=s.pdata, move=m, target=target_of(s.pdata, m), start=s))
    cur = [(e.start.snapshot, e.start.points, e.start.params) for e in eps]
    active = list(range(len(eps)))
    for t in range(1, M + 1):
        if not active:
            break
        obs = np.stack([make_obs(cur[i][1], eps[i].move, cur[i][2]) for i in active])
        srcs = [eps[i].src for i in active]
        mvs = [eps[i].move for i in active]
        if getattr(policy, "uses_index", False):
            acts = policy(obs, srcs, mvs, idx=active)
        else:
            acts = policy(obs, srcs, mvs)
        acts = np.clip(np.asarray(acts, dtype=np.float32).reshape(len(active), ACT_DIM), -1.0, 1.0)
        curves = [action_to_curve(a) for a in acts]
        results = pool.run([(cur[i][0], c) for i, c in zip(active, curves)])
        still = []
        for k, i in enumerate(active):
            e, r = eps[i], results[k]
            e.steps += int(r.steps)
            if not r.stable:
                e.outcome = "invalid"
                continue
            p, params = crossings(r.points)
            rew, term, trunc, outcome = step_outcome(e.src, e.target, p, t, M, rewards)
            e.obs.append(obs[k])
            e.actions.append(acts[k])
            e.curves.append(curves[k])
            e.rewards.append(float(rew))
            e.pdatas.append(p)
            e.params.append(params)
            e.points.append(np.asarray(r.points))
            e.snapshots.append(np.asarray(r.snapshot))
            e.ok.append(bool(r.ok))
            if term or trunc:
                e.outcome = outcome
            else:
                cur[i] = (r.snapshot, r.points, params)
                still.append(i)
        active = still
    return eps


def episode_transitions(e: Episode, move=None, rewards: Rewards = Rewards()):
    """The episode as transitions (obs, act, rew, next_obs, terminal) for goal `move` (default: its
    own). For another move (HER), rho is recomputed from each step's own passage positions and the
    last reward is the goal reward. The time-out transition is non-terminal (bootstrapped); the last
    transition of a topology change is terminal (its next_obs is never used by the learner)."""
    if e.outcome == "invalid" or not e.actions:
        return None
    relabel = move is not None and move != e.move
    move = e.move if move is None else move
    n = len(e.actions)
    params_before = [e.start.params] + e.params[:-1]
    points_before = [e.start.points] + e.points[:-1]
    if relabel:
        obs = np.stack([make_obs(points_before[j], move, params_before[j]) for j in range(n)])
    else:
        obs = np.stack(e.obs)
    rew = np.array(e.rewards, dtype=np.float32)
    term = np.zeros(n, dtype=np.float32)
    if e.outcome in ("goal", "other"):
        term[-1] = 1.0
    if relabel:
        rew[-1] = rewards.goal
    nxt = np.empty_like(obs)
    nxt[:-1] = obs[1:]
    # last next_obs: the final points; for a time-out (still the source topology) with their own
    # passages, for a terminal step with the pre-step rho (unused: no bootstrap from terminal states)
    last_params = e.params[-1] if e.outcome == "timeout" else params_before[-1]
    nxt[-1] = make_obs(e.points[-1], move, last_params)
    act = np.stack(e.actions).astype(np.float32)
    return obs, act, rew, nxt, term


def her_copies(e: Episode, rewards: Rewards = Rewards()) -> list:
    """Hindsight: [(move, transitions)] for every other move from e.src that yields the state the
    episode ended in, if that state is a legal successor. Time-outs and invalid episodes give none."""
    if e.outcome not in ("goal", "other"):
        return []
    out = []
    for m in her_moves(e.src, e.move, e.achieved):
        tr = episode_transitions(e, m, rewards)
        if tr is not None:
            out.append((m, tr))
    return out


# ---------------------------------------------------------------------------------------------
# symmetry augmentation
# ---------------------------------------------------------------------------------------------
# The rope and the table have two exact symmetries (the model is rooted at the middle link so that
# it is its own mirror image under reversal; see reference/symmetric_rope.md):
#   mirror:  y -> -y            P-data: topology.mirror (signs flip)   action: a2 -> -a2 (dy -> -dy)
#   reverse: link i -> 20 - i   P-data: topology.reverse               action: a0 -> -a0 (link -> 20-link)
# An episode seen through either map (or both) is another valid episode of the same MDP; its goal
# is every move from the mapped source that yields the mapped target.

SYMMETRIES = ("mirror", "reverse", "mirror+reverse")


def _sym_points(points, sym):
    q = np.asarray(points, dtype=np.float64).reshape(N_POINTS, 3).copy()
    if "mirror" in sym:
        q[:, 1] = -q[:, 1]
    if "reverse" in sym:
        q = q[::-1].copy()
    return q


def _sym_params(params, sym):
    params = np.asarray(params, dtype=np.float64)
    return (float(N_LINKS) - params[::-1]) if "reverse" in sym else params.copy()


def _sym_pdata(p, sym):
    if "mirror" in sym:
        p = topology.mirror(p)
    if "reverse" in sym:
        p = topology.reverse(p)
    return p


def _sym_action(a, sym):
    a = np.array(a, dtype=np.float32)
    if "mirror" in sym:
        a[2] = -a[2]
    if "reverse" in sym:
        a[0] = -a[0]
    return a


def transform_episode(e: Episode, sym: str) -> "Episode | None":
    """The episode under a symmetry ('mirror', 'reverse' or 'mirror+reverse'): points, passage
    positions, actions and states mapped; the goal is the first move from the mapped source that
    yields the mapped target (None if there is none, or for invalid episodes). Snapshots are not
    mapped (the copy is for learning, not for restarting the simulator)."""
    if sym not in SYMMETRIES:
        raise ValueError(f"unknown symmetry {sym!r}")
    if e.outcome == "invalid" or not e.actions:
        return None
    src = _sym_pdata(e.src, sym)
    target = _sym_pdata(e.target, sym)
    moves = successor_moves(src).get(target, [])
    if not moves:
        return None
    move = moves[0]
    st = e.start
    start = Start(st.snapshot, _sym_points(st.points, sym), src, _sym_params(st.params, sym))
    f = Episode(src=src, move=move, target=target, start=start)
    f.points = [_sym_points(p, sym) for p in e.points]
    f.params = [_sym_params(p, sym) for p in e.params]
    f.pdatas = [_sym_pdata(p, sym) for p in e.pdatas]
    f.actions = [_sym_action(a, sym) for a in e.actions]
    f.curves = [action_to_curve(a) for a in f.actions]
    f.rewards = list(e.rewards)
    f.snapshots = list(e.snapshots)
    f.ok = list(e.ok)
    f.outcome, f.steps = e.outcome, e.steps
    pts_before = [start.points] + f.points[:-1]
    par_before = [start.params] + f.params[:-1]
    f.obs = [make_obs(pts_before[j], move, par_before[j]) for j in range(len(f.actions))]
    return f


# ---------------------------------------------------------------------------------------------
# goal selection, level starts, fixed evaluation set
# ---------------------------------------------------------------------------------------------


def goal_space(archive: Archive, partition: str, level: int) -> list:
    """[(src, move)]: the level's transitions whose source has stored configurations."""
    lo, hi = level_sources(partition, level)
    return [(p, m) for p in archive.states(lo, hi) for m in moves_of(p)]


def sample_goals(archive: Archive, partition: str, level: int, n: int, rng: np.random.Generator):
    """n (Start, move) pairs: goal uniform over goal_space, start uniform over the source's configs."""
    space = goal_space(archive, partition, level)
    if not space:
        lo, hi = level_sources(partition, level)
        raise ValueError(f"the archive has no state with {lo}..{hi} crossings to start level {level} from")
    out = []
    for _ in range(n):
        src, m = space[int(rng.integers(0, len(space)))]
        snap, pts = archive.sample(src, rng)
        out.append((Start(snap, pts, src), m))
    return out


EVAL_SEED = 20240601


def eval_goals(archive_start: Archive, partition: str, level: int, n: int):
    """The fixed evaluation set of a level: n (Start, move) pairs drawn with a fixed seed from the
    archive the level started with. Training's periodic evaluation and `skill_eval` share it."""
    rng = np.random.default_rng([EVAL_SEED, level])
    return sample_goals(archive_start, partition, level, n, rng)


def level0_archive(pool, n_variants: int = 48, seed: int = 0, cap: int = 200) -> Archive:
    """Level 0's start: the straight rope plus random-curve variants of it that stayed unknotted
    (and every knotted result, for later levels)."""
    sim = rope_sim.RopeSim()
    snap = sim.reset()
    pts = sim.points()
    arch = Archive(cap=cap, seed=seed)
    p0, _ = crossings(pts)
    arch.add(p0, snap, pts)
    rng = np.random.default_rng([seed, 7])
    curves = [rope_sim.random_curve(rng) for _ in range(n_variants)]
    for r in pool.run([(snap, c) for c in curves]):
        if r.ok:
            p, _ = crossings(r.points)
            arch.add(p, r.snapshot, r.points)
    return arch


# ---------------------------------------------------------------------------------------------
# the gymnasium environment (one rope, in-process)
# ---------------------------------------------------------------------------------------------

import gymnasium as gym  # noqa: E402


class RopeEnv(gym.Env):
    """The skill MDP as a gymnasium.Env: obs = eta(q) ++ rho(A) (OBS_DIM floats), action in [-1, 1]^4.

    reset(options={'start': Start, 'move': move}) sets the goal explicitly; otherwise the goal is
    drawn uniformly from the level's transitions with a stored source and the start uniformly from
    the source's configurations in `archive` (default: the straight rope only).
    Reward +1 goal / 0 stay / -1 other change (configurable); terminated on any topology change,
    truncated (not terminated) after M curves; info has 'pdata', 'outcome', 'is_success', 'curve'.
    An unstable simulation step ends the episode with truncated=True and info['invalid'] = True."""

    metadata = {"render_modes": []}

    def __init__(self, archive: Archive | None = None, partition: str = "C", level: int = 0, M: int = 7,
                 rewards: Rewards = Rewards(), sim: "rope_sim.RopeSim | None" = None):
        super().__init__()
        self.sim = sim or rope_sim.RopeSim()
        if archive is None:
            archive = Archive(cap=1)
            snap = self.sim.reset()
            pts = self.sim.points()
            archive.add(crossings(pts)[0], snap, pts)
        self.archive, self.partition, self.level, self.M, self.rewards = archive, partition, int(level), int(M), rewards
        level_sources(partition, level)
        self.observation_space = gym.spaces.Box(-50.0, 50.0, (OBS_DIM,), np.float32)  # scaled points: |xy| < 2, z < 25
        self.action_space = gym.spaces.Box(-1.0, 1.0, (ACT_DIM,), np.float32)
        self._snap = self._points = self._params = None
        self.src = self.move = self.target = None
        self.t = 0

    def _obs(self):
        return make_obs(self._points, self.move, self._params)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        options = options or {}
        if "start" in options:
            start, move = options["start"], options["move"]
            if not isinstance(start, Start):
                start = Start(*start)
        else:
            start, move = sample_goals(self.archive, self.partition, self.level, 1, self.np_random)[0]
        self.src, self.move, self.target = start.pdata, move, target_of(start.pdata, move)
        self._snap, self._points, self._params = start.snapshot, start.points, start.params
        self.t = 0
        return self._obs(), {"pdata": self.src, "target": self.target, "move": move}

    def step(self, action):
        if self.move is None:
            raise RuntimeError("call reset() before step()")
        curve = action_to_curve(action)
        r = rope_sim.run_curve(self.sim, self._snap, curve)
        self.t += 1
        if not r.stable:
            return self._obs(), 0.0, False, True, {"invalid": True, "curve": curve, "outcome": "invalid",
                                                  "is_success": False, "pdata": self.src}
        p, params = crossings(r.points)
        rew, term, trunc, outcome = step_outcome(self.src, self.target, p, self.t, self.M, self.rewards)
        pre_params = self._params
        self._snap, self._points = r.snapshot, r.points
        # after a topology change the move's segment indices no longer apply: keep the pre-step rho
        self._params = params if p == self.src else pre_params
        info = {"pdata": p, "outcome": outcome, "is_success": outcome == "goal", "curve": curve,
                "snapshot": r.snapshot, "invalid": False}
        return self._obs(), float(rew), term, trunc, info


# ---------------------------------------------------------------------------------------------
# training
# ---------------------------------------------------------------------------------------------


@dataclass
class TrainConfig:
    """Settings of a skills training run (everything but SAC's own hyper-parameters)."""

    M: int = 7
    """Curves per episode at most."""
    reward_goal: float = 1.0
    """Reward for reaching the move's target state."""
    reward_stay: float = 0.0
    """Reward for a curve that leaves the topology unchanged."""
    reward_other: float = -1.0
    """Reward for any other topology change."""
    n_envs: int = 8
    """Episodes run in lockstep per round (the pool executes their curves in parallel)."""
    her: bool = True
    """Hindsight relabelling to every move that yields the achieved legal successor."""
    augment: bool = True
    """Also store every episode (and its hindsight copies) under the rope's mirror and reversal
    symmetries (4x the data per curve)."""
    random_steps: int = 1000
    """Uniform random actions for the first this many real steps (curves) of a run."""
    random_frac: float = 0.2
    """After that, this share of the episodes still runs uniform random actions (exploration that
    keeps feeding the buffer successes and hindsight copies; off-policy SAC learns from them)."""
    buffer_capacity: int = 300_000
    """Replay capacity per agent (transitions, hindsight copies included)."""
    archive_cap: int = 200
    """Configurations kept per state in the archive."""
    archive_max_crossings: int = 6
    """States with more crossings than this are not archived."""
    level0_variants: int = 48
    """Random curves from the straight rope whose results seed level 0's archive."""
    eval_every: int = 2000
    """Evaluate on the fixed goal set every this many steps (0: only at the end)."""
    eval_episodes: int = 64
    """Size of the fixed evaluation set used during training."""
    checkpoint_every: int = 2000
    """Write checkpoint.pt (and archive.npz, last/) every this many steps."""
    checkpoint_seconds: float = 300.0
    """... and at least this often in wall time."""
    save_buffers: bool = True
    """Put the replay buffers into checkpoint.pt (a resumed run then continues exactly)."""
    log_seconds: float = 10.0
    """A 'train' line in metrics.jsonl at most this often."""
    rolling: int = 200
    """Window (episodes) of the rolling success rate per agent."""
    torch_threads: int = 1
    """torch.set_num_threads for the learner (1 suits a shared 2-core box)."""
    warm_start: bool = False
    """C / AC, level k > 0: a new agent starts from the actor and critics (not alpha, which starts
    at init_alpha; fresh optimisers) of the previous levels' best agent serving the fewest-crossings
    fallback of its key (G{k-1}, then G{k-2}, ...), instead of from scratch. Measured no better
    than from scratch for C level 1, with alpha copied (0/64 eval goals at 3k, 6k and 9k steps) and
    with it restarted (0, 1 and 0 of 64; alpha fell to 0.008 by itself), against 1/64 and 3/64 at
    3k and 6k from scratch (RESULTS.md §1). Not used for the shipped policies."""

    @property
    def rewards(self) -> Rewards:
        return Rewards(self.reward_goal, self.reward_stay, self.reward_other)


def default_sac_config(**overrides):
    """SAC settings for skills on a small CPU: 2x256 networks, lr 1e-3, batch 256, UTD 2 (gradient
    steps per real curve), gamma 0.95 (episodes are at most 7 curves), alpha starting at 0.1 (so the
    entropy bonus does not swamp +-1 rewards early on), entropy target -2. These are the settings of
    the measured level-0 run (64k curves in 58 min: eval success 0.37 against random curves' 0.037)."""
    import sac as sac_mod

    base = dict(hidden=(256, 256), actor_lr=1e-3, critic_lr=1e-3, alpha_lr=1e-3, gamma=0.95, tau=0.005,
                batch_size=256, learning_starts=500, utd=2.0, init_alpha=0.1, target_entropy=-2.0)
    base.update(overrides)
    return sac_mod.SACConfig(**base).validate()


def _agent_seed(seed: int, key: str) -> int:
    import zlib

    return (int(seed) * 1_000_003 + zlib.crc32(key.encode())) % (2**31)


def _atomic_torch_save(obj, path: Path) -> None:
    import torch

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + f".tmp{os.getpid()}")
    with open(tmp, "wb") as f:
        torch.save(obj, f)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)


def _atomic_write_text(path: Path, text: str) -> None:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + f".tmp{os.getpid()}")
    tmp.write_text(text)
    os.replace(tmp, path)


def level_dir(out, level: int) -> Path:
    return Path(out) / f"level{int(level)}"


class _Trainer:
    """The training state of one (partition, level) run; `train()` drives it."""

    def __init__(self, partition, level, out, seed, workers, cfg: TrainConfig, sac_cfg, archive_path, progress):
        self.partition, self.level, self.seed, self.workers = partition, int(level), int(seed), int(workers)
        self.cfg, self.sac_cfg = cfg, sac_cfg
        self.dir = level_dir(out, level)
        self.archive_path = archive_path
        self.progress = progress
        self.agents: dict = {}
        self.buffers: dict = {}
        self.rolling: dict = {}
        self.best: dict = {}
        self.step = 0
        self.episodes = 0
        self.invalid = 0
        self.eval_curves = 0
        self.elapsed = 0.0  # wall seconds of earlier sessions (resume)
        self.last_eval: dict = {}
        self.warm_started: dict = {}  # key -> the agent file it started from
        self.rng = np.random.default_rng([seed, level, 11])

    # -- agents ----------------------------------------------------------------------------------
    def agent(self, key):
        import sac as sac_mod

        if key not in self.agents:
            self.agents[key] = sac_mod.SAC(OBS_DIM, ACT_DIM, self.sac_cfg, seed=_agent_seed(self.seed, key))
            if self.cfg.warm_start:
                self._warm_start(key, self.agents[key])
            self.buffers[key] = sac_mod.ReplayBuffer(OBS_DIM, ACT_DIM, self.cfg.buffer_capacity,
                                                     seed=_agent_seed(self.seed + 1, key))
            self.rolling.setdefault(key, deque(maxlen=self.cfg.rolling))
        return self.agents[key]

    def _warm_start(self, key: str, agent) -> None:
        import sac as sac_mod

        if self.partition not in ("C", "AC") or self.level == 0:
            return
        mtype = key.partition("_")[2]  # AC keys are G{n}_{move type}
        for c in range(self.level - 1, -1, -1):
            f = level_dir(self.dir.parent, c) / "best" / f"{_key(self.partition, c, mtype)}.pt"
            if f.is_file():
                src = sac_mod.SAC.load(f)
                for name in ("actor", "critic", "critic_target"):
                    getattr(agent, name).load_state_dict(getattr(src, name).state_dict())
                self.warm_started[key] = str(f)
                return

    def policy(self, deterministic: bool) -> Policy:
        def pol(obs, srcs, moves):
            keys = [agent_key(self.partition, s, m) for s, m in zip(srcs, moves)]
            out = np.empty((len(obs), ACT_DIM), np.float32)
            for k in set(keys):
                rows = [i for i, kk in enumerate(keys) if kk == k]
                out[rows] = self.agent(k).act(obs[rows], deterministic=deterministic).reshape(len(rows), ACT_DIM)
            return out

        return pol

    # -- checkpoints -----------------------------------------------------------------------------
    def save_agents(self, which: str, keys=None) -> None:
        for k in keys if keys is not None else list(self.agents):
            d = self.dir / which
            d.mkdir(parents=True, exist_ok=True)
            self.agents[k].save(d / f"{k}.pt")

    def save_checkpoint(self, wall: float) -> None:
        self.archive.save(self.dir / "archive.npz")
        self.save_agents("last")
        ck = {
            "format": "knot-skills-train-v1",
            "partition": self.partition, "level": self.level, "seed": self.seed,
            "step": self.step, "episodes": self.episodes, "invalid": self.invalid,
            "eval_curves": self.eval_curves, "elapsed": float(wall),
            "rng": json.dumps(self.rng.bit_generator.state),
            "best": dict(self.best), "last_eval": json.dumps(self.last_eval),
            "rolling": {k: [bool(x) for x in v] for k, v in self.rolling.items()},
            "agents": {k: a.state_dict() for k, a in self.agents.items()},
            "buffers": {k: b.state_dict() for k, b in self.buffers.items()} if self.cfg.save_buffers else {},
        }
        _atomic_torch_save(ck, self.dir / "checkpoint.pt")

    def load_checkpoint(self) -> None:
        import sac as sac_mod
        import torch

        path = self.dir / "checkpoint.pt"
        try:
            ck = torch.load(path, map_location="cpu", weights_only=True)
        except Exception as e:
            raise ValueError(f"{path}: not a readable checkpoint ({str(e).splitlines()[0][:200] if str(e) else type(e).__name__})") from None
        if not isinstance(ck, dict) or ck.get("format") != "knot-skills-train-v1":
            raise ValueError(f"{path}: not a knot skills checkpoint")
        if ck["partition"] != self.partition or int(ck["level"]) != self.level:
            raise ValueError(f"{path} is a partition {ck['partition']} level {ck['level']} run, "
                             f"not partition {self.partition} level {self.level}")
        self.step, self.episodes, self.invalid = int(ck["step"]), int(ck["episodes"]), int(ck["invalid"])
        self.eval_curves, self.elapsed = int(ck["eval_curves"]), float(ck["elapsed"])
        self.rng.bit_generator.state = json.loads(ck["rng"])
        self.best = {k: float(v) for k, v in ck["best"].items()}
        self.last_eval = json.loads(ck["last_eval"])
        for k, sd in ck["agents"].items():
            self.agent(k).load_state_dict(sd)
            self.rolling[k] = deque(ck["rolling"].get(k, []), maxlen=self.cfg.rolling)
        for k, sd in ck["buffers"].items():
            self.agent(k)
            self.buffers[k].load_state_dict(sd)
        del sac_mod


def _jsonl(path: Path, obj: dict) -> None:
    with open(path, "a") as f:
        f.write(json.dumps(obj, default=float) + "\n")


FAILURE_KINDS = ("no change", "fewer crossings", "same move type, other parameters", "another move type",
                 "not one move", "invalid")


def failure_kind(e: Episode) -> str:
    """What a failed episode did instead of its move: nothing ('no change', a time-out); lost
    crossings the move should have kept ('fewer crossings': no move here removes one); one legal
    move, of the goal's type or of another; a change no single move makes ('not one move'); or an
    unstable curve ('invalid')."""
    if e.outcome == "invalid":
        return "invalid"
    src, got = e.src, e.achieved
    if got == src:
        return "no change"
    if got.n < src.n:
        return "fewer crossings"
    moves = successor_moves(src).get(got)
    if not moves:
        return "not one move"
    if any(move_type(m) == move_type(e.move) for m in moves):
        return "same move type, other parameters"
    return "another move type"


def _evaluate(pool, goals, policy, M, rewards, partition, batch: int = 64):
    """Run the (Start, move) goals with `policy` (None: random, seeded per goal); success stats."""
    eps = []
    if policy is None:
        policy = random_policy([np.random.default_rng([EVAL_SEED, 1, i]) for i in range(len(goals))])
    for b in range(0, len(goals), batch):
        chunk = goals[b : b + batch]
        if getattr(policy, "uses_index", False):
            base = policy

            def pol(obs, srcs, moves, idx=None, _b=b, _base=base):
                return _base(obs, srcs, moves, idx=[_b + i for i in idx])

            pol.uses_index = True
        else:
            pol = policy
        eps += run_episodes(pool, [g[0] for g in chunk], [g[1] for g in chunk], pol, M, rewards=rewards)
    per_agent: dict = {}
    per_type: dict = {}
    outcomes: dict = {}
    failures: dict = {}  # move type -> failure kind -> episodes
    for e in eps:
        k = agent_key(partition, e.src, e.move)
        per_agent.setdefault(k, []).append(e.success)
        per_type.setdefault(move_type(e.move), []).append(e.success)
        outcomes[e.outcome] = outcomes.get(e.outcome, 0) + 1
        if not e.success:
            kinds, kind = failures.setdefault(move_type(e.move), {}), failure_kind(e)
            kinds[kind] = kinds.get(kind, 0) + 1
    n = len(eps)
    succ = sum(e.success for e in eps)
    return {
        "success_rate": succ / n if n else 0.0,
        "successes": int(succ),
        "episodes": n,
        "per_agent": {k: float(np.mean(v)) for k, v in sorted(per_agent.items())},
        "per_move_type": {k: float(np.mean(v)) for k, v in sorted(per_type.items())},
        "outcomes": outcomes,
        "failures": {t: {k: v[k] for k in FAILURE_KINDS if k in v} for t, v in sorted(failures.items())},
        "curves": int(sum(len(e.actions) + (e.outcome == "invalid") for e in eps)),
    }


def train(
    partition: str = "C",
    level: int = 0,
    steps: int = 20000,
    workers: int = 1,
    seed: int = 0,
    out: str | os.PathLike = "runs/skills-C",
    resume: bool = False,
    archive: str | os.PathLike | None = None,
    cfg: TrainConfig | None = None,
    sac_cfg=None,
    progress: bool = True,
    max_seconds: float | None = None,
    pool=None,
) -> dict:
    """Train the agents of `partition` on `level` for `steps` real curves (hindsight copies and
    evaluation curves not counted) and write DIR/level{K}/ (see the module docstring).

    archive: the .npz to start from; default: level 0 builds its own (straight rope + random-curve
    variants), level k > 0 reads DIR/level{k-1}/archive.npz. resume: continue DIR/level{K}/checkpoint.pt
    up to `steps` in total. max_seconds: stop (saving everything) after this much wall time.
    pool: a rope worker pool to use (e.g. `sweeps.cluster.RayPool`); the caller keeps and closes it.
    Ctrl-C / SIGTERM save a checkpoint and return with 'interrupted': True.
    Returns {'out', 'steps', 'success_rate' (last evaluation), 'best_success_rate', 'curves_per_s',
    'updates_per_s', 'episodes', 'archive', 'interrupted', ...}."""
    import torch

    cfg = cfg or TrainConfig()
    sac_cfg = sac_cfg or default_sac_config()
    level_sources(partition, level)
    if not 0.0 <= cfg.random_frac <= 1.0:
        raise ValueError(f"random_frac={cfg.random_frac} must be in [0, 1]")
    if cfg.M < 1 or cfg.n_envs < 1 or cfg.eval_episodes < 1:
        raise ValueError("M, n_envs and eval_episodes must be >= 1")
    if steps < 1:
        raise ValueError(f"steps={steps} must be >= 1")
    if workers < 1:
        raise ValueError(f"workers={workers} must be >= 1")
    out = Path(out)
    tr = _Trainer(partition, level, out, seed, workers, cfg, sac_cfg, archive, progress)
    d = tr.dir
    ck_path = d / "checkpoint.pt"
    if ck_path.exists() and not resume:
        raise ValueError(f"{d} already holds a run: pass --resume to continue it or choose another --out")
    if cfg.torch_threads > 0:
        torch.set_num_threads(cfg.torch_threads)
    rewards = cfg.rewards
    d.mkdir(parents=True, exist_ok=True)
    metrics = d / "metrics.jsonl"

    # SIGTERM behaves like Ctrl-C: save and exit cleanly
    old_term = None
    try:
        old_term = signal.signal(signal.SIGTERM, lambda *a: (_ for _ in ()).throw(KeyboardInterrupt()))
    except ValueError:  # not the main thread
        pass

    own_pool = pool is None
    if own_pool:
        pool = rope_sim.Pool(workers)
    interrupted = False
    t0 = time.time()
    try:
        resumed = resume and ck_path.exists()
        if resumed:
            saved = json.loads((d / "config.json").read_text())
            tr.cfg = cfg = TrainConfig(**saved["train"])
            sac_saved = saved["sac"]
            sac_saved["hidden"] = tuple(sac_saved["hidden"])
            tr.sac_cfg = sac_cfg = type(sac_cfg)(**sac_saved)
            rewards = cfg.rewards
            tr.load_checkpoint()
            tr.archive_start = Archive.load(d / "archive_start.npz", seed=seed)
            tr.archive = Archive.load(d / "archive.npz", seed=seed + tr.step)
        else:
            if archive is not None:
                start = Archive.load(archive, seed=seed)
            elif level == 0:
                start = level0_archive(pool, cfg.level0_variants, seed=seed, cap=cfg.archive_cap)
            else:
                prev = level_dir(out, level - 1) / "archive.npz"
                if not prev.exists():
                    raise ValueError(f"level {level} starts from level {level - 1}'s archive: {prev} not found "
                                     f"(train level {level - 1} first, or pass --archive)")
                start = Archive.load(prev, seed=seed)
            start.save(d / "archive_start.npz")
            tr.archive_start = start
            tr.archive = Archive.load(d / "archive_start.npz", seed=seed)
            tr.archive.cap = cfg.archive_cap
            config = {"partition": partition, "level": level, "seed": seed, "workers": workers,
                      "train": dataclasses.asdict(cfg), "sac": dataclasses.asdict(sac_cfg),
                      "obs_dim": OBS_DIM, "act_dim": ACT_DIM, "rho_dim": RHO_DIM}
            _atomic_write_text(d / "config.json", json.dumps(config, indent=1, default=float))
            metrics.write_text("")
        eval_set = eval_goals(tr.archive_start, partition, level, cfg.eval_episodes)
        for src, m in goal_space(tr.archive_start, partition, level):
            tr.agent(agent_key(partition, src, m))
        _run_loop(tr, pool, steps, eval_set, rewards, metrics, t0, max_seconds)
    except KeyboardInterrupt:
        interrupted = True
    finally:
        try:
            signal.signal(signal.SIGTERM, old_term) if old_term is not None else None
        except ValueError:
            pass
    wall = tr.elapsed + (time.time() - t0)
    result = {}
    try:
        if hasattr(tr, "archive"):
            tr.save_checkpoint(wall)
            if not tr.best:  # no evaluation happened yet: last is the best we have
                tr.save_agents("best")
        result = _result(tr, out, wall, interrupted)
        _jsonl(metrics, {"kind": "end", **result})
    finally:
        if own_pool:  # a pool passed in is the caller's to close
            if interrupted:
                term = getattr(pool, "terminate", None) or getattr(getattr(pool, "_pool", None), "terminate", None)
                if term:
                    term()
            try:
                pool.close()
            except Exception:
                pass
    return result


def _result(tr: _Trainer, out, wall, interrupted) -> dict:
    total_updates = sum(a.n_updates for a in tr.agents.values())
    return {
        "out": str(out), "dir": str(tr.dir), "partition": tr.partition, "level": tr.level,
        "steps": tr.step, "episodes": tr.episodes, "invalid_episodes": tr.invalid,
        "success_rate": tr.last_eval.get("success_rate", 0.0),
        "best_success_rate": {k: v for k, v in tr.best.items()},
        "rolling_success": {k: (float(np.mean(v)) if v else 0.0) for k, v in tr.rolling.items()},
        "updates": total_updates,
        "curves_per_s": tr.step / wall if wall > 0 else 0.0,
        "updates_per_s": total_updates / wall if wall > 0 else 0.0,
        "seconds": wall,
        "archive": {"states": len(tr.archive.states()), "configurations": len(tr.archive)} if hasattr(tr, "archive") else {},
        "interrupted": interrupted,
        "warm_started": dict(tr.warm_started),
    }


def _run_loop(tr: _Trainer, pool, steps, eval_set, rewards, metrics, t0, max_seconds):
    cfg = tr.cfg
    part = tr.partition
    prog = task = None
    if tr.progress:
        from rich.console import Console
        from rich.progress import BarColumn, Progress, TextColumn, TimeRemainingColumn

        prog = Progress(TextColumn("[bold]train {task.fields[tag]}"), BarColumn(), TextColumn("{task.completed}/{task.total} steps"),
                        TextColumn("{task.fields[stats]}"), TimeRemainingColumn(), console=Console(stderr=True),
                        transient=False, refresh_per_second=2)
        prog.start()
        task = prog.add_task("train", total=steps, completed=tr.step, tag=f"{part} L{tr.level}", stats="")
    win_t, win_steps, win_upd = time.time(), tr.step, sum(a.n_updates for a in tr.agents.values())
    last_log = 0.0
    last_ck_t = time.time()
    next_eval = (tr.step // cfg.eval_every + 1) * cfg.eval_every if cfg.eval_every > 0 else None
    next_ck = (tr.step // cfg.checkpoint_every + 1) * cfg.checkpoint_every
    rates = (0.0, 0.0)
    try:
        while tr.step < steps:
            if max_seconds is not None and time.time() - t0 > max_seconds:
                break
            goals = sample_goals(tr.archive, part, tr.level, cfg.n_envs, tr.rng)
            if tr.step < cfg.random_steps:
                flags = np.ones(len(goals), bool)
            else:
                flags = tr.rng.random(len(goals)) < cfg.random_frac
            pol = _mixed_policy(tr, flags)
            eps = run_episodes(pool, [g[0] for g in goals], [g[1] for g in goals], pol, cfg.M, rewards=rewards)
            new: dict = {}
            for e, is_random in zip(eps, flags):
                tr.step += len(e.actions) + (1 if e.outcome == "invalid" else 0)
                tr.episodes += 1
                for j, ok in enumerate(e.ok):
                    if ok and e.pdatas[j].n <= cfg.archive_max_crossings:
                        tr.archive.add(e.pdatas[j], e.snapshots[j], e.points[j])
                if e.outcome == "invalid":
                    tr.invalid += 1
                    continue
                key = agent_key(part, e.src, e.move)
                new[key] = new.get(key, 0) + len(e.actions)
                tr.agent(key)
                if not is_random:
                    tr.rolling[key].append(e.success)
                _store(tr, e, rewards)
                if cfg.augment:
                    for sym in SYMMETRIES:
                        f = transform_episode(e, sym)
                        if f is not None:
                            _store(tr, f, rewards)
            for key, n in new.items():
                tr.agents[key].update(tr.buffers[key], env_steps=n)
            now = time.time()
            if now - win_t >= 5.0:
                upd = sum(a.n_updates for a in tr.agents.values())
                rates = ((tr.step - win_steps) / (now - win_t), (upd - win_upd) / (now - win_t))
                win_t, win_steps, win_upd = now, tr.step, upd
            roll = {k: float(np.mean(v)) for k, v in tr.rolling.items() if v}
            if prog is not None:
                rs = " ".join(f"{k}:{v:.2f}" for k, v in sorted(roll.items()))
                ev = f" eval {tr.last_eval['success_rate']:.2f}" if tr.last_eval else ""
                prog.update(task, completed=min(tr.step, steps),
                            stats=f"{rates[0]:.1f} curves/s {rates[1]:.0f} upd/s | roll {rs}{ev} | arch {len(tr.archive.states())} st")
            if now - last_log >= cfg.log_seconds:
                last_log = now
                _jsonl(metrics, {"kind": "train", "time": now, "seconds": tr.elapsed + now - t0, "step": tr.step,
                                 "episodes": tr.episodes, "curves_per_s": rates[0], "updates_per_s": rates[1],
                                 "rolling_success": roll, "alpha": {k: a.alpha for k, a in tr.agents.items()},
                                 "buffer": {k: len(b) for k, b in tr.buffers.items()},
                                 "archive_states": len(tr.archive.states()), "archive_configurations": len(tr.archive)})
            if next_eval is not None and tr.step >= next_eval:
                next_eval += cfg.eval_every
                _eval_and_keep_best(tr, pool, eval_set, rewards, metrics, t0)
            if tr.step >= next_ck or now - last_ck_t >= cfg.checkpoint_seconds:
                next_ck = (tr.step // cfg.checkpoint_every + 1) * cfg.checkpoint_every
                last_ck_t = now
                tr.save_checkpoint(tr.elapsed + now - t0)
        if not tr.last_eval or tr.last_eval.get("step") != tr.step:
            _eval_and_keep_best(tr, pool, eval_set, rewards, metrics, t0)
    finally:
        if prog is not None:
            prog.stop()


def _mixed_policy(tr: _Trainer, random_rows: np.ndarray) -> Policy:
    """The agents' stochastic policy, with uniform random actions for the flagged episodes."""
    agents = tr.policy(deterministic=False)

    def pol(obs, srcs, moves, idx=None):
        flags = random_rows[np.asarray(idx, dtype=int)]
        out = np.empty((len(obs), ACT_DIM), np.float32)
        if flags.any():
            out[flags] = tr.rng.uniform(-1.0, 1.0, (int(flags.sum()), ACT_DIM))
        if (~flags).any():
            keep = np.nonzero(~flags)[0]
            out[keep] = agents(obs[keep], [srcs[i] for i in keep], [moves[i] for i in keep])
        return out

    pol.uses_index = True
    return pol


def _store(tr: _Trainer, e: Episode, rewards: Rewards) -> None:
    """An episode's transitions into its agent's buffer, and its hindsight copies into theirs."""
    key = agent_key(tr.partition, e.src, e.move)
    tr.agent(key)
    tr.buffers[key].add(*episode_transitions(e, rewards=rewards))
    if tr.cfg.her:
        for m, trans in her_copies(e, rewards):
            k2 = agent_key(tr.partition, e.src, m)
            tr.agent(k2)
            tr.buffers[k2].add(*trans)


def _eval_and_keep_best(tr: _Trainer, pool, eval_set, rewards, metrics, t0):
    res = _evaluate(pool, eval_set, tr.policy(deterministic=True), tr.cfg.M, rewards, tr.partition)
    tr.eval_curves += res["curves"]
    res["step"] = tr.step
    tr.last_eval = res
    improved = [k for k, v in res["per_agent"].items() if k in tr.agents and (k not in tr.best or v > tr.best[k])]
    for k in improved:
        tr.best[k] = res["per_agent"][k]
    tr.save_agents("best", improved)
    _jsonl(metrics, {"kind": "eval", "time": time.time(), "seconds": tr.elapsed + time.time() - t0, **res,
                     "improved": improved})


# ---------------------------------------------------------------------------------------------
# trained skills: loading, acting, evaluation
# ---------------------------------------------------------------------------------------------


def _key(partition: str, n: int, mtype: str) -> str:
    parts = ([f"G{n}"] if partition in ("C", "AC") else []) + ([mtype] if partition in ("A", "AC") else [])
    return "_".join(parts) if parts else "G"


def _level_dirs(path: Path) -> list:
    """The level folders under a policies folder (or the folder itself if it is one), by level."""
    path = Path(path)
    if (path / "config.json").is_file():
        return [path]
    dirs = [p for p in path.glob("level*") if (p / "config.json").is_file() and p.name[5:].isdigit()]
    return sorted(dirs, key=lambda p: int(p.name[5:]))


class Skills:
    """The trained agents of one partition, for the planner's skills executor.

        skills = Skills.load("runs/skills-C")          # every level folder found, best/ agents
        agent = skills.agent_for(src_pdata, move)       # a sac.SAC (falls back to fewer crossings)
        actions = skills.act(obs_batch, srcs, moves, deterministic=False)   # (B, 4) in [-1, 1]
        eps = run_episodes(pool, starts, moves, skills.policy(), skills.M)

    Observations are `make_obs(points, move, passage_params)` (= observe ++ encode_move)."""

    def __init__(self, agents: dict, partition: str, M: int = 7, rewards: Rewards = Rewards(), source: str = ""):
        if partition not in PARTITIONS:
            raise ValueError(f"unknown partition {partition!r}")
        self.agents, self.partition, self.M, self.rewards, self.source = dict(agents), partition, int(M), rewards, source

    @classmethod
    def load(cls, path, which: str = "best") -> "Skills":
        """Load DIR (a `train` output folder with level*/ inside, or one level folder). Agents come
        from `which`/ ('best' or 'last'), falling back to the other; a later level overrides the
        same agent key of an earlier one."""
        import sac as sac_mod

        path = Path(path)
        dirs = _level_dirs(path)
        if not dirs:
            raise ValueError(f"{path}: no trained skills (expected level*/config.json from `knot train`)")
        agents, partition, M, rewards = {}, None, 7, Rewards()
        for d in dirs:
            conf = json.loads((d / "config.json").read_text())
            if partition is not None and conf["partition"] != partition:
                raise ValueError(f"{path}: levels of different partitions ({partition}, {conf['partition']})")
            partition = conf["partition"]
            tc = TrainConfig(**conf["train"])
            M, rewards = tc.M, tc.rewards
            other = "last" if which == "best" else "best"
            files = {f.stem: f for f in sorted((d / other).glob("*.pt"))}
            files.update({f.stem: f for f in sorted((d / which).glob("*.pt"))})
            for k, f in files.items():
                agents[k] = sac_mod.SAC.load(f)
        if not agents:
            raise ValueError(f"{path}: no agent files in best/ or last/")
        return cls(agents, partition, M, rewards, source=str(path))

    def keys(self) -> list:
        return sorted(self.agents)

    def reseed(self, seed: int) -> None:
        """Reseed every agent's sampling generator (SAC samples with its own torch.Generator, not
        torch's global one), so stochastic actions are reproducible from here on."""
        for i, k in enumerate(self.keys()):
            self.agents[k].gen.manual_seed(_agent_seed(int(seed), k) + i)

    def key_for(self, src, move) -> str:
        """The agent key serving (src, move): the partition's own key, else (C, AC) the same with
        fewer crossings, else (AC) the crossing-only key... as the reference's G{c}_{m} -> G{c} fallbacks."""
        t, n = move_type(move), src.n
        for c in range(n, -1, -1):
            k = _key(self.partition, c, t)
            if k in self.agents:
                return k
        raise KeyError(f"no trained agent for a {t} move from a {n}-crossing state (have {', '.join(self.keys())})")

    def agent_for(self, src, move):
        return self.agents[self.key_for(src, move)]

    def act(self, obs: np.ndarray, srcs: Sequence, moves: Sequence, deterministic: bool = False) -> np.ndarray:
        """Batched actions: obs (B, OBS_DIM) with each row's source P-data and move; rows are grouped
        by agent so each agent runs one forward pass."""
        obs = np.asarray(obs, np.float32).reshape(-1, OBS_DIM)
        keys = [self.key_for(s, m) for s, m in zip(srcs, moves)]
        out = np.empty((len(obs), ACT_DIM), np.float32)
        for k in set(keys):
            rows = [i for i, kk in enumerate(keys) if kk == k]
            out[rows] = self.agents[k].act(obs[rows], deterministic=deterministic).reshape(len(rows), ACT_DIM)
        return out

    def policy(self, deterministic: bool = False) -> Policy:
        """A `run_episodes` policy."""
        return lambda obs, srcs, moves: self.act(obs, srcs, moves, deterministic)

    def propose(self, points, src, move, deterministic: bool = False) -> Curve:
        """One curve for the rope at `points` (whose state is `src`) to perform `move`."""
        _, params = crossings(points)
        a = self.act(make_obs(points, move, params)[None], [src], [move], deterministic)[0]
        return action_to_curve(a)


def export_policies(src, dst, which: str = "best") -> dict:
    """Write the actors of a `train` output folder SRC as a small policies folder DST that
    `Skills.load` reads: DST/level{K}/config.json and DST/level{K}/best/{key}.pt (actor-only
    `sac` files, about a tenth of a full agent), and DST/MANIFEST.json: per level, its keys, the
    last 'end' record of metrics.jsonl (steps, wall time, success) and the file sizes."""
    import sac as sac_mod

    src, dst = Path(src), Path(dst)
    dirs = _level_dirs(src)
    if not dirs:
        raise ValueError(f"{src}: no trained skills (expected level*/config.json from `knot train`)")
    manifest = {"format": "knot-policies-v1", "source": str(src), "which": which, "levels": {}}
    for d in dirs:
        conf = json.loads((d / "config.json").read_text())
        files = {f.stem: f for f in sorted((d / which).glob("*.pt"))}
        if not files:
            raise ValueError(f"{d}: no agent files in {which}/")
        out = dst / d.name
        (out / "best").mkdir(parents=True, exist_ok=True)
        _atomic_write_text(out / "config.json", json.dumps(conf, indent=1))
        sizes = {}
        for k, f in files.items():
            sac_mod.SAC.load(f).save_policy(out / "best" / f"{k}.pt")
            sizes[k] = (out / "best" / f"{k}.pt").stat().st_size
        lines = (d / "metrics.jsonl").read_text().splitlines() if (d / "metrics.jsonl").exists() else []
        ends = [r for r in map(json.loads, lines) if r.get("kind") == "end"]
        manifest["levels"][d.name] = {"level": conf["level"], "partition": conf["partition"], "keys": sorted(files),
                                      "bytes": sizes, "end": ends[-1] if ends else None}
    _atomic_write_text(dst / "MANIFEST.json", json.dumps(manifest, indent=1, default=float))
    return manifest


def skill_eval(policies, level: int, episodes: int = 100, executor: str = "skills", workers: int = 1,
               deterministic: bool = True, which: str = "best") -> dict:
    """Success of the trained skills (or of random curves, same M) on the level's fixed goal set:
    `episodes` (start configuration, move) pairs drawn with a fixed seed from the archive the level
    started with (DIR/level{K}/archive_start.npz). executor 'both' runs the two on the same goals.
    Returns {'success_rate', 'successes', 'episodes', 'per_agent', 'per_move_type', 'outcomes', ...}."""
    if executor not in ("skills", "random", "both"):
        raise ValueError(f"executor must be skills, random or both, got {executor!r}")
    if episodes < 1:
        raise ValueError(f"episodes={episodes} must be >= 1")
    dirs = [d for d in _level_dirs(Path(policies)) if json.loads((d / "config.json").read_text())["level"] == level]
    if not dirs:
        raise ValueError(f"{policies}: no level {level} run (expected level{level}/config.json)")
    d = dirs[0]
    conf = json.loads((d / "config.json").read_text())
    partition = conf["partition"]
    tc = TrainConfig(**conf["train"])
    goals = eval_goals(Archive.load(d / "archive_start.npz"), partition, level, episodes)
    out = {"level": level, "partition": partition, "episodes": episodes, "M": tc.M, "policies": str(policies)}
    with rope_sim.Pool(workers) as pool:
        runs = {}
        if executor in ("skills", "both"):
            sk = Skills.load(policies, which=which)
            t = time.time()
            runs["skills"] = _evaluate(pool, goals, sk.policy(deterministic), tc.M, tc.rewards, partition)
            runs["skills"]["seconds"] = time.time() - t
        if executor in ("random", "both"):
            t = time.time()
            runs["random"] = _evaluate(pool, goals, None, tc.M, tc.rewards, partition)
            runs["random"]["seconds"] = time.time() - t
    if executor == "both":
        out.update(executor="both", skills=runs["skills"], random=runs["random"],
                   success_rate=runs["skills"]["success_rate"], random_success_rate=runs["random"]["success_rate"],
                   ratio=(runs["skills"]["success_rate"] / runs["random"]["success_rate"]
                          if runs["random"]["success_rate"] > 0 else float("inf")))
    else:
        out.update(executor=executor, **runs[executor])
    return out


def archive_summary(path) -> dict:
    """What an archive (an .npz, or a run folder holding archive.npz) contains."""
    path = Path(path)
    if path.is_dir():
        cands = [path / "archive.npz"] + [d / "archive.npz" for d in _level_dirs(path)[::-1]]
        found = [c for c in cands if c.is_file()]
        if not found:
            raise ValueError(f"{path}: no archive.npz here or in its level folders")
        path = found[0]
    s = Archive.load(path).summary()
    s["path"] = str(path)
    return s
