"""Tests of the evaluation protocol (evaluate.py, `knot eval`): budgets in time and curves, the
paper's curve budget, records that reruns under other budgets never replace, the older folder
layout, the tables and plots, resume, and runs as Ray tasks (local, on a cluster, killed with
kill -9 and resumed). Nothing is mocked: the runs are real searches on the simulator."""
from __future__ import annotations

import functools
import json
import os
import secrets
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

import evaluate
import knots
import planner
import topology
import util
from ray_head import ray_head as ray_head_cluster


# the eval machinery under the reference search, whose columns carry no suffix (the CLI tests below
# run the default search and check its columns)
run_eval = functools.partial(evaluate.run_eval, search="reference")

ROOT = Path(__file__).resolve().parents[1]
PY = sys.executable
EASY = evaluate.load_testsets()["sets"]["3-easy"]
ONE = topology.parse_pdata("1: O 2 +\n2: U 1 +")  # the most common 1-crossing diagram from random curves


class Boom(planner.RandomExecutor):
    def episodes(self, *a, **k):
        raise RuntimeError("boom inside the executor")


def _records(folder: Path) -> dict:
    return {p.name: json.loads(p.read_text()) for p in sorted(folder.glob("g*_s*.json")) if ".traj" not in p.name}


# ---- the paper's curve budget ----
def test_the_paper_budget_is_what_paper_means_and_the_tables_read():
    """`--max-curves paper` is the budget the README states, its runs are labelled as the paper's,
    and every table reads success at the one-process budget and at the paper's."""
    assert evaluate.parse_max_curves("paper") == evaluate.PAPER_CURVES
    assert f"`--max-curves paper` = {evaluate.PAPER_CURVES:,}" in (ROOT / "README.md").read_text()
    assert evaluate.budget_label(1800.0, evaluate.PAPER_CURVES).endswith("(paper)")
    assert not evaluate.budget_label(1800.0, evaluate.ONE_PROCESS_CURVES).endswith("(paper)")
    assert evaluate.REPORT_CURVES == (evaluate.ONE_PROCESS_CURVES, evaluate.PAPER_CURVES)
    assert evaluate.ONE_PROCESS_CURVES < evaluate.PAPER_CURVES


def test_parse_max_curves():
    assert evaluate.parse_max_curves("paper") == evaluate.parse_max_curves(" Paper ") == evaluate.PAPER_CURVES
    assert evaluate.parse_max_curves("30") == evaluate.parse_max_curves(30) == 30
    assert evaluate.parse_max_curves(None) is None
    for bad in ["0", "-1", "abc", "1.5", "", "papers", "1e3", str(10**10), True]:
        with pytest.raises(util.BadInput) as e:
            evaluate.parse_max_curves(bad)
        assert "\n" not in str(e.value) and (repr(bad) in str(e.value) or str(bad) in str(e.value))


# ---- runs, records, resume ----
def test_crash_inside_executor_counts_as_failure(tmp_path, pool):
    goals = [("easy1", [topology.parse_pdata(EASY[0])])]
    s = run_eval("crash-test", Boom(), tmp_path, seeds=[0], cap_s=30, goals=goals, pool=pool)
    assert s["success_rate"] == 0.0 and s["crashes"] == 1
    rec = s["runs"][0]
    assert rec["status"] == "crash" and not rec["success"]
    assert "boom inside the executor" in rec["traceback"] and "Traceback" in rec["traceback"]
    assert "crash-test" in (tmp_path / "table.md").read_text()


def test_eval_resume_skips_finished_runs(tmp_path, pool):
    goals = [("one", [ONE])]
    s1 = run_eval("resume-test", planner.RandomExecutor(), tmp_path, seeds=[0, 7], cap_s=60, goals=goals, pool=pool)
    assert s1["success_rate"] == 1.0 and not any(r.get("skipped") for r in s1["runs"])
    files = sorted((tmp_path / "runs" / "resume-test" / "random" / "cap60s").glob("g*_s*.json"))
    assert len(files) == 4  # two records, two trajectories
    mtimes = {f: f.stat().st_mtime_ns for f in files}
    s2 = run_eval("resume-test", Boom(), tmp_path, seeds=[0, 7], cap_s=60, goals=goals, pool=pool)
    assert all(r.get("skipped") for r in s2["runs"]) and s2["success_rate"] == 1.0  # Boom never ran
    assert {f: f.stat().st_mtime_ns for f in files} == mtimes
    tab = evaluate.table(tmp_path)
    assert tab["cap 1m"]["resume-test"]["random"]["solved"] == 2
    assert (tmp_path / "anytime_resume-test.png").stat().st_size > 0


