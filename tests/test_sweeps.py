"""Tests of sweeps/: the YAML schema (rejections name the key), the shipped sweep files, a real
end-to-end `knot sweep sweeps/smoke.yaml` on Ray Tune (CSV, trial folders, resume), a trial that
fails while the other finishes, and RayPool against a Ray head started here (same results as
serial execution). Nothing is mocked: the trials run the real skills.train and evaluate.run_eval."""
from __future__ import annotations

import csv
import json
import os
import secrets
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml

from sweeps.runner import GRID_AXES, SweepError, load_sweep, parse_sweep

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


def _env():
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join(p for p in (str(ROOT), env.get("PYTHONPATH", "")) if p)
    env.pop("RAY_ADDRESS", None)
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
    assert sw.eval == {"set": "3-easy", "seeds": [7], "cap_s": 90.0, "goals": 2, "executor": "skills", "workers": 1}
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
    assert sorted(parts.grid["partition"]) == ["A", "AC", "C", "G"] and len(parts.grid["seed"]) == 5
    assert len(parts.trials()) == 20
    rewards = load_sweep(ROOT / "sweeps" / "rewards.yaml")
    assert set(rewards.grid["reward_other"]) == {-1.0, -0.1, 0.0} and set(rewards.grid["reward_stay"]) == {0.0, -0.05}
    # every shipped file documents the schema in its header
    for name in ("smoke", "partitions", "rewards"):
        lines = (ROOT / "sweeps" / f"{name}.yaml").read_text().splitlines()
        head = "\n".join(lines[: next(i for i, ln in enumerate(lines) if not ln.startswith("#"))])
        assert all(f"#   {k}:" in head for k in ("grid", "train", "sac", "eval", "resources")), name
    # a bare name finds the shipped file
    assert load_sweep("smoke").source == smoke.source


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
    code = ("import sys; from sweeps.cluster import make_pool; import rope_sim\n"
            "p = make_pool(1); print(type(p) is rope_sim.Pool, 'ray' in sys.modules); p.close()")
    r = subprocess.run([PY, "-c", code], cwd=ROOT, env=_env(), capture_output=True, text=True, timeout=120)
    assert r.stdout.split() == ["True", "False"], r.stderr


# ---- end to end on Ray Tune ---------------------------------------------------------------------


def _sweep(args, cwd, timeout=300):
    t = time.monotonic()
    r = subprocess.run([PY, "-m", "knot", "sweep", *args, "--json"], cwd=cwd, env=_env(), capture_output=True,
                       text=True, timeout=timeout)
    return r, time.monotonic() - t


def _ray_temp_dirs() -> set:
    import tempfile

    return {p.name for base in {Path(tempfile.gettempdir()), Path("/tmp")} if base.is_dir()
            for p in base.glob("knot-ray-*")}


def test_smoke_sweep_end_to_end(tmp_path):
    """`knot sweep sweeps/smoke.yaml`: 2 real trials (train + eval) on Ray Tune -> a table, a CSV
    with 2 rows and the trial folders; nothing of Ray left behind; a rerun resumes (reuses both)."""
    out = tmp_path / "out"
    before = _ray_temp_dirs()
    r, wall = _sweep([str(ROOT / "sweeps" / "smoke.yaml"), "--out", str(out)], cwd=tmp_path)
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
    # Tune saw the intermediate reports (train level, eval run, done) of each trial
    progress = list((root / "tune").glob("*/*/progress.csv"))
    assert len(progress) == 2
    for p in progress:
        assert len(p.read_text().strip().splitlines()) == 1 + 3  # header + level 0 + 1 eval run + done
    # the table on stdout, progress lines on stderr; Ray itself quiet (no banner, no status tables)
    assert "sweep smoke: 2 trials" in r.stdout and "level 0 trained" in r.stderr
    for noise in ("Started a local Ray instance", "Trial status", "View detailed results", "== Status =="):
        assert noise not in r.stderr
    assert _ray_temp_dirs() <= before, "Ray's temp folder was left behind"
    print(f"smoke sweep: {wall:.1f}s wall")

    # rerun: both trials are reused from disk, Ray does not start
    r2, wall2 = _sweep(["smoke", "--out", str(out)], cwd=tmp_path)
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


