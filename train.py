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


def check_run_dir(out, level: int, resume: bool, force: bool) -> Path:
    """`knot train`'s level folder OUT/levelK, checked before any work (util.BadInput otherwise): with
    `resume` it holds a checkpoint; without, it is new or empty, or `force` (the caller clears it)."""
    d = level_dir(out, level)
    held = os.path.lexists(d / "checkpoint.pt")  # a FIFO or a device there is refused when it is read
    if resume and (force or not held):
        raise util.BadInput("--resume and --force: continue the run, or clear it and start again, not both" if force
                            else f"--resume: {d} holds no checkpoint.pt to continue; leave out --resume to start a new run")
    if not resume and held and not force:
        raise util.BadInput(f"{d} already holds a run: pass --resume to continue it, --force to clear it, or choose "
                            "another --out")
    return d if resume else util.check_fresh_dir(d, force, "--out level folder")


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
        self.learn_from: dict = {}  # key -> what its updates sample (prior.MixedBuffer), else its buffer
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
        except (KeyError, TypeError, ValueError, RuntimeError, IndexError, AttributeError) as e:
            msg = " ".join(str(e).split())[:200]
            raise ValueError(f"{path}: damaged knot skills checkpoint ({type(e).__name__}: {msg})") from None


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
    tr = _Trainer(partition, level, Path(out), seed, workers, cfg, sac_cfg, archive, progress)
    tr.recipe = None if recipe is None else str(recipe)
    if (tr.dir / "checkpoint.pt").exists() and not resume:
        raise ValueError(f"{tr.dir} already holds a run: pass --resume to continue it or choose another --out")
    resumed = resume and (tr.dir / "checkpoint.pt").exists()
    _precheck(tr, Path(out), resumed)
    tr.dir.mkdir(parents=True, exist_ok=True)
    old_term = _sigterm_as_ctrl_c()
    own_pool = pool is None
    pool = rope_sim.Pool(workers) if own_pool else pool
    interrupted = False
    t0 = time.time()
    try:
        _resume(tr) if resumed else _start(tr, pool, Path(out))
        if tr.cfg.torch_threads > 0:
            torch.set_num_threads(tr.cfg.torch_threads)
        eval_set = eval_goals(tr.archive_start, partition, level, tr.cfg.eval_episodes)
        for src, m in goal_space(tr.archive_start, partition, level):
            tr.agent(agent_key(partition, src, m))
        if tr.cfg.prior_curves > 0:
            draw = lambda n, rng: sample_goals(tr.archive_start, partition, level, n, rng)  # noqa: E731
            _jsonl(tr.dir / "metrics.jsonl", {"kind": "prior", **prior.attach(tr, pool, draw, fresh=not resumed)})
        _run_loop(tr, pool, steps, eval_set, tr.cfg.rewards, tr.dir / "metrics.jsonl", t0, max_seconds)
    except KeyboardInterrupt:
        interrupted = True
    except BaseException:
        if own_pool:
            pool.terminate()
        raise
    finally:
        _restore_sigterm(old_term)
    wall = tr.elapsed + (time.time() - t0)
    try:
        if hasattr(tr, "archive"):
            tr.save_checkpoint(wall)
            if not tr.best:  # no evaluation happened yet: last is the best we have
                tr.save_agents("best")
        result = _result(tr, out, wall, interrupted)
        _jsonl(tr.dir / "metrics.jsonl", {"kind": "end", **result})
    finally:
        if own_pool:  # a pool passed in is the caller's to close
            pool.terminate() if interrupted else pool.close()
    return result


def _check_config(cfg: TrainConfig) -> None:
    mdp.check_action_space(cfg.action_space)
    if not 0.0 <= cfg.random_frac <= 1.0:
        raise ValueError(f"random_frac={cfg.random_frac} must be in [0, 1]")
    if not cfg.checkpoint_seconds > 0:
        raise ValueError(f"checkpoint_seconds={cfg.checkpoint_seconds} must be > 0")
    for name, lo, hi in (("M", 1, 100), ("n_envs", 1, 4096), ("buffer_capacity", 1, 10**8), ("eval_episodes", 1, 10**5),
                         ("archive_cap", 1, 10**6), ("checkpoint_every", 1, 10**12), ("rolling", 1, 10**6), ("torch_threads", 0, 1024)):
        if not lo <= getattr(cfg, name) <= hi:
            raise ValueError(f"{name}={getattr(cfg, name)} must be in [{lo}, {hi:,}]")