def test_settled_needs_the_same_budget_and_policies():
    ok = {"status": "failed", "cap_s": 60.0, "seconds": 60.0, "policies": None, "max_curves": None}
    assert evaluate._settled(ok, 60)
    assert not evaluate._settled(dict(ok, cap_s=10.0), 60)  # another cap, shorter
    assert not evaluate._settled(dict(ok, cap_s=120.0), 60)  # or longer
    assert not evaluate._settled(dict(ok, max_curves=40), 60)
    assert evaluate._settled(dict(ok, max_curves=40), 60, max_curves=40)
    assert not evaluate._settled(dict(ok, status="crash"), 60)
    assert not evaluate._settled(dict(ok, status="solved", seconds=90.0), 60)
    assert evaluate._settled(dict(ok, status="solved", seconds=9.0), 60)
    assert not evaluate._settled(dict(ok, status="solved", seconds=9.0, policies="other"), 60)


def test_a_rerun_with_other_policies_never_replaces_records(tmp_path, pool):
    goals = [("one", [ONE])]
    ex = planner.RandomExecutor()
    run_eval("mine", ex, tmp_path, seeds=[0], cap_s=3.0, goals=goals, pool=pool, max_curves=5)
    folder = tmp_path / "runs" / "mine" / "random" / "cap3s_c5"
    first = _records(folder)
    with pytest.raises(ValueError, match="other policies"):
        run_eval("mine", ex, tmp_path, seeds=[0], cap_s=3.0, goals=goals, pool=pool, max_curves=5,
                          policies="runs/other")
    assert _records(folder) == first


def test_settled_needs_the_same_weights():
    ok = {"status": "failed", "cap_s": 60.0, "seconds": 60.0, "policies": None, "max_curves": None}
    assert evaluate._settled(dict(ok, weights="aaa"), 60, weights="aaa")
    assert not evaluate._settled(dict(ok, weights="aaa"), 60, weights="bbb")
    assert not evaluate._settled(dict(ok, weights=None), 60, weights="bbb")
    assert evaluate._settled(ok, 60, weights="bbb")  # written before records named their weights


def test_a_rerun_with_other_weights_never_replaces_records(tmp_path, pool):
    """The shipped policies may change between two runs of the same command: the records say which
    weights made them, and a rerun with others is refused instead of resuming into a mixed column."""
    import copy

    import torch

    goals = [("one", [ONE])]
    ex = planner.make_executor("inverse")
    run_eval("mine", ex, tmp_path, seeds=[0], cap_s=3.0, goals=goals, pool=pool, max_curves=5)
    folder = tmp_path / "runs" / "mine" / "inverse" / "cap3s_c5"
    first = _records(folder)
    assert [r["weights"] for r in first.values()] == [ex.weights()] and ex.weights() is not None
    again = planner.InverseExecutor(copy.deepcopy(ex.net))
    assert again.weights() == ex.weights()
    s = run_eval("mine", again, tmp_path, seeds=[0], cap_s=3.0, goals=goals, pool=pool, max_curves=5)
    assert all(r.get("skipped") for r in s["runs"])  # the same weights: resumed, nothing rerun
    with torch.no_grad():
        next(again.net.parameters()).view(-1)[0] += 1e-3
    assert again.weights() != ex.weights()
    with pytest.raises(ValueError, match="other weights"):
        run_eval("mine", again, tmp_path, seeds=[0], cap_s=3.0, goals=goals, pool=pool, max_curves=5)
    with pytest.raises(ValueError, match="other weights"):  # what `knot eval` checks before it starts
        evaluate._check_same_policies(folder, None, again.weights())
    assert _records(folder) == first
    assert planner.RandomExecutor().weights() is None
    sk = planner.make_executor("skills")
    assert sk.weights() == planner.make_executor("skills").weights() != ex.weights()


