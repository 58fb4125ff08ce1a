"""The committed results are data a fresh clone can use: no file holds an absolute path of the
machine it was made on, every eval record names its trajectory beside it, `knot eval` writes
records that way and resumes from the committed Table I records, and every script under results/
answers --help."""
from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

import evaluate
import planner
import topology
from rope_sim import Pool

ROOT = Path(__file__).resolve().parents[1]
PY = sys.executable
# an absolute path into a machine's own folders: a home, the work area, a scratch folder
MACHINE_PATH = re.compile(r"(?<![\w.~$-])/(?:work|root|home|tmp|Users|mnt|var/folders)/[\w.-]")


def _committed() -> list[str]:
    r = subprocess.run(["git", "ls-files", "-z"], cwd=ROOT, capture_output=True)
    if r.returncode != 0:
        pytest.skip("not a git checkout")
    return [p for p in r.stdout.decode().split("\0") if p]


def _text(path: Path) -> str | None:
    data = path.read_bytes()
    if b"\0" in data[:8192]:
        return None
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError:
        return None


def test_no_committed_file_holds_an_absolute_path_of_this_machine():
    """Neither this checkout's own absolute path nor a path into a home, work or scratch folder
    appears in any committed text file (tests may name such paths as hostile input, but not the
    checkout's own)."""
    own = str(ROOT)
    bad = []
    for rel in _committed():
        p = ROOT / rel
        text = _text(p) if p.is_file() else None
        if text is None:
            continue
        if own in text or (not rel.startswith("tests/") and MACHINE_PATH.search(text)):
            m = MACHINE_PATH.search(text)
            bad.append(f"{rel}: {m.group(0) if m else own}")
    assert not bad, f"{len(bad)} files hold absolute paths, e.g. {bad[:5]}"


def test_the_machine_path_rule_catches_what_it_should():
    for s in ('"trajectory": "/work/knot/results/x.json"', ". /root/.venv/bin/activate", "cd /tmp/before",
              "/home/runner/work/knot", "/Users/me/knot"):
        assert MACHINE_PATH.search(s), s
    for s in ("results/eval-paper/run.sh", "$SCRATCH/before", "~/tmp/x", "a/tmp/b", "https://x.org/home/y", "/usr/bin/env"):
        assert not MACHINE_PATH.search(s), s


def test_every_committed_eval_record_names_its_trajectory_beside_it():
    recs = [p for p in _committed() if p.startswith("results/") and re.search(r"/g\d+_s\d+\.json$", p)]
    assert len(recs) >= 450  # Table I alone has 450
    for rel in recs:
        rec = json.loads((ROOT / rel).read_text())
        if "trajectory" in rec:
            t = rec["trajectory"]
            assert "/" not in t and (ROOT / rel).with_name(t).is_file(), f"{rel}: trajectory {t!r}"


def test_an_eval_record_names_its_trajectory_relative_to_its_folder(tmp_path):
    one = topology.parse_pdata("1: O 2 +\n2: U 1 +")
    with Pool(1) as pool:
        s = evaluate.run_eval("mine", planner.RandomExecutor(), tmp_path, seeds=[0], cap_s=60.0,
                              goals=[("one", [one])], pool=pool, max_curves=20)
    [path] = (tmp_path / "runs" / "mine").glob("*/cap60s_c20/g00_s0.json")  # the column names the search
    folder, rec = path.parent, json.loads(path.read_text())
    assert s["runs"][0]["trajectory"] == rec["trajectory"] == "g00_s0.traj.json"
    assert json.loads((folder / rec["trajectory"]).read_text())["steps"] is not None


@pytest.mark.parametrize("env,column", [({"SETS": "3-easy"}, ""),
                                        ({"SETS": "3-hard", "SEARCH": "scored", "EXECUTOR": "aimed"}, "aimed+scored")],
                         ids=["reference", "scored-aimed"])
def test_table_one_resumes_from_the_committed_records(tmp_path, env, column):
    """A copy of one set's Table I records (of one column, where the script is asked for one search
    and executor: any other would have to run): its reproduce script, limited to that set, skips
    every run (records with relative trajectories are settled) and writes the same rows."""
    s = env["SETS"]
    out = tmp_path / "eval-paper"
    shutil.copytree(ROOT / "results" / "eval-paper" / "runs" / s / column, out / "runs" / s / column)
    before = {p: p.read_bytes() for p in (out / "runs").rglob("*.json")}
    env = dict(os.environ, OUT=str(out), PYTHONPATH=str(ROOT), **env)
    r = subprocess.run(["bash", str(ROOT / "results" / "eval-paper" / "run.sh")], cwd=tmp_path, env=env,
                       capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr[-2000:]
    assert {p: p.read_bytes() for p in (out / "runs").rglob("*.json")} == before  # nothing run again
    row = _row(out / "table.md", s)
    committed = _row(ROOT / "results" / "eval-paper" / "table.md", s)
    assert row and all(committed.get(col) == cell for col, cell in row.items())


def _row(table_md: Path, set_name: str) -> dict:
    """{(search, executor header): cell} of a set's rows in the first table of a table.md that has
    them (columns the committed table has beyond a copy's, such as another search's, are not compared)."""
    header, cells = None, {}
    for line in table_md.read_text().splitlines():
        if line.startswith("| set |"):
            if cells:
                break
            header = [c.strip() for c in line.strip("|").split("|")]
        elif line.startswith(f"| {set_name} |") and header:
            row = [c.strip() for c in line.strip("|").split("|")]
            cells.update({(row[1], h): c for h, c in zip(header[2:], row[2:])})
    return cells


def _scripts() -> list[str]:
    return [p for p in _committed() if p.startswith("results/") and p.endswith((".sh", ".py"))]


@pytest.mark.parametrize("script", _scripts() if (ROOT / ".git").exists() else [])
def test_every_script_under_results_answers_help(script):
    cmd = ["bash", script] if script.endswith(".sh") else [PY, script]
    r = subprocess.run([*cmd, "--help"], cwd=ROOT, capture_output=True, text=True, timeout=120,
                       env=dict(os.environ, PYTHONPATH=str(ROOT)))
    assert r.returncode == 0 and "usage" in (r.stdout + r.stderr).lower(), (script, r.stdout[-500:], r.stderr[-500:])