def check_args(partition, level, steps, workers, cfg: TrainConfig) -> None:
    level_sources(partition, level)
    _check_config(cfg)
    if steps < 1:
        raise ValueError(f"steps={steps} must be >= 1")
    if workers < 1:
        raise ValueError(f"workers={workers} must be >= 1")


def _sigterm_as_ctrl_c():
    """SIGTERM behaves like Ctrl-C (save and exit cleanly); returns the old handler."""
    try:
        return signal.signal(signal.SIGTERM, lambda *a: (_ for _ in ()).throw(KeyboardInterrupt()))
    except ValueError:  # not the main thread
        return None


def _restore_sigterm(old) -> None:
    if old is not None:
        try:
            signal.signal(signal.SIGTERM, old)
        except ValueError:
            pass


def _start(tr: _Trainer, pool, out: Path) -> None:
    """A new run: its start archive (see `train`), config.json and an empty metrics.jsonl."""
    cfg, d, level, seed = tr.cfg, tr.dir, tr.level, tr.seed
    start = tr.start if tr.start is not None else level0_archive(pool, cfg.level0_variants, seed=seed, cap=cfg.archive_cap)
    start.save(d / "archive_start.npz")
    tr.archive_start = start
    tr.archive = Archive.load(d / "archive_start.npz", seed=seed)
    tr.archive.cap = cfg.archive_cap
    config = {"partition": tr.partition, "level": level, "seed": seed, "workers": tr.workers,
              "train": dataclasses.asdict(cfg), "sac": dataclasses.asdict(tr.sac_cfg),
              "obs_dim": OBS_DIM, "act_dim": mdp.act_dim(tr.cfg.action_space), "rho_dim": RHO_DIM}
    if tr.recipe is not None:
        config["recipe"] = tr.recipe
    util.write_json(d / "config.json", config)
    util.write_text(d / "metrics.jsonl", "")


MAX_METRICS_BYTES = 256 * 2**20  # one line per evaluation and per stage: a long run writes a few MB


def _resume(tr: _Trainer) -> None:
    """Continue from checkpoint.pt with the run's own settings; metrics.jsonl loses the lines the
    killed segment wrote after the checkpoint, so that its steps never go backwards. The run's
    settings were read by `_precheck`."""
    d = tr.dir
    tr.load_checkpoint()
    tr.archive_start = Archive.load(d / "archive_start.npz", seed=tr.seed)
    tr.archive = Archive.load(d / "archive.npz", seed=tr.seed + tr.step)
    metrics = d / "metrics.jsonl"
    lines = util.read_text(metrics, "metrics log", MAX_METRICS_BYTES).splitlines() if os.path.lexists(metrics) else []
    kept = [ln for ln in lines if _line_step(ln) <= tr.step]
    util.write_text(metrics, "".join(ln + "\n" for ln in kept))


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


def _precheck(tr: _Trainer, out: Path, resuming: bool) -> None:
    """Read before any worker starts: a resumed run's config, or a new run's start archive (`tr.start`, None: build one)."""
    prev = level_dir(out, tr.level - 1) / "archive.npz"
    if resuming:
        tr.cfg, tr.sac_cfg = _saved_configs(tr.dir)
    elif tr.archive_path is None and tr.level > 0 and not prev.exists():
        raise ValueError(f"level {tr.level} starts from level {tr.level - 1}'s archive: {prev} not found "
                         f"(train level {tr.level - 1} first, or pass --archive)")
    path = tr.archive_path if tr.archive_path is not None else prev if tr.level > 0 else None
    tr.start = Archive.load(path, seed=tr.seed) if path is not None and not resuming else None


def _line_step(line: str) -> float:
    """The training step a metrics.jsonl line was written at (inf for a damaged line: dropped)."""
    try:
        rec = json.loads(line)
        return float(rec.get("step", rec.get("steps", 0)))
    except (ValueError, AttributeError, TypeError):
        return float("inf")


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
    }


