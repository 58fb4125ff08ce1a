"""Tests of sweeps/: the YAML schema (rejections name the key), the shipped sweep files, the
results folder (bootstrap intervals, table, chart, learning curves, resume from it without the run
folder), a real end-to-end `knot sweep sweeps/smoke.yaml` on Ray Tune (CSV, trial folders, the
learning curve in Tune's logs, resume), a sweep whose driver is killed with SIGKILL, a trial that
fails while the other finishes, and RayPool against a Ray head started here (same results as
serial execution). Nothing is mocked in the end-to-end tests: the trials run the real train.train,
skill_eval.skill_eval and evaluate.run_eval."""
from __future__ import annotations

import csv
import json
import os
import secrets
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml

import util
from sweeps import report
from sweeps.runner import SweepError, load_sweep, parse_sweep, run_sweep
from sweeps.trial import _EvalTail, train_plan
from ray_head import free_port, ray_head as ray_head_cluster

ROOT = Path(__file__).resolve().parents[1]
PY = sys.executable

BASE = {
    "grid": {"partition": ["G", "C"], "seed": [0]},
    "train": {"steps": 100},
}


def _doc(**changes):
    """BASE with top-level sections replaced (None deletes one)."""
    doc = json.loads(json.dumps(BASE))
    for k, v in changes.items():
        if v is None:
            doc.pop(k, None)
        else:
            doc[k] = v
    return doc


def _env(**extra):
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join(p for p in (str(ROOT), env.get("PYTHONPATH", "")) if p)
    env.pop("RAY_ADDRESS", None)
    env.update(extra)
    return env


# ---- schema ---------------------------------------------------------------------------------

REJECTIONS = [
    # (document, the key the one-line message must start with)
    (_doc(grdi={}), "grdi: unknown key"),
    (_doc(grid=None), "grid: missing"),
    (_doc(grid={}), "grid: empty"),
    (_doc(grid=[1, 2]), "grid: expected a mapping"),
    (_doc(grid={"partition": ["G"], "seed": []}), "grid.seed: empty list"),
    (_doc(grid={"partition": ["G"]}), "grid.seed: missing"),
    (_doc(grid={"partition": ["G"], "seed": [0], "lr": [1.0]}), "grid.lr: unknown key"),
    (_doc(grid={"partition": ["G"], "seed": [0, "1"]}), "grid.seed[1]: expected int"),
    (_doc(grid={"partition": ["G"], "seed": True}), "grid.seed[0]: expected int"),
    (_doc(grid={"partition": ["G"], "seed": [-1]}), "grid.seed[0]: -1 must be >= 0"),
    (_doc(grid={"partition": ["X"], "seed": [0]}), "grid.partition[0]: 'X' is not one of"),
    (_doc(grid={"partition": ["G", "G"], "seed": [0]}), "grid.partition: repeated"),
    (_doc(grid={"partition": "G", "seed": 0, "reward_other": ["1e-1"]}), "grid.reward_other[0]: '1e-1' is a string"),
    (_doc(grid={"partition": "G", "seed": 0, "reward_stay": ["low"]}), "grid.reward_stay[0]: expected float"),
    (_doc(grid={"partition": "G", "seed": 0, "M": [0]}), "grid.M[0]: 0 must be >= 1"),
    (_doc(grid={"partition": "G", "seed": 0, "reward_goal": {"a": 1}}), "grid.reward_goal: expected a value or a list"),
    (_doc(train=None), "train: missing"),
    (_doc(train={}), "train.steps: missing"),
    (_doc(train={"steps": 0}), "train.steps: 0 must be >= 1"),
    (_doc(train={"steps": 2.5}), "train.steps: expected int"),
    (_doc(train={"steps": 10, "stepz": 1}), "train.stepz: unknown key"),
    (_doc(train={"steps": 10, "M": 5}), "train.M: set it as grid.M"),
    (_doc(train={"steps": 10, "reward_other": -0.5}), "train.reward_other: set it as grid.reward_other"),
    (_doc(train={"steps": 10, "her": "yes"}), "train.her: expected bool"),
    (_doc(train={"steps": 10, "n_envs": 0}), "train.n_envs: 0 must be >= 1"),
    (_doc(train={"steps": 10, "levels": []}), "train.levels: empty list"),
    (_doc(train={"steps": 10, "levels": [1, 2]}), "train.levels: [1, 2] must start at 0"),
    (_doc(train={"steps": 10, "levels": [0, 2]}), "train.levels: [0, 2] must be consecutive"),
    (_doc(train={"steps": [10, 20], "levels": [0]}), "train.steps: 2 values for 1 levels"),
    (_doc(train={"steps": 10, "workers": 0}), "train.workers: 0 must be >= 1"),
    (_doc(train={"steps": 10, "max_time": "ten minutes"}), "train.max_time: bad duration"),
    (_doc(sac={"lr": 0.1}), "sac.lr: unknown key"),
    (_doc(sac={"hidden": []}), "sac.hidden: expected a non-empty list"),
    (_doc(sac={"hidden": [64, "wide"]}), "sac.hidden[1]: expected int"),
    (_doc(sac={"gamma": 2.0}), "sac: gamma must be in [0, 1]"),
    (_doc(eval={"seeds": [0]}), "eval.set: missing"),
    (_doc(eval={"set": "4-hard"}), "eval.set: '4-hard' is not one of"),
    (_doc(eval={"set": "3-easy", "cap": "5 minutes"}), "eval.cap: bad duration"),
    (_doc(eval={"set": "3-easy", "cap": -3}), "eval.cap: duration must be > 0"),
    (_doc(eval={"set": "3-easy", "goals": 99}), "eval.goals: 99 but set 3-easy has 10 goals"),
    (_doc(eval={"set": "3-easy", "seeds": []}), "eval.seeds: empty list"),
    (_doc(eval={"set": "3-easy", "executor": "inverse"}), "eval.executor: 'inverse' is not one of"),
    (_doc(eval={"set": "3-easy", "budget": "5m"}), "eval.budget: unknown key"),
    (_doc(eval={"set": ["3-easy", "nope"]}), "eval.set[1]: 'nope' is not one of"),
    (_doc(eval={"set": []}), "eval.set: empty list"),
    (_doc(eval={"set": ["3-easy", "3-easy"]}), "eval.set: repeated"),
    (_doc(eval={"set": "3-easy", "max_curves": 0}), "eval.max_curves: 0 must be >= 1"),
    (_doc(eval={"set": "3-easy", "max_curves": "lots"}), "eval.max_curves: 'lots' is not a positive integer"),
    (_doc(eval={"set": "3-easy", "max_curves": 2.5}), "eval.max_curves: expected int"),
    (_doc(eval={"set": "3-easy", "skill_episodes": -1}), "eval.skill_episodes: -1 must be >= 0"),
    (_doc(grid={"partition": "C", "seed": 0, "rewards": []}), "grid.rewards: expected a mapping"),
    (_doc(grid={"partition": "C", "seed": 0, "rewards": {}}), "grid.rewards: empty"),
    (_doc(grid={"partition": "C", "seed": 0, "rewards": {"a": {"reward_goal": 1.0, "reward_stay": 0.0}}}),
     "grid.rewards.a.reward_other: missing"),
    (_doc(grid={"partition": "C", "seed": 0, "rewards": {"a": {"reward_goal": 1, "reward_stay": 0, "reward_other": -1,
                                                                 "M": 3}}}), "grid.rewards.a.M: unknown key"),
    (_doc(grid={"partition": "C", "seed": 0, "rewards": {"a": {"reward_goal": "x", "reward_stay": 0, "reward_other": -1}}}),
     "grid.rewards.a.reward_goal: expected float"),
    (_doc(grid={"partition": "C", "seed": 0, "rewards": {"a": {"reward_goal": 1, "reward_stay": 0, "reward_other": -1,
                                                                 "reward_lots": -1}}}), "grid.rewards.a.reward_lots: unknown key"),
    (_doc(grid={"partition": "C", "seed": 0, "rewards": {"a": {"reward_goal": 1, "reward_stay": 0, "reward_other": -1,
                                                                 "reward_lost": -1}}},
          train={"steps": 10, "reward_lost": -2.0}), "train.reward_lost: also set by a setting of grid.rewards"),
    (_doc(grid={"partition": "C", "seed": 0, "reward_stay": 0.0,
                "rewards": {"a": {"reward_goal": 1, "reward_stay": 0, "reward_other": -1}}}), "grid.reward_stay: set it inside"),
    (_doc(train={"steps": 10, "single_run": ["X"]}), "train.single_run[0]: 'X' is not one of"),
    (_doc(train={"steps": 10, "single_run": ["G", "G"]}), "train.single_run: repeated"),
    (_doc(resources={"gpu": 1}), "resources.gpu: unknown key"),
    (_doc(resources={"cpu": 0}), "resources.cpu: 0.0 must be > 0"),
    (_doc(name="a/b"), "name: 'a/b' must be letters"),
    ([1, 2], "sweep file: expected a mapping"),
    (None, "sweep file: empty"),
]


