"""Tests of mdp.py: the move encoding, the MDP rules, hindsight, partitions, the archive, and short
real training / resume / evaluation runs on the real simulator."""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

import archive
import evaluate
import mdp
import rope_env
import rope_sim
import sac
import skill_eval
import skills
import topology
import torch
import train
from mdp import (ACT_DIM, OBS_DIM, RHO_DIM, Episode, Rewards, Start, action_to_curve, agent_key, curve_to_action,
                 encode_move, episode_transitions, her_copies, observe, step_outcome)
from archive import Archive
from train import TrainConfig

RW = Rewards(1.0, 0.0, -1.0)

ROOT = Path(__file__).resolve().parents[1]


# ---- helpers --------------------------------------------------------------------------------

S0 = topology.parse_pdata("")


def _states_by_crossings(max_n=2):
    """One list of states per crossing number 0..max_n, reached by successors from S0."""
    levels = [[S0]]
    for _ in range(max_n):
        nxt = {}
        for p in levels[-1][:6]:
            for _, d in topology.successors(p):
                if d.n == len(levels):
                    nxt.setdefault(d, None)
        levels.append(sorted(nxt, key=topology.PData.compact)[:6])
    return levels


def _params(n, rng):
    return np.sort(rng.uniform(0.0, rope_sim.N_LINKS, 2 * n))


@pytest.fixture(scope="module")
def straight():
    sim = rope_sim.RopeSim()
    snap = sim.reset()
    return snap, sim.points()


# ---- observation, encoding, action ----------------------------------------------------------


def test_rho_fixed_length_for_every_move_and_crossing_count():
    rng = np.random.default_rng(0)
    seen_types = set()
    for states in _states_by_crossings(2):
        for p in states:
            moves = mdp.moves_of(p)
            assert moves, f"no moves from {p.compact()}"
            params = _params(p.n, rng)
            encs = [encode_move(m, params, p.n) for m in moves]
            for m, e in zip(moves, encs):
                seen_types.add(mdp.move_type(m))
                assert e.shape == (RHO_DIM,) and e.dtype == np.float32
                t = mdp.move_type(m)
                assert e[:3].tolist() == [float(t == x) for x in mdp.MOVE_TYPES]
                sign, left, obu, ul = e[-4:]
                # absent parameters are 0, present ones +-1
                assert (sign != 0) == (t in ("R1", "Cross")) and (left != 0) == (t in ("R1", "R2"))
                assert (obu != 0) == (t == "R2")
                assert (ul != 0) == (t == "R2" and m.under_left is not None)
                assert set(np.unique(e[-4:])) <= {-1.0, 0.0, 1.0}
            # different moves -> different encodings
            assert len({e.tobytes() for e in encs}) == len(moves), p.compact()
            obs = mdp.make_obs(np.zeros((22, 3)), moves[0], params)
            assert obs.shape == (OBS_DIM,)
    assert seen_types == set(mdp.MOVE_TYPES)


def test_rho_masks_follow_the_current_passages():
    params = np.array([3.5, 10.25, 12.0, 17.75])  # 2 crossings -> 5 segments
    masks = [mdp.link_mask(*mdp.segment_span(k, params)) for k in range(5)]
    np.testing.assert_allclose(np.sum(masks, axis=0), np.ones(21), atol=1e-6)  # the segments tile the rope
    assert masks[0][:3].tolist() == [1, 1, 1] and masks[0][3] == 0.5 and masks[0][4:].sum() == 0
    assert masks[4][17] == 0.25 and masks[4][18:].tolist() == [1, 1, 1]
    with pytest.raises(ValueError):
        mdp.segment_span(5, params)
    with pytest.raises(ValueError):
        encode_move(mdp.moves_of(S0)[0], params, 0)  # 4 passages are not 0 crossings
    # the same move on a rope whose passages moved gives a different encoding
    p1 = _states_by_crossings(1)[1][0]
    m = mdp.moves_of(p1)[0]
    assert not np.array_equal(encode_move(m, [5.0, 15.0]), encode_move(m, [8.0, 12.0]))


