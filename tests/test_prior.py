"""Prior data (prior.py): hindsight labels of random curves, determinism, the BC warm start, and
the trainer with prior data end to end on the real simulator."""
from __future__ import annotations

import json
import shutil

import numpy as np
import pytest
import torch

import archive
import mdp
import prior
import sac
import skills
import topology
import train

REWARDS = mdp.Rewards(1.0, -0.05, -0.25)


@pytest.fixture(scope="module")
def arch(pool):
    return archive.level0_archive(pool, 16, seed=0)


def _collect(pool, arch, n=48, seed=(0, 0)):
    draw = lambda k, rng: archive.sample_goals(arch, "C", 0, k, rng)  # noqa: E731
    return prior.collect(pool, draw, n, REWARDS, "C", list(seed))


@pytest.fixture(scope="module")
def data(pool, arch):
    return _collect(pool, arch)


def test_labels_are_the_moves_topology_computes(data):
    assert data.curves == 48 and data.success_curves > 0 and data.labels
    by_pair: dict = {}
    for src, move, achieved in data.labels:
        assert topology.apply_move(src, move) == achieved
        by_pair.setdefault((src, achieved), []).append(move)
    for (src, achieved), moves in by_pair.items():
        legal = mdp.successor_moves(src)[achieved]
        assert set(legal) <= set(moves), "every legal move yielding the achieved state is a label"
        assert set(moves) <= set(legal)
    obs, act = data.successes["G0"]
    assert len(obs) == len(data.labels) == sum(data.by_type.values())
    assert obs.shape[1] == mdp.OBS_DIM and act.shape[1] == mdp.ACT_DIM and np.abs(act).max() <= 1.0
    o, a, r, nxt, term = data.transitions["G0"]
    assert len(o) == len(a) == len(r) == len(nxt) == len(term) > len(obs)
    assert (r == REWARDS.goal).sum() == len(obs) and np.isin(r, np.float32([1.0, -0.05, -0.25])).all()
    assert (term[r == np.float32(REWARDS.stay)] == 0).all() and (term[r != np.float32(REWARDS.stay)] == 1).all()


def test_labels_go_to_the_agent_serving_their_move(pool, arch):
    """Partition A: a hindsight label of another move type goes to that type's agent (as train.Trainer._store
    routes hindsight copies), so each agent's successes are of its own type."""
    draw = lambda k, rng: archive.sample_goals(arch, "A", 0, k, rng)  # noqa: E731
    d = prior.collect(pool, draw, 48, REWARDS, "A", [0, 0])
    assert d.successes and set(d.successes) <= set(mdp.MOVE_TYPES)
    counts = {k: len(v[0]) for k, v in d.successes.items()}
    assert counts == {t: n for t, n in d.by_type.items() if n}


def test_collection_is_deterministic_under_a_seed(pool, arch, data):
    again = _collect(pool, arch)
    assert [(s.compact(), str(m), t.compact()) for s, m, t in again.labels] == \
        [(s.compact(), str(m), t.compact()) for s, m, t in data.labels]
    for x, y in zip(again.transitions["G0"], data.transitions["G0"]):
        np.testing.assert_array_equal(x, y)
    other = _collect(pool, arch, n=16, seed=(1, 0))
    assert not np.array_equal(other.transitions["G0"][1][:16], data.transitions["G0"][1][:16])


def test_a_policy_replaces_the_random_curves(pool, arch, data):
    """`policy` (for rounds of goal-conditioned supervised learning) acts instead of the uniform
    curves; the random one given explicitly is the default, and the goal curves are counted."""
    draw = lambda k, rng: archive.sample_goals(arch, "C", 0, k, rng)  # noqa: E731
    same = prior.collect(pool, draw, 48, REWARDS, "C", [0, 0], policy=mdp.random_policy)
    np.testing.assert_array_equal(same.transitions["G0"][1], data.transitions["G0"][1])
    assert same.goal_curves == data.goal_curves <= data.success_curves
    fixed = np.float32([0.1, 0.4, -0.3, 0.5])
    const = lambda rngs: (lambda obs, srcs, moves, idx=None: np.tile(fixed, (len(obs), 1)))  # noqa: E731
    got = prior.collect(pool, draw, 16, REWARDS, "C", [0, 0], augment=False, policy=const)
    np.testing.assert_array_equal(got.transitions["G0"][1], np.tile(fixed, (len(got.transitions["G0"][1]), 1)))


def test_bc_raises_the_log_likelihood_of_the_successes(data):
    obs, act = data.successes["G0"]
    agent = sac.SAC(mdp.OBS_DIM, mdp.ACT_DIM, sac.SACConfig(hidden=(32, 32)), seed=0)
    info = prior.bc_warm_start(agent, obs, act, steps=200, batch=32, lr=3e-3, seed=0, holdout=0.0)
    assert info["loglik_train_after"] > info["loglik_train_before"] + 0.5
    with torch.no_grad():
        ll = prior.log_likelihood(agent.actor, torch.from_numpy(obs), torch.from_numpy(act)).mean()
    assert abs(float(ll) - info["loglik_train_after"]) < 1e-4


