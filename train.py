"""Skill training: the settings (and the recipe files that hold them) and the trainer.

`train(partition, level, steps, ...)` writes OUT/level{K}/:
  config.json          the run's settings (partition, level, seed, TrainConfig, SACConfig)
  archive_start.npz    the archive the level started from (the fixed eval goals are drawn from it)
  archive.npz          everything reached so far (the next level's start)
  best/<agent>.pt      best agent by the fixed evaluation set; last/<agent>.pt the latest
  checkpoint.pt        full training state for --resume (agents, optimisers, buffers, counters, rng)
  metrics.jsonl        one JSON object per line: kind "train" (progress), "eval" or "end"

The curriculum (archive.py): level 0 starts from the straight rope and random-curve variants of
it; level k starts from the archive level k-1 reached. Partitions C / AC train on sources with
exactly k crossings at level k; G / A on 0..k. The periodic evaluation runs on the level's fixed
goal set (skill_eval.py).
"""
from __future__ import annotations

import dataclasses
import json
import os
import signal
import time
from collections import deque
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

import mdp
import prior
import rope_sim
import sac
import util
from archive import Archive, goal_space, level0_archive, level_sources, sample_goals
from mdp import (OBS_DIM, RHO_DIM, Episode, Policy, Rewards, agent_key, episode_transitions, her_copies, run_episodes)
from skill_eval import eval_goals, evaluate_goals
from skills import agent_seed, level_dirs, read_config


# ---------------------------------------------------------------------------------------------
# settings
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
    reward_lost: float | None = None
    """Reward for a change to fewer crossings than the start has (the curve undid part of the start
    configuration; no move removes a crossing). auto: reward_other."""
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
    action_space: str = "curve"
    """What the agents' action numbers mean (mdp.ACTION_SPACES): 'curve', the curve (link, dx, dy,
    z_max) itself; 'two-hand', the curve and a fifth number, the link a second hand holds in place
    meanwhile, or none."""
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
    prior_curves: int = 0
    """Prior data (prior.py): this many single random curves from the level's start archive, each
    labelled in hindsight with every move it performs, before the online episodes; they count as
    real steps (curves) of the run. 0: off."""
    prior_ratio: float = 0.5
    """With prior data: the share of every SAC batch drawn from it (RLPD's symmetric sampling)."""
    bc_steps: int = 0
    """With prior data: Adam steps of behaviour cloning (maximum likelihood of the tanh-Gaussian
    actor on the prior successes, SAC's batch size and actor_lr) before SAC starts."""
    staleness: int = 0
    """Rounds the acting policy may lag the learner. 0: the sequential loop (collect a round, then
    take its updates). 1: the overlapped loop: a round's updates are taken in M slices while the rope
    workers simulate the next round's curves, so acting and learning overlap (as deterministic as
    the sequential loop: the slices are fixed by the data, not by timing)."""

    @property
    def rewards(self) -> Rewards:
        return Rewards(self.reward_goal, self.reward_stay, self.reward_other, self.reward_lost)


@dataclass(frozen=True)
class Recipe:
    """A training recipe (recipes/*.yaml): the run's partition and level, and its full settings
    (fields the file leaves out keep their defaults)."""

    partition: str
    level: int
    train: TrainConfig
    sac: "sac.SACConfig"


RECIPE_KEYS = ("partition", "level", "train", "sac")


def recipe_path(path) -> Path:
    """The recipe file `path` names: a file, or the bare name of a shipped recipe (`skills-C-level0`)."""
    p = Path(path)
    if p.exists():  # a FIFO or a device is refused by util.read_text, not taken for a shipped name
        return p
    shipped = Path(__file__).parent / "recipes" / (p.name if p.suffix in (".yaml", ".yml") else f"{p.name}.yaml")
    if p.parent == Path(".") and shipped.is_file():
        return shipped
    raise util.BadInput(f"{path}: no such recipe file")


