"""Tests of sac.py: buffer, acting, the update's parts, checkpoints, and learning on Pendulum."""
import dataclasses
import pickle

import numpy as np
import pytest
import torch

import util
from sac import SAC, Adam, ReplayBuffer, SACConfig, load_checkpoint

@pytest.fixture(autouse=True)
def one_thread():
    """One torch thread: on a shared 2-core box, 2 threads stall in OpenMP barriers (10-40x slower)."""
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


# the generic SAC settings these tests were written for (the defaults are the rope skills')
SMALL = SACConfig(hidden=(32, 32), batch_size=16, learning_starts=1, utd=1.0, gamma=0.99, init_alpha=1.0,
                  target_entropy=None)


def filled_buffer(obs_dim=5, act_dim=2, n=200, seed=0) -> ReplayBuffer:
    rng = np.random.default_rng(seed)
    buf = ReplayBuffer(obs_dim, act_dim, capacity=1000, seed=seed)
    buf.add(rng.normal(size=(n, obs_dim)), rng.uniform(-1, 1, (n, act_dim)), rng.normal(size=n),
            rng.normal(size=(n, obs_dim)), rng.random(n) < 0.1)
    return buf


def params(agent: SAC) -> list[torch.Tensor]:
    return [p.detach().clone() for m in (agent.actor, agent.critic, agent.critic_target) for p in m.parameters()] \
        + [agent.log_alpha.detach().clone()]


# ---- replay buffer ----------------------------------------------------------------------------
def test_buffer_single_batched_and_ring():
    buf = ReplayBuffer(3, 2, capacity=5, seed=0)
    for i in range(3):
        buf.add(np.full(3, i), np.full(2, i), i, np.full(3, i + 0.5), False)
    buf.add(np.arange(4)[:, None] + 10 * np.ones((4, 3)), np.zeros((4, 2)), [10, 11, 12, 13],
            np.zeros((4, 3)), [True, False, True, False])  # a batch, e.g. hindsight relabels
    assert len(buf) == 5 and buf.ptr == 2
    assert list(buf.rew) == [12, 13, 2, 10, 11]  # the oldest two were overwritten
    assert list(buf.terminal) == [1, 0, 0, 1, 0]
    assert buf.next_obs[2, 0] == 2.5
    obs, act, rew, next_obs, term = buf.sample(64)
    assert obs.shape == (64, 3) and act.shape == (64, 2) and rew.shape == (64,) and term.shape == (64,)
    assert obs.dtype == np.float32 and set(rew) <= {12, 13, 2, 10, 11}
    assert np.all(obs[:, 0][rew == 2] == 2)  # rows stay together
    buf.add(np.zeros((12, 3)), np.zeros((12, 2)), np.arange(12), np.zeros((12, 3)), np.zeros(12))
    assert len(buf) == 5 and sorted(buf.rew) == [7, 8, 9, 10, 11]  # oversize batch: newest survive


def test_buffer_errors():
    with pytest.raises(ValueError):
        ReplayBuffer(3, 2, 5).sample(4)
    with pytest.raises(ValueError):
        ReplayBuffer(3, 2, 5).add(np.zeros(4), np.zeros(2), 0, np.zeros(3), False)


# ---- acting and config ------------------------------------------------------------------------
def test_act_shapes_range_and_determinism():
    agent = SAC(5, 3, SMALL, seed=1)
    one = agent.act(np.zeros(5))
    many = agent.act(np.random.default_rng(0).normal(size=(7, 5)) * 100)
    assert one.shape == (3,) and many.shape == (7, 3)
    assert np.all(np.abs(many) <= 1) and np.all(np.abs(agent.random_action(50)) <= 1)
    det = agent.act(np.ones(5), deterministic=True)
    np.testing.assert_array_equal(det, agent.act(np.ones(5), deterministic=True))
    np.testing.assert_array_equal(det, SAC(5, 3, SMALL, seed=1).act(np.ones(5), deterministic=True))
    assert not np.array_equal(det, SAC(5, 3, SMALL, seed=2).act(np.ones(5), deterministic=True))


