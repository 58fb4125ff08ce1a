"""The rope MDP of the skills: what a skill sees, what it does, what it is rewarded for.

A *skill* is a policy pi(eta(q), rho(A)) -> curve that performs one Reidemeister-type move A
(R1 / R2 / Cross, with its parameters) on the rope, in an episode of up to M curves.

  * `observe(points)` -> eta: the 22 rope points, centred so the middle link's xy is at the origin.
  * `encode_move(move, params)` -> rho(A): fixed length `RHO_DIM` (one-hot type | over mask |
    under mask | sign, left, over_before_under, under_left), the masks computed from the *current*
    passage positions, 0 for parameters a move does not have.
  * `action_to_curve(a)`: the action space, 4 numbers in [-1, 1] -> `rope_sim.Curve`; or, for
    "two-hand", 5 numbers: the curve and the link a second hand holds (`two_hand_action_to_curve`);
    `to_curve` / `to_action` decode and encode in any of ACTION_SPACES.
  * `aimed_curve(points, *move_segments(start, move), a)`: 4 numbers read in the frame of the
    requested move's segments (the `aimed` executor's curves and the landscape probes').
  * `step_outcome(...)`: the reward and termination rule (goal / stay / other change; a time-out
    at M curves is truncation, not termination). The reward values live in `train.TrainConfig`.
  * `agent_key(partition, src, move)`: the partition mapping (G, A, C, AC) of a transition to an agent.
  * `run_episodes(pool, starts, moves, policy, M, rewards=...)`: a batch of episodes in lockstep on
    a `rope_sim.Pool`; `advance` is the one step function (`rope_env.RopeEnv` uses it too).
  * `her_copies(...)`: hindsight relabelling to every move that yields the achieved legal successor.
  * `transform_episode(e, sym)`: an episode under the rope's mirror / reversal symmetries.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import lru_cache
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
OBS_DIM = OBS_POINTS_DIM + RHO_DIM  # 115: eta ++ rho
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


def unscale_eta(scaled: np.ndarray) -> np.ndarray:
    """The inverse of `scale_eta`: the network's units -> eta (22 x 3, metres, centred)."""
    q = np.asarray(scaled, dtype=np.float64).reshape(N_POINTS, 3).copy()
    q[:, :2] *= XY_SCALE
    q[:, 2] = q[:, 2] * Z_SCALE + Z_REST
    return q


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
    p, params = topology.crossings_from_points(points)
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
    """The state `move` leads to from `src` (ValueError if it is not a legal move there)."""
    for m, d in _successors(src):
        if m == move:
            return d
    raise ValueError(f"{move} is not a legal move from {src.compact() or 'the unknot'}")


# ---------------------------------------------------------------------------------------------
# rewards and termination
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Rewards:
    """Reward values of the skill MDP; their defaults are `train.TrainConfig`'s reward_* fields."""

    goal: float  # reached the move's target state
    stay: float  # topology unchanged
    other: float  # any other topology change
    lost: float | None = None  # a change to fewer crossings (no move removes one); None: `other`


def step_outcome(src, target, achieved, t: int, M: int, rewards: Rewards):
    """The rule of one step. `t` = curves executed so far in the episode (1..M).
    Returns (reward, terminated, truncated, outcome) with outcome 'goal', 'stay', 'timeout' or 'other'.
    Time-out (stay at t == M) is truncation: the learner bootstraps from it. A change that loses
    crossings of the start (the curve undid part of it) is an 'other' outcome with its own reward
    `rewards.lost` when that is set."""
    if achieved == target:
        return rewards.goal, True, False, "goal"
    if achieved == src:
        if t >= M:
            return rewards.stay, False, True, "timeout"
        return rewards.stay, False, False, "stay"
    if rewards.lost is not None and achieved.n < src.n:
        return rewards.lost, True, False, "other"
    return rewards.other, True, False, "other"


# ---------------------------------------------------------------------------------------------
# partitions and levels
# ---------------------------------------------------------------------------------------------

