"""The evidence search (evidence.py, planner.EvidenceSearch): its counts equal hand counts, its
choices follow the evidence, it is deterministic under a curve budget, and the reference search
still reproduces the committed Table I records curve for curve."""
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import evidence
import mdp
import planner
import rope_sim
import topology

ROOT = Path(__file__).resolve().parents[1]
P = topology.parse_pdata
UNKNOT = P("")
ONE = P("1: O 2 +\n2: U 1 +")
ONE_B = P("1: U 2 -\n2: O 1 -")
TWO = P("1: O 4 +\n2: U 3 +\n3: O 2 +\n4: U 1 +")


def _diamond():
    """unknot -> ONE -> TWO and unknot -> ONE_B -> TWO: two plans to one goal."""
    return {UNKNOT: [ONE, ONE_B], ONE: [TWO], ONE_B: [TWO]}, [TWO]


def test_edge_model_estimates_equal_hand_counts():
    succ, goals = _diamond()
    m = evidence.EdgeModel(succ, goals, prior=(1.0, 3.0))
    trials = [(UNKNOT, ONE, True, 6), (UNKNOT, ONE, False, 6), (UNKNOT, ONE, False, 5), (ONE, TWO, False, 6),
              (ONE, TWO, True, 4), (UNKNOT, ONE_B, False, 6)]
    for src, dst, hit, curves in trials:
        m.record(src, dst, hit, curves)
    assert m.to_json() == {"unknot>1O2+_2U1+": [3, 1, 17], "unknot>1U2-_2O1-": [1, 0, 6],
                           "1O2+_2U1+>1O4+_2U3+_3O2+_4U1+": [2, 1, 10]}
    assert m.mean(UNKNOT, ONE) == pytest.approx((1 + 1) / (1 + 3 + 3))
    assert m.mean(ONE, TWO) == pytest.approx((1 + 1) / (1 + 3 + 2))
    assert m.mean(ONE_B, TWO) == pytest.approx(1 / 4)  # untried: the prior
    assert m.cost(UNKNOT, ONE, default=6.0) == pytest.approx((6 + 17) / (1 + 3))


def test_thompson_draws_turn_from_an_edge_that_keeps_failing():
    succ, goals = _diamond()
    m = evidence.EdgeModel(succ, goals)
    rng = np.random.default_rng(0)
    first = [m.draw(rng, 6.0)[1][UNKNOT] for _ in range(400)]
    assert 0.35 < first.count(ONE) / 400 < 0.65  # no evidence: both plans alike
    for _ in range(60):
        m.record(ONE, TWO, False, 6)  # the last move from ONE keeps failing
    later = [m.draw(rng, 6.0)[1][UNKNOT] for _ in range(400)]
    assert later.count(ONE_B) / 400 > 0.9
    value, nxt = m.draw(rng, 6.0)
    assert value[TWO] == (1.0, 0.0) and nxt[ONE] == TWO and set(value) == {UNKNOT, ONE, ONE_B, TWO}


def test_configuration_choice_tries_fresh_ones_and_returns_to_one_that_hit():
    ev = evidence.ConfigEvidence(strength=2.0)
    rng = np.random.default_rng(1)
    configs = list(range(10))
    for c in configs[:9]:
        for _ in range(5):
            ev.record(ONE, TWO, c, False)  # nine configurations failed 5 times each
    assert {ev.choose(ONE, TWO, configs, 0.2, rng) for _ in range(50)} == {9}  # the untried one first
    ev.record(ONE, TWO, 3, True)
    ev.record(ONE, TWO, 3, True)
    picks = [ev.choose(ONE, TWO, configs, 0.2, rng) for _ in range(200)]
    assert set(picks) == {3, 9} and picks.count(3) > picks.count(9)  # one that hit competes with it
    ev.record(ONE, TWO, 9, False)
    picks = [ev.choose(ONE, TWO, configs, 0.2, rng) for _ in range(200)]  # all tried: by their draws
    assert max(set(picks), key=picks.count) == 3 and picks.count(0) < 20