def test_action_to_curve_equal_link_shares_and_ranges():
    a0 = np.linspace(-1, 1, 21 * 1000, endpoint=False) + 1.0 / (21 * 1000)
    links = [action_to_curve(np.array([x, 0, 0, 0])).link for x in a0]
    counts = np.bincount(links, minlength=21)
    assert counts.min() == counts.max() == 1000
    assert action_to_curve(np.array([1.0, 1, 1, 1])) == rope_sim.Curve(20, 0.5, 0.5, 0.07)
    c = action_to_curve(np.array([-1.0, -1, -1, -1]))
    assert (c.link, c.dx, c.dy) == (0, -0.5, -0.5) and c.z_max == pytest.approx(1e-4)
    rng = np.random.default_rng(1)
    for _ in range(20):
        c = rope_sim.random_curve(rng)
        c2 = action_to_curve(curve_to_action(c))
        assert c2.link == c.link and np.allclose([c2.dx, c2.dy, c2.z_max], [c.dx, c.dy, c.z_max], atol=1e-6)
    with pytest.raises(ValueError):
        action_to_curve(np.array([0.0, 0.0, np.nan, 0.0]))
    with pytest.raises(ValueError):
        action_to_curve(np.zeros(3))


def test_observe_centres_the_middle_link(straight):
    _, pts = straight
    shifted = pts + np.array([0.3, -0.2, 0.0])
    o1, o2 = observe(pts).reshape(22, 3), observe(shifted).reshape(22, 3)
    np.testing.assert_allclose(o1, o2, atol=1e-6)
    np.testing.assert_allclose((o1[10, :2] + o1[11, :2]) / 2, 0.0, atol=1e-7)
    np.testing.assert_allclose(o1[:, 2], pts[:, 2], atol=1e-7)


# ---- rewards and termination ----------------------------------------------------------------


def test_step_outcome_rules():
    l1 = _states_by_crossings(1)[1]
    tgt, other = l1[0], l1[1]
    assert step_outcome(S0, tgt, tgt, 1, 7, RW) == (1.0, True, False, "goal")
    assert step_outcome(S0, tgt, S0, 1, 7, RW) == (0.0, False, False, "stay")
    assert step_outcome(S0, tgt, S0, 7, 7, RW) == (0.0, False, True, "timeout")  # truncation, not terminal
    assert step_outcome(S0, tgt, other, 3, 7, RW) == (-1.0, True, False, "other")
    assert step_outcome(S0, tgt, tgt, 7, 7, RW) == (1.0, True, False, "goal")  # success on the last curve wins
    r = Rewards(goal=5.0, stay=-0.1, other=-2.0)
    assert step_outcome(S0, tgt, tgt, 1, 3, r)[0] == 5.0
    assert step_outcome(S0, tgt, S0, 1, 3, r)[0] == -0.1
    assert step_outcome(S0, tgt, other, 1, 3, r)[0] == -2.0


def test_lost_crossings_get_their_own_reward_only_when_set():
    levels = _states_by_crossings(2)
    one, two = levels[1][0], levels[2]
    tgt, side = two[0], two[1]
    lost = Rewards(goal=1.0, stay=0.0, other=-0.25, lost=-1.0)
    assert step_outcome(one, tgt, S0, 1, 7, lost) == (-1.0, True, False, "other")  # back to the unknot
    assert step_outcome(one, tgt, side, 1, 7, lost) == (-0.25, True, False, "other")  # a change, none lost
    assert step_outcome(one, tgt, S0, 1, 7, Rewards(1.0, 0.0, -0.25)) == (-0.25, True, False, "other")
    assert TrainConfig(reward_lost=-0.5).rewards.lost == -0.5 and TrainConfig().rewards.lost is None