PARTITIONS = ("G", "A", "C", "AC")


def check_partition(partition: str) -> str:
    if partition not in PARTITIONS:
        raise ValueError(f"unknown partition {partition!r} (use one of {', '.join(PARTITIONS)})")
    return partition


def partition_key(partition: str, n: int, mtype: str) -> str:
    """The partition mapping: the agent serving a move of type `mtype` from an n-crossing state.
    G -> 'G'; A -> the move type ('R1', 'R2', 'Cross'); C -> 'G{n}'; AC -> 'G{n}_{type}'."""
    check_partition(partition)
    parts = ([f"G{n}"] if partition in ("C", "AC") else []) + ([mtype] if partition in ("A", "AC") else [])
    return "_".join(parts) if parts else "G"


def agent_key(partition: str, src, move) -> str:
    """The agent of a transition src -move-> ... under `partition` (see `partition_key`)."""
    return partition_key(partition, src.n, move_type(move))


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


@lru_cache(maxsize=1)
def snapshot_dim() -> int:
    """The length of a rope snapshot (qpos + qvel of the rope model)."""
    sim = rope_sim.RopeSim()
    return sim.nq + sim.nv


def check_configurations(snapshots: np.ndarray, points: np.ndarray) -> None:
    """K stored rope configurations, as files hold them: snapshots (K, snapshot_dim()) and points
    (K, 22, 3), finite floats. ValueError saying what does not fit."""
    k = len(snapshots)
    if snapshots.ndim != 2 or snapshots.dtype.kind != "f" or (k and snapshots.shape[1] != snapshot_dim()):
        raise ValueError(f"snapshots of shape {snapshots.shape}, not K x {snapshot_dim()} floats")
    if points.shape != (k, N_POINTS, 3) or points.dtype.kind != "f":
        raise ValueError(f"points of shape {points.shape}, not {k} x {N_POINTS} x 3 floats")
    if not (np.isfinite(snapshots).all() and np.isfinite(points).all()):
        raise ValueError("snapshots or points contain NaN or inf")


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
    outcome: str = "running"  # 'goal', 'other', 'timeout', 'invalid' (an unstable curve: discard), 'budget'
    steps: int = 0  # simulator steps spent
    action_space: str = "curve"  # what `actions` are in (ACTION_SPACES); `curves` are what ran

    @property
    def success(self) -> bool:
        return self.outcome == "goal"

    @property
    def achieved(self):
        return self.pdatas[-1] if self.pdatas else self.src

    @property
    def done(self) -> bool:
        return self.outcome != "running"

    def current(self) -> tuple:
        """(snapshot, points, passage positions) of the configuration the next curve starts from."""
        if not self.actions:
            return self.start.snapshot, self.start.points, self.start.params
        return self.snapshots[-1], self.points[-1], self.params[-1]


Policy = Callable[[np.ndarray, list, list], np.ndarray]


def random_policy(rngs, dim: int = ACT_DIM) -> Policy:
    """The random executor as a policy: uniform actions (= uniform random curves) of `dim` numbers;
    episode i draws from its own generator rngs[i], so results do not depend on how episodes are batched."""
    rngs = list(rngs)

    def policy(obs, srcs, moves, idx=None):
        idx = range(len(obs)) if idx is None else idx
        return np.stack([rngs[i].uniform(-1.0, 1.0, dim) for i in idx]).astype(np.float32)

    policy.uses_index = True
    return policy


# ---------------------------------------------------------------------------------------------
# action spaces: what an agent's numbers mean (TrainConfig.action_space; the simulator always
# gets a Curve)
# ---------------------------------------------------------------------------------------------
ACTION_SPACES = ("curve", "two-hand")


def check_action_space(space: str) -> str:
    if space not in ACTION_SPACES:
        raise ValueError(f"unknown action space {space!r}: use {' or '.join(ACTION_SPACES)}")
    return space