def test_reruns_under_other_budgets_add_records_beside_the_old_ones(tmp_path, pool):
    """Another --cap or another --max-curves into the same folder: a budget folder each, none
    replaced; the tables have one table per budget and say which budget each column is at."""
    goals = [("one", [ONE])]
    ex = planner.RandomExecutor()
    col = tmp_path / "runs" / "mine" / "random"
    run_eval("mine", ex, tmp_path, seeds=[0], cap_s=3.0, goals=goals, pool=pool)
    first = _records(col / "cap3s")
    run_eval("mine", ex, tmp_path, seeds=[0], cap_s=2.0, goals=goals, pool=pool)
    s = run_eval("mine", ex, tmp_path, seeds=[0], cap_s=60.0, goals=goals, pool=pool, max_curves=20)
    assert s["runs"][0]["max_curves"] == 20 and s["runs"][0]["curves"] <= 20 and not s["runs"][0].get("skipped")
    assert sorted(p.name for p in col.iterdir()) == ["cap2s", "cap3s", "cap60s_c20"]
    assert _records(col / "cap3s") == first
    for d, cap, mc in [("cap2s", 2.0, None), ("cap3s", 3.0, None), ("cap60s_c20", 60.0, 20)]:
        m = json.loads((col / d / "manifest.json").read_text())
        assert (m["cap_s"], m["max_curves"]) == (cap, mc)
        assert [(r["cap_s"], r["max_curves"]) for r in _records(col / d).values()] == [(cap, mc)]
    tab = evaluate.table(tmp_path)
    assert list(tab) == ["cap 2s", "cap 3s", "cap 1m, 20 curves"]
    assert all(set(t) == {"mine"} and set(t["mine"]) == {"random"} for t in tab.values())
    md = (tmp_path / "table.md").read_text()
    assert "### cap 1m, 20 curves" in md and "| set | search | random |" in md and "0.0333" not in md
    assert set(json.loads((tmp_path / "table.json").read_text())["table"]) == set(tab)
    # and the same budget again is resumed, not rerun
    again = run_eval("mine", Boom(), tmp_path, seeds=[0], cap_s=2.0, goals=goals, pool=pool)
    assert all(r.get("skipped") for r in again["runs"])


def test_the_older_layout_is_read_and_resumed(tmp_path, pool):
    """Records written directly in <column>/ (one manifest per column) count under the budget each
    ran with; a rerun under that budget skips them; nothing of that folder is rewritten."""
    old = tmp_path / "runs" / "mine" / "random"
    goals = [("one", [ONE])]
    util.write_json(old / "manifest.json", {"set": "mine", "column": "random", "cap_s": 5.0, "seeds": [0, 7],
                                            "goals": [["one", [str(ONE)]]]})
    base = {"set": "mine", "column": "random", "goal": 0, "label": "one", "policies": None, "curves": 12,
            "status": "solved", "seconds": 1.5, "success": True}
    util.write_json(old / "g00_s0.json", dict(base, seed=0, cap_s=60.0))  # its cap, not the manifest's
    util.write_json(old / "g00_s7.json", dict(base, seed=7, cap_s=5.0))
    util.write_json(old / "g00_s0_c40.json", dict(base, seed=0, cap_s=60.0, max_curves=40))
    before = {p.name: p.read_bytes() for p in old.iterdir()}
    tab = evaluate.table(tmp_path)
    assert {b: t["mine"]["random"]["solved"] for b, t in tab.items()} == {"cap 5s": 1, "cap 1m": 1, "cap 1m, 40 curves": 1}
    s = run_eval("mine", Boom(), tmp_path, seeds=[0, 7], cap_s=60.0, goals=goals, pool=pool, max_curves=40)
    assert [r.get("skipped", False) for r in s["runs"]] == [True, False] and s["runs"][1]["status"] == "crash"
    assert {p.name: p.read_bytes() for p in old.iterdir() if p.is_file()} == before
    cell = evaluate.table(tmp_path)["cap 1m, 40 curves"]["mine"]["random"]
    assert (cell["solved"], cell["done"], cell["total"], cell["crashes"]) == (1, 2, 2, 1)