def load_recipe(path) -> Recipe:
    """Read and check a recipe file (util.BadInput naming the file and the first bad key or value)."""
    import yaml

    p = recipe_path(path)
    try:
        doc = yaml.safe_load(util.read_text(p, "recipe", max_bytes=2**16))  # safe: no object tags
    except yaml.YAMLError as e:
        raise util.BadInput(f"{p}: not valid YAML ({util.one_line(e, 200)})") from None
    except RecursionError:
        raise util.BadInput(f"{p}: nested deeper than {util.MAX_NESTING} levels") from None
    util.check_nesting(doc, str(p))
    try:
        if not isinstance(doc, dict):
            raise TypeError("expected a mapping of partition, level, train and sac")
        unknown = sorted(str(k) for k in doc if k not in RECIPE_KEYS)
        if unknown:
            raise TypeError(f"{unknown[0]}: unknown key (known: {', '.join(RECIPE_KEYS)})")
        partition, level = doc.get("partition", "C"), doc.get("level", 0)
        if not isinstance(level, int) or isinstance(level, bool):
            raise TypeError(f"level: {level!r} is not an integer")
        tr, sc = _recipe_section(TrainConfig, doc.get("train"), "train"), _recipe_section(sac.SACConfig, doc.get("sac"), "sac")
        cfg, sac_cfg = TrainConfig(**tr), sac.SACConfig(**sc).validate()
        level_sources(partition, level)
        _check_config(cfg)
    except (TypeError, ValueError) as e:
        raise util.BadInput(f"{p}: {util.one_line(e, 200)}") from None
    return Recipe(partition, level, cfg, sac_cfg)


def _recipe_section(cls, d, where: str) -> dict:
    """A recipe's `train` or `sac` mapping as keyword arguments of `cls` (TypeError naming a bad key)."""
    import typing

    d = dict(util.check_types(cls, {} if d is None else d, where))
    hints = typing.get_type_hints(cls)
    number = lambda x: isinstance(x, (int, float)) and not isinstance(x, bool)  # noqa: E731
    for k, v in d.items():
        kind = hints[k]
        if kind in (float, float | None) and number(v):
            d[k] = float(v)
        elif kind == float | None and v is not None:
            raise TypeError(f"{where}.{k}: {v!r} is not a float or null")
        elif kind == bool | None and v is not None and not isinstance(v, bool):
            raise TypeError(f"{where}.{k}: {v!r} is not true, false or null")
        elif kind == tuple[int, ...]:
            if not isinstance(v, list) or not all(isinstance(h, int) and not isinstance(h, bool) for h in v):
                raise TypeError(f"{where}.{k}: {v!r} is not a list of integers")
            d[k] = tuple(v)
    return d


# ---------------------------------------------------------------------------------------------
# training
# ---------------------------------------------------------------------------------------------


def level_dir(out, level: int) -> Path:
    return Path(out) / f"level{int(level)}"


def check_run_dir(out, level: int, resume: bool, force: bool, keep: dict | None = None) -> Path:
    """`knot train`'s level folder OUT/levelK, checked before any work (util.BadInput otherwise): with
    `resume` it holds a checkpoint; without, it is new or empty, or `force` (the caller clears it; not
    through a link from OUT down, nor over one of the run's inputs, `keep`)."""
    d = level_dir(out, level)
    held = os.path.lexists(d / "checkpoint.pt")  # a FIFO or a device there is refused when it is read
    if resume and (force or not held):
        raise util.BadInput("--resume and --force: continue the run, or clear it and start again, not both" if force
                            else f"--resume: {d} holds no checkpoint.pt to continue; leave out --resume to start a new run")
    if not resume and held and not force:
        raise util.BadInput(f"{d} already holds a run: pass --resume to continue it, --force to clear it, or choose "
                            "another --out")
    return d if resume else util.check_fresh_dir(d, force, "--out level folder", root=out, keep=keep)