# The two-hand action space: 5 numbers in [-1, 1], a0..a3 the curve as in the curve space and
# a4 the link the second hand holds, read like a0 (21 equal shares). A link the second hand cannot
# hold (the grasped link, or one within rope_sim.MIN_HOLD_GAP - 1 links of it) means no second hand,
# so "none" is among the choices and a uniform action is sometimes the one-hand curve. a4 reads
# like a0 so that the rope's reversal maps both the same way (a0 -> -a0, a4 -> -a4).
TWO_HAND_ACT_DIM = 5


def act_dim(space: str = "curve") -> int:
    """How many numbers an action of `space` has."""
    return TWO_HAND_ACT_DIM if check_action_space(space) == "two-hand" else ACT_DIM


def held_link(a4: float, link: int) -> int | None:
    """a4 in [-1, 1] -> the held link (its share, as a0's), None where it cannot be held beside `link`."""
    held = int(np.clip(math.floor((float(a4) + 1.0) / 2.0 * N_LINKS), 0, N_LINKS - 1))
    return held if abs(held - link) >= rope_sim.MIN_HOLD_GAP else None


def two_hand_action_to_curve(a: np.ndarray) -> Curve:
    """5 numbers in [-1, 1] -> Curve with a second hand (see above)."""
    a = np.clip(np.asarray(a, dtype=np.float64).reshape(-1), -1.0, 1.0)
    if a.shape != (TWO_HAND_ACT_DIM,) or not np.isfinite(a).all():
        raise ValueError(f"a two-hand action is {TWO_HAND_ACT_DIM} finite numbers, got {a!r}")
    c = action_to_curve(a[:ACT_DIM])
    return Curve(c.link, c.dx, c.dy, c.z_max, held_link(a[4], c.link))


# Aimed curves: 4 numbers in [-1, 1] read in the frame of a requested move's segments instead of the
# table's. a0 picks the grasped link along the over segment (R1: its one segment); a1 the aim link
# along the under segment (R1: that segment's links at least 3 from the grasped one); a2 where past
# the aim link it lands, along the aim link's normal (-1: AIM_REACH on the grasped link's side, +1 on
# the far side); a3 z_max over rope_sim.Z_RANGE; an optional a4 the held link, as `held_link` reads it.
AIM_REACH = 0.15  # metres past the aim link, either side, that a2 reaches


def move_segments(start: "Start", move) -> tuple[np.ndarray, np.ndarray]:
    """Links of the over and the under segment of `move` (its masks in rho, from the start's passages)."""
    rho = encode_move(move, start.params)
    o = len(MOVE_TYPES)
    over_m, under_m = rho[o:o + N_LINKS], rho[o + N_LINKS:o + 2 * N_LINKS]
    over, under = np.flatnonzero(over_m > 0.5), np.flatnonzero(under_m > 0.5)
    return (over if len(over) else np.flatnonzero(over_m > 0)), (under if len(under) else np.flatnonzero(under_m > 0))


def _along(links: np.ndarray, a: float) -> int:
    """a in [-1, 1] -> one of `links` (in rope order), -1 the first, +1 the last."""
    return int(links[int(round((np.clip(a, -1, 1) + 1) / 2 * (len(links) - 1)))])


def aimed_curve(points, over: np.ndarray, under: np.ndarray, a) -> Curve:
    """An aimed action (4 numbers, or 5 with the held link) -> Curve, for the segments `move_segments` gives."""
    p = np.asarray(points)[:, :2]
    centre = 0.5 * (p[:-1] + p[1:])
    i = _along(over, a[0])
    aim = under
    if i in set(under.tolist()):  # R1: another link of the same segment
        far = under[np.abs(under - i) >= 3]
        aim = far if len(far) else under
    j = _along(aim, a[1])
    t = p[j + 1] - p[j]
    normal = np.array([-t[1], t[0]]) / max(float(np.hypot(*t)), 1e-9)
    if float(normal @ (centre[i] - centre[j])) > 0:
        normal = -normal  # +normal points away from the grasped link
    d = np.clip(centre[j] - centre[i] + normal * float(a[2]) * AIM_REACH, *rope_sim.D_RANGE)
    z = rope_sim.Z_RANGE[0] + (float(a[3]) + 1) / 2 * (rope_sim.Z_RANGE[1] - rope_sim.Z_RANGE[0])
    held = held_link(a[4], i) if len(a) > 4 else None
    return Curve(i, float(d[0]), float(d[1]), float(np.clip(z, *rope_sim.Z_RANGE)), held)