# ---- tables ----
def _entry(runs, cap=60.0, max_curves=None):
    """runs: [(status, seconds, curves)] for goals 0, 1, ... with seed 0."""
    recs = [{"goal": g, "seed": 0, "status": st, "seconds": t, "curves": c} for g, (st, t, c) in enumerate(runs)]
    return {"manifest": {"cap_s": cap, "goals": runs, "seeds": [0]}, "records": recs, "cap_s": cap,
            "max_curves": max_curves}


def test_success_at_the_reference_curve_budgets_comes_from_the_same_runs():
    wall = _entry([("solved", 5.0, 100), ("solved", 20.0, 3000), ("solved", 50.0, 9000), ("failed", 60.0, 1000)])
    at = evaluate._cell(wall)["at_curves"]
    assert at == {"2500": {"solved": 1, "success_rate": 0.25, "lower_bound": True},
                  "8000": {"solved": 2, "success_rate": 0.5, "lower_bound": True}}
    curves = _entry([("solved", 5.0, 100), ("solved", 20.0, 2600), ("failed", 30.0, 3000)], cap=3600.0, max_curves=3000)
    assert evaluate._cell(curves)["at_curves"] == {"2500": {"solved": 1, "success_rate": 1 / 3, "lower_bound": False}}
    paper = _entry([("solved", 5.0, 100), ("failed", 30.0, 8000)], cap=3600.0, max_curves=evaluate.PAPER_CURVES)
    md = evaluate.table_markdown({"cap 1h, 8,000 curves (paper)": {"s": {"random": evaluate._cell(paper)}}})
    assert "50% at 2,500 curves, 50% at 8,000 curves" in md and "### cap 1h, 8,000 curves (paper)" in md and "| s | reference | 50% (1/2)" in md


def test_paired_speedups_use_only_runs_both_columns_solved():
    def col(times, cap=60.0):  # times per (goal, seed 0); None = failed
        return _entry([("failed", cap, 10 * cap) if t is None else ("solved", t, 10 * t) for t in times], cap)

    cols = {"random": col([10.0, 40.0, None, 30.0]), "skills-C": col([2.0, 20.0, 5.0, None])}
    sp = evaluate.paired_speedups(cols)
    # the interval: the median of a resample of the ratios (5, 2) is 2, 3.5 or 5
    assert sp == {"random/skills-C": {"pairs": 2, "median_speedup": (5.0 + 2.0) / 2, "median_curve_speedup": 3.5,
                                      "curve_speedup_ci": [2.0, 5.0]}}
    assert evaluate.bootstrap_median_ci([3.0] * 7) == [3.0, 3.0]
    lo, hi = evaluate.bootstrap_median_ci(np.arange(1.0, 41.0))
    assert 14 < lo < 20.5 < hi < 27 and evaluate.bootstrap_median_ci(np.arange(1.0, 41.0)) == [lo, hi]
    cell = evaluate._cell(cols["skills-C"])
    assert cell["solved"] == 3 and cell["median_seconds_solved"] == 5.0 and cell["seeds"] == [0]
    assert cell["median_curves_solved"] == 50.0 and cell["budget"] == "cap 1m"
    md = evaluate.table_markdown({"cap 1m": {"s": {k: evaluate._cell(v) for k, v in cols.items()}}}, {"cap 1m": {"s": sp}})
    assert "| cap 1m | s | random / skills-C | 2 | 3.50× | 3.50× | 2.00–5.00× |" in md and "### cap 1m" in md and "seeds 0" in md
    # curves and seconds can disagree: the curve ratio is its own
    cols["random"]["records"][0]["curves"] = 400  # 10 s, 400 curves against 2 s, 20 curves
    assert evaluate.paired_speedups(cols)["random/skills-C"]["median_curve_speedup"] == (20.0 + 2.0) / 2
    # the paper's Table I beside ours, for the sets it reports
    md = evaluate.table_markdown({"cap 1m": {"3-hard": {"random": evaluate._cell(cols["random"])},
                                              "s": {"random": evaluate._cell(cols["random"])}}})
    assert "| paper, Table I (30 min): C / TWISTED |" in md and md.count(" | 46 % / 0 % |") == 1
    assert evaluate.paper_success()["3-medium"] == {"G": 28, "A": 28, "C": 44, "AC": 26, "TWISTED": 0}


