"""The measurement entry points RESULTS.md cites (experiments/ and results/eval-paper/fisher.py):
each runs its smoke mode from the repository root and writes what it says; Fisher's test gives the
exact p of small tables and RESULTS.md's pooled counts from the committed Table I records."""
from __future__ import annotations

import importlib.util
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PY = sys.executable


def _run(*args, timeout=300):
    r = subprocess.run([PY, *args], cwd=ROOT, capture_output=True, text=True, timeout=timeout,
                       env=dict(os.environ, PYTHONPATH=str(ROOT)))
    assert r.returncode == 0, r.stderr[-2000:]
    return r


def test_reach_smoke_remakes_the_committed_rows(tmp_path):
    """The first 2 level-1 goals at 128 curves each: the same counts as the committed run's rows."""
    out = tmp_path / "reach.json"
    _run("-m", "experiments.reach", "1", "128", str(out), "--smoke")
    d = json.loads(out.read_text())
    assert d["goals"] == 2 and d["curves_per_goal"] == 128
    committed = json.loads((ROOT / "results" / "skills" / "multimodal" / "reach_l1.json").read_text())["rows"][:2]
    assert d["rows"] == committed


def test_reach_refuses_a_bad_count(tmp_path):
    r = subprocess.run([PY, "-m", "experiments.reach", "1", "0", str(tmp_path / "x.json")], cwd=ROOT,
                       capture_output=True, text=True, env=dict(os.environ, PYTHONPATH=str(ROOT)))
    assert r.returncode == 2 and "n: 0" in r.stderr and not (tmp_path / "x.json").exists()


def test_random_draws_smoke_gives_one_rate_per_draw_and_level(tmp_path):
    out = tmp_path / "draws.json"
    _run("-m", "experiments.random_draws", "2", str(out), "--smoke")
    d = json.loads(out.read_text())
    assert sorted(d["levels"]) == ["0", "1", "2"]
    for v in d["levels"].values():
        assert len(v["rates"]) == 2 and all(r in (0.0, 0.5, 1.0) for r in v["rates"])


def test_learning_curves_draw_from_the_committed_metrics(tmp_path):
    out = tmp_path / "curves.png"
    _run("-m", "experiments.learning_curves", "--out", str(out))
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


@pytest.mark.slow
def test_cluster_scale_trains_through_a_two_node_cluster_and_locally(tmp_path):
    """Two 1-CPU Ray nodes, 2 rope workers: one run on the cluster, one local, with SAC updates."""
    out = tmp_path / "cluster.json"
    _run("-m", "experiments.cluster_scale", str(out), "--steps", "150", "--random-steps", "30", "--workers", "2",
         "--nodes", "2", timeout=600)
    d = json.loads(out.read_text())
    assert d["nodes"] == 2 and [r["cluster"] for r in d["rows"]] == [False, True]
    for r in d["rows"]:
        assert r["workers"] == 2 and r["curves"] >= 150 and r["updates_per_s"] > 0


def test_cluster_scale_refuses_random_steps_beyond_the_run_and_a_folder_as_out(tmp_path):
    r = subprocess.run([PY, "-m", "experiments.cluster_scale", str(tmp_path / "x.json"), "--steps", "50",
                        "--random-steps", "50"], cwd=ROOT, capture_output=True, text=True,
                       env=dict(os.environ, PYTHONPATH=str(ROOT)))
    assert r.returncode == 2 and "--random-steps" in r.stderr and not (tmp_path / "x.json").exists()
    r = subprocess.run([PY, "-m", "experiments.cluster_scale", str(tmp_path)], cwd=ROOT, capture_output=True,
                       text=True, env=dict(os.environ, PYTHONPATH=str(ROOT)))
    assert r.returncode == 2 and "is a folder" in r.stderr and "Traceback" not in r.stderr, r.stderr