def test_exact_acting_is_a_float64_pass_rounded_to_float32():
    """act(exact=True) is what deployed skills act with, so that an eval record replays on any CPU:
    bit for bit an independent float64 forward pass (numpy), rounded to float32 at the end; the
    bf16 matmul setting does not touch it; its noise is float64 normal draws from the agent's own
    generator."""
    agent = SAC(10, 4, SACConfig(hidden=(32, 32)), seed=3)
    obs = np.random.default_rng(0).normal(size=(6, 10)).astype(np.float32)
    sd = {k: v.double().numpy() for k, v in agent.actor.state_dict().items()}
    h = obs.astype(np.float64)
    for i in range(2):
        h = np.maximum(h @ sd[f"body.{i}.weight"].T + sd[f"body.{i}.bias"], 0.0)
    out = h @ sd["head.weight"].T + sd["head.bias"]
    mean, log_std = out[:, :4], np.clip(out[:, 4:], -5.0, 2.0)
    a = agent.act(obs, deterministic=True, exact=True)
    assert a.dtype == np.float32 and np.array_equal(a, np.tanh(mean).astype(np.float32))
    agent.bf16_matmul = True
    assert np.array_equal(agent.act(obs, deterministic=True, exact=True), a)
    agent.gen.manual_seed(11)
    s = agent.act(obs, exact=True)
    eps = torch.randn((6, 4), generator=torch.Generator().manual_seed(11), dtype=torch.float64).numpy()
    assert np.array_equal(s, np.tanh(mean + np.exp(log_std) * eps).astype(np.float32))
    assert agent.act(obs[0], deterministic=True, exact=True).shape == (4,)


@pytest.mark.parametrize("bad", [dict(hidden=()), dict(gamma=1.5), dict(tau=0), dict(actor_lr=-1),
                                 dict(n_critics=0), dict(batch_size=0), dict(utd=0)])
def test_config_rejects_bad_values(bad):
    with pytest.raises(ValueError):
        SAC(3, 1, SACConfig(**bad))


def test_same_seed_same_training_and_global_rng_untouched():
    buf_a, buf_b = filled_buffer(seed=3), filled_buffer(seed=3)
    state = torch.get_rng_state()
    a, b = SAC(5, 2, SMALL, seed=4), SAC(5, 2, SMALL, seed=4)
    for _ in range(5):
        a.update(buf_a), b.update(buf_b)
    assert torch.equal(state, torch.get_rng_state())
    assert all(torch.equal(x, y) for x, y in zip(params(a), params(b)))


# ---- the update -------------------------------------------------------------------------------
def test_learning_starts_and_utd():
    cfg = dataclasses.replace(SMALL, learning_starts=50, utd=0.5)
    agent, buf = SAC(5, 2, cfg), filled_buffer(n=40)
    assert agent.update(buf) == {} and agent.n_updates == 0  # 40 < learning_starts
    buf = filled_buffer(n=60)
    infos = [agent.update(buf) for _ in range(8)]
    assert agent.n_updates == 4 and agent.n_actor_updates == 4
    assert sum(bool(i) for i in infos) == 4 and sum("actor_loss" in i for i in infos) == 4
    agent.update(buf, env_steps=6)  # a batch of 6 env steps -> 3 more gradient steps
    assert agent.n_updates == 7


def test_actor_loss_trains_no_critic_weight():
    """Actor and critic share one backward pass: the critic's gradients must be those of its own
    loss alone, the same as in the sequential order, where the critic's loss is back-propagated alone."""
    grads = {}
    for seq in (False, True):
        agent = SAC(5, 2, dataclasses.replace(SMALL, sequential_update=seq), seed=0)
        step = agent.opt.step

        def capture(agent=agent, step=step, seq=seq):
            if seq not in grads:  # the first Adam step of the update
                grads[seq] = [p.grad.clone() for p in agent.critic.parameters()]
                grads[seq, "actor"] = [p.grad for p in agent.actor.parameters()]
            step()

        agent.opt.step = capture
        assert "actor_loss" in agent.update(filled_buffer())
    assert all(torch.equal(x, y) for x, y in zip(grads[False], grads[True]))
    assert all(g is not None for g in grads[False, "actor"]) and all(g is None for g in grads[True, "actor"])


