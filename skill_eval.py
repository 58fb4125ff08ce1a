"""Skill evaluation: how often skills (or random curves, or the inverse model) perform their move
from fixed (start configuration, move) goals, and why they fail when they do not.

  * `evaluate_goals(pool, goals, policy, ...)`: one episode of up to M curves per goal; the success
    rate overall, per agent and per move type, and what each failure did instead (`failure_kind`).
  * `eval_goals(archive_start, partition, level, n)`: a level's fixed goal set, drawn with EVAL_SEED
    from the archive it started from (training's periodic evaluation uses it too).
  * `save_goals` / `load_goals`: a goal set as DIR/level{K}/goals.npz, what a shipped level carries.
  * `skill_eval(policies, level, ...)`: `knot skill-eval`; `export_policies`: a run's actors plus
    each level's goal set, so that the exported folder is measured on the same goals.
"""
from __future__ import annotations

import time
from pathlib import Path

import numpy as np

import inverse
import mdp
import rope_sim
import skills
import topology
import util
from archive import Archive, sample_goals
from mdp import Episode, agent_key, move_type, random_policy, run_episodes, successor_moves
from skills import Skills, config_rewards, level_dirs, read_config

SHIPPED_INVERSE = Path(__file__).resolve().parent / "policies" / "inverse.pt"


# ---------------------------------------------------------------------------------------------
# measuring skills on (start configuration, move) goals
# ---------------------------------------------------------------------------------------------
EVAL_SEED = 20240601  # the fixed goal sets and random-curve baselines are drawn with it


def eval_goals(archive_start: Archive, partition: str, level: int, n: int):
    """The fixed evaluation set of a level: n (Start, move) pairs drawn with a fixed seed from the
    archive the level started with. Training's periodic evaluation and `skill_eval` share it."""
    rng = np.random.default_rng([EVAL_SEED, level])
    return sample_goals(archive_start, partition, level, n, rng)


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


def evaluate_goals(pool, goals, policy, M, rewards, partition, batch: int = 64, spaces=None) -> dict:
    """Run the (Start, move) goals with `policy` (None: random, seeded per goal), whose actions are in
    the action space `spaces(src, move)` names (default: curves); success stats."""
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
        eps += run_episodes(pool, [g[0] for g in chunk], [g[1] for g in chunk], pol, M, rewards=rewards,
                            spaces=spaces)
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


# ---------------------------------------------------------------------------------------------
# fixed goal sets: what `knot skill-eval` measures a policies folder on
# ---------------------------------------------------------------------------------------------
GOALS_FILE = "goals.npz"  # in a level folder, beside config.json
MAX_GOALS = 10_000
MAX_GOALS_BYTES = 256 * 2**20  # 10,000 goals unpack to about 60 MB


def save_goals(path, goals) -> None:
    """A fixed goal set [(mdp.Start, move)] as an .npz: snapshots, points, each source's P-data, the
    move's index among `mdp.moves_of(source)`, and its target (checked when it is read back)."""
    srcs = [s.pdata for s, _ in goals]
    util.save_npz(path, snapshots=np.stack([np.asarray(s.snapshot, np.float64) for s, _ in goals]),
                  points=np.stack([np.asarray(s.points, np.float64) for s, _ in goals]),
                  src=np.array([p.compact() for p in srcs], dtype=str),
                  move_index=np.array([mdp.moves_of(p).index(m) for p, (_, m) in zip(srcs, goals)], dtype=np.int64),
                  target=np.array([mdp.target_of(p, m).compact() for p, (_, m) in zip(srcs, goals)], dtype=str))


def load_goals(path) -> list:
    """Read a goal set written by `save_goals` (ValueError naming the file for anything else)."""
    path = Path(path)
    try:
        z = util.load_npz(path, "goal set", max_unpacked=MAX_GOALS_BYTES)
        snaps, pts, src, idx, target = (z[k] for k in ("snapshots", "points", "src", "move_index", "target"))
        n = len(src)
        if any(a.dtype.kind not in "iuf" for a in (snaps, pts, idx)) or any(a.dtype.kind != "U" for a in (src, target)):
            raise ValueError("arrays of the wrong types")
        if not 0 < n <= MAX_GOALS or pts.shape != (n, mdp.N_POINTS, 3) or len(snaps) != n or len(idx) != n \
                or len(target) != n or not np.isfinite(pts).all() or not np.isfinite(snaps).all():
            raise ValueError("arrays of the wrong shape or with non-finite values")
        if np.abs(pts).max() > 100 or np.abs(snaps).max() > 1e6:
            raise ValueError("values far outside a rope's configuration")
        goals = []
        for i in range(n):
            p = topology.parse_pdata(str(src[i]))
            moves = mdp.moves_of(p)
            if not 0 <= int(idx[i]) < len(moves):
                raise ValueError(f"goal {i}: move {int(idx[i])} of {len(moves)}")
            m = moves[int(idx[i])]
            if mdp.target_of(p, m) != topology.parse_pdata(str(target[i])):
                raise ValueError(f"goal {i}: the move does not lead to its recorded target")
            goals.append((mdp.Start(snaps[i], pts[i], p), m))
    except FileNotFoundError:
        raise ValueError(f"{path}: no such goal set") from None
    except (OSError, KeyError, ValueError, IndexError) as e:
        raise ValueError(f"{path}: not a knot goal set ({util.one_line(e)})") from None
    return goals