def test_table_md_has_a_row_per_set_and_search_and_a_column_per_executor():
    """Table I's layout: the reference search's columns (no suffix) and each other search's share
    the executor columns, one row per search (the reference search first, then the planner's order), `–` where a search has no run."""
    def cell(solved):
        return {"success_rate": solved / 2, "solved": solved, "done": 2, "total": 2, "median_seconds_solved": None,
                "median_curves_solved": None, "seeds": [0]}
    md = evaluate.table_markdown({"cap 1m": {"s": {"random": cell(0), "skills-C+scored": cell(1),
                                                   "random+evidence": cell(2), "aimed+scored": cell(1)}}})
    lines = [x for x in md.splitlines() if x.startswith("| s |") or x.startswith("| set |")]
    assert lines == ["| set | search | skills-C | random | aimed | paper, Table I (30 min): C / TWISTED |",
                     "| s | reference | – | 0% (0/2); seeds 0 | – | – |",
                     "| s | evidence | – | 100% (2/2); seeds 0 | – | – |",
                     "| s | scored | 50% (1/2); seeds 0 | – | 50% (1/2); seeds 0 | – |"]
    assert evaluate.split_column("skills-C+scored") == ("skills-C", "scored")
    assert evaluate.split_column("inverse") == ("inverse", "reference")


def test_anytime_curves_take_a_colour_per_executor_and_a_line_style_per_search():
    st = evaluate.anytime_styles(["aimed+scored, cap 1m", "inverse, cap 1m", "inverse+evidence, cap 1m",
                                  "inverse+scored, cap 1m", "skills-C, cap 1m"], ["c0", "c1", "c2"])
    assert list(st) == ["skills-C, cap 1m", "inverse+evidence, cap 1m", "inverse+scored, cap 1m", "inverse, cap 1m",
                        "aimed+scored, cap 1m"]
    assert [(x["color"], x["ls"]) for x in st.values()] == [("c0", ":"), ("c1", "--"), ("c1", "-"), ("c1", ":"), ("c2", "-")]
    assert st["inverse, cap 1m"]["name"] == "inverse, reference search"  # one budget: the title names it
    two = evaluate.anytime_styles(["random, cap 1m", "random, cap 2m"], ["c0"])
    assert [x["name"] for x in two.values()] == ["random, reference search, cap 1m", "random, reference search, cap 2m"]


def test_budget_names():
    assert evaluate.budget_dir(120.0) == "cap120s" and evaluate.budget_dir(3600, 8000) == "cap3600s_c8000"
    assert evaluate.budget_dir(0.5) == "cap0.5s"
    assert [evaluate.budget_label(c) for c in (90, 120, 3600, 5400, 0.5)] == ["cap 90s", "cap 2m", "cap 1h", "cap 90m",
                                                                              "cap 0.5s"]
    assert evaluate.budget_label(1800, evaluate.PAPER_CURVES) == "cap 30m, 8,000 curves (paper)"


def test_sets_load_from_the_repo_copy():
    goals, cap = evaluate.set_goals("3-easy")
    assert len(goals) == 10 and cap == 1800
    assert evaluate.set_goals("3-medium-1h")[1] == 3600
    assert len(evaluate.set_goals("4-eval")[0]) == 10
    (label, diagrams), = evaluate.set_goals("figure8")[0]
    assert label == "figure8" and all(d.n == 4 for d in diagrams)
    with pytest.raises(ValueError):
        evaluate.set_goals("nope")