def test_sequential_update_shows_the_actor_the_updated_critic():
    """After one update the two orders agree on the critic (same loss, same step) and differ on the
    actor, whose loss ran the critic before (joint) or after (sequential) the critic's step."""
    agents = [SAC(5, 2, dataclasses.replace(SMALL, sequential_update=seq), seed=0) for seq in (False, True)]
    for agent in agents:
        agent.update(filled_buffer())
    joint, seq = agents
    assert all(torch.equal(x, y) for x, y in zip(joint.critic.parameters(), seq.critic.parameters()))
    assert not all(torch.equal(x, y) for x, y in zip(joint.actor.parameters(), seq.actor.parameters()))


def test_adam_matches_torch_adam():
    torch.manual_seed(0)
    ours = [torch.randn(7, 3, requires_grad=True), torch.randn(5, requires_grad=True)]
    ref = [p.detach().clone().requires_grad_() for p in ours]
    mine, theirs = Adam([(ours[:1], 1e-2), (ours[1:], 3e-3)]), torch.optim.Adam(
        [{"params": ref[:1], "lr": 1e-2}, {"params": ref[1:], "lr": 3e-3}], fused=True)
    for _ in range(6):
        g = [torch.randn_like(p) for p in ours]
        for p, q, x in zip(ours, ref, g):
            p.grad, q.grad = x.clone(), x.clone()
        mine.step(), theirs.step()
        assert all(p.grad is None for p in ours)  # step() clears the gradients it used
    assert all(torch.allclose(p, q, rtol=0, atol=1e-7) for p, q in zip(ours, ref))
    ours[1].grad = torch.ones(5)  # only the second group has gradients: the first is left alone
    before = ours[0].detach().clone()
    mine.step()
    assert torch.equal(ours[0], before) and mine.steps[1][0] == 7 and mine.steps[0][0] == 6


@pytest.mark.parametrize("target, direction", [(5.0, +1), (-20.0, -1)])
def test_alpha_moves_toward_its_target(target, direction):
    agent = SAC(5, 2, dataclasses.replace(SMALL, target_entropy=target, alpha_lr=1e-2), seed=0)
    buf, start = filled_buffer(), agent.alpha
    alphas = [agent.update(buf) and agent.alpha for _ in range(30)]
    assert direction * (alphas[-1] - start) > 0.1 * start
    assert all(direction * (y - x) > 0 for x, y in zip([start] + alphas[:-1], alphas))  # monotone here


def test_fixed_alpha_and_variants_run():
    buf = filled_buffer()
    for cfg in (dataclasses.replace(SMALL, autotune=False, init_alpha=0.2),
                dataclasses.replace(SMALL, n_critics=3),
                dataclasses.replace(SMALL, bf16_matmul=True)):
        agent = SAC(5, 2, cfg)
        info = [agent.update(buf) for _ in range(3)][-1]
        assert all(np.isfinite(v) for v in info.values())
        if not cfg.autotune:
            assert agent.alpha == pytest.approx(0.2)


@pytest.mark.parametrize("terminal, expected", [(1.0, 3.0), (0.0, 6.0)])
def test_critic_regresses_to_the_bellman_target(terminal, expected):
    """Constant reward 3, gamma 0.5, alpha ~ 0: terminal transitions -> Q = 3; non-terminal ones
    (time-outs) bootstrap -> Q = 3 / (1 - 0.5) = 6."""
    n = 256
    rng = np.random.default_rng(0)
    buf = ReplayBuffer(4, 1, n)
    buf.add(rng.normal(size=(n, 4)), rng.uniform(-1, 1, (n, 1)), np.full(n, 3.0), rng.normal(size=(n, 4)),
            np.full(n, terminal))
    cfg = dataclasses.replace(SMALL, batch_size=64, gamma=0.5, tau=0.05, autotune=False, init_alpha=1e-8)
    agent = SAC(4, 1, cfg)
    for _ in range(600):
        info = agent.update(buf)
    assert info["q"] == pytest.approx(expected, abs=0.15)


