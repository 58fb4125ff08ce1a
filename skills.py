"""Trained skills: load a policies folder, act with the agent a partition assigns, export actors
(skill_eval.py measures them).

A policies folder is what `knot train` writes (OUT/level{K}/ with config.json and best/, last/
agent files) or the small actor-only form that `export_policies` writes and `policies/` ships.

    skills = Skills.load("policies")                   # every level folder found, best/ agents
    agent = skills.agent_for(src_pdata, move)           # a sac.SAC (falls back to fewer crossings)
    actions = skills.act(obs_batch, srcs, moves)        # (B, 4) in [-1, 1]
    eps = mdp.run_episodes(pool, starts, moves, skills.policy(), skills.M, rewards=skills.rewards)
"""
from __future__ import annotations

import json
import math
import zlib
from pathlib import Path
from typing import Sequence

import numpy as np

import mdp
import sac
import util
from mdp import OBS_DIM, Policy, Rewards, move_type, partition_key


def agent_seed(seed: int, key: str) -> int:
    """The seed of agent `key` in a run seeded `seed` (stable across processes)."""
    return (int(seed) * 1_000_003 + zlib.crc32(key.encode())) % (2**31)


def level_dirs(path) -> list:
    """The level folders under a policies folder (or the folder itself if it is one), by level."""
    path = Path(path)
    if (path / "config.json").is_file():
        return [path]
    dirs = [p for p in path.glob("level*") if (p / "config.json").is_file() and p.name[5:].isdigit()]
    return sorted(dirs, key=lambda p: int(p.name[5:]))


MAX_AGENT_BYTES = 2**30  # a full agent with its optimiser is a few MB


def load_agent(path) -> "sac.SAC":
    """A SAC agent file (`sac.SAC.load`), opened as an input file (a FIFO or a device is refused)."""
    with util.open_input(path, "agent file", MAX_AGENT_BYTES) as f:
        return sac.SAC.load(path, f)


def read_config(level_dir) -> dict:
    """A level folder's config.json, checked for what loading needs (ValueError naming the file)."""
    path = Path(level_dir) / "config.json"
    conf = util.read_json(path, "training config", max_bytes=MAX_CONFIG_BYTES)
    if not isinstance(conf, dict):
        raise ValueError(f"{path}: not a knot training config (expected a JSON object)")
    try:
        t = conf["train"]
        if not isinstance(t, dict):
            raise TypeError("train")
        mdp.check_partition(conf["partition"])
        _config_int(conf, "level", 0, 100)
        _config_int(t, "M", 1, 1000, "train.")
        for k in ("reward_goal", "reward_stay", "reward_other"):
            if isinstance(t[k], bool) or not isinstance(t[k], (int, float)) or not math.isfinite(t[k]):
                raise ValueError(f"train.{k}: {t[k]!r} is not a finite number")
        mdp.check_action_space(t.get("action_space", "curve"))  # absent before it existed: curves
        lost = t.get("reward_lost")  # absent in configs written before it existed
        if lost is not None and (isinstance(lost, bool) or not isinstance(lost, (int, float)) or not math.isfinite(lost)):
            raise ValueError(f"train.reward_lost: {lost!r} is not a finite number or null")
    except (KeyError, TypeError) as e:
        raise ValueError(f"{path}: not a knot training config (missing or wrong field {util.one_line(e)})") from None
    except ValueError as e:
        raise ValueError(f"{path}: {util.one_line(e)}") from None
    return conf


MAX_CONFIG_BYTES = 2**20  # a config.json is about 3 kB


def _config_int(d: dict, key: str, lo: int, hi: int, prefix: str = "") -> None:
    v = d[key]
    if isinstance(v, bool) or not isinstance(v, int) or not lo <= v <= hi:
        raise ValueError(f"{prefix}{key}: {v!r} is not an integer in [{lo}, {hi}]")


def config_rewards(conf: dict) -> Rewards:
    t = conf["train"]
    lost = t.get("reward_lost")
    return Rewards(float(t["reward_goal"]), float(t["reward_stay"]), float(t["reward_other"]),
                   None if lost is None else float(lost))