def _collect(tr: _Trainer, pool, rewards: Rewards) -> dict:
    """One round: n_envs episodes (some with random actions), archived, stored with their hindsight
    and symmetric copies. Returns {agent key: real curves it got}."""
    cfg = tr.cfg
    goals = sample_goals(tr.archive, tr.partition, tr.level, cfg.n_envs, tr.rng)
    if tr.step < cfg.random_steps:
        flags = np.ones(len(goals), bool)
    else:
        flags = tr.rng.random(len(goals)) < cfg.random_frac
    eps = run_episodes(pool, [g[0] for g in goals], [g[1] for g in goals], _mixed_policy(tr, flags), cfg.M,
                       rewards=rewards, spaces=tr.spaces)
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
        key = agent_key(tr.partition, e.src, e.move)
        new[key] = new.get(key, 0) + len(e.actions)
        tr.agent(key)
        if not is_random:
            tr.rolling[key].append(e.success)
        for f in mdp.with_images(e) if cfg.augment else [e]:
            _store(tr, f, rewards)
    return new


def _run_loop(tr: _Trainer, pool, steps, eval_set, rewards, metrics, t0, max_seconds):
    cfg = tr.cfg
    prog = tr.progress if callable(tr.progress) else None  # the caller's display (`display.train_progress`)
    win_t, win_steps, win_upd = time.time(), tr.step, sum(a.n_updates for a in tr.agents.values())
    last_log = 0.0
    last_ck_t = time.time()
    next_eval = (tr.step // cfg.eval_every + 1) * cfg.eval_every if cfg.eval_every > 0 else None
    next_ck = (tr.step // cfg.checkpoint_every + 1) * cfg.checkpoint_every
    rates = (0.0, 0.0)
    while tr.step < steps:
        if max_seconds is not None and time.time() - t0 > max_seconds:
            break
        for key, n in _collect(tr, pool, rewards).items():
            tr.agents[key].update(tr.learn_from.get(key, tr.buffers[key]), env_steps=n)
        now = time.time()
        if now - win_t >= 5.0:
            upd = sum(a.n_updates for a in tr.agents.values())
            rates = ((tr.step - win_steps) / (now - win_t), (upd - win_upd) / (now - win_t))
            win_t, win_steps, win_upd = now, tr.step, upd
        roll = {k: float(np.mean(v)) for k, v in tr.rolling.items() if v}
        if prog is not None:
            prog(_shown(tr, steps, rates, roll))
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
    if prog is not None:  # the last frame: the final step and evaluation
        prog(_shown(tr, steps, rates, {k: float(np.mean(v)) for k, v in tr.rolling.items() if v}))


def _shown(tr: _Trainer, steps: int, rates, roll: dict) -> dict:
    """What a progress display shows of a training run."""
    return {"tag": f"{tr.partition} level {tr.level}", "step": tr.step, "steps": steps, "rolling": roll,
            "curves_per_s": rates[0], "updates_per_s": rates[1], "archive_states": len(tr.archive.states()),
            "eval": tr.last_eval["success_rate"] if tr.last_eval else None}


def _mixed_policy(tr: _Trainer, random_rows: np.ndarray) -> Policy:
    """The agents' stochastic policy, with uniform random actions for the flagged episodes."""
    agents = tr.policy(deterministic=False)

    def pol(obs, srcs, moves, idx=None):
        flags = random_rows[np.asarray(idx, dtype=int)]
        out = np.empty((len(obs), mdp.act_dim(tr.cfg.action_space)), np.float32)
        if flags.any():
            out[flags] = tr.rng.uniform(-1.0, 1.0, (int(flags.sum()), mdp.act_dim(tr.cfg.action_space)))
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
    tr.buffers[key].add(*episode_transitions(e, rewards))
    if tr.cfg.her:
        for m, trans in her_copies(e, rewards):
            k2 = agent_key(tr.partition, e.src, m)
            tr.agent(k2)
            tr.buffers[k2].add(*trans)


def _eval_and_keep_best(tr: _Trainer, pool, eval_set, rewards, metrics, t0):
    res = evaluate_goals(pool, eval_set, tr.policy(deterministic=True), tr.cfg.M, rewards, tr.partition,
                         spaces=tr.spaces)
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