def _fake_episode(straight, move, achieved_seq, outcome):
    """An episode from the straight rope whose steps end in the given P-data (points all straight)."""
    snap, pts = straight
    start = Start(snap, pts)
    e = Episode(src=S0, move=move, target=mdp.target_of(S0, move), start=start)
    for j, p in enumerate(achieved_seq):
        rew, term, trunc, out = step_outcome(S0, e.target, p, j + 1, 7, RW)
        e.obs.append(mdp.make_obs(pts, move, start.params))
        e.actions.append(np.full(4, 0.1 * j, np.float32))
        e.curves.append(action_to_curve(e.actions[-1]))
        e.rewards.append(rew)
        e.pdatas.append(p)
        e.params.append(np.zeros(2 * p.n))
        e.points.append(pts)
        e.snapshots.append(snap)
        e.ok.append(True)
    e.outcome = outcome
    return e


def test_her_relabels_to_every_move_that_yields_the_achieved_successor(straight):
    by_dst = mdp.successor_moves(S0)
    moves = mdp.moves_of(S0)
    move = moves[0]
    target = mdp.target_of(S0, move)
    others = [d for d in by_dst if d != target]
    assert others, "S0 needs at least two successors"
    achieved = others[0]
    e = _fake_episode(straight, move, [S0, S0, achieved], "other")
    tr = episode_transitions(e, RW)
    obs, act, rew, nxt, term = tr
    assert rew.tolist() == [0.0, 0.0, -1.0] and term.tolist() == [0.0, 0.0, 1.0]
    np.testing.assert_array_equal(nxt[:-1], obs[1:])
    copies = her_copies(e, RW)
    assert sorted(map(repr, (m for m, _ in copies))) == sorted(map(repr, by_dst[achieved]))
    for m, (o, a, r, n2, t) in copies:
        assert mdp.target_of(S0, m) == achieved  # consistent with the achieved state
        assert r.tolist() == [0.0, 0.0, 1.0] and t.tolist() == [0.0, 0.0, 1.0]
        np.testing.assert_array_equal(a, act)
        rho = encode_move(m, [])
        for row in o:
            np.testing.assert_array_equal(row[mdp.OBS_POINTS_DIM:], rho)
            np.testing.assert_array_equal(row[:-RHO_DIM], obs[0][:-RHO_DIM])
    # a success is also copied to the other moves with the same target, never to itself
    e2 = _fake_episode(straight, move, [target], "goal")
    ms = [m for m, _ in her_copies(e2, RW)]
    assert move not in ms and all(mdp.target_of(S0, m) == target for m in ms)
    assert len(ms) == len(by_dst[target]) - 1
    # time-outs, invalid episodes and illegal jumps are not relabelled
    assert her_copies(_fake_episode(straight, move, [S0] * 7, "timeout"), RW) == []
    tr_to = episode_transitions(_fake_episode(straight, move, [S0] * 7, "timeout"), RW)
    assert tr_to[4].tolist() == [0.0] * 7  # the time-out bootstraps
    far = _states_by_crossings(3)[3][0]  # 3 crossings: no single move from S0 reaches it
    assert her_copies(_fake_episode(straight, move, [far], "other"), RW) == []


def _loop_points():
    """22 points of a rope whose far part loops back over its near part: one crossing."""
    u = 0.04
    pts = [(i * u, 0.0, 0.01) for i in range(6)] + [(5 * u, u, 0.02), (2.5 * u, u, 0.03)]
    pts += [(2.5 * u, -u * (1 + k), 0.03 if k == 0 else 0.01) for k in range(14)]
    return np.array(pts)