# ---- the CLI ----
def test_eval_and_tie_cli_with_a_curve_budget_in_process(tmp_path):
    """`knot eval --parallel 1 --max-curves 30` runs in this process without Ray; `--max-curves
    paper` is PAPER_CURVES for `knot tie` too."""
    import knot

    had_ray = "ray" in sys.modules
    out = tmp_path / "ev"
    r = CliRunner().invoke(knot.cli, ["eval", "--set", "overhand", "--executor", "random", "--max-curves", "30",
                                      "--seeds", "0", "--workers", "1", "--cap", "1m", "--parallel", "1",
                                      "--out", str(out), "--quiet", "--json"])
    assert r.exit_code == 0, r.output[-2000:]
    res = json.loads(r.output.strip().splitlines()[-1])
    assert res["budget"] == "cap 1m, 30 curves" and [x["curves"] for x in res["runs"]] == [30]
    assert (out / "runs" / "overhand" / "random+scored" / "cap60s_c30" / "g00_s0.json").is_file()
    assert "| overhand | scored | 0% (0/1)" in (out / "table.md").read_text()
    assert "| set | search | random |" in (out / "table.md").read_text()
    assert had_ray or "ray" not in sys.modules
    r = CliRunner().invoke(knot.cli, ["tie", "--target", "overhand", "--executor", "random", "--budget", "1s",
                                      "--max-curves", "paper", "--workers", "1", "--out", str(tmp_path / "tie"),
                                      "--quiet", "--json"])
    assert r.exit_code == 3, r.output[-2000:]
    assert json.loads((tmp_path / "tie" / "trajectory.json").read_text())["max_curves"] == evaluate.PAPER_CURVES


def test_eval_cli_runs_all_three_executors_by_default(tmp_path):
    """Without --executor, `knot eval` runs skills, random and inverse on every (goal, seed): one
    record folder per executor, one table column each, and a JSON object per executor beside the
    skills' summary at the top level (the keys `knot eval --json` always has); each executor's
    records are what it gives alone."""
    import knot

    out, alone = tmp_path / "all", tmp_path / "alone"
    common = ["--set", "overhand", "--max-curves", "20", "--seeds", "0", "--workers", "1", "--cap", "1m",
              "--parallel", "1", "--quiet", "--json"]
    r = CliRunner().invoke(knot.cli, ["eval", *common, "--out", str(out)])
    assert r.exit_code == 0, r.output[-2000:]
    res = json.loads(r.output.strip().splitlines()[-1])
    columns = ["skills-C+scored", "random+scored", "inverse+scored"]
    assert res["set"] == "overhand" and [x["column"] for x in res["executors"]] == columns
    assert {k: res[k] for k in ("column", "success_rate", "runs")} == {k: res["executors"][0][k]
                                                                       for k in ("column", "success_rate", "runs")}
    assert all([y["curves"] for y in x["runs"]] == [20] for x in res["executors"])
    table_md = (out / "table.md").read_text()
    for column in columns:
        assert (out / "runs" / "overhand" / column / "cap60s_c20" / "g00_s0.json").is_file()
    header = "| set | search | skills-C | inverse | random |"
    assert header in table_md and table_md.count("| overhand | scored |") == 1
    r = CliRunner().invoke(knot.cli, ["eval", *common, "--executor", "inverse", "--out", str(alone)])
    assert r.exit_code == 0, r.output[-2000:]
    one = json.loads(r.output.strip().splitlines()[-1])
    assert one["column"] == "inverse+scored" and "executors" not in one
    traj = [json.loads((d / "runs" / "overhand" / "inverse+scored" / "cap60s_c20" / "g00_s0.traj.json").read_text())["steps"]
            for d in (out, alone)]
    assert traj[0] == traj[1]
    r = CliRunner().invoke(knot.cli, ["eval", *common, "--out", str(out)])  # everything recorded: all skipped
    assert r.exit_code == 0 and len(json.loads(r.output.strip().splitlines()[-1])["executors"]) == 3


