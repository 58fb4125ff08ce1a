"""The planner: plans as a DAG, replanning from intermediate states, the hard budget, the random
executor tying real goals on the real simulator, replay, the eval protocol (crashes, resume), the
inverse-model baseline (inverse.py) and the CLI."""
import json
import time

import networkx as nx
import numpy as np
import pytest
from click.testing import CliRunner

import evaluate
import inverse
import knots
import planner
import topology
import trajectory
from rope_sim import Curve

EASY = evaluate.load_testsets()["sets"]["3-easy"]
ONE = topology.parse_pdata("1: O 2 +\n2: U 1 +")  # the most common 1-crossing diagram from random curves
UNKNOT = topology.parse_pdata("")


# ---- plans ----
def test_plans_count_and_sample_match_path_enumeration():
    goal = topology.parse_pdata(EASY[0])
    plans = planner.Plans([goal])
    paths = {tuple(p) for p in nx.all_simple_paths(plans.graph, UNKNOT, goal)}
    assert plans.count[UNKNOT] == len(paths) > 1
    assert plans.dist[UNKNOT] == nx.shortest_path_length(plans.graph, UNKNOT, goal)
    rng = np.random.default_rng(0)
    sampled = {tuple(plans.sample(UNKNOT, rng)) for _ in range(60 * len(paths))}
    assert sampled == paths  # uniform over all plans, and nothing else


def test_plans_exist_from_every_intermediate_state():
    """The reference compared search depth with the absolute crossing count, so a 2-crossing state
    got no plan to a 3-crossing goal. Here every state with a path to the goal has plans."""
    goal = topology.parse_pdata(EASY[0])
    plans = planner.Plans([goal])
    g = plans.graph
    inter = [s for s in g if 0 < s.n < goal.n and nx.has_path(g, s, goal)]
    assert any(s.n == 1 for s in inter) and any(s.n == 2 for s in inter)
    rng = np.random.default_rng(1)
    for s in inter:
        assert plans.count[s] > 0 and plans.dist[s] == nx.shortest_path_length(g, s, goal)
        path = plans.sample(s, rng)
        assert path[0] == s and path[-1] == goal
        assert all(g.has_edge(a, b) for a, b in zip(path, path[1:]))
    # states that cannot reach the goal are not in the DAG
    assert all(not nx.has_path(g, s, goal) for s in g if s.n <= goal.n and not plans.useful(s))


def test_bad_targets_are_one_line_errors():
    for bad in ["no-such-knot", "1: U 9 +", "1: O 2 +\n2: O 1 +"]:
        with pytest.raises(ValueError):
            planner.resolve_goals(bad)
    five = "_".join(f"{i}{'O' if i % 2 else 'U'}{11 - i}+" for i in range(1, 11))  # 5 crossings
    with pytest.raises(ValueError):
        planner.Plans.check_goals([topology.parse_pdata(five)])


# ---- the search on the simulator ----
def test_random_executor_ties_a_one_crossing_goal_and_replay_matches(pool):
    res = planner.tie([ONE], "random", budget_s=90, seed=0, pool=pool)
    assert res.success and res.final_pdata == ONE and res.seconds < 90
    steps = res.trajectory["steps"]
    assert steps and topology.parse_pdata(steps[-1]["pdata"]) == ONE
    rep = trajectory.replay(res.trajectory)
    assert rep.matches and rep.same_code and rep.final_pdata == ONE
    assert [str(p) for p in rep.pdatas] == [s["pdata"] for s in steps]


def test_random_executor_ties_a_3easy_goal_and_replans(pool):
    """3-easy #6, seed 0, the reference search: about 270 curves with the current rope (a curve budget,
    so that the load cannot make it fail)."""
    goal = topology.parse_pdata(EASY[5])
    res = planner.tie([goal], "random", budget_s=1800, seed=0, pool=pool, max_curves=1500,
                      cfg=planner.SearchConfig(search="reference"))
    assert res.success, res.stats
    assert trajectory.replay(res.trajectory).matches
    # the loop started from states reached on the way, not only from the straight rope
    assert sum(v for k, v in res.stats["starts"].items() if k >= 1) > 0
    assert res.stats["reached"].get(2, 0) > 0