def test_symmetry_augmentation_is_consistent(straight):
    snap, straight_pts = straight
    loop = _loop_points()
    pd, params = mdp.crossings(loop)
    assert pd.n == 1
    move = next(m for m in mdp.moves_of(S0) if mdp.target_of(S0, m) == pd)
    start = Start(snap, straight_pts)
    e = Episode(src=S0, move=move, target=pd, start=start)
    e.obs = [mdp.make_obs(straight_pts, move, start.params)]
    e.actions = [np.array([0.3, -0.2, 0.5, 0.9], np.float32)]
    e.curves = [action_to_curve(e.actions[0])]
    e.rewards, e.pdatas, e.params, e.points = [1.0], [pd], [params], [loop]
    e.snapshots, e.ok, e.outcome = [snap], [True], "goal"
    for sym in mdp.SYMMETRIES:
        f = mdp.transform_episode(e, sym)
        assert f is not None and f.outcome == "goal" and f.rewards == [1.0]
        # the mapped states are what the P-data routine says of the mapped points
        p2, par2 = mdp.crossings(f.points[0])
        assert p2 == f.pdatas[0] == f.target and mdp.target_of(f.src, f.move) == f.target
        np.testing.assert_allclose(par2, f.params[0], atol=1e-9)
        assert mdp.crossings(f.start.points)[0] == f.src == S0
        c0, c1 = e.curves[0], f.curves[0]
        assert c1.link == (20 - c0.link if "reverse" in sym else c0.link)
        assert c1.dy == pytest.approx(-c0.dy if "mirror" in sym else c0.dy) and c1.dx == pytest.approx(c0.dx)
        o, a, r, n2, t = episode_transitions(f, RW)
        np.testing.assert_array_equal(o[0][mdp.OBS_POINTS_DIM:], encode_move(f.move, f.start.params))
    mirrored = mdp.transform_episode(e, "mirror")
    assert mirrored.target == topology.mirror(pd) and mirrored.target != pd
    assert len(mdp.with_images(e)) == 4
    with pytest.raises(ValueError, match="unknown symmetry"):
        mdp.transform_episode(e, "rot90")


# ---- partitions -----------------------------------------------------------------------------


def test_partition_mapping_for_every_variant():
    levels = _states_by_crossings(2)
    expect_types = {}
    for n, states in enumerate(levels):
        for p in states:
            for m in mdp.moves_of(p):
                t = mdp.move_type(m)
                expect_types.setdefault(n, set()).add(t)
                assert agent_key("G", p, m) == "G"
                assert agent_key("A", p, m) == t
                assert agent_key("C", p, m) == f"G{n}"
                assert agent_key("AC", p, m) == f"G{n}_{t}"
    assert expect_types[1] == {"R1", "R2", "Cross"}
    with pytest.raises(ValueError):
        agent_key("B", S0, mdp.moves_of(S0)[0])
    assert archive.level_sources("C", 2) == (2, 2) and archive.level_sources("AC", 1) == (1, 1)
    assert archive.level_sources("G", 2) == (0, 2) and archive.level_sources("A", 0) == (0, 0)
    # goal space for a level: only sources of the level's crossing number that have configurations
    arch = Archive(cap=3)
    for n, states in enumerate(levels):
        for p in states[:2]:
            arch.add(p, np.zeros(5), np.zeros((22, 3)))
    space = archive.goal_space(arch, "C", 1)
    assert space and all(src.n == 1 and src in arch for src, _ in space)
    assert {src.n for src, _ in archive.goal_space(arch, "G", 2)} == {0, 1, 2}
    assert len(archive.goal_space(arch, "AC", 1)) == sum(len(mdp.moves_of(p)) for p in arch.states(1, 1))


# ---- archive --------------------------------------------------------------------------------


def test_archive_round_trip_cap_and_summary(tmp_path):
    levels = _states_by_crossings(2)
    states = [levels[0][0], levels[1][0], levels[1][1], levels[2][0]]
    rng = np.random.default_rng(3)
    a = Archive(cap=4, seed=1)
    for k, p in enumerate(states):
        for _ in range(3 + 2 * k):
            a.add(p, rng.normal(size=93), rng.normal(size=(22, 3)))
    assert [a.count(p) for p in states] == [3, 4, 4, 4]  # capped per state
    path = tmp_path / "sub" / "archive.npz"
    a.save(path)
    assert not [f for f in path.parent.iterdir() if "tmp" in f.name]
    b = Archive.load(path)
    assert b.summary() == a.summary()
    for p in states:
        for i in range(a.count(p)):
            np.testing.assert_array_equal(a.get(p, i)[0], b.get(p, i)[0])
            np.testing.assert_array_equal(a.get(p, i)[1], b.get(p, i)[1])
    s = b.summary()
    assert s["by_crossings"]["1"] == {"states": 2, "configurations": 8} and s["configurations"] == 15
    snap, pts = b.sample(states[1], rng)
    assert snap.shape == (93,) and pts.shape == (22, 3)
    with pytest.raises(KeyError):
        b.sample(levels[2][1], rng)
    (tmp_path / "bad.npz").write_bytes(b"not an archive")
    with pytest.raises(ValueError):
        Archive.load(tmp_path / "bad.npz")