def curve_to_two_hand_action(c: Curve) -> np.ndarray:
    """The inverse of `two_hand_action_to_curve` (no second hand -> a4 = a0, the grasped link's share)."""
    a = curve_to_action(c)
    a4 = a[0] if c.held is None else (c.held + 0.5) / N_LINKS * 2.0 - 1.0
    return np.append(a, np.float32(a4)).astype(np.float32)


def to_curve(a: np.ndarray, obs: np.ndarray, space: str = "curve") -> Curve:
    """An action in `space` on the observation it was chosen for -> Curve."""
    if check_action_space(space) == "two-hand":
        return two_hand_action_to_curve(a)
    return action_to_curve(a)


def to_action(c: Curve, obs: np.ndarray, space: str = "curve") -> np.ndarray | None:
    """Curve -> its action in `space` for the move in `obs` (None: not expressible there)."""
    if check_action_space(space) == "two-hand":
        return curve_to_two_hand_action(c)
    return curve_to_action(c)


def advance(e: Episode, obs: np.ndarray, action: np.ndarray, curve: Curve, result, M: int, rewards: Rewards) -> bool:
    """The MDP's one step: record the outcome of `curve` (the pool's CurveResult) in episode `e`.
    Returns whether the episode goes on (False after a topology change, the M-th curve or an
    unstable curve, which ends it as 'invalid')."""
    e.steps += int(result.steps)
    if not result.stable:
        e.outcome = "invalid"
        return False
    p, params = crossings(result.points)
    rew, term, trunc, outcome = step_outcome(e.src, e.target, p, len(e.actions) + 1, M, rewards)
    e.obs.append(obs)
    e.actions.append(action)
    e.curves.append(curve)
    e.rewards.append(float(rew))
    e.pdatas.append(p)
    e.params.append(params)
    e.points.append(np.asarray(result.points))
    e.snapshots.append(np.asarray(result.snapshot))
    e.ok.append(bool(result.ok))
    if term or trunc:
        e.outcome = outcome
        return False
    return True


def run_episodes(pool, starts: Sequence[Start], moves: Sequence, policy: Policy, M: int, *,
                 rewards: Rewards, spaces: Callable | None = None) -> list[Episode]:
    """Run len(starts) episodes in lockstep on `pool` (rope_sim.Pool or anything with
    .run([(snapshot, curve)]) -> [CurveResult]): at each step the policy gets the observations of all
    running episodes as one batch, `policy(obs (B, OBS_DIM), srcs, moves) -> actions (B, 4)`, and the
    pool executes the B curves (a two-hand agent's rows: 5 numbers). An episode ends on any topology change or after M curves.
    Returns the episodes in order, each with every intermediate state (for trees, HER, archives).
    `spaces(src, move)` names the action space of the agent serving each episode (default: "curve")."""
    if len(starts) != len(moves):
        raise ValueError(f"{len(starts)} starts but {len(moves)} moves")
    if M < 1:
        raise ValueError(f"M={M} must be >= 1")
    eps = [Episode(src=s.pdata, move=m, target=target_of(s.pdata, m), start=s,
                   action_space=check_action_space(spaces(s.pdata, m)) if spaces else "curve")
           for s, m in zip(starts, moves)]
    active = list(range(len(eps)))
    while active:
        cur = [eps[i].current() for i in active]
        obs = np.stack([make_obs(pts, eps[i].move, params) for i, (_, pts, params) in zip(active, cur)])
        srcs = [eps[i].src for i in active]
        mvs = [eps[i].move for i in active]
        if getattr(policy, "uses_index", False):
            acts = policy(obs, srcs, mvs, idx=active)
        else:
            acts = policy(obs, srcs, mvs)
        acts = np.clip(np.asarray(acts, dtype=np.float32).reshape(len(active), -1), -1.0, 1.0)
        # each episode reads its own space's numbers (a batch may mix one- and two-hand agents)
        acts = [a[:act_dim(eps[i].action_space)] for a, i in zip(acts, active)]
        curves = [to_curve(a, o, eps[i].action_space) for a, o, i in zip(acts, obs, active)]
        results = pool.run([(snap, c) for (snap, _, _), c in zip(cur, curves)])
        for i in active[len(results):]:  # a curve budget ran out before these episodes' next curve
            eps[i].outcome = "budget"
        active = [i for k, i in enumerate(active[: len(results)])
                  if advance(eps[i], obs[k], acts[k], curves[k], results[k], M, rewards)]
    return eps