def _fisher():
    spec = importlib.util.spec_from_file_location("fisher", ROOT / "results" / "eval-paper" / "fisher.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_fisher_p_of_small_tables():
    f = _fisher()
    assert abs(f.fisher_p(3, 3, 0, 3) - 0.1) < 1e-12  # each extreme table has p 1/20
    assert f.fisher_p(5, 10, 5, 10) == 1.0
    assert abs(f.fisher_p(10, 10, 0, 10) - 2 / 184756) < 1e-15


def test_fisher_pools_table_one_as_results_md_says():
    r = _run("results/eval-paper/fisher.py", "--seeds", "0,7", "--sets", "3-medium,3-hard,3-eval,4-eval")
    pooled = [x for x in r.stdout.splitlines() if x.startswith("pooled:")]
    assert pooled == ["pooled: skills-C 55/120, inverse 56/120, random 45/120; skills-C vs inverse p=1.00, "
                      "skills-C vs random p=0.24, inverse vs random p=0.19"]


def test_fisher_pools_the_paper_three_by_search_as_results_md_says():
    r = _run("results/eval-paper/fisher.py", "--seeds", "7", "--sets", "3-medium,3-hard", "--searches",
             "reference,evidence,scored")
    pooled = [x for x in r.stdout.splitlines() if x.startswith("pooled:")]
    assert pooled == ["pooled: reference 26/60, evidence 34/60, scored 41/60; reference vs evidence p=0.20, "
                      "reference vs scored p=9.8e-03, evidence vs scored p=0.26"]
    r = _run("results/eval-paper/fisher.py", "--seeds", "7", "--sets", "3-medium,3-hard", "--searches",
             "reference,scored", "--curves", "2500")
    assert r.stdout.splitlines()[-1] == ("pooled: reference 26/60 (median 4,014 curves, 7 within 2,500), scored 41/60 "
                                         "(median 1,926 curves, 23 within 2,500); reference vs scored p=9.8e-03; "
                                         "within 2,500: reference vs scored p=1.3e-03")


def test_fisher_pools_the_test_sets_at_both_seeds_as_readme_says():
    """The README's pooled claims at seeds 0 and 7: 3-eval and 4-eval (all of it test), and the four harder sets."""
    r = _run("results/eval-paper/fisher.py", "--seeds", "0,7", "--sets", "3-eval,4-eval", "--searches",
             "reference,scored", "--curves", "2500")
    assert r.stdout.splitlines()[-1] == ("pooled: reference 111/240 (median 2,980 curves, 47 within 2,500), scored 158/240 "
                                         "(median 1,320 curves, 118 within 2,500); reference vs scored p=2.2e-05; "
                                         "within 2,500: reference vs scored p=1.0e-11")
    r = _run("results/eval-paper/fisher.py", "--seeds", "0,7", "--sets", "3-medium,3-hard,3-eval,4-eval", "--searches",
             "reference,scored")
    assert r.stdout.splitlines()[-1] == "pooled: reference 156/360, scored 241/360; reference vs scored p=2.5e-10"


def test_configurations_replays_a_solved_run_as_committed(tmp_path):
    """The cheapest solved record of the committed last-move configuration study, replayed curve for
    curve: the same configurations, features and winner; a missing column is one line and exit 2."""
    out = tmp_path / "c.json"
    _run("-m", "experiments.configurations", "--runs", "3-hard/aimed+evidence", "--cheapest", "1", "--out", str(out))
    (path, rows), = json.loads(out.read_text())["configurations"].items()
    committed = json.loads((ROOT / "results" / "landscape" / "configurations.json").read_text())["configurations"]
    assert rows == committed[path] and sum(r["winner"] for r in rows) == 1
    r = subprocess.run([PY, "-m", "experiments.configurations", "--runs", "3-hard/nobody", "--out", str(tmp_path / "x.json")],
                       cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert r.returncode == 2 and "3-hard/nobody" in r.stderr and len(r.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "x.json").exists()


def test_searches_plots_the_same_runs_that_fisher_counts(tmp_path):
    """experiments.searches reads the records through fisher.py's functions; its pooled counts over the runs every search
    has equal fisher.py's on the test split, and it writes its PNG; a bad set is one line and exit 2."""
    spec = importlib.util.spec_from_file_location("searches", ROOT / "experiments" / "searches.py")
    searches = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(searches)
    runs = searches.common_runs(["3-medium", "3-hard"], ["reference", "scored"], [7])
    pooled = {se: [c for e in runs for c in runs[e][se]] for se in ("reference", "scored")}
    assert {se: (sum(c is not None for c in cs), len(cs)) for se, cs in pooled.items()} == \
        {"reference": (26, 60), "scored": (41, 60)}  # fisher.py --searches reference,scored, pinned above
    out = tmp_path / "s.png"
    _run("-m", "experiments.searches", "--sets", "3-medium,3-hard", "--out", str(out))
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    r = subprocess.run([PY, "-m", "experiments.searches", "--sets", "3-nothing", "--out", str(tmp_path / "x.png")],
                       cwd=ROOT, capture_output=True, text=True, env=dict(os.environ, PYTHONPATH=str(ROOT)))
    assert r.returncode == 2 and "3-nothing" in r.stderr and len(r.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "x.png").exists()