# ---- real episodes, env, training -----------------------------------------------------------


def test_run_episodes_on_the_real_simulator(straight):
    snap, pts = straight
    moves = mdp.moves_of(S0)[:3]
    with rope_sim.Pool(1) as pool:
        eps = mdp.run_episodes(pool, [Start(snap, pts)] * 3, moves, mdp.random_policy([np.random.default_rng(0)] * 3), 3, rewards=RW)
    for e, m in zip(eps, moves):
        assert e.move == m and e.src == S0 and 1 <= len(e.actions) <= 3
        assert e.outcome in ("goal", "other", "timeout", "invalid")
        for j, p in enumerate(e.pdatas):
            assert (e.rewards[j], p) == (step_outcome(S0, e.target, p, j + 1, 3, RW)[0], p)
            assert topology.pdata_from_points(e.points[j]) == p
        if e.outcome == "timeout":
            assert len(e.actions) == 3 and all(p == S0 for p in e.pdatas)
        assert all(np.abs(a).max() <= 1 for a in e.actions)


def test_gymnasium_env(straight):
    from gymnasium.utils.env_checker import check_env

    env = rope_env.RopeEnv(cfg=train.TrainConfig(M=2))
    check_env(env, skip_render_check=True)
    obs, info = env.reset(seed=0, options={"start": Start(*straight), "move": mdp.moves_of(S0)[0]})
    assert obs.shape == (OBS_DIM,) and env.observation_space.contains(obs)
    done, t = False, 0
    while not done:
        obs, r, term, trunc, info = env.step(env.action_space.sample())
        t += 1
        done = term or trunc
        assert r in (1.0, 0.0, -1.0)
    assert t <= 2 and (trunc == (info["outcome"] in ("timeout", "invalid")))


def _tiny(steps_eval=100):
    cfg = train.TrainConfig(n_envs=4, random_steps=40, eval_every=steps_eval, eval_episodes=6, checkpoint_every=60,
                             level0_variants=4, buffer_capacity=5000, log_seconds=0.0, M=4)
    sac_cfg = sac.SACConfig(hidden=(32, 32), learning_starts=32, batch_size=32)
    return cfg, sac_cfg