# ---- checkpoints ------------------------------------------------------------------------------
@pytest.mark.parametrize("sequential", [False, True])
def test_save_load_continue_is_bit_identical(tmp_path, sequential):
    cfg = dataclasses.replace(SMALL, n_critics=3, utd=1.5, sequential_update=sequential)
    agent, buf = SAC(5, 2, cfg, seed=7), filled_buffer(seed=7)
    for _ in range(5):
        agent.update(buf)
    agent.act(np.zeros(5)), agent.random_action()
    util.save_torch(agent.state_dict(), tmp_path / "ck.pt")
    util.save_torch(buf.state_dict(), tmp_path / "buf.pt")
    loaded = SAC.load(tmp_path / "ck.pt")
    loaded_buf = ReplayBuffer(5, 2, buf.capacity)
    loaded_buf.load_state_dict(torch.load(tmp_path / "buf.pt", weights_only=True))
    assert loaded.cfg == agent.cfg and len(loaded_buf) == len(buf)
    for _ in range(3):  # includes a fractional-credit step and an actor step
        info_a, info_b = agent.update(buf), loaded.update(loaded_buf)
        assert info_a == info_b
    assert all(torch.equal(x, y) for x, y in zip(params(agent), params(loaded)))
    np.testing.assert_array_equal(agent.act(np.ones(5)), loaded.act(np.ones(5)))
    np.testing.assert_array_equal(agent.random_action(), loaded.random_action())
    assert SAC.load(tmp_path / "ck.pt").n_updates == 7  # without the buffer
    other = SAC(5, 2, dataclasses.replace(cfg, sequential_update=not sequential))
    other.load_state_dict(load_checkpoint(tmp_path / "ck.pt"))
    assert other.cfg.sequential_update == sequential  # the update order travels with the run
    assert sorted(p.name for p in tmp_path.iterdir()) == ["buf.pt", "ck.pt"]  # no temporary left behind


def test_policy_only_file_acts_the_same_and_refuses_to_learn(tmp_path):
    agent, buf = SAC(5, 2, SMALL, seed=3), filled_buffer()
    for _ in range(5):
        agent.update(buf)
    util.save_torch(agent.state_dict(), tmp_path / "full.pt")
    util.save_torch(agent.policy_state_dict(), tmp_path / "policy.pt")
    pol = SAC.load(tmp_path / "policy.pt")
    obs = np.random.default_rng(0).normal(size=(4, 5))
    np.testing.assert_array_equal(agent.act(obs, deterministic=True), pol.act(obs, deterministic=True))
    assert (tmp_path / "policy.pt").stat().st_size < (tmp_path / "full.pt").stat().st_size / 3
    with pytest.raises(ValueError, match="policy-only"):
        pol.update(buf)
    sd = torch.load(tmp_path / "policy.pt", weights_only=True)
    del sd["actor"]
    torch.save(sd, tmp_path / "bad.pt")
    with pytest.raises(ValueError, match="damaged"):
        SAC.load(tmp_path / "bad.pt")