def episode_transitions(e: Episode, rewards: Rewards, move=None):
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
    return obs, np.stack(e.actions).astype(np.float32), rew, nxt, term


def her_copies(e: Episode, rewards: Rewards) -> list:
    """Hindsight: [(move, transitions)] for every other move from e.src that yields the state the
    episode ended in, if that state is a legal successor. Time-outs and invalid episodes give none."""
    if e.outcome not in ("goal", "other"):
        return []
    out = []
    for m in her_moves(e.src, e.move, e.achieved):
        tr = episode_transitions(e, rewards, m)
        if tr is not None:
            out.append((m, tr))
    return out


# ---------------------------------------------------------------------------------------------
# symmetry augmentation
# ---------------------------------------------------------------------------------------------
# The rope and the table have two exact symmetries (the model is rooted at the middle link so that
# it is its own mirror image under reversal, hinge for hinge):
#   mirror:  y -> -y            P-data: topology.mirror (signs flip)   action: a2 -> -a2 (dy -> -dy)
#   reverse: link i -> 20 - i   P-data: topology.reverse               action: a0 -> -a0 (link -> 20-link)
# An episode seen through either map (or both) is another valid episode of the same MDP; its goal
# is every move from the mapped source that yields the mapped target.

SYMMETRIES = ("mirror", "reverse", "mirror+reverse")


def _sym_points(points, sym):
    q = np.array(points, dtype=np.float64).reshape(N_POINTS, 3)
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
        if len(a) > ACT_DIM:  # the held link of a two-hand action
            a[ACT_DIM] = -a[ACT_DIM]
    return a


def transform_episode(e: Episode, sym: str) -> "Episode | None":
    """The episode under a symmetry (one of SYMMETRIES: 'mirror', 'reverse', 'mirror+reverse'):
    points, passage positions, actions and states mapped; the goal is the first move from the mapped source that yields the mapped target (None if
    there is none, or for invalid episodes). Snapshots are not mapped (the copy is for learning, not
    for restarting the simulator)."""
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
    f = Episode(src=src, move=move, target=target, start=start, action_space=e.action_space)
    f.points = [_sym_points(p, sym) for p in e.points]
    f.params = [_sym_params(p, sym) for p in e.params]
    f.pdatas = [_sym_pdata(p, sym) for p in e.pdatas]
    f.actions = [_sym_action(a, sym) for a in e.actions]
    f.curves = [to_curve(a, None, e.action_space) for a in f.actions]
    f.rewards = list(e.rewards)
    f.snapshots = list(e.snapshots)
    f.ok = list(e.ok)
    f.outcome, f.steps = e.outcome, e.steps
    pts_before = [start.points] + f.points[:-1]
    par_before = [start.params] + f.params[:-1]
    f.obs = [make_obs(pts_before[j], move, par_before[j]) for j in range(len(f.curves))]
    return f


def with_images(e: Episode) -> list[Episode]:
    """The episode, then its images under SYMMETRIES that exist: what augmentation stores."""
    return [e] + [f for f in (transform_episode(e, sym) for sym in SYMMETRIES) if f is not None]