# ---- RayPool on a Ray head started here ------------------------------------------------------------


def _free_port() -> int:
    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port


@pytest.fixture
def ray_head(tmp_path):
    """A one-node Ray cluster (`ray start --head --block`, 2 CPUs, free ports, its own token and
    temp folder), stopped by signalling that process only."""
    from sweeps.cluster import short_temp_dir

    temp = short_temp_dir()
    port = _free_port()
    env = _env()
    env.pop("PYTHONPATH")  # the cluster must get the code from the driver (working_dir), not from here
    env.update(RAY_AUTH_TOKEN=secrets.token_hex(32), RAY_USAGE_STATS_ENABLED="0")
    ports = ["--node-manager-port", "--object-manager-port", "--dashboard-agent-listen-port",
             "--dashboard-agent-grpc-port", "--runtime-env-agent-port", "--metrics-export-port"]
    cmd = [str(Path(PY).parent / "ray"), "start", "--head", "--block", f"--port={port}", "--num-cpus=2",
           f"--temp-dir={temp}", "--include-dashboard=false", "--disable-usage-stats",
           f"--object-store-memory={100 * 2**20}"] + [f"{p}={_free_port()}" for p in ports]
    log = open(tmp_path / "head.log", "w")
    proc = subprocess.Popen(cmd, env=env, cwd=tmp_path, stdout=log, stderr=subprocess.STDOUT, start_new_session=True)
    try:
        deadline = time.monotonic() + 60
        while True:
            assert proc.poll() is None, (tmp_path / "head.log").read_text()[-2000:]
            try:
                socket.create_connection(("127.0.0.1", port), timeout=0.5).close()
                break
            except OSError:
                assert time.monotonic() < deadline, "the Ray head did not come up"
                time.sleep(0.2)
        yield {"address": f"127.0.0.1:{port}", "token": env["RAY_AUTH_TOKEN"]}
    finally:
        proc.send_signal(signal.SIGTERM)
        try:
            proc.wait(60)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(10)
        log.close()
        import shutil

        shutil.rmtree(temp, ignore_errors=True)


POOL_CLIENT = r"""
import json, sys
import numpy as np
import rope_sim
from sweeps.cluster import make_pool, RayPool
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


def test_cli_reports_an_unreachable_cluster(tmp_path):
    """A bad --address is a one-line error (exit 2), not a traceback or a hang."""
    port = _free_port()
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
def test_train_and_tie_cli_on_a_cluster(ray_head, tmp_path):
    """`knot train --address` and `knot tie --address` run their rope workers as Ray actors."""
    env = _env()
    env["RAY_AUTH_TOKEN"] = ray_head["token"]
    r = subprocess.run([PY, "-m", "knot", "train", "--level", "0", "--steps", "40", "--workers", "2",
                        "--address", ray_head["address"], "--n-envs", "4", "--random-steps", "20",
                        "--eval-every", "0", "--eval-episodes", "4", "--hidden", "32,32", "--batch", "16",
                        "--quiet", "--out", str(tmp_path / "skills"), "--json"],
                       cwd=ROOT, env=env, capture_output=True, text=True, timeout=400)
    assert r.returncode == 0, r.stderr[-3000:]
    assert json.loads(r.stdout.strip().splitlines()[-1])["steps"] >= 40
    r = subprocess.run([PY, "-m", "knot", "tie", "--target", "overhand", "--executor", "random", "--budget", "5s",
                        "--workers", "2", "--address", ray_head["address"], "--out", str(tmp_path / "tie"), "--json"],
                       cwd=ROOT, env=env, capture_output=True, text=True, timeout=400)
    assert r.returncode == 0, r.stderr[-3000:]
    traj = json.loads((tmp_path / "tie" / "trajectory.json").read_text())
    assert traj["workers"] == 2 and json.loads(r.stdout.strip().splitlines()[-1])["curves"] > 0


def test_private_local_ray_refuses_connections_without_its_token(tmp_path):
    """The local Ray that knot starts (sweeps.cluster.connect with no address) has token
    authentication on with a fresh secret: a client without it is refused."""
    code = ("import json, os, sys, subprocess\n"
            "from sweeps.cluster import connect, short_temp_dir\n"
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