def test_v1_checkpoint_still_loads_and_resumes(tmp_path):
    """knot-sac-v1 kept two torch.optim.Adam states (critics; actor + log alpha)."""
    agent, buf = SAC(5, 2, SMALL, seed=2), filled_buffer()
    for _ in range(4):
        agent.update(buf)
    sd = agent.state_dict()
    critic_opt = torch.optim.Adam(agent.critic.parameters())
    actor_opt = torch.optim.Adam([{"params": agent.actor.parameters()}, {"params": [agent.log_alpha]}])
    for opt, group in ((critic_opt, 0), (actor_opt, 1), (actor_opt, 2)):
        for p, m, v, t in zip(agent.opt.groups[group][0], *(getattr(agent.opt, k)[group] for k in ("exp_avg", "exp_avg_sq", "steps"))):
            opt.state[p] = {"step": t.clone(), "exp_avg": m.clone(), "exp_avg_sq": v.clone()}
    del sd["opt"], sd["config"]["sequential_update"]  # v1 had neither
    sd["config"].update(policy_delay=1, critic_layernorm=False, critic_dropout=0.0, grad_clip=None, torch_threads=0,
                        device="cpu")  # v1 files carry options this version no longer has, at their defaults
    sd.update(format="knot-sac-v1", critic_opt=critic_opt.state_dict(), actor_opt=actor_opt.state_dict())
    torch.save(sd, tmp_path / "v1.pt")
    old, old_buf = SAC.load(tmp_path / "v1.pt"), ReplayBuffer(5, 2, buf.capacity)
    old_buf.load_state_dict(buf.state_dict())
    assert old.cfg.sequential_update  # v1 was trained that way: it resumes that way
    agent.cfg = dataclasses.replace(agent.cfg, sequential_update=True)
    for name in ("exp_avg", "exp_avg_sq", "steps"):
        assert all(torch.equal(x, y) for g, h in zip(getattr(agent.opt, name), getattr(old.opt, name)) for x, y in zip(g, h))
    assert agent.update(buf) == old.update(old_buf)


def test_corrupt_foreign_or_missing_checkpoint_gives_clear_error(tmp_path):
    agent = SAC(5, 2, SMALL)
    good = tmp_path / "good.pt"
    util.save_torch(agent.state_dict(), good)
    (tmp_path / "truncated.pt").write_bytes(good.read_bytes()[:200])
    (tmp_path / "garbage.pt").write_bytes(b"\x00not a checkpoint" * 50)
    (tmp_path / "empty.pt").write_bytes(b"")
    torch.save({"model": torch.zeros(3)}, tmp_path / "foreign.pt")
    torch.save([1, 2, 3], tmp_path / "list.pt")
    (tmp_path / "pickle.pt").write_bytes(pickle.dumps(dataclasses.replace))  # code: weights_only refuses it
    for name in ("truncated", "garbage", "empty", "foreign", "list", "pickle"):
        with pytest.raises(ValueError, match=name) as e:
            SAC.load(tmp_path / f"{name}.pt")
        assert "\n" not in str(e.value)
    sd = torch.load(good, weights_only=True)
    del sd["critic"]
    torch.save(sd, tmp_path / "damaged.pt")
    with pytest.raises(ValueError, match="damaged"):
        SAC.load(tmp_path / "damaged.pt")
    sd = torch.load(good, weights_only=True)
    sd["critic"]["weights.0"] = torch.zeros(3)  # wrong shape: torch's multi-line error, one line here
    torch.save(sd, tmp_path / "shape.pt")
    with pytest.raises(ValueError, match="damaged") as e:
        SAC.load(tmp_path / "shape.pt")
    assert "\n" not in str(e.value)
    sd = torch.load(good, weights_only=True)
    sd["opt"]["exp_avg"][0] = sd["opt"]["exp_avg"][0][:1]  # optimiser state for other networks
    torch.save(sd, tmp_path / "opt.pt")
    with pytest.raises(ValueError, match="damaged.*optimiser state"):
        SAC.load(tmp_path / "opt.pt")
    with pytest.raises(ValueError, match="obs_dim"):
        SAC(6, 2, SMALL).load_state_dict(load_checkpoint(good))
    with pytest.raises(FileNotFoundError):
        SAC.load(tmp_path / "missing.pt")
    sd = torch.load(good, weights_only=True)
    sd["config"]["critic_layernorm"] = True  # an option this version no longer has, set
    torch.save(sd, tmp_path / "retired.pt")
    with pytest.raises(ValueError, match="critic_layernorm"):
        SAC.load(tmp_path / "retired.pt")