class Skills:
    """The trained agents of one partition, for the planner's skills executor.
    Observations are `mdp.make_obs(points, move, passage_params)` (= eta ++ rho(A))."""

    def __init__(self, agents: dict, partition: str, M: int, rewards: Rewards, source: str = "",
                 spaces: dict | None = None):
        mdp.check_partition(partition)
        self.agents, self.partition, self.M, self.rewards, self.source = dict(agents), partition, int(M), rewards, source
        self.spaces = {k: mdp.check_action_space((spaces or {}).get(k, "curve")) for k in self.agents}

    @classmethod
    def load(cls, path, which: str = "best") -> "Skills":
        """Load DIR (a `train` output folder with level*/ inside, or one level folder). Agents come
        from `which`/ ('best' or 'last'), falling back to the other; a later level overrides the
        same agent key of an earlier one."""
        path = Path(path)
        dirs = level_dirs(path)
        if not dirs:
            raise ValueError(f"{path}: no trained skills (expected level*/config.json from `knot train`)")
        agents, spaces, partition = {}, {}, None
        for d in dirs:
            conf = read_config(d)
            if partition is not None and conf["partition"] != partition:
                raise ValueError(f"{path}: levels of different partitions ({partition}, {conf['partition']})")
            partition, M, rewards = conf["partition"], int(conf["train"]["M"]), config_rewards(conf)
            other = "last" if which == "best" else "best"
            files = {f.stem: f for f in sorted((d / other).glob("*.pt"))}
            files.update({f.stem: f for f in sorted((d / which).glob("*.pt"))})
            for k, f in files.items():
                agents[k] = load_agent(f)
                spaces[k] = conf["train"].get("action_space", "curve")
                mdp.check_action_space(spaces[k])
                if agents[k].obs_dim != OBS_DIM or agents[k].act_dim != mdp.act_dim(spaces[k]):
                    raise ValueError(f"{f}: an agent for observations of {agents[k].obs_dim} and actions of "
                                     f"{agents[k].act_dim}, not a rope skill of the {spaces[k]} space "
                                     f"({OBS_DIM}, {mdp.act_dim(spaces[k])})")
        if not agents:
            raise ValueError(f"{path}: no agent files in best/ or last/")
        return cls(agents, partition, M, rewards, source=str(path), spaces=spaces)

    def keys(self) -> list:
        return sorted(self.agents)

    def reseed(self, seed: int) -> None:
        """Reseed every agent's sampling generator (SAC samples with its own torch.Generator, not
        torch's global one), so stochastic actions are reproducible from here on."""
        for i, k in enumerate(self.keys()):
            self.agents[k].gen.manual_seed(agent_seed(int(seed), k) + i)

    def key_for(self, src, move) -> str:
        """The agent key serving (src, move): the partition's own key, else (C, AC) the same with
        fewer crossings, as the reference code falls back from G{c}_{m} to lower levels."""
        t, n = move_type(move), src.n
        for c in range(n, -1, -1):
            k = partition_key(self.partition, c, t)
            if k in self.agents:
                return k
        raise KeyError(f"no trained agent for a {t} move from a {n}-crossing state (have {', '.join(self.keys())})")

    def agent_for(self, src, move):
        return self.agents[self.key_for(src, move)]

    def space_for(self, src, move) -> str:
        """The action space (mdp.ACTION_SPACES) of the agent serving (src, move)."""
        return self.spaces[self.key_for(src, move)]

    def act(self, obs: np.ndarray, srcs: Sequence, moves: Sequence, deterministic: bool = False) -> np.ndarray:
        """Batched actions: obs (B, OBS_DIM) with each row's source P-data and move; rows are grouped
        by agent so each agent runs one forward pass. With two-hand agents among them the rows have 5
        numbers, and a one-hand agent's fifth (unread) is its first."""
        obs = np.asarray(obs, np.float32).reshape(-1, OBS_DIM)
        keys = [self.key_for(s, m) for s, m in zip(srcs, moves)]
        width = max(a.act_dim for a in self.agents.values())
        out = np.empty((len(obs), width), np.float32)
        for k in set(keys):
            rows = [i for i, kk in enumerate(keys) if kk == k]
            a = self.agents[k]
            # exact: the same actions on any CPU, so that an eval record replays anywhere
            out[rows, :a.act_dim] = a.act(obs[rows], deterministic=deterministic, exact=True).reshape(len(rows), a.act_dim)
            out[rows, a.act_dim:] = out[rows, :1]
        return out

    def policy(self, deterministic: bool = False) -> Policy:
        """A `mdp.run_episodes` policy."""
        return lambda obs, srcs, moves: self.act(obs, srcs, moves, deterministic)


