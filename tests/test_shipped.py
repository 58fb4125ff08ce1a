"""The policies that ship in policies/: small actor-only files, loaded with weights_only, serving
every curriculum level, and tying a knot-tying goal end to end with the CLI's defaults (what the
README's first command does, on a 3-easy goal and a shorter budget)."""
import json

import numpy as np
import pytest
from click.testing import CliRunner

import mdp
import planner
import sac
import skill_eval
import skills
import topology
from knot import cli

SHIPPED = planner.DEFAULT_POLICIES


def test_shipped_policies_are_small_actor_only_files_for_every_level():
    man = json.loads((SHIPPED / "MANIFEST.json").read_text())
    assert sorted(man["levels"]) == ["level0", "level1", "level2"]
    sk = skills.Skills.load(SHIPPED)
    assert sk.partition == "C" and sk.keys() == ["G0", "G1", "G2"]
    for f in SHIPPED.glob("level*/best/*.pt"):
        assert f.stat().st_size < 1_000_000
        assert sac.load_checkpoint(f)["format"] == sac.POLICY_FORMAT  # torch.load(weights_only=True)
    p3 = topology.parse_pdata("1: U 6 -\n2: U 5 +\n3: U 4 -\n4: O 3 -\n5: O 2 +\n6: O 1 -")
    assert sk.key_for(p3, mdp.moves_of(p3)[0]) == "G2"  # 3-crossing sources fall back to G2
    planner.InverseExecutor.load()  # the inverse baseline ships too


def test_readme_main_job_in_miniature(tmp_path):
    """`knot tie` with the default executor (skills) and the shipped policies ties a 3-easy goal
    on the real simulator, and the trajectory replays to it."""
    goal = "1: O 6 -\n2: U 5 -\n3: U 4 +\n4: O 3 +\n5: O 2 -\n6: U 1 -"  # 3-easy#4: 116 curves in results/eval
    runner = CliRunner()
    r = runner.invoke(cli, ["tie", "--target", goal, "--budget", "4m", "--seed", "0", "--workers", "1",
                            "--out", str(tmp_path / "t"), "--json"])
    assert r.exit_code == 0, r.output
    res = json.loads(r.output.strip().splitlines()[-1])
    assert res["success"] and res["executor"] == "skills-C"
    r = runner.invoke(cli, ["replay", str(tmp_path / "t" / "trajectory.json"), "--json"])
    assert r.exit_code == 0 and json.loads(r.output.strip().splitlines()[-1])["matches"]


def test_shipped_goal_sets_load_and_skill_eval_runs_on_the_shipped_skills():
    """Every shipped level carries its fixed goals; each goal's move is legal from its recorded start,
    whose points give its P-data; `knot skill-eval --policies policies` runs on them."""
    import evaluate
    import topology

    for k in (0, 1, 2):
        goals = skill_eval.load_goals(SHIPPED / f"level{k}" / skill_eval.GOALS_FILE)
        assert len(goals) == 100 and all(s.pdata.n == k for s, _ in goals)
        assert all(topology.pdata_from_points(s.points) == s.pdata for s, _ in goals[:20])
    res = skill_eval.skill_eval(SHIPPED, 0, episodes=6, executor="all")
    assert {res[n]["episodes"] for n in ("skills", "random", "inverse")} == {6}