def test_a_rerun_with_other_seeds_adds_them_to_the_table(tmp_path, pool):
    """Table I runs seed 0 of a set, then seed 7, into one folder: the tables count both seeds' runs
    (the second run's manifest adds its seeds; it does not replace the first's)."""
    goals = [("a", knots.named_targets()["overhand"])]
    for seeds in ([0], [7], [0]):
        run_eval("mine", planner.RandomExecutor(), tmp_path, seeds=seeds, cap_s=60.0, goals=goals,
                          pool=pool, max_curves=12)
    m = json.loads((tmp_path / "runs" / "mine" / "random" / "cap60s_c12" / "manifest.json").read_text())
    assert m["seeds"] == [0, 7]
    cell = evaluate.table(tmp_path)["cap 1m, 12 curves"]["mine"]["random"]
    assert cell["total"] == 2 and cell["done"] == 2 and cell["seeds"] == [0, 7]
    assert "seeds 0,7" in (tmp_path / "table.md").read_text()
    # another goal list (not an extension of the first) starts the manifest afresh
    other = [("b", knots.named_targets()["figure8"])]
    run_eval("mine", planner.RandomExecutor(), tmp_path, seeds=[7], cap_s=60.0, goals=other, pool=pool,
                      max_curves=12)
    m = json.loads((tmp_path / "runs" / "mine" / "random" / "cap60s_c12" / "manifest.json").read_text())
    assert m["seeds"] == [7] and m["goals"][0][0] == "b"


# ---- runs as Ray tasks (slow: each starts Ray) ----
def _env(**extra):
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join(p for p in (str(ROOT), env.get("PYTHONPATH", "")) if p)
    env.pop("RAY_ADDRESS", None)
    env.update(extra)
    return env




EVAL = ["-m", "knot", "eval", "--set", "overhand", "--executor", "random", "--cap", "5m", "--workers", "1",
        "--quiet", "--json"]


def _same_runs(a: Path, b: Path) -> None:
    """The records, trajectories and manifests of two eval folders agree apart from timings."""
    def load(root):
        out = {}
        for p in sorted((root / "runs").rglob("*.json")):
            d = json.loads(p.read_text().replace(str(root), "OUT"))
            for k in ("seconds", "total_seconds", "search_s", "sim_s"):  # wall times
                d.pop(k, None)
            out[str(p.relative_to(root))] = d
        return out
    la, lb = load(a), load(b)
    assert la == lb and la


@pytest.fixture
def ray_head(tmp_path):
    """A one-node Ray cluster with token authentication and its own token (tests/ray_head.py)."""
    env = _env(RAY_AUTH_MODE="token", RAY_AUTH_TOKEN=secrets.token_hex(32), RAY_USAGE_STATS_ENABLED="0")
    env.pop("PYTHONPATH")  # the cluster must get the code from the driver (working_dir), not from here
    with ray_head_cluster(tmp_path, env) as head:
        yield head


@pytest.mark.slow
def test_eval_on_a_cluster_matches_the_sequential_eval(ray_head, tmp_path):
    """`knot eval --address ADDR`: the runs are Ray tasks on the cluster (from the code the driver
    ships); records, trajectories and tables equal those of `--parallel 1` apart from timings."""
    args = ["--seeds", "0,7,42", "--max-curves", "40"]
    seq = subprocess.run([PY, *EVAL, *args, "--out", str(tmp_path / "seq")], cwd=tmp_path, env=_env(),
                         capture_output=True, text=True, timeout=300)
    assert seq.returncode == 0, seq.stderr[-3000:]
    env = _env(RAY_AUTH_MODE="token", RAY_AUTH_TOKEN=ray_head["token"])
    r = subprocess.run([PY, *EVAL, *args, "--address", ray_head["address"], "--out", str(tmp_path / "ray")],
                       cwd=tmp_path, env=env, capture_output=True, text=True, timeout=400)
    assert r.returncode == 0, r.stderr[-3000:]
    assert "cluster " + ray_head["address"] in r.stderr
    _same_runs(tmp_path / "seq", tmp_path / "ray")
    tables = [json.loads((tmp_path / d / "table.json").read_text())["table"] for d in ("seq", "ray")]
    for t in tables:
        for cell in t["cap 5m, 40 curves"]["overhand"].values():
            cell.pop("median_seconds_solved")
    assert tables[0] == tables[1]


def _session_pids(sid: int) -> list[int]:
    """The processes of session `sid` (the killed eval's, with the Ray it started)."""
    pids = []
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                stat = (d / "stat").read_text()
            except OSError:
                continue
            if int(stat.rsplit(")", 1)[1].split()[3]) == sid:
                pids.append(int(d.name))
    return pids


