"""The overlapped training loop (TrainConfig.staleness = 1): the learner takes the last round's
updates while the rope workers simulate the next round's curves. Real training runs on the real
simulator, tiny networks."""
from __future__ import annotations

import numpy as np
import pytest
import torch

import mdp
import sac
import train
import util


def _tiny(staleness: int):
    cfg = train.TrainConfig(n_envs=4, random_steps=40, eval_every=0, eval_episodes=4, checkpoint_every=10**6,
                            level0_variants=4, buffer_capacity=5000, log_seconds=1.0, M=4, staleness=staleness)
    sac_cfg = sac.SACConfig(hidden=(32, 32), learning_starts=1, batch_size=32, utd=2.0)
    return cfg, sac_cfg


def _run(tmp_path, name, staleness, workers, monkeypatch, steps=160):
    """A run, and per round: (updates taken before it started, curves it brought)."""
    rounds = []
    collect = train.Trainer._collect

    def recorded(self, pool, rewards):
        before = sum(a.n_updates for a in self.agents.values())
        new = collect(self, pool, rewards)
        rounds.append((before, sum(new.values())))
        return new

    monkeypatch.setattr(train.Trainer, "_collect", recorded)
    cfg, sac_cfg = _tiny(staleness)
    res = train.train("C", 0, steps=steps, workers=workers, seed=3, out=tmp_path / name, cfg=cfg, sac_cfg=sac_cfg,
                      progress=False)
    monkeypatch.setattr(train.Trainer, "_collect", collect)
    return res, rounds


def _checkpoint(tmp_path, name) -> dict:
    return util.torch_load(tmp_path / name / "level0" / "checkpoint.pt", "checkpoint")


def test_the_overlapped_loop_lags_by_one_round_at_most(tmp_path, monkeypatch):
    """Sequential: before round r, every update owed for rounds < r is taken. Overlapped: exactly
    those for rounds < r - 1 (the last round's are taken while round r runs)."""
    _, seq = _run(tmp_path, "seq", 0, 1, monkeypatch)
    _, ovl = _run(tmp_path, "ovl", 1, 1, monkeypatch)
    for rounds, lag in ((seq, 0), (ovl, 1)):
        curves = np.cumsum([0] + [c for _, c in rounds])
        assert len(rounds) >= 6
        for r, (before, _) in enumerate(rounds):
            assert before == 2 * curves[max(r - lag, 0)], (lag, r, rounds)


def test_the_overlapped_loop_is_deterministic_across_pools_and_learns(tmp_path, monkeypatch):
    r1, rounds1 = _run(tmp_path, "a", 1, 1, monkeypatch)
    r2, rounds2 = _run(tmp_path, "b", 1, 2, monkeypatch)  # two rope worker processes, curves started early
    assert rounds1 == rounds2 and r1["updates"] == r2["updates"] > 0
    assert 0.0 <= r2["loop"]["wait_seconds"] <= r2["loop"]["seconds"] and r2["staleness"] == 1
    assert r2["loop"]["curves"] == r2["steps"] and r2["loop"]["updates"] == r2["updates"]
    a, b = _checkpoint(tmp_path, "a"), _checkpoint(tmp_path, "b")
    for k, v in a["agents"]["G0"]["actor"].items():
        assert torch.equal(v, b["agents"]["G0"]["actor"][k]), k
    assert a["owed"] == b["owed"] and a["owed"]  # the last round's updates wait in the checkpoint
    # its critic fits its own replay data better than an untrained one (the loss falls)
    _, sac_cfg = _tiny(1)
    trained, fresh = (sac.SAC(mdp.OBS_DIM, mdp.act_dim("curve"), sac_cfg, seed=3) for _ in range(2))
    trained.load_state_dict(a["agents"]["G0"])
    buf = sac.ReplayBuffer(mdp.OBS_DIM, mdp.act_dim("curve"), 5000)
    buf.load_state_dict(a["buffers"]["G0"])
    batch = tuple(x.copy() for x in buf.sample(len(buf)))
    assert trained.gradient_step(batch)["critic_loss"] < fresh.gradient_step(batch)["critic_loss"]


def test_a_staleness_past_one_is_refused():
    with pytest.raises(ValueError, match="staleness"):
        train.check_args("C", 0, 10, 1, train.TrainConfig(staleness=2))