def export_policies(src, dst, which: str = "best", force: bool = False) -> dict:
    """Write the actors of a `train` output folder SRC as a small policies folder DST that
    `Skills.load` reads: DST/level{K}/config.json and DST/level{K}/best/{key}.pt (actor-only
    `sac` files, about a tenth of a full agent), and DST/MANIFEST.json, written from what DST then
    holds: per level, its keys, the recipe it was trained with (config.json's, if any), the last
    'end' record of metrics.jsonl (steps, wall time, success) and the file sizes. A non-empty DST is refused unless `force`."""
    src, dst = Path(src), Path(dst)
    dirs = level_dirs(src)
    if not dirs:
        raise ValueError(f"{src}: no trained skills (expected level*/config.json from `knot train`)")
    if dst.exists() and not dst.is_dir():
        raise ValueError(f"{dst}: is a file, not a folder")
    if dst.exists() and any(dst.iterdir()) and not force:
        raise ValueError(f"{dst} is not empty: pass --force to write the exported levels over it")
    levels, exports = {}, {}
    for d in dirs:  # read and check everything first: a bad file leaves DST as it was
        conf = read_config(d)
        files = {f.stem: f for f in sorted((d / which).glob("*.pt"))}
        if not files:
            raise ValueError(f"{d}: no agent files in {which}/")
        exports[d.name] = (conf, {k: load_agent(f).policy_state_dict() for k, f in files.items()})
        ends = [r for r in _jsonl_records(d / "metrics.jsonl") if r.get("kind") == "end"]
        levels[d.name] = {"recipe": conf.get("recipe"), "end": ends[-1] if ends else None, "source": str(d)}
    for name in exports:  # --force writes over DST's files: never through a link
        best = dst / name / "best"
        files = [*(best / f"{k}.pt" for k in exports[name][1]), dst / name / "config.json", dst / "MANIFEST.json"]
        util.no_links(dst, best, *files, *best.glob("*"), what="policies folder")
        for p in (dst / name, best):  # every level is checked before the first is written
            if p.exists() and not p.is_dir():
                raise ValueError(f"policies folder {p}: is a file, not a folder; remove it")
        for p in files:
            if p.is_dir():
                raise ValueError(f"policies folder {p}: is a folder, not a file; remove it")
    for name, (conf, actors) in exports.items():
        out = dst / name
        util.write_json(out / "config.json", conf)
        for k, sd in actors.items():
            util.save_torch(sd, out / "best" / f"{k}.pt")
        for stale in (out / "best").glob("*.pt"):  # agents of an earlier export into this level
            if stale.stem not in actors:
                stale.unlink()
    return write_manifest(dst, levels, which)


def _jsonl_records(path) -> list:
    """The JSON objects of a metrics.jsonl (damaged lines skipped)."""
    try:
        lines = util.read_bytes(path, "metrics log", util.MAX_METRICS_BYTES).decode(errors="replace").splitlines()
    except (OSError, ValueError):
        return []
    out = []
    for ln in lines:
        try:
            rec = json.loads(ln)
        except (ValueError, RecursionError):
            continue
        if isinstance(rec, dict):
            out.append(rec)
    return out


def write_manifest(dst, records: dict, which: str = "best") -> dict:
    """DST/MANIFEST.json from the level folders DST holds now (records: level name -> 'end', 'source'
    for the levels just written; the others keep what the old manifest said of them)."""
    dst = Path(dst)
    old = {}
    if (dst / "MANIFEST.json").is_file():
        try:
            old = util.read_json(dst / "MANIFEST.json").get("levels", {})
        except (ValueError, AttributeError):
            old = {}
        old = {k: v for k, v in old.items() if isinstance(v, dict)} if isinstance(old, dict) else {}
    manifest = {"format": "knot-policies-v1", "which": which, "levels": {}}
    for d in level_dirs(dst):
        conf = read_config(d)
        files = sorted((d / "best").glob("*.pt"))
        rec = records.get(d.name) or {k: old.get(d.name, {}).get(k) for k in ("recipe", "end", "source")}
        manifest["levels"][d.name] = {"level": conf["level"], "partition": conf["partition"],
                                      "keys": [f.stem for f in files], "bytes": {f.stem: f.stat().st_size for f in files},
                                      **rec}
    util.write_json(dst / "MANIFEST.json", manifest)
    return manifest