def _all_records(out: Path) -> dict:
    """The records of every executor's folder under OUT/runs/overhand/, by column and file name."""
    return {f"{d.parent.name}/{k}": v for d in sorted((out / "runs" / "overhand").glob("*/cap300s_c60"))
            for k, v in _records(d).items()}


@pytest.mark.slow
def test_a_killed_parallel_eval_resumes_with_the_missing_runs_only(tmp_path):
    """kill -9 of `knot eval --parallel 2` with all three executors (the default; and of the Ray it
    started) after its first record: the rerun keeps every record written, runs only the missing
    runs, and ends as sequential evals of each executor alone."""
    out = tmp_path / "par"
    eval_all = [a for a in EVAL if a not in ("--executor", "random")]
    args = [*eval_all, "--seeds", "0,7,42,101", "--max-curves", "60", "--parallel", "2", "--out", str(out)]
    temps = set(Path("/tmp").glob("knot-ray-*"))
    proc = subprocess.Popen([PY, *args], cwd=tmp_path, env=_env(), stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL, start_new_session=True)
    try:
        deadline = time.monotonic() + 240
        while not _all_records(out):
            assert proc.poll() is None and time.monotonic() < deadline
            time.sleep(0.05)
    finally:
        for pid in _session_pids(proc.pid):  # the eval and everything it started, by id
            try:
                os.kill(pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
        proc.wait(30)
        import shutil

        for t in set(Path("/tmp").glob("knot-ray-*")) - temps:  # the killed Ray's session files
            shutil.rmtree(t, ignore_errors=True)
    kept = _all_records(out)
    assert 1 <= len(kept) < 12, kept.keys()
    r = subprocess.run([PY, *args], cwd=tmp_path, env=_env(), capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr[-3000:]
    after = _all_records(out)
    assert len(after) == 12 and all(after[k] == v for k, v in kept.items())
    res = json.loads(r.stdout.strip().splitlines()[-1])
    assert [x["column"] for x in res["executors"]] == ["skills-C+scored", "random+scored", "inverse+scored"]
    assert sum(x.get("skipped", False) for e in res["executors"] for x in e["runs"]) == len(kept)
    for x in ("skills", "random", "inverse"):
        seq = subprocess.run([PY, *eval_all, "--executor", x, "--seeds", "0,7,42,101", "--max-curves", "60",
                              "--out", str(tmp_path / "seq")], cwd=tmp_path, env=_env(), capture_output=True,
                             text=True, timeout=400)
        assert seq.returncode == 0, seq.stderr[-3000:]
    _same_runs(tmp_path / "seq", out)


def test_the_breakdown_counts_last_move_batches_and_hits_from_the_edges():
    """Where the curves went: the last-move batches and hits are the record's edges into a goal
    diagram, summed over the runs by hand."""
    goal = "1: O 4 +\n2: U 3 +\n3: O 2 +\n4: U 1 +"
    g = "1O4+_2U3+_3O2+_4U1+"

    def rec(edges, curves):
        return {"goals": [goal], "curves": curves, "sim_s": 10.0, "search_s": 0.1, "edges": edges,
                "breakdown": {"by_moves_left": {"1": curves}, "exploring": 0, "last_move": curves, "configs": {"unknot": 1}}}

    a = rec({"unknot>1O2+_2U1+": [4, 1, 24], f"1O2+_2U1+>{g}": [10, 1, 60]}, 84)
    b = rec({f"1O2+_2U1+>{g}": [7, 0, 42], f"1U2+_2O1+>{g}": [3, 0, 18], "unknot>1U2+_2O1+": [2, 2, 12]}, 72)
    assert evaluate.last_move_counts(a) == (10, 1) and evaluate.last_move_counts(b) == (10, 0)
    assert evaluate.last_move_counts({"goals": [goal]}) == (0, 0)  # a record from before the edges
    bd = evaluate.breakdown_summary({"c8000": {"3-x": {"col": {"records": [a, b]}}}})["c8000"]["3-x"]["col"]
    assert (bd["last_move_batches"], bd["last_move_hits"], bd["runs"]) == (20, 1, 2)
    assert "| 1 of 20 |" in "\n".join(evaluate._breakdown_markdown({"c8000": {"3-x": {"col": bd}}}))
