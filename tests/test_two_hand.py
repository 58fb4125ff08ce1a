"""The second hand: a curve that names a held link pins it in place while the other hand carries
(rope_sim.Curve.held), the two-hand action space (mdp), trajectories and replay, and the landscape
probe's entry point. Every test runs the real simulator."""
import json

import numpy as np
import pytest
from click.testing import CliRunner

import mdp
import planner
import rope_sim as rs
import topology
import trajectory
from rope_sim import N_LINKS, Curve, RopeSim, run_curve
from rope_walks import walk_states


def _held_drift_mm(sim, snap, curve):
    """The held link's largest distance (mm) from where it was pinned, sampled after every step
    while the second hand holds it, and the number of steps it was held."""
    sim.restore(snap)
    place = sim.points()  # its centre is the middle of its two points
    place = 0.5 * (place[curve.held] + place[curve.held + 1])
    worst, held_steps = [0.0], [0]

    def monitor(s):
        if s.data.eq_active[N_LINKS + curve.held]:
            held_steps[0] += 1
            c = s.data.site_xpos[s._c_ids[curve.held]]
            worst[0] = max(worst[0], float(np.linalg.norm(c - place)) * 1e3)

    res = run_curve(sim, snap, curve, monitor=monitor)
    return worst[0], held_steps[0], res


# ---- the primitive ----
def test_held_link_stays_pinned_throughout_the_curve(sim):
    """Sampled after every step of the lift, carry, lowering and hold: from the straight rope a
    link held far from the carried one stays within 2 mm; over uniform two-hand curves from
    random-walk states the median worst drift is under 1 mm and nine in ten stay within 2 mm."""
    straight = sim.reset()
    for link, held, dx, dy in ((3, 15, 0.2, 0.25), (17, 6, -0.3, -0.1), (10, 19, 0.0, 0.3), (0, 12, 0.35, -0.2)):
        drift, steps, res = _held_drift_mm(sim, straight, Curve(link, dx, dy, 0.04, held))
        assert res.stable and steps > 40 and drift < 2.0, (link, held, drift)
        assert steps == res.steps - res.phase_steps["settle"]  # held until the release, not while it settles
    rng = np.random.default_rng(11)
    drifts = []
    for snap in walk_states(sim, 40, seed=4, walk_len=5):
        c = mdp.two_hand_action_to_curve(rng.uniform(-1, 1, 5))
        if c.held is not None:
            drifts.append(_held_drift_mm(sim, snap, c)[0])
    drifts = np.array(drifts)
    assert len(drifts) >= 25
    assert np.median(drifts) < 1.0 and (drifts <= 2.0).mean() >= 0.9, np.round(np.sort(drifts), 2)


def test_the_held_link_changes_the_result_and_is_released(sim):
    straight = sim.reset()
    one = run_curve(sim, straight, Curve(3, 0.1, 0.4, 0.04))
    two = run_curve(sim, straight, Curve(3, 0.1, 0.4, 0.04, 15))
    assert one.ok and two.ok
    # one hand drags link 15 along; the second hand keeps it within a few mm of where it lay
    sim.reset()
    p0 = sim.points()
    c0 = 0.5 * (p0[15] + p0[16])
    assert np.linalg.norm(0.5 * (one.points[15] + one.points[16]) - c0) > 0.05
    assert np.linalg.norm(0.5 * (two.points[15] + two.points[16]) - c0) < 0.002
    sim.restore(two.snapshot)
    assert not sim.data.eq_active.any()  # nothing stays grasped or held after a curve


def _one_hand_model_xml(cfg):
    """Today's model without the second hand: the holder body and its connects removed."""
    lines = rs.build_xml(cfg).splitlines()
    return "\n".join(x for x in lines if 'name="holder"' not in x and "<connect " not in x)


def test_no_held_link_is_bit_identical_to_the_one_hand_model(sim, monkeypatch):
    """The second hand's parts in the model change nothing while unused: the same snapshot and
    points bytes as the model without them, from the straight rope and from tangled states."""
    xml = _one_hand_model_xml(rs.PhysicsConfig())
    monkeypatch.setattr(rs, "build_xml", lambda cfg: xml)
    old = RopeSim()
    monkeypatch.undo()
    assert old.model.nmocap == 1 and sim.model.nmocap == 2 and old.model.neq == N_LINKS
    rng = np.random.default_rng(2)
    for snap in walk_states(sim, 12, seed=9, walk_len=5):
        c = rs.random_curve(rng)
        a, b = run_curve(sim, snap, c), run_curve(old, snap, c)
        assert a.snapshot.tobytes() == b.snapshot.tobytes() and a.points.tobytes() == b.points.tobytes()
        assert a.steps == b.steps and a.phase_steps == b.phase_steps