@pytest.mark.parametrize("doc,prefix", REJECTIONS, ids=[p.split(":")[0] + "-" + str(i) for i, (_, p) in enumerate(REJECTIONS)])
def test_schema_rejections_name_the_key(doc, prefix):
    with pytest.raises(SweepError) as exc:
        parse_sweep(doc)
    msg = str(exc.value)
    assert msg.startswith(prefix), msg
    assert "\n" not in msg


def test_schema_accepts_and_expands_the_grid():
    doc = {
        "grid": {"partition": ["G", "A", "C"], "seed": [0, 1], "reward_other": [-1, -0.1], "M": 5},
        "train": {"steps": [30, 40], "levels": [0, 1], "her": False, "max_time": "2m"},
        "sac": {"hidden": [64, 64], "actor_lr": 3.0e-4},
        "eval": {"set": "3-easy", "goals": 2, "cap": "90s", "seeds": 7},
    }
    sw = parse_sweep(doc, default_name="mine")
    assert sw.name == "mine"
    assert sw.grid["reward_other"] == [-1.0, -0.1] and all(isinstance(v, float) for v in sw.grid["reward_other"])
    assert sw.train["steps"] == [30, 40] and sw.train["max_seconds"] == 120.0 and sw.train["config"] == {"her": False}
    assert sw.eval == {"sets": ["3-easy"], "seeds": [7], "cap_s": {"3-easy": 90.0}, "goals": 2, "executor": "skills",
                       "workers": 1, "skill_episodes": 100}
    trials = sw.trials()
    assert len(trials) == 3 * 2 * 2
    keys = [t.key for t in trials]
    assert len(set(keys)) == len(keys)
    assert keys[0].startswith("G_s0_o-1_m5_")
    # the key is stable under equivalent spellings, and any change of the settings makes new trials
    same = json.loads(json.dumps(doc))
    same["eval"].update(cap=90, seeds=[7])
    assert [t.key for t in parse_sweep(same).trials()] == keys
    changed = json.loads(json.dumps(doc))
    changed["train"]["steps"] = [30, 41]
    assert not {t.key for t in parse_sweep(changed).trials()} & set(keys)


def test_shipped_sweep_files():
    smoke = load_sweep(ROOT / "sweeps" / "smoke.yaml")
    assert len(smoke.trials()) == 2 and smoke.eval is not None
    parts = load_sweep(ROOT / "sweeps" / "partitions.yaml")
    assert sorted(parts.grid["partition"]) == ["A", "AC", "C", "G"] and len(parts.grid["seed"]) >= 3
    assert len(parts.trials()) == 4 * len(parts.grid["seed"])
    # more seeds later: every trial already run keeps its key (so its recorded result counts)
    import yaml

    doc = yaml.safe_load((ROOT / "sweeps" / "partitions.yaml").read_text())
    doc["grid"]["seed"] = list(doc["grid"]["seed"]) + [97, 98]
    assert {t.key for t in parts.trials()} < {t.key for t in parse_sweep(doc).trials()}
    # every partition trains the same curves on moves up to 3 crossings: C and AC over levels 0, 1,
    # 2 (level k on sources with k crossings), G and A once on level 2 (sources 0..2)
    import train

    plans = {t.params["partition"]: train_plan(t.params["partition"], t.train) for t in parts.trials()}
    assert len({sum(steps for _, steps, _ in plan) for plan in plans.values()}) == 1
    assert [lv for lv, _, _ in plans["C"]] == [lv for lv, _, _ in plans["AC"]] == [0, 1, 2]
    assert [lv for lv, _, _ in plans["G"]] == [lv for lv, _, _ in plans["A"]] == [2]
    assert train.level_sources("G", 2) == (0, 2) and train.level_sources("C", 2) == (2, 2)
    for sw in (parts, load_sweep(ROOT / "sweeps" / "rewards.yaml")):
        assert sw.eval["sets"] == ["3-medium", "3-hard"] and sw.eval["seeds"] == [0, 7]
        assert isinstance(sw.eval["max_curves"], int) and sw.eval["skill_episodes"] > 0
    rewards = load_sweep(ROOT / "sweeps" / "rewards.yaml")
    assert rewards.grid["partition"] == ["C"] and len(rewards.grid["seed"]) >= 3
    settings = {t.params["rewards"]: tuple(t.params[k] for k in ("reward_goal", "reward_stay", "reward_other"))
                for t in rewards.trials()}
    assert settings == {"paper": (1.0, 0.0, -1.0), "shipped": (1.0, -0.05, -0.25), "lost": (1.0, -0.05, -0.25)}
    assert len(rewards.trials()) == 3 * len(rewards.grid["seed"])
    lost = {t.params["rewards"]: t.config(Path("/r"))["train_config"].get("reward_lost") for t in rewards.trials()}
    assert lost == {"paper": None, "shipped": None, "lost": -1.0}  # only `lost` punishes losing a crossing apart
    # every shipped file says in a header what it is for and what a trial costs
    for name in ("smoke", "partitions", "rewards"):
        lines = (ROOT / "sweeps" / f"{name}.yaml").read_text().splitlines()
        head = "\n".join(lines[: next(i for i, ln in enumerate(lines) if not ln.startswith("#"))])
        assert head.strip() and "budget" in head.lower(), name
    # the committed trials still belong to the shipped files (an edit that changes their settings
    # would orphan them: their keys hash every setting)
    for sw in (parts, rewards):
        committed = {p.name[: -len(".json")] for p in (ROOT / "results" / "sweeps" / sw.name / "trials").glob("*.json")
                     if not p.name.endswith(".curve.json")}
        assert committed <= {t.key for t in sw.trials()}, sw.name
    # a bare name finds the shipped file
    assert load_sweep("smoke").source == smoke.source