def test_search_replans_from_intermediate_states(pool):
    """Start states are drawn from everything reached that has a plan (∝ crossings + 1)."""
    goal = topology.parse_pdata(EASY[0])
    search = planner.Search(planner.Plans([goal]), planner.RandomExecutor(), pool, seed=3)
    import time

    deadline = time.monotonic() + 15
    while time.monotonic() < deadline and not any(p.n >= 1 for p in search._start_states):
        search.step(deadline)
    assert any(p.n >= 1 for p in search._start_states), search.reached()
    for _ in range(10):
        search.follow_plan(time.monotonic() + 10)
    assert sum(v for k, v in search.starts.items() if k >= 1) > 0
    # every node but the root hangs off a parent with no more crossings, through its curves
    for node in search.tree.nodes[1:]:
        assert node.steps and node.pdata.n >= search.tree.nodes[node.parent].pdata.n
        assert node.steps[-1].pdata == node.pdata


def test_budget_is_a_hard_limit(pool):
    figure8 = knots.named_targets()["figure8"]
    res = planner.tie(figure8, "random", budget_s=3.0, seed=0, pool=pool)
    assert not res.success
    # the limit is checked before every batch: none begins past it, and the run lasts to it. How long
    # the batch in flight at the deadline takes depends on the machine's load, so it is not timed here.
    assert res.stats["last_batch_s"] is not None and res.stats["last_batch_s"] < 3.0
    assert res.stats["total_seconds"] >= 3.0 and res.curves > 0
    assert trajectory.replay(res.trajectory).matches  # the best partial trajectory replays too


# ---- inverse model ----
def test_encode_pdata_is_injective_and_uncapped_at_3():
    g = topology.build_graph(3)
    encs = {inverse.encode_pdata(p).tobytes() for p in g}
    assert len(encs) == g.number_of_nodes()
    f8 = knots.named_targets()["figure8"][0]
    assert inverse.encode_pdata(f8).shape == (inverse.ENC_DIM,)


def test_inverse_model_collects_trains_saves_and_proposes(tmp_path, pool):
    data = inverse.collect_inverse_data(10, pool, seed=0)
    assert len(data["curves"]) == 10
    for s, d in zip(data["src"], data["dst"]):
        assert topology.parse_pdata(str(d)).n == topology.parse_pdata(str(s)).n + 1
    ckpt, info = inverse.train_inverse(data, epochs=3)
    assert np.isfinite(info["val_loss"])
    inverse.save_inverse(ckpt, tmp_path / "inverse.pt")
    assert [f.name for f in tmp_path.iterdir()] == ["inverse.pt"]  # written atomically, no temporary left
    ex = planner.make_executor("inverse", tmp_path)
    assert ex.edge_ok(UNKNOT, ONE) and not ex.edge_ok(UNKNOT, topology.parse_pdata(EASY[0]))
    curves = inverse.sample_curves(ex.net, np.asarray(data["points"][0]), UNKNOT, ONE, 5, np.random.default_rng(0))
    assert len(curves) == 5 and all(isinstance(c, Curve) for c in curves)
    c = Curve(3, 0.25, -0.1, 0.05)
    back = inverse._target_to_curve(*inverse._curve_to_target(c))
    assert back.link == 3 and np.allclose(back.to_list(), c.to_list(), atol=1e-6)
    (tmp_path / "bad.pt").write_bytes(b"not a checkpoint")
    with pytest.raises(ValueError):
        inverse.load_inverse(tmp_path / "bad.pt")
    with pytest.raises(ValueError):
        planner.make_executor("inverse", tmp_path / "missing")


# ---- the command line ----
def test_cli_tie_replay_and_errors(tmp_path):
    from knot import cli

    runner = CliRunner()
    r = runner.invoke(cli, ["tie", "--target", "granny-knot", "--executor", "random"])
    assert r.exit_code == 2 and "error:" in r.output and len(r.output.strip().splitlines()) == 1
    out = tmp_path / "tie"
    r = runner.invoke(cli, ["tie", "--target", str(ONE), "--executor", "random", "--budget", "90s", "--workers", "1",
                            "--out", str(out), "--gif", "--json"])
    assert r.exit_code == 0, r.output
    j = json.loads(r.output.strip().splitlines()[-1])
    assert j["success"] and j["final_pdata"] == str(ONE) and j["curves"] >= 1
    assert {"success", "seconds", "curves", "final_pdata", "trajectory"} <= set(j)
    assert (out / "strip.png").stat().st_size > 0 and (out / "tie.gif").stat().st_size > 0
    pts = tmp_path / "final.npy"
    r = runner.invoke(cli, ["replay", j["trajectory"], "--points-out", str(pts), "--json"])
    assert r.exit_code == 0, r.output
    rj = json.loads(r.output.strip().splitlines()[-1])
    assert rj["matches"] and rj["final_pdata"] == str(ONE)
    assert np.load(pts).shape == (22, 3)
    assert topology.pdata_from_points(np.load(pts)) == ONE
    (tmp_path / "junk.json").write_text("{}")
    r = runner.invoke(cli, ["replay", str(tmp_path / "junk.json")])
    assert r.exit_code == 2 and "error:" in r.output