# ---- learning -----------------------------------------------------------------------------------
def pendulum_return(agent: SAC, seed: int, episodes: int) -> float:
    import gymnasium as gym

    env, total = gym.make("Pendulum-v1"), 0.0
    for ep in range(episodes):
        obs, _ = env.reset(seed=10_000 + seed + ep)
        done = False
        while not done:
            obs, r, term, trunc, _ = env.step(2.0 * agent.act(obs, deterministic=True))
            total += r
            done = term or trunc
    return total / episodes


def train_pendulum(cfg: SACConfig, steps: int, seed: int) -> SAC:
    import gymnasium as gym

    env, agent, buf = gym.make("Pendulum-v1"), SAC(3, 1, cfg, seed), ReplayBuffer(3, 1, steps, seed)
    obs, _ = env.reset(seed=seed)
    for t in range(steps):
        act = agent.random_action() if t < cfg.learning_starts else agent.act(obs)
        next_obs, r, term, trunc, _ = env.step(2.0 * act)
        buf.add(obs, act, r, next_obs, term)  # truncation (time-out) bootstraps
        obs = env.reset()[0] if term or trunc else next_obs
        agent.update(buf)
    return agent


PENDULUM = SACConfig(gamma=0.99, learning_starts=100, utd=1.0, init_alpha=1.0, target_entropy=None)


def test_pendulum_learns_quickly():
    cfg = dataclasses.replace(PENDULUM, hidden=(64, 64))
    untrained = pendulum_return(SAC(3, 1, cfg, seed=0), seed=0, episodes=3)
    trained = pendulum_return(train_pendulum(cfg, 3000, seed=0), seed=0, episodes=3)
    assert untrained < -900 and trained > untrained + 500, (untrained, trained)


@pytest.mark.slow
def test_pendulum_full_budget_swings_up():
    """>= -150 at 8000 steps, the usual bar for a working SAC (SB3 lr 1e-3: -110 on seed 0)."""
    cfg = PENDULUM
    assert pendulum_return(train_pendulum(cfg, 8000, seed=0), seed=0, episodes=10) > -150


def test_sac_imports_nothing_of_ours():
    import ast
    import pathlib

    tree = ast.parse((pathlib.Path(__file__).parents[1] / "sac.py").read_text())
    names = {a.name.split(".")[0] for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names}
    names |= {n.module.split(".")[0] for n in ast.walk(tree) if isinstance(n, ast.ImportFrom) and n.module}
    assert names <= {"__future__", "dataclasses", "json", "math", "os", "warnings", "contextlib",
                     "numpy", "torch"}, names


@pytest.mark.slow
def test_bench_sac_cli_smoke():
    import json

    from click.testing import CliRunner

    from knot import cli

    res = CliRunner().invoke(cli, ["bench", "sac", "--steps", "300", "--seeds", "0", "--update-rounds", "1", "--json"])
    assert res.exit_code == 0, res.output
    out = json.loads(res.output.strip().splitlines()[-1])
    for key in ("own_return", "sb3_return", "own_wall_s", "sb3_wall_s", "own_updates_per_s", "sb3_updates_per_s"):
        assert key in out
    assert len(out["own_return"]) == 1 and out["own_updates_per_s"] > 0 and out["sb3_updates_per_s"] > 0


def test_bench_sac_bad_input():
    from click.testing import CliRunner

    from knot import cli

    res = CliRunner().invoke(cli, ["bench", "sac", "--seeds", "0,x"])
    assert res.exit_code == 2 and "--seeds" in res.output and "'x'" in res.output


def test_a_damaged_agent_state_is_refused_not_a_stalled_run():
    cfg = SACConfig(hidden=(8,), learning_starts=1).validate()
    sd = SAC(5, 2, cfg, seed=0).state_dict()
    for k, v in (("utd_credit", 1e9), ("utd_credit", float("nan")), ("utd_credit", -1.0), ("n_actor_updates", 5)):
        agent = SAC(5, 2, cfg, seed=0)
        with pytest.raises(ValueError, match="out of range"):
            agent.load_state_dict({**sd, k: v})
    buf = ReplayBuffer(5, 2, 10)
    with pytest.raises(ValueError, match="capacity"):
        buf.load_state_dict({**buf.state_dict(), "size": 11})