def test_schema_named_rewards_single_run_sets_and_budget():
    doc = _doc(grid={"partition": ["G", "C"], "seed": [0, 1],
                     "rewards": {"paper": {"reward_goal": 1, "reward_stay": 0, "reward_other": -1},
                                 "shipped": {"reward_goal": 1, "reward_stay": -0.05, "reward_other": -0.25}}},
               train={"steps": [10, 20, 30], "levels": [0, 1, 2], "single_run": "G", "max_time": "1m"},
               eval={"set": ["3-medium", "3-hard"], "max_curves": "paper", "seeds": [0, 7], "cap": "10m"})
    sw = parse_sweep(doc)
    import evaluate

    assert sw.eval["sets"] == ["3-medium", "3-hard"] and sw.eval["max_curves"] == evaluate.parse_max_curves("paper")
    assert sw.eval["cap_s"] == {"3-medium": 600.0, "3-hard": 600.0}
    assert parse_sweep(_doc(eval={"set": "3-hard", "max_curves": 300})).eval["max_curves"] == 300
    trials = sw.trials()
    assert len(trials) == 8 and trials[0].key.startswith("G_s0_rpaper_")
    assert {t.params["rewards"] for t in trials} == {"paper", "shipped"}
    assert all(t.params["reward_stay"] == (0.0 if t.params["rewards"] == "paper" else -0.05) for t in trials)
    g = next(t for t in trials if t.params["partition"] == "G")
    c = next(t for t in trials if t.params["partition"] == "C")
    assert train_plan("G", g.train) == [(2, 60, 180.0)]
    assert train_plan("C", c.train) == [(0, 10, 60.0), (1, 20, 60.0), (2, 30, 60.0)]
    # the trial gets its TrainConfig fields, the named rewards resolved
    conf = c.config(Path("/r"))
    assert conf["train_config"]["reward_other"] == c.params["reward_other"]
    # an unchanged file keeps its trial keys; the reward values are in the hash
    assert [t.key for t in parse_sweep(doc).trials()] == [t.key for t in trials]
    other = json.loads(json.dumps(doc))
    other["grid"]["rewards"]["paper"]["reward_other"] = -0.5
    assert {t.key for t in parse_sweep(other).trials()} & {t.key for t in trials} == {
        t.key for t in trials if t.params["rewards"] == "shipped"}


# ---- the results folder: bootstrap, table, chart, learning curves, resume ----------------------


def test_bootstrap_ci_known_values():
    """Deterministic under its fixed seed; degenerate cases exact; the percentile interval agrees
    with the exact bootstrap distribution (all n^n resamples) to one grid step."""
    assert report.bootstrap_ci([]) == {"n": 0, "mean": None, "lo": None, "hi": None}
    assert report.bootstrap_ci([0.3]) == {"n": 1, "mean": 0.3, "lo": 0.3, "hi": 0.3}
    assert report.bootstrap_ci([0.5] * 4) == {"n": 4, "mean": 0.5, "lo": 0.5, "hi": 0.5}
    # two seeds, 0 and 1: resampled means 0, 0.5, 1 with chances 1/4, 1/2, 1/4 -> [0, 1]
    assert report.bootstrap_ci([0.0, 1.0]) == {"n": 2, "mean": 0.5, "lo": 0.0, "hi": 1.0}
    # docs/notebook.md section 4, partition C: 0.2 / 0.4 / 0.4 / 0.2 / 0.0
    vals = [0.2, 0.4, 0.4, 0.2, 0.0]
    ci = report.bootstrap_ci(vals)
    assert ci == report.bootstrap_ci(vals)  # the same every time
    assert ci["n"] == 5 and ci["mean"] == pytest.approx(0.24)
    assert ci["lo"] == pytest.approx(0.12) and ci["hi"] == pytest.approx(0.36)
    import itertools

    import numpy as np

    exact = np.sort([np.mean(c) for c in itertools.product(vals, repeat=len(vals))])
    lo, hi = np.percentile(exact, [2.5, 97.5])
    assert abs(ci["lo"] - lo) <= 0.04 + 1e-9 and abs(ci["hi"] - hi) <= 0.04 + 1e-9
    assert report.BOOT_RESAMPLES == 10_000 and report.BOOT_LEVEL == 0.95


def _record(key, params, medium, hard, skill):
    return {"key": key, "status": "ok", "params": params, "seconds": 1.0, "finished": "2026-12-16T00:00:00Z",
            "metrics": {"skill_eval_success_rate": skill, "eval_success_rate": (medium + hard) / 2,
                        "eval_by_set": {"3-medium": {"success_rate": medium}, "3-hard": {"success_rate": hard}}}}