# ---------------------------------------------------------------------------------------------
# `knot skill-eval`: the skills, random curves and the inverse model on a level's fixed goals
# ---------------------------------------------------------------------------------------------
SKILL_EXECUTORS = ("skills", "random", "inverse", "both", "all")  # both: skills and random; all: the three


def skill_eval(policies, level: int, episodes: int = 100, executor: str = "skills", workers: int = 1,
               deterministic: bool = True, which: str = "best", inverse_path=None) -> dict:
    """Success on a level's fixed goal set: `episodes` (start configuration, move) pairs, one episode
    of up to M curves each, drawn with a fixed seed from the archive the level started with
    (DIR/level{K}/archive_start.npz) or read from the goal set shipped beside the policies
    (DIR/level{K}/goals.npz). Each executor runs the same goals: the skills, uniform random curves,
    or the inverse model (one sampled curve per step for the move's target; `inverse_path`, default
    the shipped policies/inverse.pt). With several executors the result holds one entry each."""
    if executor not in SKILL_EXECUTORS:
        raise ValueError(f"executor must be one of {', '.join(SKILL_EXECUTORS)}, got {executor!r}")
    if episodes < 1:
        raise ValueError(f"episodes={episodes} must be >= 1")
    found = [(d, c) for d in level_dirs(Path(policies)) for c in [read_config(d)] if int(c["level"]) == level]
    if not found:
        raise ValueError(f"{policies}: no level {level} run (expected level{level}/config.json)")
    d, conf = found[0]
    partition, M, rewards = conf["partition"], int(conf["train"]["M"]), config_rewards(conf)
    if (d / "archive_start.npz").is_file():
        goals, source = eval_goals(Archive.load(d / "archive_start.npz"), partition, level, episodes), "archive_start.npz"
    else:
        goals, source = load_goals(d / GOALS_FILE)[:episodes], GOALS_FILE
    names = {"both": ["skills", "random"], "all": ["skills", "random", "inverse"]}.get(executor, [executor])
    rngs = [np.random.default_rng([EVAL_SEED, 2, i]) for i in range(len(goals))]
    loaded = Skills.load(policies, which=which) if "skills" in names else None
    make = {"skills": lambda: loaded.policy(deterministic),
            "random": lambda: None,
            "inverse": lambda: inverse.episode_policy(inverse.load_inverse(
                Path(inverse_path) if inverse_path else SHIPPED_INVERSE)[0], rngs)}
    chosen = {n: make[n]() for n in names}  # load everything before the simulator starts
    out = {"level": level, "partition": partition, "episodes": len(goals), "M": M, "policies": str(policies),
           "goals": str(d / source), "executor": executor}
    with rope_sim.Pool(workers) as pool:
        for name, policy in chosen.items():
            t = time.time()
            out[name] = evaluate_goals(pool, goals, policy, M, rewards, partition,
                                              spaces=loaded.space_for if name == "skills" else None)
            out[name]["seconds"] = time.time() - t
    if len(names) == 1:
        out.update(out.pop(names[0]))
    else:
        out["success_rate"] = out["skills"]["success_rate"]
        for n in names[1:]:
            rate = out[n]["success_rate"]
            out[f"{n}_success_rate"] = rate
            out[f"ratio_to_{n}"] = out["skills"]["success_rate"] / rate if rate > 0 else float("inf")
    return out


GOAL_SET_SIZE = 100  # the goals a shipped level carries for `knot skill-eval`


def export_policies(src, dst, which: str = "best", force: bool = False) -> dict:
    """`skills.export_policies`, plus each level's fixed goal set (levelK/goals.npz, the same
    GOAL_SET_SIZE goals `skill_eval` draws from the run's start archive), so that the exported
    folder can be checked with `knot skill-eval --policies DST`."""
    goal_sets = {}  # drawn before anything is written: a damaged archive leaves DST as it was
    for d in level_dirs(src):
        conf = read_config(d)
        if (d / "archive_start.npz").is_file():
            goal_sets[d.name] = eval_goals(Archive.load(d / "archive_start.npz"), conf["partition"],
                                           int(conf["level"]), GOAL_SET_SIZE)
    manifest = skills.export_policies(src, dst, which, force=force)
    for name, goals in goal_sets.items():
        if (Path(dst) / name).is_dir():
            save_goals(Path(dst) / name / GOALS_FILE, goals)
    return manifest
