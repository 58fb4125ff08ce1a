"""What a newcomer meets at the command line: output fit for pipes (one result a line, a --json
line that parses, logs without source paths, a final progress line with the final numbers), an
--out that never mixes two runs, the shipped skills by name from any folder, `knot --version`,
durations with units, and a sweep file not found that names the shipped ones."""
import json
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SOURCE_PATH = re.compile(r"\b\w+\.py:\d+")  # rich's log_path, e.g. knot.py:664


def knot(args, cwd, timeout=300):
    """`knot ARGS` in a subprocess with stdout and stderr piped (not terminals)."""
    env = dict(os.environ, PYTHONPATH=str(ROOT), COLUMNS="80")
    env.pop("RAY_ADDRESS", None)
    return subprocess.run([sys.executable, "-m", "knot", *map(str, args)], cwd=cwd, env=env, capture_output=True,
                          text=True, timeout=timeout)


def piped_ok(r, results: int, code: int = 0):
    """Exit `code`, `results` result lines then one JSON line on stdout, and no source path on stderr."""
    assert r.returncode == code, r.stderr[-3000:]
    lines = r.stdout.rstrip("\n").split("\n")
    assert len(lines) == results + 1, r.stdout  # a wrapped result would add lines
    assert not SOURCE_PATH.search(r.stderr), r.stderr[-2000:]
    return lines[:-1], json.loads(lines[-1])


@pytest.fixture
def deep(tmp_path):
    """An output folder whose path alone is long enough that any result line naming it passes 80 columns."""
    d = tmp_path / ("a-rather-long-folder-name-for-output-" * 2)
    d.mkdir()
    return d


def test_tie_piped(deep):
    r = knot(["tie", "--target", "overhand", "--executor", "random", "--budget", "1m", "--max-curves", "12",
              "--workers", "1", "--out", deep / "tie", "--json"], deep)
    (line,), res = piped_ok(r, 1, code=3)  # 3: not tied within the budget
    assert line.startswith("not solved") and line.endswith(f"wrote {deep / 'tie'}") and len(line) > 80
    assert res["curves"] == 12 and not res["success"]
    last = [x for x in r.stderr.splitlines() if x.startswith("tie overhand")][-1]  # the last frame: final numbers
    assert "100%" in last and "12 curves of 12" in last and "elapsed" in last and "left 0:00:00" in last


def test_eval_piped_ends_on_the_final_numbers(deep):
    r = knot(["eval", "--set", "overhand", "--executor", "random", "--seeds", "0,7", "--max-curves", "8", "--cap", "1m",
              "--workers", "1", "--out", deep / "eval", "--json"], deep)
    lines, res = piped_ok(r, len(r.stdout.rstrip("\n").split("\n")) - 1)
    assert re.match(r"overhand / random\S* at cap 1m, 8 curves: 0/2 solved", lines[-1]) and lines[-1].endswith("crashes 0")
    assert res["budget"] == "cap 1m, 8 curves" and len(res["runs"]) == 2
    frames = [x for x in r.stderr.splitlines() if x.startswith("eval overhand")]
    assert "2/2 runs" in frames[-1] and "solved: 0 of 2 runs settled" in frames[-1]
    assert "unsolved in" in r.stderr and ": failed" not in r.stderr


def test_train_and_train_inverse_piped(deep):
    r = knot(["train", "--steps", "16", "--n-envs", "2", "--eval-episodes", "2", "--level0-variants", "2",
              "--out", deep / "skills", "--json"], deep)
    (line,), res = piped_ok(r, 1)
    assert line.startswith(str(deep / "skills" / "level0")) and res["steps"] >= 16
    last = [x for x in r.stderr.splitlines() if x.startswith("train C level 0")][-1]
    assert f"{res['steps']:,}/16 curves" in last and "last eval" in last
    r = knot(["train-inverse", "--samples", "10", "--epochs", "2", "--workers", "1", "--out", deep / "inv", "--json"],
             deep)
    (line,), res = piped_ok(r, 1)
    assert line.endswith(f"wrote {deep / 'inv'}") and res["samples"] == 10
    assert [x for x in r.stderr.splitlines() if x.startswith("collect")][-1].count("10/10 samples") == 1


def test_the_shipped_skills_by_name_from_any_folder(tmp_path):
    r = knot(["skill-eval", "--level", "1", "--episodes", "2", "--json"], tmp_path)
    assert r.returncode == 0, r.stderr[-2000:]
    res = json.loads(r.stdout.strip().splitlines()[-1])
    assert res["episodes"] == 2 and Path(res["goals"]).name == "goals.npz"
    r2 = knot(["skill-eval", "--policies", "shipped", "--level", "1", "--episodes", "2", "--json"], tmp_path)
    assert json.loads(r2.stdout.strip().splitlines()[-1])["policies"] == res["policies"]


def test_out_is_never_mixed(tmp_path):
    """A non-empty --out is refused (one line, exit 2) unless --force, which clears it first; a
    symbolic link is not cleared through."""
    old = tmp_path / "old"
    old.mkdir()
    (old / "tie.gif").write_text("an earlier run's")
    tie = ["tie", "--target", "unknot", "--executor", "random", "--budget", "5s", "--workers", "1"]
    for cmd in (tie + ["--out", old], ["train-inverse", "--samples", "10", "--out", old]):
        r = knot(cmd, tmp_path)
        assert r.returncode == 2 and r.stderr.count("\n") == 1 and "--force" in r.stderr, r.stderr
    (tmp_path / "link").symlink_to(old)
    r = knot(tie + ["--out", tmp_path / "link", "--force"], tmp_path)
    assert r.returncode == 2 and "symbolic link" in r.stderr and (old / "tie.gif").is_file()
    r = knot(tie + ["--out", old, "--force"], tmp_path)
    assert r.returncode == 0, r.stderr[-2000:]
    assert sorted(p.name for p in old.iterdir()) == ["strip.png", "trajectory.json"]  # the old gif is gone
    # train: its level folder; --resume needs something to resume
    (tmp_path / "skills" / "level0").mkdir(parents=True)
    (tmp_path / "skills" / "level0" / "prior.npz").write_text("x")
    r = knot(["train", "--steps", "10", "--out", tmp_path / "skills"], tmp_path)
    assert r.returncode == 2 and "not empty" in r.stderr and "--force" in r.stderr
    r = knot(["train", "--steps", "10", "--out", tmp_path / "fresh", "--resume"], tmp_path)
    assert r.returncode == 2 and r.stderr.count("\n") == 1 and "no checkpoint.pt" in r.stderr
    assert not (tmp_path / "fresh").exists()


def test_version_durations_and_sweep_names(tmp_path):
    r = knot(["--version"], tmp_path)
    assert r.returncode == 0 and re.fullmatch(r"knot \d+\.\d+\.\d+\S*\n", r.stdout)
    r = knot(["tie", "--target", "overhand", "--budget", "10"], tmp_path)
    assert r.returncode == 2 and "'10' has no unit" in r.stderr and "10s" in r.stderr
    r = knot(["sweep", "sweeps/partitions.yaml"], tmp_path)
    assert r.returncode == 2 and "partitions, rewards, smoke" in r.stderr and "knot sweep smoke" in r.stderr