class Trainer:
    """The training state of one (partition, level) run; `train()` drives it."""

    def __init__(self, partition, level, out, seed, workers, cfg: TrainConfig, sac_cfg, archive_path, progress,
                 recipe: str | None = None):
        self.partition, self.level, self.seed, self.workers = partition, int(level), int(seed), int(workers)
        self.cfg, self.sac_cfg, self.recipe = cfg, sac_cfg, recipe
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
        self.learn_from: dict = {}  # key -> what its updates sample (prior.MixedBuffer), else its buffer
        self.owed: dict = {}  # staleness 1: key -> real curves of the last round whose updates are pending
        self.slices = 0  # ... and how many of their M slices were taken
        self.wait_s = 0.0  # seconds the learner waited for the rope workers (this session)
        self.loop: dict = {}
        self.rng = np.random.default_rng([seed, level, 11])

    # -- agents ----------------------------------------------------------------------------------
    def spaces(self, src, move) -> str:
        """The action space of the agent serving (src, move): the run's own, for every agent."""
        return self.cfg.action_space

    def agent(self, key):

        if key not in self.agents:
            self.agents[key] = sac.SAC(OBS_DIM, mdp.act_dim(self.cfg.action_space), self.sac_cfg, seed=agent_seed(self.seed, key))
            self.buffers[key] = sac.ReplayBuffer(OBS_DIM, mdp.act_dim(self.cfg.action_space), self.cfg.buffer_capacity,
                                                     seed=agent_seed(self.seed + 1, key))
            self.rolling.setdefault(key, deque(maxlen=self.cfg.rolling))
        return self.agents[key]

    def policy(self, deterministic: bool) -> Policy:
        def pol(obs, srcs, moves):
            keys = [agent_key(self.partition, s, m) for s, m in zip(srcs, moves)]
            out = np.empty((len(obs), mdp.act_dim(self.cfg.action_space)), np.float32)
            for k in set(keys):
                rows = [i for i, kk in enumerate(keys) if kk == k]
                out[rows] = self.agent(k).act(obs[rows], deterministic=deterministic).reshape(len(rows), -1)
            return out

        return pol

    # -- checkpoints -----------------------------------------------------------------------------
    def save_agents(self, which: str, keys=None) -> None:
        for k in keys if keys is not None else list(self.agents):
            util.save_torch(self.agents[k].state_dict(), self.dir / which / f"{k}.pt")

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
            "owed": dict(self.owed), "slices": self.slices,
        }
        util.save_torch(ck, self.dir / "checkpoint.pt")

    def load_checkpoint(self) -> None:
        path = self.dir / "checkpoint.pt"
        ck = util.torch_load(path, "checkpoint")
        if not isinstance(ck, dict) or ck.get("format") != "knot-skills-train-v1":
            raise ValueError(f"{path}: not a knot skills checkpoint")
        if ck.get("partition") != self.partition or ck.get("level") != self.level:
            raise ValueError(f"{path} is a partition {ck.get('partition')} level {ck.get('level')} run, "
                             f"not partition {self.partition} level {self.level}")
        try:
            self.step, self.episodes, self.invalid, self.eval_curves = (util.file_number(ck[k], k, 0, util.MAX_COUNT, True)
                                                                        for k in ("step", "episodes", "invalid", "eval_curves"))
            self.elapsed = util.file_number(ck["elapsed"], "elapsed", 0, 10**9)
            self.rng.bit_generator.state = json.loads(ck["rng"])
            self.best = {k: util.file_number(v, f"best.{k}", -1e9, 1e9) for k, v in ck["best"].items()}
            self.last_eval = json.loads(ck["last_eval"])
            for k, sd in ck["agents"].items():
                self.agent(k).load_state_dict(sd)
                self.rolling[k] = deque(ck["rolling"].get(k, []), maxlen=self.cfg.rolling)
            for k, sd in ck["buffers"].items():
                self.agent(k)
                self.buffers[k].load_state_dict(sd)
            self.owed = {k: util.file_number(n, f"owed.{k}", 0, util.MAX_COUNT, True) for k, n in ck.get("owed", {}).items()}
            self.slices = util.file_number(ck.get("slices", 0), "slices", 0, 100, True)
            for k in self.owed:
                self.agent(k)
        except (KeyError, TypeError, ValueError, RuntimeError, IndexError, AttributeError) as e:
            msg = " ".join(str(e).split())[:200]
            raise ValueError(f"{path}: damaged knot skills checkpoint ({type(e).__name__}: {msg})") from None

    # -- a run: start or resume, the rounds, the evaluations ---------------------------------------
    def _start(self, pool, out: Path) -> None:
        """A new run: its start archive (see `train`), config.json and an empty metrics.jsonl."""
        cfg, d, level, seed = self.cfg, self.dir, self.level, self.seed
        start = self.start if self.start is not None else level0_archive(pool, cfg.level0_variants, seed=seed, cap=cfg.archive_cap)
        start.save(d / "archive_start.npz")
        self.archive_start = start
        self.archive = Archive.load(d / "archive_start.npz", seed=seed)
        self.archive.cap = cfg.archive_cap
        config = {"partition": self.partition, "level": level, "seed": seed, "workers": self.workers,
                  "train": dataclasses.asdict(cfg), "sac": dataclasses.asdict(self.sac_cfg),
                  "obs_dim": OBS_DIM, "act_dim": mdp.act_dim(self.cfg.action_space), "rho_dim": RHO_DIM}
        if self.recipe is not None:
            config["recipe"] = self.recipe
        util.write_json(d / "config.json", config)
        util.write_text(d / "metrics.jsonl", "")

    def _resume(self) -> None:
        """Continue from checkpoint.pt with the run's own settings; metrics.jsonl loses the lines the
        killed segment wrote after the checkpoint, so that its steps never go backwards. The run's
        settings were read by `_precheck`."""
        d = self.dir
        self.load_checkpoint()
        self.archive_start = Archive.load(d / "archive_start.npz", seed=self.seed)
        self.archive = Archive.load(d / "archive.npz", seed=self.seed + self.step)
        metrics = d / "metrics.jsonl"
        lines = util.read_text(metrics, "metrics log", util.MAX_METRICS_BYTES).splitlines() if os.path.lexists(metrics) else []
        kept = [ln for ln in lines if _line_step(ln) <= self.step]
        util.write_text(metrics, "".join(ln + "\n" for ln in kept))

    def _precheck(self, out: Path, resuming: bool) -> None:
        """Read before any worker starts: a resumed run's config, or a new run's start archive
        (`self.start`; None: build one)."""
        prev = level_dir(out, self.level - 1) / "archive.npz"
        if resuming:
            self.cfg, self.sac_cfg = _saved_configs(self.dir)
        elif self.archive_path is None and self.level > 0 and not prev.exists():
            raise ValueError(f"level {self.level} starts from level {self.level - 1}'s archive: {prev} not found "
                             f"(train level {self.level - 1} first, or pass --archive)")
        path = self.archive_path if self.archive_path is not None else prev if self.level > 0 else None
        self.start = Archive.load(path, seed=self.seed) if path is not None and not resuming else None

    def _result(self, out, wall, interrupted) -> dict:
        total_updates = sum(a.n_updates for a in self.agents.values())
        return {
            "out": str(out), "dir": str(self.dir), "partition": self.partition, "level": self.level,
            "steps": self.step, "episodes": self.episodes, "invalid_episodes": self.invalid,
            "success_rate": self.last_eval.get("success_rate", 0.0),
            "best_success_rate": {k: v for k, v in self.best.items()},
            "rolling_success": {k: (float(np.mean(v)) if v else 0.0) for k, v in self.rolling.items()},
            "updates": total_updates,
            "curves_per_s": self.step / wall if wall > 0 else 0.0,
            "updates_per_s": total_updates / wall if wall > 0 else 0.0,
            "staleness": self.cfg.staleness,
            "loop": self.loop,  # the SAC loop alone: its curves, seconds, waits for the rope, updates
            "seconds": wall,
            "archive": {"states": len(self.archive.states()), "configurations": len(self.archive)} if hasattr(self, "archive") else {},
            "interrupted": interrupted,
        }

    def _collect(self, pool, rewards: Rewards) -> dict:
        """One round: n_envs episodes (some with random actions), archived, stored with their hindsight
        and symmetric copies. Returns {agent key: real curves it got}."""
        cfg = self.cfg
        goals = sample_goals(self.archive, self.partition, self.level, cfg.n_envs, self.rng)
        if self.step < cfg.random_steps:
            flags = np.ones(len(goals), bool)
        else:
            flags = self.rng.random(len(goals)) < cfg.random_frac
        eps = run_episodes(pool, [g[0] for g in goals], [g[1] for g in goals], self._mixed_policy(flags), cfg.M,
                           rewards=rewards, spaces=self.spaces)
        new: dict = {}
        for e, is_random in zip(eps, flags):
            self.step += len(e.actions) + (1 if e.outcome == "invalid" else 0)
            self.episodes += 1
            for j, ok in enumerate(e.ok):
                if ok and e.pdatas[j].n <= cfg.archive_max_crossings:
                    self.archive.add(e.pdatas[j], e.snapshots[j], e.points[j])
            if e.outcome == "invalid":
                self.invalid += 1
                continue
            key = agent_key(self.partition, e.src, e.move)
            new[key] = new.get(key, 0) + len(e.actions)
            self.agent(key)
            if not is_random:
                self.rolling[key].append(e.success)
            for f in mdp.with_images(e) if cfg.augment else [e]:
                self._store(f, rewards)
        return new

    def _run_loop(self, pool, steps, eval_set, rewards, metrics, t0, max_seconds):
        cfg = self.cfg
        prog = self.progress if callable(self.progress) else None  # the caller's display (`display.train_progress`)
        win_t, win_steps, win_upd = time.time(), self.step, sum(a.n_updates for a in self.agents.values())
        last_log = 0.0
        last_ck_t = time.time()
        next_eval = (self.step // cfg.eval_every + 1) * cfg.eval_every if cfg.eval_every > 0 else None
        next_ck = (self.step // cfg.checkpoint_every + 1) * cfg.checkpoint_every
        rates = (0.0, 0.0)
        t_start, first = time.time(), self.step
        upd0 = sum(a.n_updates for a in self.agents.values())
        while self.step < steps:
            if max_seconds is not None and time.time() - t0 > max_seconds:
                break
            if cfg.staleness == 0:
                for key, n in self._collect(_Rope(self, pool), rewards).items():
                    self._learn(key, n)
            else:  # the last round's updates, a slice while each step's curves run, then what is left
                new = self._collect(_Rope(self, pool, lambda: self._pay(1)), rewards)
                self._pay(cfg.M)
                self.owed, self.slices = new, 0
            now = time.time()
            self.loop = {"curves": self.step - first, "seconds": now - t_start, "wait_seconds": self.wait_s,
                         "updates": sum(a.n_updates for a in self.agents.values()) - upd0}
            if now - win_t >= 5.0:
                upd = sum(a.n_updates for a in self.agents.values())
                rates = ((self.step - win_steps) / (now - win_t), (upd - win_upd) / (now - win_t))
                win_t, win_steps, win_upd = now, self.step, upd
            roll = {k: float(np.mean(v)) for k, v in self.rolling.items() if v}
            if prog is not None:
                prog(self._shown(steps, rates, roll))
            if now - last_log >= cfg.log_seconds:
                last_log = now
                _jsonl(metrics, {"kind": "train", "time": now, "seconds": self.elapsed + now - t0, "step": self.step,
                                 "episodes": self.episodes, "curves_per_s": rates[0], "updates_per_s": rates[1],
                                 "rolling_success": roll, "alpha": {k: a.alpha for k, a in self.agents.items()},
                                 "buffer": {k: len(b) for k, b in self.buffers.items()},
                                 "archive_states": len(self.archive.states()), "archive_configurations": len(self.archive)})
            if next_eval is not None and self.step >= next_eval:
                next_eval += cfg.eval_every
                self._eval_and_keep_best(pool, eval_set, rewards, metrics, t0)
            if self.step >= next_ck or now - last_ck_t >= cfg.checkpoint_seconds:
                next_ck = (self.step // cfg.checkpoint_every + 1) * cfg.checkpoint_every
                last_ck_t = now
                self.save_checkpoint(self.elapsed + now - t0)
        if not self.last_eval or self.last_eval.get("step") != self.step:
            self._eval_and_keep_best(pool, eval_set, rewards, metrics, t0)
        if prog is not None:  # the last frame: the final step and evaluation
            prog(self._shown(steps, rates, {k: float(np.mean(v)) for k, v in self.rolling.items() if v}))

    def _pay(self, k: int) -> None:
        """Take the next `k` of the M slices of the owed updates (each agent's share of them exact)."""
        M, done = self.cfg.M, self.slices
        self.slices = min(M, done + k)
        for key, n in self.owed.items():
            part = n * self.slices // M - n * done // M
            if part > 0:
                self._learn(key, part)

    def _learn(self, key, curves: int) -> None:
        """The updates `curves` real curves earn agent `key`, from its buffer (or its prior mix)."""
        self.agents[key].update(self.learn_from.get(key, self.buffers[key]), env_steps=curves)

    def _shown(self, steps: int, rates, roll: dict) -> dict:
        """What a progress display shows of a training run."""
        return {"tag": f"{self.partition} level {self.level}", "step": self.step, "steps": steps, "rolling": roll,
                "curves_per_s": rates[0], "updates_per_s": rates[1], "archive_states": len(self.archive.states()),
                "eval": self.last_eval["success_rate"] if self.last_eval else None}

    def _use_prior(self, pool, fresh: bool) -> dict:
        """Prior data (prior.py): every agent with prior transitions learns from a prior.MixedBuffer;
        a new run (`fresh`) also counts the prior curves as real steps, offers their results to the
        archive, and warm-starts each agent's actor on its successes (TrainConfig.bc_steps; saved
        as DIR/bc/<agent>.pt). A resumed run keeps its agents and step count. Returns the summary
        for metrics.jsonl."""
        t0, cfg = time.time(), self.cfg
        draw = lambda n, rng: sample_goals(self.archive_start, self.partition, self.level, n, rng)  # noqa: E731
        args = prior.collect_args(cfg, self.partition, self.seed, self.level)
        data, info = prior.for_run(self.dir, pool, draw, args, fresh)
        for key, buf in data.buffers(self.seed).items():
            self.agent(key)
            self.learn_from[key] = prior.MixedBuffer(self.buffers[key], buf, cfg.prior_ratio)
        if fresh:
            self.step += data.curves
            for p, snap, pts in data.reached:
                if p.n <= cfg.archive_max_crossings:
                    self.archive.add(p, snap, pts)
            if cfg.bc_steps > 0:
                for i, (key, (o, a)) in enumerate(sorted(data.successes.items())):
                    info["bc"][key] = prior.bc_warm_start(self.agent(key), o, a, cfg.bc_steps, self.sac_cfg.batch_size,
                                                          self.sac_cfg.actor_lr, seed=self.seed * 1000 + 31 + i)
                self.save_agents("bc", sorted(data.successes))
        info["step"] = self.step
        info["seconds"] = time.time() - t0
        return info

    def _mixed_policy(self, random_rows: np.ndarray) -> Policy:
        """The agents' stochastic policy, with uniform random actions for the flagged episodes."""
        agents = self.policy(deterministic=False)

        def pol(obs, srcs, moves, idx=None):
            flags = random_rows[np.asarray(idx, dtype=int)]
            out = np.empty((len(obs), mdp.act_dim(self.cfg.action_space)), np.float32)
            if flags.any():
                out[flags] = self.rng.uniform(-1.0, 1.0, (int(flags.sum()), mdp.act_dim(self.cfg.action_space)))
            if (~flags).any():
                keep = np.nonzero(~flags)[0]
                out[keep] = agents(obs[keep], [srcs[i] for i in keep], [moves[i] for i in keep])
            return out

        pol.uses_index = True
        return pol

    def _store(self, e: Episode, rewards: Rewards) -> None:
        """An episode's transitions into its agent's buffer, and its hindsight copies into theirs."""
        key = agent_key(self.partition, e.src, e.move)
        self.agent(key)
        self.buffers[key].add(*episode_transitions(e, rewards))
        if self.cfg.her:
            for m, trans in her_copies(e, rewards):
                k2 = agent_key(self.partition, e.src, m)
                self.agent(k2)
                self.buffers[k2].add(*trans)

    def _eval_and_keep_best(self, pool, eval_set, rewards, metrics, t0):
        res = evaluate_goals(pool, eval_set, self.policy(deterministic=True), self.cfg.M, rewards, self.partition,
                             spaces=self.spaces)
        self.eval_curves += res["curves"]
        res["step"] = self.step
        self.last_eval = res
        improved = [k for k, v in res["per_agent"].items() if k in self.agents and (k not in self.best or v > self.best[k])]
        for k in improved:
            self.best[k] = res["per_agent"][k]
        self.save_agents("best", improved)
        _jsonl(metrics, {"kind": "eval", "time": time.time(), "seconds": self.elapsed + time.time() - t0, **res,
                         "improved": improved})


class _Rope:
    """The rope pool as the training loop sees it: it counts the seconds the learner waits for the
    curves, and with `work` (the overlapped loop) starts the curves, works, then waits for them."""

    def __init__(self, trainer: Trainer, pool, work=None):
        self.trainer, self.pool, self.work = trainer, pool, work

    def run(self, jobs) -> list:
        submit = getattr(self.pool, "submit", None) if self.work is not None else None
        pending = submit(jobs) if submit is not None else None
        if self.work is not None:
            self.work()  # a pool that cannot start curves early: the same work, before them
        t = time.perf_counter()
        res = pending() if pending is not None else self.pool.run(jobs)
        self.trainer.wait_s += time.perf_counter() - t
        return res


def _jsonl(path: Path, obj: dict) -> None:
    util.append_line(path, json.dumps(obj, default=float))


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
    progress=None,
    max_seconds: float | None = None,
    pool=None,
    recipe: str | None = None,
) -> dict:
    """Train the agents of `partition` on `level` for `steps` real curves (hindsight copies and
    evaluation curves not counted) and write DIR/level{K}/ (see the module docstring).

    archive: the .npz to start from; default: level 0 builds its own (straight rope + random-curve
    variants), level k > 0 reads DIR/level{k-1}/archive.npz. resume: continue DIR/level{K}/checkpoint.pt
    up to `steps` in total (a run stops after the round of n_envs episodes that reaches `steps`, so it can
    overrun by up to n_envs x M - 1 curves). max_seconds: stop (saving everything) after this much wall time.
    progress: called with a dict of what a display shows (`display.train_progress`) after every round.
    pool: a rope worker pool to use (e.g. `cluster.RayPool`); the caller keeps and closes it.
    recipe: the recipe file the settings came from, recorded in config.json.
    Ctrl-C / SIGTERM save a checkpoint and return with 'interrupted': True.
    Returns {'out', 'steps', 'success_rate' (last evaluation), 'best_success_rate', 'curves_per_s',
    'updates_per_s', 'episodes', 'archive', 'interrupted', ...}."""
    cfg = cfg or TrainConfig()
    sac_cfg = sac_cfg or sac.SACConfig()
    check_args(partition, level, steps, workers, cfg)
    tr = Trainer(partition, level, Path(out), seed, workers, cfg, sac_cfg, archive, progress,
                 None if recipe is None else str(recipe))
    if (tr.dir / "checkpoint.pt").exists() and not resume:
        raise ValueError(f"{tr.dir} already holds a run: pass --resume to continue it or choose another --out")
    resumed = resume and (tr.dir / "checkpoint.pt").exists()
    tr._precheck(Path(out), resumed)
    tr.dir.mkdir(parents=True, exist_ok=True)
    own_pool = pool is None
    pool = rope_sim.Pool(workers) if own_pool else pool
    interrupted = False
    t0 = time.time()
    with util.as_ctrl_c(signal.SIGTERM):  # SIGTERM saves and stops as Ctrl-C does
        try:
            tr._resume() if resumed else tr._start(pool, Path(out))
            if tr.cfg.torch_threads > 0:
                torch.set_num_threads(tr.cfg.torch_threads)
            eval_set = eval_goals(tr.archive_start, partition, level, tr.cfg.eval_episodes)
            for src, m in goal_space(tr.archive_start, partition, level):
                tr.agent(agent_key(partition, src, m))
            if tr.cfg.prior_curves > 0:
                _jsonl(tr.dir / "metrics.jsonl", {"kind": "prior", **tr._use_prior(pool, fresh=not resumed)})
            tr._run_loop(pool, steps, eval_set, tr.cfg.rewards, tr.dir / "metrics.jsonl", t0, max_seconds)
        except KeyboardInterrupt:
            interrupted = True
        except BaseException:
            if own_pool:
                pool.terminate()
            raise
    wall = tr.elapsed + (time.time() - t0)
    try:
        if hasattr(tr, "archive"):
            tr.save_checkpoint(wall)
            if not tr.best:  # no evaluation happened yet: last is the best we have
                tr.save_agents("best")
        result = tr._result(out, wall, interrupted)
        _jsonl(tr.dir / "metrics.jsonl", {"kind": "end", **result})
    finally:
        if own_pool:  # a pool passed in is the caller's to close
            pool.terminate() if interrupted else pool.close()
    return result


def _check_config(cfg: TrainConfig) -> None:
    mdp.check_action_space(cfg.action_space)
    for name in ("random_frac", "prior_ratio"):
        if not 0.0 <= getattr(cfg, name) <= 1.0:
            raise ValueError(f"{name}={getattr(cfg, name)} must be in [0, 1]")
    for name, lo in (("checkpoint_seconds", 1e-9), ("log_seconds", 0.0)):  # log_seconds 0: a line every round
        if not lo <= getattr(cfg, name) <= util.MAX_DURATION_S:
            raise ValueError(f"{name}={getattr(cfg, name)} must be {'> 0' if lo else '>= 0'} and at most "
                             f"{util.MAX_DURATION_S:,} s")
    for name, lo, hi in (("M", 1, 100), ("n_envs", 1, 4096), ("buffer_capacity", 1, 5 * 10**6), ("eval_episodes", 1, 10**5),
                         ("archive_cap", 1, 10**6), ("checkpoint_every", 1, 10**12), ("rolling", 1, 10**6), ("torch_threads", 0, 1024),
                         ("random_steps", 0, util.MAX_COUNT), ("eval_every", 0, util.MAX_COUNT), ("level0_variants", 0, 10**6),
                         ("archive_max_crossings", 0, 50), ("prior_curves", 0, 10**8), ("bc_steps", 0, 10**8),
                         ("staleness", 0, 1)):
        if not lo <= getattr(cfg, name) <= hi:
            raise ValueError(f"{name}={getattr(cfg, name)} must be in [{lo}, {hi:,}]")


def check_args(partition, level, steps, workers, cfg: TrainConfig) -> None:
    level_sources(partition, level)
    _check_config(cfg)
    if steps < 1:
        raise ValueError(f"steps={steps} must be >= 1")
    if workers < 1:
        raise ValueError(f"workers={workers} must be >= 1")


# settings earlier versions had, at the value that means "off": a run that had it off resumes
RETIRED = {"move_frame": False, "explore": "uniform", "warm_start": False, "augment_rotations": False}


def config_from_dict(d: dict) -> TrainConfig:
    """The TrainConfig a run's config.json recorded (ValueError for a setting this version lacks)."""
    d = dict(d)
    for k, off in RETIRED.items():
        if k in d and d.pop(k) != off:
            raise ValueError(f"it was trained with {k}, which this version no longer has")
    return util.typed_dataclass(TrainConfig, d, "train")


def _saved_configs(d: Path):
    """(TrainConfig, SACConfig) of the run in level folder d, from its config.json (ValueError naming it)."""
    saved = read_config(d)
    try:
        cfg = config_from_dict(saved["train"])
        sac_cfg = sac.config_from_dict(util.check_types(sac.SACConfig, saved["sac"], "sac", unknown_ok=True))
        _check_config(cfg)
    except (KeyError, TypeError, ValueError) as e:
        raise ValueError(f"{d / 'config.json'}: not this version's training config ({util.one_line(e)})") from None
    return cfg, sac_cfg


def _line_step(line: str) -> float:
    """The training step a metrics.jsonl line was written at (inf for a damaged line: dropped)."""
    try:
        rec = json.loads(line)
        return float(rec.get("step", rec.get("steps", 0)))
    except (ValueError, AttributeError, TypeError):
        return float("inf")


# ---------------------------------------------------------------------------------------------
# what a run's archive holds (`knot archive`)
# ---------------------------------------------------------------------------------------------


def archive_summary(path) -> dict:
    """What an archive (an .npz, or a run folder holding archive.npz) contains."""
    path = Path(path)
    if path.is_dir():
        cands = [path / "archive.npz"] + [d / "archive.npz" for d in level_dirs(path)[::-1]]
        found = [c for c in cands if c.is_file()]
        if not found:
            raise ValueError(f"{path}: no archive.npz here or in its level folders")
        path = found[0]
    s = Archive.load(path).summary()
    s["path"] = str(path)
    return s