def test_skills_executor_runs_agent_episodes_in_the_planner(pool):
    """The skills executor with a real (freshly initialised, untrained) SAC agent for partition C:
    episodes of up to M curves for the planned move join T, and a solution replays."""
    import mdp
    import sac
    import skills

    agent = sac.SAC(mdp.OBS_DIM, mdp.ACT_DIM, sac.SACConfig(hidden=(32, 32)), seed=0)
    ex = planner.SkillsExecutor(skills.Skills({"G0": agent}, "C", M=3, rewards=mdp.Rewards(goal=1.0, stay=0.0, other=-1.0)), batch=4)
    assert ex.describe() == "skills-C-b4"  # a non-default batch names its column
    res = planner.tie([ONE], ex, budget_s=90, seed=0, pool=pool)
    assert res.success, res.stats
    assert trajectory.replay(res.trajectory).matches
    # the agents' sampling is reseeded from the search's rng: the same seed, the same run, even
    # with an executor that has already been used (as in `knot eval`, where runs share it)
    again = planner.tie([ONE], ex, budget_s=90, seed=0, pool=pool)
    assert again.trajectory["steps"] == res.trajectory["steps"] and again.curves == res.curves


def _busy(seconds: float) -> None:
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        pass


@pytest.mark.parametrize("executor", ["random", "skills"])
def test_curve_budget_is_hard_and_the_same_under_load(executor):
    """`max_curves` is a hard limit on simulated curves, counted at the pool for every executor; under
    it alone a seeded run gives the same result whether or not another process keeps a core busy."""
    import multiprocessing

    goals = planner.resolve_goals("figure8")[1]  # not reached in 150 curves
    runs = []
    for load in (False, True):
        busy = multiprocessing.get_context("spawn").Process(target=_busy, args=(60.0,)) if load else None
        if busy:
            busy.start()
        try:
            r = planner.tie(goals, executor, budget_s=600.0, seed=3, workers=1, max_curves=150)
        finally:
            if busy:
                busy.terminate()
                busy.join()
        runs.append(r)
    a, b = runs
    assert not a.success and a.curves == b.curves == 150 and a.trajectory["max_curves"] == 150
    assert a.trajectory["steps"] == b.trajectory["steps"] and a.stats["reached"] == b.stats["reached"]


@pytest.mark.parametrize("executor", ["inverse", "skills"])
def test_a_seeded_search_does_not_depend_on_the_torch_thread_count(executor, pool):
    """The networks' outputs differ in the last bits with torch's thread count (a Ray task has one, a
    plain process one per core); the executors infer on one thread, so the same seed gives the same
    curves, bit for bit, whatever the process was set to."""
    import torch

    goals = planner.resolve_goals("overhand")[1]
    ex = planner.make_executor(executor)
    before = torch.get_num_threads()
    runs = []
    try:
        for threads in (1, 2):
            torch.set_num_threads(threads)
            runs.append(planner.tie(goals, ex, budget_s=600.0, seed=42, pool=pool, max_curves=60))
    finally:
        torch.set_num_threads(before)
    a, b = runs
    assert a.curves == b.curves == 60 and a.trajectory["steps"] == b.trajectory["steps"]


# ---- the skills executor keeps every configuration its episodes pass through ----
@pytest.fixture(scope="module")
def shipped():
    return planner.SkillsExecutor.load(planner.DEFAULT_POLICIES)