def test_short_training_resume_eval_and_load(tmp_path):
    cfg, sac_cfg = _tiny()
    out = tmp_path / "run"
    r1 = train.train("C", 0, steps=120, workers=1, seed=0, out=out, cfg=cfg, sac_cfg=sac_cfg, progress=False)
    d = out / "level0"
    assert r1["steps"] >= 120 and not r1["interrupted"]
    for f in ("config.json", "archive_start.npz", "archive.npz", "checkpoint.pt", "metrics.jsonl",
              "best/G0.pt", "last/G0.pt"):
        assert (d / f).exists(), f
    assert r1["updates"] > 0 and 0.0 <= r1["success_rate"] <= 1.0
    with pytest.raises(ValueError, match="resume"):
        train.train("C", 0, steps=200, out=out, cfg=cfg, sac_cfg=sac_cfg, progress=False)
    r2 = train.train("C", 0, steps=200, workers=1, seed=0, out=out, resume=True, cfg=cfg, sac_cfg=sac_cfg,
                      progress=False)
    assert r2["steps"] >= 200 and r2["episodes"] > r1["episodes"] and r2["updates"] > r1["updates"]
    lines = [json.loads(x) for x in (d / "metrics.jsonl").read_text().splitlines()]
    train_steps = [x["step"] for x in lines if x["kind"] == "train"]
    assert train_steps == sorted(train_steps) and max(train_steps) >= 200
    ends = [x for x in lines if x["kind"] == "end"]
    assert [e["steps"] for e in ends] == [r1["steps"], r2["steps"]]
    # the loader and the evaluation
    sk = skills.Skills.load(out)
    assert sk.keys() == ["G0"] and sk.partition == "C"
    m = mdp.moves_of(S0)[0]
    assert sk.key_for(S0, m) == "G0"
    p2 = _states_by_crossings(2)[2][0]
    assert sk.key_for(p2, mdp.moves_of(p2)[0]) == "G0"  # falls back to fewer crossings
    a = sk.act(np.zeros((3, OBS_DIM), np.float32), [S0] * 3, [m] * 3, deterministic=True)
    assert a.shape == (3, ACT_DIM) and np.abs(a).max() <= 1
    sk.reseed(5)
    s1 = sk.act(np.zeros((3, OBS_DIM), np.float32), [S0] * 3, [m] * 3)
    sk.reseed(5)
    np.testing.assert_array_equal(s1, sk.act(np.zeros((3, OBS_DIM), np.float32), [S0] * 3, [m] * 3))
    # the shippable form: actors only, read by the same loader, acting the same
    man = skills.export_policies(out, tmp_path / "ship")
    assert man["levels"]["level0"]["keys"] == ["G0"] and man["levels"]["level0"]["end"]["steps"] == r2["steps"]
    shipped = skills.Skills.load(tmp_path / "ship")
    o = np.random.default_rng(1).normal(size=(3, OBS_DIM)).astype(np.float32)
    np.testing.assert_array_equal(shipped.act(o, [S0] * 3, [m] * 3, True), sk.act(o, [S0] * 3, [m] * 3, True))
    with pytest.raises(ValueError, match="no trained skills"):
        skills.export_policies(tmp_path / "ship" / "level0" / "best", tmp_path / "x")
    ev = skill_eval.skill_eval(out, 0, episodes=4, executor="both")
    assert ev["skills"]["episodes"] == ev["random"]["episodes"] == 4
    ev2 = skill_eval.skill_eval(out, 0, episodes=4, executor="random")
    assert ev2["success_rate"] == ev["random"]["success_rate"]  # same goals, same seeded curves
    with pytest.raises(ValueError):
        skill_eval.skill_eval(out, 3, episodes=4)
    # an exported folder carries its goal set: skill-eval on it measures the same goals
    skill_eval.export_policies(out, tmp_path / "ship2")
    ev3 = skill_eval.skill_eval(tmp_path / "ship2", 0, episodes=4, executor="all")
    assert ev3["goals"].endswith("goals.npz") and ev3["skills"]["successes"] == ev["skills"]["successes"]
    assert ev3["random"]["successes"] == ev["random"]["successes"] and ev3["inverse"]["episodes"] == 4
    # the next level starts from this level's archive (or says why it cannot)
    arch = Archive.load(d / "archive.npz")
    if not arch.states(1, 1):
        with pytest.raises(ValueError, match="no state"):
            train.train("C", 1, steps=10, out=out, cfg=cfg, sac_cfg=sac_cfg, progress=False)


def test_cli_archive_and_errors(tmp_path):
    a = Archive(cap=2)
    a.add(S0, np.zeros(93), np.zeros((22, 3)))
    a.save(tmp_path / "archive.npz")
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    r = subprocess.run([sys.executable, "-m", "knot", "archive", str(tmp_path), "--json"], capture_output=True,
                       text=True, env=env, cwd=ROOT, timeout=300)
    assert r.returncode == 0, r.stderr
    s = json.loads(r.stdout.strip().splitlines()[-1])
    assert s["configurations"] == 1 and s["by_crossings"] == {"0": {"states": 1, "configurations": 1}}
    r = subprocess.run([sys.executable, "-m", "knot", "train", "--level", "-1", "--out", str(tmp_path / "x")],
                       capture_output=True, text=True, env=env, cwd=ROOT, timeout=300)
    assert r.returncode == 2 and r.stderr.strip().startswith("error:") and len(r.stderr.strip().splitlines()) == 1