def test_curve_held_validation_and_lists():
    c = Curve(4, 0.1, -0.2, 0.03)
    assert c.held is None and c.to_list() == [4, 0.1, -0.2, 0.03] and Curve.from_list(c.to_list()) == c
    h = Curve(4, 0.1, -0.2, 0.03, 12)
    assert h.to_list() == [4, 0.1, -0.2, 0.03, 12] and Curve.from_list(h.to_list()) == h
    assert Curve.from_list([4, 0.1, -0.2, 0.03, 12.0]).held == 12
    assert Curve.from_list([4, 0.1, -0.2, 0.03, None]).held is None
    assert h.mirrored() == Curve(16, -0.1, 0.2, 0.03, 8) and h.mirrored().mirrored() == h
    for bad, name in ((21, "held=21"), (-1, "held=-1"), (4, "held=4"), (6, "held=6"), (2.5, "held=2.5"), (True, "held=True")):
        with pytest.raises(ValueError, match=name.replace(".", r"\.")):
            Curve(4, 0.1, -0.2, 0.03, bad)
    assert Curve(4, 0.1, -0.2, 0.03, 4 + rs.MIN_HOLD_GAP).held == 4 + rs.MIN_HOLD_GAP
    with pytest.raises(ValueError, match="got 6"):
        Curve.from_list([4, 0.1, -0.2, 0.03, 12, 1])


# ---- the action space ----
def test_two_hand_action_space():
    assert "two-hand" in mdp.ACTION_SPACES and mdp.act_dim("two-hand") == 5 and mdp.act_dim("curve") == 4
    rng = np.random.default_rng(0)
    held = []
    for _ in range(400):
        a = rng.uniform(-1, 1, 5)
        c = mdp.to_curve(a, None, "two-hand")
        base = mdp.action_to_curve(a[:4])
        assert (c.link, c.dx, c.dy, c.z_max) == (base.link, base.dx, base.dy, base.z_max)
        held.append(c.held)
        back = mdp.two_hand_action_to_curve(mdp.curve_to_two_hand_action(c))
        assert back.link == c.link and back.held == c.held and np.allclose([back.dx, back.dy, back.z_max], [c.dx, c.dy, c.z_max], atol=1e-6)
    none = np.mean([h is None for h in held])
    assert 0.1 < none < 0.35  # "none" is among the choices (the links too near the grasped one)
    assert set(h for h in held if h is not None) == set(range(N_LINKS))
    # reversal maps the held link as it maps the grasped one
    a = np.array([-0.7, 0.2, 0.3, 0.1, 0.6], np.float32)
    c, r = mdp.two_hand_action_to_curve(a), mdp.two_hand_action_to_curve(mdp._sym_action(a, "reverse"))
    assert (r.link, r.held) == (N_LINKS - 1 - c.link, N_LINKS - 1 - c.held)
    with pytest.raises(ValueError):
        mdp.two_hand_action_to_curve(np.zeros(4))


def test_two_hand_episodes_run_and_transform(pool):
    sim = RopeSim()
    straight = sim.reset()
    start = mdp.Start(straight, sim.points())
    moves = mdp.moves_of(start.pdata)[:4]
    rngs = [np.random.default_rng([3, i]) for i in range(len(moves))]
    eps = mdp.run_episodes(pool, [start] * len(moves), moves, mdp.random_policy(rngs, 5), 2,
                           rewards=mdp.Rewards(1.0, -0.05, -0.25), spaces=lambda s, m: "two-hand")
    assert all(e.action_space == "two-hand" and len(e.actions[0]) == 5 for e in eps)
    assert any(c.held is not None for e in eps for c in e.curves)
    for e in eps:
        for sym in mdp.SYMMETRIES:
            f = mdp.transform_episode(e, sym)
            if f is not None:
                assert all(len(a) == 5 for a in f.actions)
                tr = mdp.episode_transitions(f, mdp.Rewards(1.0, -0.05, -0.25))
                assert tr is None or tr[1].shape[1] == 5


@pytest.fixture(scope="module")
def pool():
    with rs.Pool(1) as p:
        yield p