def test_the_resume_cache_holds_the_transitions_and_refuses_others(tmp_path, data):
    path = tmp_path / "prior.npz"
    prior.save_cache(path, "settings A", data)
    back = prior.load_cache(path, "settings A")
    assert (back.curves, back.invalid, back.success_curves, back.by_type) == \
        (data.curves, data.invalid, data.success_curves, data.by_type)
    assert set(back.transitions) == set(data.transitions)
    for k in data.transitions:
        for x, y in zip(back.transitions[k], data.transitions[k]):
            np.testing.assert_array_equal(x, y)
    assert prior.load_cache(path, "settings B") is None  # made under other settings: collect again
    assert prior.load_cache(tmp_path / "missing.npz", "settings A") is None
    path.write_bytes(path.read_bytes()[:100])  # damaged
    assert prior.load_cache(path, "settings A") is None


def test_mixed_buffer_draws_the_ratio_from_each():
    on, pr = sac.ReplayBuffer(3, 1, 10, seed=0), sac.ReplayBuffer(3, 1, 10, seed=1)
    mix = prior.MixedBuffer(on, pr, 0.25)
    pr.add(np.ones((4, 3)), np.ones((4, 1)), np.ones(4), np.ones((4, 3)), np.ones(4))
    assert len(mix) == 4 and (mix.sample(8)[2] == 1).all()  # no online data yet: prior only
    on.add(np.zeros((4, 3)), np.zeros((4, 1)), np.zeros(4), np.zeros((4, 3)), np.zeros(4))
    assert mix.sample(8)[2].tolist() == [1, 1, 0, 0, 0, 0, 0, 0]


def test_training_with_prior_data_end_to_end(tmp_path):
    cfg = train.TrainConfig(n_envs=4, random_steps=0, eval_every=0, eval_episodes=4, checkpoint_every=1000,
                            level0_variants=4, buffer_capacity=5000, log_seconds=0.0, M=3,
                            prior_curves=24, bc_steps=5, reward_stay=-0.05, reward_other=-0.25)
    sac_cfg = sac.SACConfig(hidden=(16, 16), learning_starts=16, batch_size=16)
    out = tmp_path / "run"
    r = train.train("C", 0, steps=40, workers=1, seed=0, out=out, cfg=cfg, sac_cfg=sac_cfg, progress=False)
    d = out / "level0"
    lines = [json.loads(x) for x in (d / "metrics.jsonl").read_text().splitlines()]
    pri = [x for x in lines if x["kind"] == "prior"]
    assert len(pri) == 1 and pri[0]["curves"] == 24 and pri[0]["step"] == 24 and pri[0]["fresh"]
    assert r["steps"] >= 40 and r["updates"] > 0 and (d / "best" / "G0.pt").exists()
    if pri[0]["success_curves"]:
        assert (d / "bc" / "G0.pt").exists() and pri[0]["bc"]["G0"]["steps"] == 5
    # a resumed run reads the same prior data back from the run folder and keeps its step count; a
    # copy without the cache collects it again and continues to the same agent
    assert (d / prior.CACHE).is_file() and not pri[0]["cached"]
    twin = tmp_path / "twin"
    shutil.copytree(out, twin)
    (twin / "level0" / prior.CACHE).unlink()
    r2 = train.train("C", 0, steps=48, workers=1, seed=0, out=out, resume=True, cfg=cfg, sac_cfg=sac_cfg,
                     progress=False)
    lines = [json.loads(x) for x in (d / "metrics.jsonl").read_text().splitlines()]
    pri2 = [x for x in lines if x["kind"] == "prior"]
    assert len(pri2) == 2 and not pri2[1]["fresh"] and pri2[1]["transitions"] == pri[0]["transitions"]
    assert pri2[1]["cached"] and pri2[1]["success_labels"] == pri[0]["success_labels"]
    assert r2["steps"] >= 48
    r3 = train.train("C", 0, steps=48, workers=1, seed=0, out=twin, resume=True, cfg=cfg, sac_cfg=sac_cfg,
                     progress=False)
    assert r3["steps"] == r2["steps"] and r3["updates"] == r2["updates"]
    a, b = sac.SAC.load(d / "last" / "G0.pt"), sac.SAC.load(twin / "level0" / "last" / "G0.pt")
    for x, y in zip(a.actor.state_dict().values(), b.actor.state_dict().values()):
        torch.testing.assert_close(x, y, rtol=0, atol=0)
    # the trained folder loads as skills that act as its agent does
    assert json.loads((d / "config.json").read_text())["obs_dim"] == mdp.OBS_DIM
    sk = skills.Skills.load(out)
    assert sk.agents["G0"].obs_dim == mdp.OBS_DIM
    s0 = topology.parse_pdata("")
    m = mdp.moves_of(s0)[0]
    assert sk.space_for(s0, m) == "curve"
    o = np.random.default_rng(2).normal(size=(2, mdp.OBS_DIM)).astype(np.float32)
    np.testing.assert_array_equal(sk.act(o, [s0] * 2, [m] * 2, True),
                                  sk.agents["G0"].act(o, deterministic=True, exact=True))
