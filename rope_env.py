"""The skill MDP as a `gymnasium.Env`, for libraries that expect one (one rope, in-process).

It steps with `mdp.advance`, the same step function as the batched episodes of training and
planning, so the two cannot drift apart. Only this module (and bench.py) imports gymnasium.
"""
from __future__ import annotations

import gymnasium as gym
import numpy as np

import mdp
import rope_sim
from archive import Archive, level_sources, sample_goals
from train import TrainConfig


class RopeEnv(gym.Env):
    """obs = eta(q) ++ rho(A) (mdp.OBS_DIM floats), action in [-1, 1]^4, decoded in `cfg.action_space`
    (mdp.ACTION_SPACES; "curve": `mdp.action_to_curve`); in [-1, 1]^5 for "two-hand"
    (`mdp.two_hand_action_to_curve`).

    reset(options={'start': mdp.Start, 'move': move}) sets the goal explicitly; otherwise the goal is
    drawn uniformly from the level's transitions with a stored source and the start uniformly from
    the source's configurations in `archive` (default: the straight rope only).
    Rewards and M come from `cfg` (a train.TrainConfig); terminated on any topology change,
    truncated (not terminated) after M curves; info has 'pdata', 'outcome', 'is_success', 'curve'.
    An unstable simulation step ends the episode with truncated=True and info['invalid'] = True."""

    metadata = {"render_modes": []}

    def __init__(self, archive: Archive | None = None, partition: str = "C", level: int = 0,
                 cfg: TrainConfig | None = None, sim: rope_sim.RopeSim | None = None):
        super().__init__()
        cfg = cfg or TrainConfig()
        self.sim = sim or rope_sim.RopeSim()
        if archive is None:
            archive = Archive(cap=1)
            snap = self.sim.reset()
            pts = self.sim.points()
            archive.add(mdp.crossings(pts)[0], snap, pts)
        self.archive, self.partition, self.level = archive, partition, int(level)
        self.M, self.rewards = cfg.M, cfg.rewards
        self.space = mdp.check_action_space(cfg.action_space)
        level_sources(partition, level)
        self.observation_space = gym.spaces.Box(-50.0, 50.0, (mdp.OBS_DIM,), np.float32)  # scaled points: |xy| < 2, z < 25
        self.action_space = gym.spaces.Box(-1.0, 1.0, (mdp.act_dim(self.space),), np.float32)
        self.episode: mdp.Episode | None = None

    def _obs(self, params) -> np.ndarray:
        _, points, _ = self.episode.current()
        return mdp.make_obs(points, self.episode.move, params)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        options = options or {}
        if "start" in options:
            start, move = options["start"], options["move"]
        else:
            start, move = sample_goals(self.archive, self.partition, self.level, 1, self.np_random)[0]
        self.episode = mdp.Episode(src=start.pdata, move=move, target=mdp.target_of(start.pdata, move), start=start,
                                   action_space=self.space)
        return self._obs(start.params), {"pdata": start.pdata, "target": self.episode.target, "move": move}

    def step(self, action):
        e = self.episode
        if e is None:
            raise RuntimeError("call reset() before step()")
        if e.done:
            raise RuntimeError("the episode has ended: call reset()")
        snap, points, pre_params = e.current()
        obs = mdp.make_obs(points, e.move, pre_params)
        curve = mdp.to_curve(action, obs, self.space)
        a = np.clip(np.asarray(action, dtype=np.float32).reshape(mdp.act_dim(self.space)), -1.0, 1.0)
        r = rope_sim.run_curve(self.sim, snap, curve)
        mdp.advance(e, obs, a, curve, r, self.M, self.rewards)
        if e.outcome == "invalid":
            return self._obs(pre_params), 0.0, False, True, {"invalid": True, "curve": curve, "outcome": "invalid",
                                                           "is_success": False, "pdata": e.src}
        p = e.pdatas[-1]
        # after a topology change the move's segment indices no longer apply: keep the pre-step rho
        params = e.params[-1] if p == e.src else pre_params
        outcome = "stay" if e.outcome == "running" else e.outcome
        info = {"pdata": p, "outcome": outcome, "is_success": outcome == "goal", "curve": curve,
                "snapshot": e.snapshots[-1], "invalid": False}
        return self._obs(params), e.rewards[-1], outcome in ("goal", "other"), outcome == "timeout", info