def test_train_records_the_two_hand_space(tmp_path):
    """A short run in the two-hand space: 5-number agents that the loader serves, and config.json says so."""
    import sac
    import skills
    import train

    cfg = train.TrainConfig(n_envs=4, random_steps=40, eval_every=60, eval_episodes=4, checkpoint_every=60,
                            level0_variants=4, buffer_capacity=5000, log_seconds=0.0, M=3, action_space="two-hand")
    out = tmp_path / "run"
    r = train.train("C", 0, steps=90, workers=1, seed=0, out=out, cfg=cfg, progress=False,
                    sac_cfg=sac.SACConfig(hidden=(32, 32), learning_starts=32, batch_size=32))
    assert r["updates"] > 0
    conf = json.loads((out / "level0" / "config.json").read_text())
    assert conf["train"]["action_space"] == "two-hand" and conf["act_dim"] == 5
    sk = skills.Skills.load(out)
    src = mdp.crossings(RopeSim().points())[0]
    move = mdp.moves_of(src)[0]
    assert sk.agents["G0"].act_dim == 5 and sk.space_for(src, move) == "two-hand"
    a = sk.act(np.zeros((2, mdp.OBS_DIM), np.float32), [src] * 2, [move] * 2)
    assert a.shape == (2, 5)


# ---- trajectories ----
def _two_hand_trajectory(sim):
    straight = sim.reset()
    curves = [Curve(3, 0.45, 0.15, 0.05, 14), Curve(17, -0.3, -0.12, 0.03, 8), Curve(10, 0.05, 0.25, 0.06, 18)]
    steps, snap = [], straight
    for c in curves:
        r = run_curve(sim, snap, c)
        assert r.stable
        steps.append(planner.Step(c, topology.pdata_from_points(r.points), r.points))
        snap = r.snapshot
    return trajectory.trajectory_dict(steps, success=False, seconds=1.0, goals=[], executor="test", seed=0,
                                   curves=len(steps), budget_s=1.0, physics=sim.cfg)


def test_two_hand_trajectory_replays_to_its_pdata(sim, tmp_path):
    from knot import cli

    traj = _two_hand_trajectory(sim)
    assert [len(s["curve"]) for s in traj["steps"]] == [5, 5, 5]
    rep = trajectory.replay(traj)
    assert [str(p) for p in rep.pdatas] == [s["pdata"] for s in traj["steps"]] and rep.matches
    path = tmp_path / "t.json"
    path.write_text(json.dumps(traj))
    assert trajectory.load_trajectory(path)["steps"][0]["curve"][4] == 14
    r = CliRunner().invoke(cli, ["replay", str(path), "--json"])
    assert r.exit_code == 0, r.output
    assert json.loads(r.output.strip().splitlines()[-1])["matches"]


@pytest.mark.parametrize("held, why", [(25, "held=25 is out of range"), (4, "held=4 is within"), ("x", "held='x'")])
def test_out_of_range_held_link_is_one_line_exit_2(sim, tmp_path, held, why):
    from knot import cli

    traj = _two_hand_trajectory(sim)
    traj["steps"][1]["curve"][4] = held
    traj["steps"][1]["curve"][0] = 3
    path = tmp_path / "t.json"
    path.write_text(json.dumps(traj))
    r = CliRunner().invoke(cli, ["replay", str(path)])
    assert r.exit_code == 2 and len(r.output.strip().splitlines()) == 1, r.output
    assert why in r.output and "steps[1].curve" in r.output and str(path) in r.output


# ---- the landscape probe ----
def test_landscape_probe_smoke(tmp_path):
    """Two goals, four curves of each family: the paired families share a0..a3, and the one-hand
    family reproduces the first probe's draw (generators [level, 78, k])."""
    from experiments import landscape

    out = tmp_path / "l.json"
    assert landscape.main(["--level", "1", "--curves", "4", "--starts", "2", "--out", str(out)]) == 0
    res = json.loads(out.read_text())
    assert res["curves_per_start"] == 4 and len(res["rows"]) == 2
    for f in landscape.FAMILIES:
        s = res["summary"][f]
        assert s["starts"] == 2 and 0 <= s["hit_rate"] <= 1 and 0 <= s["lost_rate"] <= 1
    assert 0 < res["summary"]["two-hand"]["held_share"] <= 1
    starts = landscape.level_starts(1, 1)
    s, moves, target, _ = starts[0]
    over, under = mdp.move_segments(s, moves[0])
    a = np.random.default_rng([1, 78, 0]).uniform(-1, 1, (4, 4))
    one = mdp.aimed_curve(s.points, over, under, a[0])
    two = mdp.aimed_curve(s.points, over, under, np.append(a[0], 0.9))
    assert one.held is None and (two.link, two.dx, two.dy, two.z_max) == (one.link, one.dx, one.dy, one.z_max)
    assert landscape.main(["--curves", "4", "--out", str(out)]) == 2