@pytest.mark.slow
@pytest.mark.parametrize("staleness", ["0", "1"])
def test_kill_and_resume_continues_the_step_counter(tmp_path, staleness):
    """kill -9 of `knot train --checkpoint-every 40`, then --resume: the step counter continues and
    metrics.jsonl never goes back in steps (the killed segment's lines after the checkpoint go);
    with either loop (the overlapped one keeps its pending updates in the checkpoint)."""
    out = tmp_path / "run"
    args = [sys.executable, "-m", "knot", "train", "--out", str(out), "--n-envs", "4", "--random-steps", "40",
            "--eval-every", "0", "--eval-episodes", "4", "--checkpoint-every", "40", "--log-seconds", "0",
            "--level0-variants", "4", "--buffer-capacity", "5000", "--M", "4", "--hidden", "32,32",
            "--learning-starts", "32", "--batch-size", "32", "--quiet", "--staleness", staleness]
    p = subprocess.Popen(args + ["--steps", "100000"], cwd=ROOT, env={**os.environ, "PYTHONPATH": str(ROOT)})
    ck = out / "level0" / "checkpoint.pt"
    t0 = time.time()
    step = 0
    while time.time() - t0 < 240:
        time.sleep(0.5)
        if ck.exists():
            try:
                step = torch.load(ck, weights_only=True)["step"]
            except Exception:
                continue
            if step >= 80:
                break
    time.sleep(1.0)  # the killed segment writes metrics lines past its last checkpoint
    p.send_signal(signal.SIGKILL)
    p.wait(30)
    step = torch.load(ck, weights_only=True)["step"]
    assert step >= 40
    r = subprocess.run(args + ["--steps", str(step + 40), "--resume", "--json"], cwd=ROOT, capture_output=True,
                       text=True, env={**os.environ, "PYTHONPATH": str(ROOT)}, timeout=300)
    assert r.returncode == 0, r.stderr
    res = json.loads(r.stdout.strip().splitlines()[-1])
    assert step + 40 <= res["steps"] < step + 40 + 4 * 4 + 1
    lines = [json.loads(x) for x in (out / "level0" / "metrics.jsonl").read_text().splitlines()]
    steps = [x.get("step", x.get("steps")) for x in lines]
    assert steps == sorted(steps), steps
    assert [x["steps"] for x in lines if x["kind"] == "end"] == [res["steps"]]


def test_failure_kind_names_what_happened_instead():
    succ = mdp.successor_moves(S0)
    r1 = next(m for d, ms in succ.items() for m in ms if mdp.move_type(m) == "R1")
    src = topology.apply_move(S0, r1)  # one crossing
    moves = mdp.successor_moves(src)
    r1s = [(m, d) for d, ms in moves.items() for m in ms if mdp.move_type(m) == "R1"]
    (goal, target), (_, other_r1) = r1s[0], next((m, d) for m, d in r1s if d != r1s[0][1])
    r2 = next(d for d, ms in moves.items() if mdp.move_type(ms[0]) == "R2" and d != target)
    far = next(d for _, d in topology.successors(r2) if d not in moves)  # two moves away
    kind = lambda got, outcome="other": skill_eval.failure_kind(  # noqa: E731
        mdp.Episode(src, goal, target, None, pdatas=[got], outcome=outcome))
    assert kind(src, "timeout") == "no change"
    assert kind(S0) == "fewer crossings"
    assert kind(other_r1) == "same move type, other parameters"
    assert kind(r2) == "another move type"
    assert kind(far) == "not one move"
    assert kind(src, "invalid") == "invalid"