def test_the_configuration_scorer_tries_the_best_scored_of_its_draws():
    configs = list(range(100))
    ev = evidence.ConfigEvidence()
    a, b = np.random.default_rng(3), np.random.default_rng(3)
    # one draw, or no score: the evidence search's uniform untried pick, draw for draw
    assert [ev.choose(ONE, TWO, configs, 0.2, a, score=lambda i: -i, draws=1) for _ in range(20)] == \
           [ev.choose(ONE, TWO, configs, 0.2, b) for _ in range(20)]
    a, hand = np.random.default_rng(4), np.random.default_rng(4)
    for _ in range(20):  # nothing tried: eight uniform draws, the best-scored (the first among equals) wins
        drawn = [configs[int(hand.integers(100))] for _ in range(8)]
        assert ev.choose(ONE, TWO, configs, 0.2, a, score=lambda i: i // 10, draws=8) == max(drawn, key=lambda i: i // 10)
    for c in configs[50:]:
        ev.record(ONE, TWO, c, False)  # the best-scored half failed: the tournament is among the untried
    picks = [ev.choose(ONE, TWO, configs, 0.2, a, score=lambda i: i, draws=8) for _ in range(50)]
    assert max(picks) < 50 and np.mean(picks) > 35


def test_segment_score_counts_the_under_segments_links():
    sim = rope_sim.RopeSim()
    root = planner.Tree(sim.reset(), sim.points()).nodes[0]
    plans = planner.Plans([TWO])
    assert [planner.segment_score(root, plans.moves(UNKNOT, t)) for t in plans.succ[UNKNOT]] == [21, 21]  # one segment
    rec, traj = _committed("results/eval-paper/runs/3-easy/random/cap1800s_c8000/g06_s7.json")
    plans, scores = planner.Plans([topology.parse_pdata(g) for g in rec["goals"]]), []
    for st in traj["steps"]:  # the straight rope replayed along a committed solution
        r = sim.execute(rope_sim.Curve.from_list(st["curve"]))
        node = planner.Node(topology.pdata_from_points(r.points), sim.snapshot(), np.asarray(r.points), 0, (), 0.0)
        for t in plans.succ.get(node.pdata, []) if node.pdata.n else []:  # with crossings: segments split the rope
            start, moves = mdp.Start(node.snapshot, node.points, node.pdata), plans.moves(node.pdata, t)
            under = [len(mdp.move_segments(start, m)[1]) for m in moves]
            assert planner.segment_score(node, moves) == max(under) and 1 <= max(under) < 21
            scores.append(max(under))
    assert scores  # the solution passed through states with moves left


def test_scored_search_ties_a_goal_deterministically(pool):
    """Two seeded runs repeat curve for curve; and the search reads no budget (the limit only cuts
    the last batch short), so a run given exactly the curves a longer run solved in repeats it, and
    one given a curve fewer is no later: a record solved within N curves counts as solved at budget N."""
    goals = planner.resolve_goals("1: O 4 +\n2: U 3 +\n3: O 2 +\n4: U 1 +")[1]
    cfg = planner.SearchConfig(search="scored")
    a, b = [planner.tie(goals, "aimed", budget_s=600, seed=5, pool=pool, max_curves=400, cfg=cfg) for _ in range(2)]
    assert a.success and a.stats["search"] == "scored" and a.trajectory["search"] == "scored"
    assert a.curves == b.curves and a.trajectory["steps"] == b.trajectory["steps"] and a.stats["edges"] == b.stats["edges"]
    c, d = [planner.tie(goals, "aimed", budget_s=600, seed=5, pool=pool, max_curves=n, cfg=cfg)
            for n in (a.curves, a.curves - 1)]
    assert c.success and c.curves == a.curves and c.trajectory["steps"] == a.trajectory["steps"]
    assert d.curves < a.curves and d.trajectory["steps"][:-1] == a.trajectory["steps"][:-1]


def test_evidence_search_ties_a_goal_deterministically_and_logs_where_curves_went(pool):
    goals = planner.resolve_goals("1: O 4 +\n2: U 3 +\n3: O 2 +\n4: U 1 +")[1]
    cfg = planner.SearchConfig(search="evidence")
    runs = [planner.tie(goals, "random", budget_s=600, seed=5, pool=pool, max_curves=400, cfg=cfg) for _ in range(2)]
    a, b = runs
    assert a.stats["search"] == "evidence" and a.trajectory["search"] == "evidence"
    assert a.curves == b.curves and a.trajectory["steps"] == b.trajectory["steps"]
    assert a.stats["edges"] == b.stats["edges"] and a.stats["breakdown"] == b.stats["breakdown"]
    bd = a.stats["breakdown"]
    assert sum(bd["by_crossings"].values()) == sum(bd["by_moves_left"].values()) == a.curves
    assert bd["exploring"] == 0 and 0 <= bd["last_move"] <= a.curves
    # a blind executor's batch counts for every next state of its source
    assert a.stats["edges"]["unknot>1O2+_2U1+"][0] == a.stats["edges"]["unknot>1U2+_2O1+"][0]
    assert a.stats["search_s"] < a.stats["sim_s"]


def _committed(rel: str) -> tuple[dict, dict]:
    rec = json.loads((ROOT / rel).read_text())
    traj = json.loads((ROOT / rel.replace(".json", ".traj.json")).read_text())
    return rec, traj


@pytest.mark.parametrize("rel", [
    "results/eval-paper/runs/3-easy/skills-C/cap1800s_c8000/g01_s7.json",
    "results/eval-paper/runs/3-easy/inverse/cap1800s_c8000/g06_s0.json",
    "results/eval-paper/runs/3-easy/random/cap1800s_c8000/g06_s7.json",
])
def test_reference_search_reproduces_committed_table_records(rel, pool):
    rec, traj = _committed(rel)
    executor = {"skills-C": "skills", "inverse": "inverse", "random": "random"}[rec["column"]]
    goals = [topology.parse_pdata(g) for g in rec["goals"]]
    r = planner.tie(goals, executor, budget_s=rec["cap_s"], seed=rec["seed"], pool=pool,
                    max_curves=rec["max_curves"], cfg=planner.SearchConfig(search="reference"))
    assert r.success and r.curves == rec["curves"] and str(r.final_pdata) == rec["final_pdata"]
    assert [s["curve"] for s in r.trajectory["steps"]] == [s["curve"] for s in traj["steps"]]


def test_an_unknown_search_is_a_one_line_error(tmp_path):
    r = subprocess.run([sys.executable, "-m", "knot", "tie", "--target", "overhand", "--search", "greedy", "--out",
                        str(tmp_path / "o")], capture_output=True, text=True, cwd=tmp_path, timeout=120)
    assert r.returncode == 2 and "greedy" in r.stderr and len(r.stderr.strip().splitlines()) == 1
    with pytest.raises(ValueError, match="unknown search"):
        planner.tie([ONE], "random", cfg=planner.SearchConfig(search="greedy"))
    assert not (tmp_path / "o").exists()


def test_the_command_line_offers_exactly_the_planners_executors_and_searches():
    """options.py spells the names itself (so that start-up does not load planner); they must agree."""
    import knot
    import options

    def choices(command, option):
        return next(tuple(p.type.choices) for p in knot.cli.commands[command].params if p.name == option)

    assert choices("tie", "executor") == options.EXECUTORS == planner.EXECUTORS
    assert choices("eval", "executor") == ("all",) + planner.EXECUTORS
    assert choices("tie", "search") == choices("eval", "search") == options.SEARCHES == planner.SEARCHES
    defaults = {p.default for c in ("tie", "eval") for p in knot.cli.commands[c].params if p.name == "search"}
    assert defaults == {options.DEFAULT_SEARCH} == {planner.SearchConfig().search}
    for name in ("random", "aimed"):
        assert planner.make_executor(name).name == name
    with pytest.raises(ValueError, match="use skills, random, aimed or inverse"):
        planner.make_executor("greedy")


def test_evidence_search_reproduces_its_committed_records(pool):
    """The evidence search's Table I records (results/eval-paper, +evidence columns) stay valid: a
    rerun gives the same run, curve for curve."""
    rel = "results/eval-paper/runs/3-medium/skills-C+evidence/cap1800s_c8000/g02_s0.json"
    rec, traj = _committed(rel)
    goals = [topology.parse_pdata(g) for g in rec["goals"]]
    r = planner.tie(goals, "skills", budget_s=rec["cap_s"], seed=rec["seed"], pool=pool, max_curves=rec["max_curves"],
                    cfg=planner.SearchConfig(search="evidence"))
    assert rec["search"] == "evidence" and r.success and r.curves == rec["curves"]
    assert [s["curve"] for s in r.trajectory["steps"]] == [s["curve"] for s in traj["steps"]]
    assert r.stats["edges"] == rec["edges"] and r.stats["breakdown"] == rec["breakdown"]


def test_aimed_curves_grasp_the_moves_over_segment_and_tie_deterministically(pool):
    """The aimed executor reads uniform numbers in the planned move's frame: every curve grasps a link
    of the over segment of one of the edge's moves; a seeded run repeats curve for curve."""
    goals = planner.resolve_goals("1: O 4 +\n2: U 3 +\n3: O 2 +\n4: U 1 +")[1]
    cfg = planner.SearchConfig(search="evidence")
    runs = [planner.tie(goals, "aimed", budget_s=600, seed=4, pool=pool, max_curves=300, cfg=cfg) for _ in range(2)]
    a, b = runs
    assert a.curves == b.curves and a.trajectory["steps"] == b.trajectory["steps"]
    assert a.success and a.stats["edges"] == b.stats["edges"]
    # not blind: a batch counts for the planned next state only
    assert a.stats["edges"]["unknot>1O2+_2U1+"][0] != a.stats["edges"]["unknot>1U2+_2O1+"][0]

    # from a one-crossing configuration, every curve grasps a link of the planned moves' over segments
    sim = rope_sim.RopeSim(pool.cfg)
    sim.reset()
    for step in a.trajectory["steps"]:  # replay the run to its first one-crossing configuration
        r = sim.execute(rope_sim.Curve.from_list(step["curve"]))
        start = mdp.Start(r.snapshot, r.points)
        if start.pdata.n == 1:
            break
    plans = planner.Plans([TWO])
    dsts = plans.succ.get(start.pdata, [])
    assert start.pdata.n == 1 and dsts
    for dst in dsts:
        moves = plans.moves(start.pdata, dst)
        overs = set().union(*(set(mdp.move_segments(start, m)[0].tolist()) for m in moves))
        node = planner.Tree(r.snapshot, r.points).nodes[0]
        eps = planner.AimedExecutor().episodes(node, dst, moves, np.random.default_rng(0), pool, float("inf"))
        assert len(eps) == 6 and {e.curves[0].link for e in eps if e.curves} <= overs


def test_tie_and_eval_take_the_aimed_executor_on_the_command_line(tmp_path):
    """`--executor aimed` reaches the planner from both commands; eval's record names its column."""
    r = subprocess.run([sys.executable, "-m", "knot", "tie", "--target", "overhand", "--executor", "aimed", "--max-curves",
                        "24", "--quiet", "--out", str(tmp_path / "t")], capture_output=True, text=True, cwd=ROOT, timeout=300)
    assert r.returncode in (0, 3), r.stderr[-1500:]  # 3: not solved within the budget
    assert json.loads((tmp_path / "t" / "trajectory.json").read_text())["executor"] == "aimed"
    r = subprocess.run([sys.executable, "-m", "knot", "eval", "--set", "3-easy", "--executor", "aimed", "--seeds", "0",
                        "--max-curves", "12", "--workers", "1", "--quiet", "--out", str(tmp_path / "e")],
                       capture_output=True, text=True, cwd=ROOT, timeout=600)
    assert r.returncode == 0, r.stderr[-1500:]
    recs = [json.loads(p.read_text()) for p in (tmp_path / "e" / "runs" / "3-easy" / "aimed+scored").glob("*/g*_s0.json")]
    assert len(recs) == 10 and all(x["column"] == "aimed+scored" and x["curves"] <= 12 for x in recs)