def test_report_table_and_chart(tmp_path):
    """table.md / table.json / success.png from trial records: per partition the mean and bootstrap
    interval over seeds of each eval set and of skill-eval, the paper's 3-medium beside them, and
    a partition with a missing seed counted as such."""
    grid = {"partition": ["G", "A", "C", "AC"], "seed": [0, 1]}
    values = {("G", 0): (0.2, 0.1, 0.3), ("G", 1): (0.4, 0.1, 0.5), ("A", 0): (0.0, 0.0, 0.1),
              ("A", 1): (0.2, 0.0, 0.1), ("C", 0): (0.5, 0.3, 0.6), ("C", 1): (0.3, 0.1, 0.4), ("AC", 0): (0.1, 0.0, 0.2)}
    trials = [(f"{p}_s{s}_x", {"partition": p, "seed": s}) for p in grid["partition"] for s in grid["seed"]]
    for key, params in trials:
        if (params["partition"], params["seed"]) in values:
            util.write_json(report.trial_path(tmp_path, key), _record(key, params, *values[params["partition"], params["seed"]]))
    out = report.write_report(tmp_path, "parts", grid, trials, ["3-medium", "3-hard"], caption="a caption")
    md = (tmp_path / "table.md").read_text()
    assert md == out["markdown"] and "a caption" in md
    lines = [ln for ln in md.splitlines() if ln.startswith("| ")]
    header = [c.strip() for c in lines[0].strip("|").split("|")]
    assert header[:2] == ["setting", "trials done"] and "skill-eval" in header
    assert header.index("eval 3-medium") < header.index("eval 3-hard")
    rows = {ln.split(" | ")[0][2:]: ln for ln in lines[1:]}
    assert list(rows) == ["G", "A", "C", "AC"]
    assert rows["C"] == "| C | 2 of 2 | 40 % [30, 50] | 20 % [10, 30] | 50 % [40, 60] | 44 % |"
    assert rows["AC"].startswith("| AC | 1 of 2 | 10 % [10, 10] |") and rows["AC"].endswith("| 26 % |")
    assert rows["G"].endswith("| 28 % |") and rows["A"].endswith("| 28 % |")
    tab = json.loads((tmp_path / "table.json").read_text())
    g = next(x for x in tab["groups"] if x["setting"] == {"partition": "G"})
    assert g["stats"]["3-medium"] == report.bootstrap_ci([0.2, 0.4]) and g["paper_3_medium"] == 0.28
    assert tab["bootstrap"] == {"resamples": 10_000, "seed": 0, "level": 0.95, "interval": "percentile"}
    assert len(tab["trials"]) == 8 and "values" not in tab["trials"][-1]
    png = (tmp_path / "success.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 5000
    # another setting than partitions (named rewards): no paper column, labelled by the setting
    grid2 = {"partition": ["C"], "seed": [0, 1], "rewards": ["paper", "shipped"]}
    trials2 = [(f"r{r}{s}", {"partition": "C", "seed": s, "rewards": r}) for s in (0, 1) for r in ("paper", "shipped")]
    for key, params in trials2:
        util.write_json(report.trial_path(tmp_path / "r", key), _record(key, params, 0.1 * params["seed"], 0.0, 0.2))
    md2 = report.write_report(tmp_path / "r", "rewards", grid2, trials2, ["3-medium", "3-hard"])["markdown"]
    assert "paper 3-medium" not in md2 and "| paper | 2 of 2 | 5 % [0, 10] |" in md2


def _fake_trial(d: Path, key: str, params: dict) -> None:
    """A finished trial's folder in the run folder: two levels' metrics.jsonl and result.json."""
    for level, evals, end in ((0, [(50, 0.1), (100, 0.2)], 104), (1, [(60, 0.3), (60, 0.35), (96, 0.4)], 96)):
        lines = [{"kind": "train", "step": 10}] + [{"kind": "eval", "step": st, "success_rate": r, "seconds": st / 10,
                                                    "episodes": 8} for st, r in evals]
        lines.append({"kind": "end", "steps": end, "seconds": end / 10})
        util.write_text(d / "train" / f"level{level}" / "metrics.jsonl", "".join(json.dumps(x) + "\n" for x in lines))
    util.write_json(d / "result.json", {"key": key, "status": "ok", "params": params, "seconds": 5.0,
                                        "finished": "2026-12-16T10:00:00Z",
                                        "metrics": {"train_steps": 200, "skill_eval_success_rate": 0.25}})


def test_publish_writes_the_record_and_the_learning_curve(tmp_path):
    _fake_trial(tmp_path / "t", "C_s0_abc", {"partition": "C", "seed": 0})
    rec = report.publish(tmp_path / "res", tmp_path / "t")
    assert rec == report.read_record(tmp_path / "res", "C_s0_abc") and rec["finished"] == "2026-12-16T10:00:00Z"
    curve = json.loads(report.curve_path(tmp_path / "res", "C_s0_abc").read_text())
    assert [(p["level"], p["step"], p["curves"], p["success_rate"]) for p in curve] == [
        (0, 50, 50, 0.1), (0, 100, 100, 0.2), (1, 60, 164, 0.35), (1, 96, 200, 0.4)]
    assert curve[-1]["seconds"] == pytest.approx(10.4 + 9.6)
    # not finished: nothing published
    (tmp_path / "u").mkdir()
    assert report.publish(tmp_path / "res", tmp_path / "u") is None
    assert report.read_record(tmp_path / "res", "missing") is None


def test_a_sweep_resumes_from_the_results_folder_without_the_run_folder(tmp_path):
    """A trial recorded in results/sweeps/NAME/ is finished even when runs/ is gone (a fresh
    clone): rerunning reuses it, and with every trial recorded Ray does not even start."""
    sw = load_sweep("smoke")
    keys = [t.key for t in sw.trials()]
    runs, results = tmp_path / "runs", tmp_path / "results"
    # the first trial finished on another machine: its run folder is not here
    _fake_trial(tmp_path / "elsewhere", keys[0], sw.trials()[0].params)
    report.publish(results / "smoke", tmp_path / "elsewhere")
    from sweeps.runner import _Results

    res = _Results(sw, runs.resolve() / "smoke", results)
    assert res.finished() == {keys[0]}  # the second is still to run
    # both recorded (the second finished in a run folder that is gone too): nothing runs
    _fake_trial(tmp_path / "gone", keys[1], sw.trials()[1].params)
    report.publish(results / "smoke", tmp_path / "gone")
    logs = []
    out = run_sweep(sw, runs, log=logs.append, results=results)
    assert out["ran"] == 0 and out["resumed"] == 2 and not any("running" in m for m in logs)
    assert "2 of 2 trials already done" in logs[0]
    assert [r["status"] for r in out["trials"]] == ["ok", "ok"] and all(r["resumed"] for r in out["trials"])
    assert {r["skill_eval_success_rate"] for r in out["trials"]} == {0.25}
    assert out["table"] == str(results / "smoke" / "table.md") and (results / "smoke" / "success.png").is_file()
    assert "| G | 1 of 1 |" in out["summary"] and json.loads((results / "smoke" / "sweep.json").read_text())["source"] == "smoke.yaml"
    # a record of other settings (an edited sweep file) does not count
    assert report.read_record(results / "smoke", keys[0].rsplit("_", 1)[0] + "_000000") is None


def test_eval_tail_reports_each_new_eval_line_once(tmp_path):
    """The learning curve reaches Tune while a level trains: each `eval` line once, also when the
    file is rewritten (a resumed run drops the lines after its checkpoint)."""
    path = tmp_path / "metrics.jsonl"
    got = []
    tail = _EvalTail(path, lambda rec: got.append(rec["step"]))
    tail.poll()  # no file yet
    with open(path, "w") as f:
        f.write(json.dumps({"kind": "train", "step": 5}) + "\n" + json.dumps({"kind": "eval", "step": 10}) + "\n")
        f.write('{"kind": "eval", "st')  # a line being written
    tail.poll()
    assert got == [10]
    with open(path, "a") as f:
        f.write('ep": 20}\n')
    tail.poll()
    assert got == [10, 20]
    util.write_text(path, json.dumps({"kind": "eval", "step": 10}) + "\n" + json.dumps({"kind": "eval", "step": 30}) + "\n")
    tail.poll()
    assert got == [10, 20, 30]
    with tail:  # the thread, and the last poll on the way out
        with open(path, "a") as f:
            f.write(json.dumps({"kind": "eval", "step": 40}) + "\n")
    assert got == [10, 20, 30, 40]


def test_yaml_errors_are_one_line(tmp_path):
    p = tmp_path / "bad.yaml"
    p.write_text("grid: [unclosed\n")
    with pytest.raises(SweepError, match=r"bad.yaml: not valid YAML \(line"):
        load_sweep(p)
    with pytest.raises(SweepError, match="no such sweep file"):
        load_sweep(tmp_path / "missing.yaml")


def test_cli_rejects_bad_file_before_ray(tmp_path):
    """`knot sweep` exits 2 with one line naming the key, and has not imported Ray."""
    p = tmp_path / "bad.yaml"
    p.write_text(yaml.safe_dump(_doc(grid={"partition": ["G"], "seed": []})))
    r = subprocess.run([PY, "-X", "importtime", "-m", "knot", "sweep", str(p)], cwd=tmp_path, env=_env(),
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 2
    lines = [ln for ln in r.stderr.splitlines() if not ln.startswith("import time:")]
    assert lines == ["error: grid.seed: empty list"]
    imported = {ln.split("|")[-1].strip() for ln in r.stderr.splitlines() if ln.startswith("import time:")}
    assert "sweeps.runner" in imported and "ray" not in imported


def test_no_ray_without_address():
    """make_pool without an address is rope_sim.Pool and imports nothing of Ray."""
    code = ("import sys; from cluster import make_pool; import rope_sim\n"
            "p = make_pool(1); print(type(p) is rope_sim.Pool, 'ray' in sys.modules); p.close()")
    r = subprocess.run([PY, "-c", code], cwd=ROOT, env=_env(), capture_output=True, text=True, timeout=120)
    assert r.stdout.split() == ["True", "False"], r.stderr


# ---- end to end on Ray Tune ---------------------------------------------------------------------


def _sweep(args, cwd, timeout=300, **env):
    t = time.monotonic()
    r = subprocess.run([PY, "-m", "knot", "sweep", *args, "--json"], cwd=cwd, env=_env(**env), capture_output=True,
                       text=True, timeout=timeout)
    return r, time.monotonic() - t


def _ray_temp_dirs() -> set:
    import tempfile

    return {p.name for base in {Path(tempfile.gettempdir()), Path("/tmp")} if base.is_dir()
            for p in base.glob("knot-ray-*")}


def test_smoke_sweep_end_to_end(tmp_path):
    """`knot sweep sweeps/smoke.yaml`: 2 real trials (train + skill-eval + eval) on Ray Tune -> a
    table, a CSV with 2 rows, the trial folders, the learning curves in Tune's logs and the results
    folder; nothing of Ray left behind; a rerun resumes (reuses both)."""
    out, results = tmp_path / "out", tmp_path / "results"
    import shutil
    import tempfile

    own_tmp = tempfile.mkdtemp(prefix="kt", dir="/tmp")  # short (Ray's socket paths), and only this sweep's
    r, wall = _sweep([str(ROOT / "sweeps" / "smoke.yaml"), "--out", str(out), "--results", str(results)], cwd=tmp_path,
                     TMPDIR=own_tmp)
    assert r.returncode == 0, r.stderr[-3000:]
    res = json.loads(r.stdout.strip().splitlines()[-1])
    root = out / "smoke"
    assert res["out"] == str(root) and Path(res["csv"]) == root / "results.csv"
    with open(root / "results.csv") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 2
    assert {row["partition"] for row in rows} == {"G", "C"}
    assert all(row["status"] == "ok" for row in rows)
    for t in res["trials"]:
        d = Path(t["dir"])
        assert (d / "result.json").is_file() and (d / "train" / "level0" / "config.json").is_file()
        assert (d / "eval" / "table.json").is_file()
        assert t["train_steps"] >= 120 and 0.0 <= t["eval_success_rate"] <= 1.0 and t["eval_runs"] == 1
        assert 0.0 <= t["skill_eval_success_rate"] <= 1.0 and t["eval_success_rate_3-easy"] == t["eval_success_rate"]
        # the results folder: the record and the learning curve (training's evaluations at 60 and 120+)
        rec = report.read_record(results / "smoke", t["trial"])
        assert rec["metrics"]["skill_eval_episodes"] == 4 and rec["metrics"]["eval_by_set"]["3-easy"]["total"] == 1
        curve = json.loads(report.curve_path(results / "smoke", t["trial"]).read_text())
        assert len(curve) == 2 and curve[0]["step"] >= 60 and curve[-1]["step"] >= 120
    # Tune saw every report of each trial: the learning curve as it grew (one row per evaluation
    # of training), the level, the skill evaluation, the eval run and the end
    progress = list((root / "tune").glob("*/*/progress.csv"))
    assert len(progress) == 2
    for p in progress:
        with open(p) as f:
            rows = list(csv.DictReader(f))
        moving = [x for x in rows if x["phase"] == "train_progress"]  # training's progress (at most every 30 s)
        assert moving and int(float(moving[0]["level_steps"])) == 120 and float(moving[0]["step"]) > 0
        tune_rows = [x for x in rows if x["phase"] != "train_progress"]
        assert [x["phase"] for x in tune_rows] == ["train_eval", "train_eval", "train", "skill_eval", "eval", "done"]
        assert float(tune_rows[0]["step"]) >= 60 and 0.0 <= float(tune_rows[1]["skill_success"]) <= 1.0
        assert tune_rows[-1]["eval_success_rate_3-easy"] != "nan"
    assert {"table.md", "table.json", "success.png", "sweep.json", "trials"} == {x.name for x in (results / "smoke").iterdir()}
    assert res["table"] == str(results / "smoke" / "table.md") and "| G | 1 of 1 |" in r.stdout
    # the table on stdout, progress lines on stderr; Ray itself quiet (no banner, no status tables)
    assert "sweep smoke: 2 trials" in r.stdout and "level 0 trained" in r.stderr
    for noise in ("Started a local Ray instance", "Trial status", "View detailed results", "== Status =="):
        assert noise not in r.stderr
    assert not list(Path(own_tmp).glob("knot-ray-*")), "Ray's temp folder was left behind"
    shutil.rmtree(own_tmp, ignore_errors=True)
    print(f"smoke sweep: {wall:.1f}s wall")

    # rerun: both trials are reused from disk, Ray does not start
    r2, wall2 = _sweep(["smoke", "--out", str(out), "--results", str(results)], cwd=tmp_path)
    assert r2.returncode == 0, r2.stderr[-3000:]
    res2 = json.loads(r2.stdout.strip().splitlines()[-1])
    assert [t["resumed"] for t in res2["trials"]] == [True, True]
    assert [t["eval_success_rate"] for t in res2["trials"]] == [t["eval_success_rate"] for t in res["trials"]]
    assert "2 trials already done" in r2.stderr and "running" not in r2.stderr
    assert len(list((root / "tune").iterdir())) == 1  # no new Tune experiment


FAILING = {
    # A real setting that only fails at run time: nothing with a crossing is ever archived
    # (archive_max_crossings 0, no random level-0 variants), so partition C's curriculum cannot
    # start level 1 (sources with exactly 1 crossing), while G's level 1 (sources 0..1) trains.
    "name": "failing",
    "grid": {"partition": ["G", "C"], "seed": 0},
    "train": {"steps": 24, "levels": [0, 1], "n_envs": 4, "random_steps": 1000, "level0_variants": 0,
              "archive_max_crossings": 0, "eval_every": 0, "eval_episodes": 4, "checkpoint_every": 100000,
              "save_buffers": False},
    "sac": {"hidden": [16, 16], "batch_size": 16, "learning_starts": 1000},
}


@pytest.mark.slow
def test_failing_trial_is_reported_and_the_other_finishes(tmp_path):
    p = tmp_path / "failing.yaml"
    p.write_text(yaml.safe_dump(FAILING))
    out = tmp_path / "out"
    r, wall = _sweep([str(p), "--out", str(out)], cwd=tmp_path)
    assert r.returncode == 3, r.stderr[-3000:]  # a failed trial: ran to the end without reaching its goal
    res = json.loads(r.stdout.strip().splitlines()[-1])
    by_part = {t["partition"]: t for t in res["trials"]}
    assert by_part["G"]["status"] == "ok" and by_part["G"]["train_steps"] >= 48
    assert by_part["C"]["status"] == "error"
    assert "no state with 1..1 crossings to start level 1" in by_part["C"]["error"]
    assert [t["partition"] for t in res["trials"]] == ["G", "C"]  # failures sort last
    err = json.loads((Path(by_part["C"]["dir"]) / "error.json").read_text())
    assert "Traceback" in err["traceback"] and "ValueError" in err["error"]
    assert "FAILED" in r.stderr and "failed" in r.stdout  # the progress line; the table
    with open(out / "failing" / "results.csv") as f:
        assert [row["status"] for row in csv.DictReader(f)] == ["ok", "error"]
    # rerun: G is reused, C runs again (and fails again)
    r2, _ = _sweep([str(p), "--out", str(out)], cwd=tmp_path)
    assert r2.returncode == 3
    res2 = json.loads(r2.stdout.strip().splitlines()[-1])
    assert {t["partition"]: t["resumed"] for t in res2["trials"]} == {"G": True, "C": False}
    print(f"failing sweep: {wall:.1f}s wall")


KILLED = {
    # 3 tiny trials, 2 at a time on this 2-core machine (1 CPU each): G and A train once on level
    # 1 (sources 0..1) for 100 curves, C trains level 0 then level 1 (60 + 40), then each is
    # evaluated (skill-eval, 1 goal of 3-easy)
    "name": "killed",
    "grid": {"partition": ["G", "A", "C"], "seed": 0},
    "train": {"steps": [60, 40], "levels": [0, 1], "single_run": ["G", "A"], "workers": 1, "n_envs": 4,
              "random_steps": 40, "level0_variants": 8, "eval_every": 0, "eval_episodes": 4, "checkpoint_every": 20,
              "save_buffers": False},
    "sac": {"hidden": [16, 16], "batch_size": 16, "learning_starts": 40},
    "eval": {"set": "3-easy", "goals": 1, "seeds": [0], "cap": "3s", "workers": 1, "skill_episodes": 2},
    "resources": {"cpu": 1},
}


@pytest.mark.slow
def test_a_killed_sweep_resumes_and_reruns_only_the_missing_trials(tmp_path):
    """The driver is killed with SIGKILL after a trial finished: the rerun of the same command
    reuses the finished trials (their records untouched), runs only the others, and removes the
    private Ray folder the killed driver left."""
    p = tmp_path / "killed.yaml"
    p.write_text(yaml.safe_dump(KILLED))
    out, results = tmp_path / "out", tmp_path / "results"
    cmd = [PY, "-m", "knot", "sweep", str(p), "--out", str(out), "--results", str(results), "--json"]
    keys = [t.key for t in load_sweep(p).trials()]
    before = _ray_temp_dirs()
    with open(tmp_path / "run1.err", "w") as err:
        proc = subprocess.Popen(cmd, cwd=tmp_path, env=_env(), stdout=subprocess.DEVNULL, stderr=err,
                                start_new_session=True)
    t0 = time.monotonic()
    try:
        while not any(report.read_record(results / "killed", k) for k in keys):
            assert proc.poll() is None, (tmp_path / "run1.err").read_text()[-3000:]
            assert time.monotonic() - t0 < 400, "no trial finished"
            time.sleep(0.2)
        proc.send_signal(signal.SIGKILL)
        t_kill = time.monotonic() - t0
        proc.wait(30)
        time.sleep(3)  # the trials' workers die with the killed driver's Ray
        left = _ray_temp_dirs() - before
        done = {k for k in keys if report.read_record(results / "killed", k)
                or (out / "killed" / "trials" / k / "result.json").is_file()}
        assert 1 <= len(done) < len(keys), done
        stamps = {k: report.trial_path(results / "killed", k).stat().st_mtime_ns for k in done
                  if report.read_record(results / "killed", k)}
        r2, wall2 = _sweep([str(p), "--out", str(out), "--results", str(results)], cwd=tmp_path, timeout=600)
        assert r2.returncode == 0, r2.stderr[-3000:]
        res = json.loads(r2.stdout.strip().splitlines()[-1])
        started = {ln.split(":")[0] for ln in r2.stderr.splitlines() if ln.endswith(": started")}
        assert started == set(keys) - done, (started, done)
        assert f"{len(done)} of 3 trials already done" in r2.stderr
        assert {t["trial"]: t["resumed"] for t in res["trials"]} == {k: k in done for k in keys}
        assert all(t["status"] == "ok" for t in res["trials"])
        for k, ns in stamps.items():  # a finished trial's record is not written again
            assert report.trial_path(results / "killed", k).stat().st_mtime_ns == ns
        assert all(report.read_record(results / "killed", k) for k in keys)
        assert "| C | 1 of 1 |" in (results / "killed" / "table.md").read_text()
        assert not (left & _ray_temp_dirs()), "the killed driver's Ray folder was not removed"
        print(f"killed sweep: {len(done)} of 3 done at the kill after {t_kill:.1f}s; rerun {wall2:.1f}s")
    finally:
        if proc.poll() is None:
            proc.kill()
        try:  # Ray helpers of the killed driver (its process group) that have not exited yet
            os.killpg(proc.pid, signal.SIGKILL)
        except (ProcessLookupError, PermissionError):
            pass


# ---- RayPool on a Ray head started here ------------------------------------------------------------




@pytest.fixture
def ray_head(tmp_path, request):
    """A local Ray cluster with its own token (tests/ray_head.py): one node, or with indirect
    parametrisation that many further nodes of 1 CPU each."""
    env = _env()
    env.pop("PYTHONPATH")  # the cluster must get the code from the driver (working_dir), not from here
    env.update(RAY_AUTH_TOKEN=secrets.token_hex(32), RAY_USAGE_STATS_ENABLED="0")
    with ray_head_cluster(tmp_path, env, workers=getattr(request, "param", 0)) as head:
        yield head


POOL_CLIENT = r"""
import json, sys
import numpy as np
import rope_sim
from cluster import make_pool, RayPool
sim = rope_sim.RopeSim()
snap0 = sim.reset()
rng = np.random.default_rng(3)
first = rope_sim.run_curve(sim, snap0, rope_sim.random_curve(rng)).snapshot
jobs = [(snap0 if i % 2 else first, rope_sim.random_curve(rng)) for i in range(20)]
serial = [rope_sim.run_curve(sim, s, c) for s, c in jobs]
with make_pool(2, address=sys.argv[1]) as pool:
    assert isinstance(pool, RayPool) and pool.workers == 2
    got = pool.run(jobs)
    again = pool.run(jobs[:3])
    empty = pool.run([])
    # the planner runs on it as on rope_sim.Pool (it uses run, cfg and workers)
    import planner, knots
    tie = planner.tie(knots.resolve_target("overhand"), "random", budget_s=3.0, seed=0, pool=pool)
same = all(np.array_equal(a.snapshot, b.snapshot) and np.array_equal(a.points, b.points) and a.steps == b.steps
           and a.stable == b.stable and a.settled == b.settled for a, b in zip(got, serial))
print(json.dumps({"n": len(got), "same": same, "again": all(np.array_equal(a.snapshot, b.snapshot)
                  for a, b in zip(again, serial[:3])), "empty": empty, "tie_curves": tie.curves > 0,
                  "tie_workers": tie.trajectory["workers"]}))
"""


def test_raypool_on_a_cluster_matches_serial(ray_head, tmp_path):
    env = _env()
    env["RAY_AUTH_TOKEN"] = ray_head["token"]
    r = subprocess.run([PY, "-c", POOL_CLIENT, ray_head["address"]], cwd=ROOT, env=env, capture_output=True,
                       text=True, timeout=240)
    assert r.returncode == 0, r.stderr[-3000:]
    assert json.loads(r.stdout.strip().splitlines()[-1]) == {"n": 20, "same": True, "again": True, "empty": [],
                                                             "tie_curves": True, "tie_workers": 2}


@pytest.mark.slow
def test_smoke_sweep_on_a_cluster(ray_head, tmp_path):
    """`knot sweep smoke --address ADDR`: the trials run on the cluster from the code the driver
    ships (the head was started without this checkout on its path)."""
    out = tmp_path / "out"
    env = _env()
    env["RAY_AUTH_TOKEN"] = ray_head["token"]
    r = subprocess.run([PY, "-m", "knot", "sweep", "smoke", "--address", ray_head["address"], "--out", str(out),
                        "--json"], cwd=tmp_path, env=env, capture_output=True, text=True, timeout=400)
    assert r.returncode == 0, r.stderr[-3000:]
    res = json.loads(r.stdout.strip().splitlines()[-1])
    assert len(res["trials"]) == 2 and all(t["status"] == "ok" for t in res["trials"])
    assert "cluster " + ray_head["address"] in r.stderr
    # the driver wrote the results folder as the trials ended (the default: OUT/results/NAME), none in the cwd
    assert all(report.read_record(out / "results" / "smoke", t["trial"]) for t in res["trials"])
    assert (out / "results" / "smoke" / "table.md").is_file() and not (tmp_path / "results").exists()


def test_cli_reports_an_unreachable_cluster(tmp_path):
    """A bad --address is a one-line error (exit 2), not a traceback or a hang."""
    port = free_port()
    r = subprocess.run([PY, "-m", "knot", "sweep", "smoke", "--address", f"127.0.0.1:{port}", "--out",
                        str(tmp_path)], cwd=tmp_path, env=_env(), capture_output=True, text=True, timeout=300)
    assert r.returncode == 2, r.stderr[-2000:]
    assert r.stderr.strip().splitlines()[-1].startswith("error: cannot connect to the Ray cluster at")


@pytest.mark.slow
def test_interrupted_sweep_resumes(tmp_path):
    """Ctrl-C during training: the trials are reported as interrupted; the rerun continues them from
    their checkpoints (level 0 is not trained again) and finishes."""
    doc = json.loads(json.dumps(FAILING))
    doc.update(name="intr")
    doc["train"].update(steps=200, archive_max_crossings=6, level0_variants=8, checkpoint_every=40)
    p = tmp_path / "intr.yaml"
    p.write_text(yaml.safe_dump(doc))
    out = tmp_path / "out"
    err = open(tmp_path / "run1.err", "w+")
    proc = subprocess.Popen([PY, "-m", "knot", "sweep", str(p), "--out", str(out), "--json"], cwd=tmp_path,
                            env=_env(), stdout=subprocess.PIPE, stderr=err, text=True)
    deadline = time.monotonic() + 240
    while "level 0 trained" not in (tmp_path / "run1.err").read_text():
        assert proc.poll() is None and time.monotonic() < deadline, (tmp_path / "run1.err").read_text()[-2000:]
        time.sleep(0.5)
    proc.send_signal(signal.SIGINT)
    stdout, _ = proc.communicate(timeout=120)
    assert proc.returncode == 130
    res = json.loads(stdout.strip().splitlines()[-1])
    assert {t["status"] for t in res["trials"]} <= {"interrupted", "ok"} and "interrupted" in {t["status"] for t in res["trials"]}
    r2, _ = _sweep([str(p), "--out", str(out)], cwd=tmp_path)
    assert r2.returncode == 0, r2.stderr[-3000:]
    res2 = json.loads(r2.stdout.strip().splitlines()[-1])
    assert all(t["status"] == "ok" for t in res2["trials"])
    first = (tmp_path / "run1.err").read_text()
    for t in res2["trials"]:
        if f"{t['trial']}: level 0 trained" not in first:
            continue
        ends = [json.loads(line) for line in (Path(t["dir"]) / "train" / "level0" / "metrics.jsonl").read_text().splitlines()
                if '"end"' in line]
        # level 0 ended in the first run; the rerun only re-opened its finished checkpoint
        assert len(ends) == 2 and ends[0]["steps"] == ends[1]["steps"]


@pytest.mark.slow
def test_sigterm_stops_a_sweep_cleanly(tmp_path):
    """SIGTERM during training stops the sweep as Ctrl-C does: exit 130 with a line on resuming, no
    Ray stack dump, and its private knot-ray-* folder removed."""
    import shutil
    import tempfile

    doc = json.loads(json.dumps(FAILING))
    doc.update(name="term")
    doc["train"].update(steps=200, archive_max_crossings=6, level0_variants=8, checkpoint_every=40)
    p = tmp_path / "term.yaml"
    p.write_text(yaml.safe_dump(doc))
    temp = Path(tempfile.mkdtemp(prefix="kt", dir="/tmp"))  # short enough for Ray's socket paths: used as is
    try:
        err = open(tmp_path / "run.err", "w+")
        proc = subprocess.Popen([PY, "-m", "knot", "sweep", str(p), "--out", str(tmp_path / "out")], cwd=tmp_path,
                                env={**_env(), "TMPDIR": str(temp)}, stdout=subprocess.PIPE, stderr=err, text=True)
        deadline = time.monotonic() + 240
        while "level 0 trained" not in (tmp_path / "run.err").read_text():
            assert proc.poll() is None and time.monotonic() < deadline, (tmp_path / "run.err").read_text()[-2000:]
            time.sleep(0.5)
        assert list(temp.glob("knot-ray-*")), "the sweep's Ray folder is not under TMPDIR"
        proc.send_signal(signal.SIGTERM)
        proc.communicate(timeout=120)
        text = (tmp_path / "run.err").read_text()
        assert proc.returncode == 130, text[-3000:]
        assert "Traceback" not in text and "Stack trace" not in text and "SIGABRT" not in text, text[-3000:]
        assert "rerun the same command" in text.strip().splitlines()[-1]
        assert not list(temp.glob("knot-ray-*")), "the sweep left its Ray folder"
    finally:
        shutil.rmtree(temp, ignore_errors=True)


@pytest.mark.slow
@pytest.mark.parametrize("ray_head", [1], indirect=True)
def test_train_and_tie_cli_on_a_cluster(ray_head, tmp_path):
    """`knot train --address` and `knot tie --address` run their rope workers as Ray actors on a
    two-node cluster (train's 3 workers, one CPU each, do not fit the head's 2 CPUs; its overlapped
    loop starts each step's curves on them before it learns)."""
    env = _env()
    env["RAY_AUTH_TOKEN"] = ray_head["token"]
    r = subprocess.run([PY, "-m", "knot", "train", "--level", "0", "--steps", "40", "--workers", "3", "--staleness", "1",
                        "--address", ray_head["address"], "--n-envs", "4", "--random-steps", "20",
                        "--eval-every", "0", "--eval-episodes", "4", "--hidden", "32,32", "--batch-size", "16",
                        "--quiet", "--out", str(tmp_path / "skills"), "--json"],
                       cwd=ROOT, env=env, capture_output=True, text=True, timeout=400)
    assert r.returncode == 0, r.stderr[-3000:]
    assert json.loads(r.stdout.strip().splitlines()[-1])["steps"] >= 40
    r = subprocess.run([PY, "-m", "knot", "tie", "--target", "overhand", "--executor", "random", "--budget", "5s",
                        "--workers", "2", "--address", ray_head["address"], "--out", str(tmp_path / "tie"), "--json"],
                       cwd=ROOT, env=env, capture_output=True, text=True, timeout=400)
    assert r.returncode == 3, r.stderr[-3000:]  # 5 s is far too short to tie it: ran, goal not reached
    traj = json.loads((tmp_path / "tie" / "trajectory.json").read_text())
    assert traj["workers"] == 2 and json.loads(r.stdout.strip().splitlines()[-1])["curves"] > 0


def test_private_local_ray_refuses_connections_without_its_token(tmp_path):
    """The local Ray that knot starts (cluster.connect with no address) has token
    authentication on with a fresh secret: a client without it is refused."""
    code = ("import json, os, sys, subprocess\n"
            "from cluster import connect, short_temp_dir\n"
            "import ray\n"
            "connect(None, num_cpus=1, temp_dir=short_temp_dir())\n"
            "gcs = ray.get_runtime_context().gcs_address\n"
            "env = {k: v for k, v in os.environ.items() if not k.startswith('RAY_AUTH')}\n"
            "probe = f'import ray; ray.init(address={gcs!r}); print(\"CONNECTED\")'\n"
            "r = subprocess.run([sys.executable, '-c', probe], env=env, capture_output=True, text=True, timeout=120)\n"
            "print(json.dumps({'mode': os.environ.get('RAY_AUTH_MODE'), 'token': len(os.environ.get('RAY_AUTH_TOKEN', '')),"
            " 'rc': r.returncode, 'connected': 'CONNECTED' in r.stdout,"
            " 'refused': 'AuthenticationError' in r.stderr or 'InvalidAuthToken' in r.stderr}))\n"
            "ray.shutdown()\n")
    env = {k: v for k, v in os.environ.items() if not k.startswith("RAY_AUTH")}
    r = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=300,
                       env={**env, "PYTHONPATH": str(ROOT)})
    assert r.returncode == 0, r.stderr[-2000:]
    out = json.loads(r.stdout.strip().splitlines()[-1])
    assert out == {"mode": "token", "token": 64, "rc": 1, "connected": False, "refused": True}, out


@pytest.mark.skipif(not hasattr(os, "sched_setaffinity"), reason="no CPU affinity on this platform")
def test_a_local_ray_instance_gets_only_the_cores_this_process_may_use():
    """`taskset -c K knot ...` must give this process one core: one trial at a time for a local Ray
    instance, one rope worker by default, and 4 workers at most."""
    from util import usable_cpus

    code = ("import os, json; os.sched_setaffinity(0, {sorted(os.sched_getaffinity(0))[0]}); "
            "import util; from cluster import make_pool; p = make_pool(); "
            "print(json.dumps([util.usable_cpus(), util.max_local_workers(), p.workers])); p.close()")
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, check=True)
    assert json.loads(out.stdout.strip().splitlines()[-1]) == [1, 4, 1]
    assert usable_cpus() == len(os.sched_getaffinity(0))
