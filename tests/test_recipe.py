"""Tests of the training recipes (recipes/*.yaml): they hold the settings the shipped skills were
trained with, `knot train --config` trains with them (command-line options override them), and a
bad recipe is one line of error."""
from __future__ import annotations

import dataclasses
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

import sac
import train

ROOT = Path(__file__).resolve().parents[1]
LEVELS = (0, 1, 2)
RETIRED = {"warm_start", "policy_delay", "critic_layernorm", "critic_dropout", "grad_clip", "device", "torch_threads"}


def _knot(*args):
    return subprocess.run([sys.executable, "-m", "knot", *map(str, args)], capture_output=True, text=True, cwd=ROOT,
                          env={**os.environ, "PYTHONPATH": str(ROOT)}, timeout=600)


@pytest.mark.parametrize("level", LEVELS)
def test_each_shipped_level_names_a_recipe_that_holds_its_settings(level):
    manifest = json.loads((ROOT / "policies" / "MANIFEST.json").read_text())
    name = manifest["levels"][f"level{level}"]["recipe"]
    assert name == f"recipes/skills-C-level{level}.yaml"
    rec = train.load_recipe(ROOT / name)
    conf = json.loads((ROOT / "policies" / f"level{level}" / "config.json").read_text())
    assert (rec.partition, rec.level) == (conf["partition"], conf["level"])
    for part, saved in ((rec.train, conf["train"]), (rec.sac, conf["sac"])):
        mine = dataclasses.asdict(part)
        for k, v in saved.items():
            if k in RETIRED:
                continue
            assert mine[k] == (tuple(v) if isinstance(v, list) else v), (name, k)
    assert rec.train.rewards.stay == -0.05 and rec.train.rewards.other == -0.25


@pytest.mark.parametrize("level", LEVELS)
def test_shipped_configs_read_as_this_versions_settings(level):
    """Retired settings recorded off (warm_start: false) read as absent; recorded on, refused."""
    conf = json.loads((ROOT / "policies" / f"level{level}" / "config.json").read_text())
    cfg = train.config_from_dict(conf["train"])
    assert cfg.rewards == train.load_recipe(ROOT / "recipes" / f"skills-C-level{level}.yaml").train.rewards
    for key, on in (("warm_start", True), ("move_frame", True), ("augment_rotations", True), ("explore", "move-aware")):
        with pytest.raises(ValueError, match=key):
            train.config_from_dict({**conf["train"], key: on})


def test_a_shipped_recipe_loads_by_its_bare_name():
    assert train.load_recipe("skills-C-level1") == train.load_recipe(ROOT / "recipes" / "skills-C-level1.yaml")


@pytest.mark.parametrize("text, match", [
    ("train:\n  reward_sty: 1\n", "train.reward_sty: unknown field"),
    ("steps: 3\n", "steps: unknown key"),
    ("train:\n  reward_lost: abc\n", "reward_lost"),
    ("sac:\n  hidden: 3\n", "sac.hidden"),
    ("train:\n  M: 0\n", "M=0"),
    ("partition: Q\n", "partition 'Q'"),
    ("train: [\n", "not valid YAML"),
    ("- 1\n", "expected a mapping"),
])
def test_a_bad_recipe_is_refused_naming_the_key(tmp_path, text, match):
    f = tmp_path / "r.yaml"
    f.write_text(text)
    with pytest.raises(ValueError, match=match):
        train.load_recipe(f)


def test_cli_bad_recipe_is_one_line_exit_2(tmp_path):
    (tmp_path / "r.yaml").write_text("train:\n  reward_sty: 1\n")
    for path in (tmp_path / "r.yaml", tmp_path / "missing.yaml"):
        r = _knot("train", "--config", path, "--steps", 10, "--out", tmp_path / "out")
        assert r.returncode == 2, r.stderr
        assert r.stderr.strip().startswith("error:") and str(path) in r.stderr and len(r.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "out").exists()


# the options of recipes/skills-C-level0.yaml written out; the shared ones below only shrink the run
WRITTEN_OUT = ["--partition", "C", "--level", 0, "--reward-stay", -0.05, "--reward-other", -0.25, "--eval-every", 6000,
               "--prior-curves", 30000, "--bc-steps", 3000]
SMALL = ["--prior-curves", 120, "--bc-steps", 20, "--eval-episodes", 4, "--level0-variants", 4, "--random-steps", 40,
         "--hidden", "32,32", "--learning-starts", 32, "--batch-size", 32, "--log-seconds", 1000]
CLOCK = {"time", "seconds", "curves_per_s", "updates_per_s", "collect_seconds", "wait_seconds", "out", "dir"}


def _unclocked(x):
    """A metrics record without its wall-clock figures (at any depth)."""
    if isinstance(x, dict):
        return {k: _unclocked(v) for k, v in x.items() if k not in CLOCK}
    return [_unclocked(v) for v in x] if isinstance(x, list) else x


def _records(d: Path) -> list:
    lines = [json.loads(x) for x in (d / "metrics.jsonl").read_text().splitlines()]
    return [_unclocked(x) for x in lines if x["kind"] != "train"]


def test_train_with_the_recipe_equals_the_options_written_out(tmp_path):
    """`--config` plus overrides, against the recipe's values as options plus the same overrides:
    the same evaluations, the same end record, the same settings in config.json."""
    steps = 200
    a = _knot("train", "--config", "recipes/skills-C-level0.yaml", "--steps", steps, "--seed", 0, *SMALL, "--quiet",
              "--out", tmp_path / "a")
    assert a.returncode == 0, a.stderr
    b = _knot("train", *WRITTEN_OUT, "--steps", steps, "--seed", 0, *SMALL, "--quiet", "--out", tmp_path / "b")
    assert b.returncode == 0, b.stderr
    da, db = tmp_path / "a" / "level0", tmp_path / "b" / "level0"
    ra, rb = _records(da), _records(db)
    assert [r["kind"] for r in ra] == ["prior", "eval", "end"] and ra == rb
    ca, cb = json.loads((da / "config.json").read_text()), json.loads((db / "config.json").read_text())
    assert ca.pop("recipe") == "recipes/skills-C-level0.yaml" and "recipe" not in cb
    assert ca == cb
    assert ca["train"]["reward_stay"] == -0.05 and ca["train"]["prior_curves"] == 120  # recipe, then the override
    assert ca["train"]["eval_every"] == 6000 and ca["sac"]["hidden"] == [32, 32]