def _replays(search, sim) -> None:
    """Re-execute each leaf's chain of curves from the straight rope: every node on it ends in its
    recorded P-data and points; the deepest leaf also through `trajectory.replay`."""
    tree = search.tree
    parents = {n.parent for n in tree.nodes}
    leaves = [i for i in range(1, len(tree)) if i not in parents]
    for i in leaves:
        sim.reset()
        for j in tree.path(i)[1:]:
            node = tree.nodes[j]
            for st in node.steps:
                r = sim.execute(st.curve)
                assert r.stable and topology.pdata_from_points(r.points) == st.pdata
            assert st.pdata == node.pdata and np.allclose(r.points, node.points, atol=1e-5)
            assert np.allclose(r.snapshot, node.snapshot)
    deep = max(leaves, key=lambda i: len(tree.steps_to(i)))
    traj = trajectory.trajectory_dict(tree.steps_to(deep), success=False, seconds=0.0, goals=[], executor="skills",
                                   seed=0, curves=0, budget_s=1.0, physics=search.pool.cfg)
    assert trajectory.replay(traj, sim).final_pdata == tree.nodes[deep].pdata


def test_a_batch_other_than_the_default_is_its_own_column(shipped):
    """Records of another batch size land in their own column (and folder), so that a resumed
    evaluation never settles the default's runs with them; the weights are the same."""
    big = planner.SkillsExecutor(shipped.skills, batch=12)
    assert shipped.describe() == "skills-C" and big.describe() == "skills-C-b12"
    assert big.weights() == shipped.weights()
    # and so for the baselines' batch of single curves
    assert planner.RandomExecutor().describe() == "random" and planner.RandomExecutor(1).describe() == "random-b1"
    net = planner.InverseExecutor.load().net
    assert planner.InverseExecutor(net).describe() == "inverse"
    assert planner.InverseExecutor(net, batch=1).describe() == "inverse-b1"


def test_skills_batch_adds_every_configuration_and_each_replays(pool, shipped):
    from rope_sim import RopeSim

    plans = planner.Plans(planner.resolve_goals("overhand")[1], edge_ok=shipped.edge_ok)
    search = planner.Search(plans, shipped, planner.CurveBudget(pool, 36), seed=0)
    root = search.tree.nodes[0]
    dst = plans.sample(root.pdata, search.rng)[1]
    eps = shipped.episodes(root, dst, plans.moves(root.pdata, dst), search.rng, search.pool, float("inf"))
    added = search.absorb(0, eps)
    kept = [(k, j) for k, e in enumerate(eps) for j, p in enumerate(e.pdatas) if p.n >= root.pdata.n and plans.useful(p)]
    assert len(added) == len(kept) == len(search.tree) - 1
    assert len(added) > sum(1 for e in eps if e.curves)  # intermediate configurations joined T
    ids = iter(i for i, _ in added)
    for e in eps:
        at = 0
        for j, p in enumerate(e.pdatas):
            if p.n < root.pdata.n or not plans.useful(p):
                continue
            i = next(ids)
            node = search.tree.nodes[i]
            assert node.parent == at and node.pdata == p and np.array_equal(node.snapshot, e.snapshots[j])
            at = i
            if j < len(e.pdatas) - 1:  # the episode went on: it was still in the source state
                assert p == root.pdata and len(node.steps) == 1
    _replays(search, RopeSim(pool.cfg))
    assert search.reached() and all(i in search._configs[search.tree.nodes[i].pdata] for i, _ in added)


def _grown(pool, shipped, seed, curves=40):
    plans = planner.Plans(planner.resolve_goals("overhand")[1], edge_ok=shipped.edge_ok)
    search = planner.Search(plans, shipped, planner.CurveBudget(pool, curves), seed=seed)
    while search.goal_node is None and not search.out_of_budget(float("inf")):
        search.step(float("inf"))
    return search


def test_skills_search_tree_replays_and_is_the_same_under_a_seed(pool, shipped):
    from rope_sim import RopeSim

    a, b = _grown(pool, shipped, 5), _grown(pool, shipped, 5)
    assert a.pool.used == b.pool.used == 40 and len(a.tree) == len(b.tree) > 1
    for x, y in zip(a.tree.nodes, b.tree.nodes):
        assert x.pdata == y.pdata and x.parent == y.parent and np.array_equal(x.snapshot, y.snapshot)
        assert [s.curve for s in x.steps] == [s.curve for s in y.steps]
    assert a._configs == b._configs and a.stats == b.stats
    tree = a.tree.nodes
    assert any(i and tree[n.parent].pdata == n.pdata for i, n in enumerate(tree))  # intermediate ones
    _replays(a, RopeSim(pool.cfg))
