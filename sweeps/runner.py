"""Sweeps: a YAML grid of `knot train` + `knot eval` trials, run on Ray Tune.

    knot sweep partitions [--address ADDR] [--out DIR] [--results DIR] [--json]

The YAML schema (every key is checked before Ray starts; an unknown key, a wrong type or an empty
grid is a one-line error naming the key, e.g. `grid.seed: empty list`):

    name: partitions            # optional: the run folder's name (default: the file's stem)
    description: ...            # optional: free text
    grid:                       # required: the axes; the trials are their cartesian product.
      partition: [G, A, C, AC]  #   each axis is one value or a non-empty list of values
      seed: [0, 1, 2, 3, 4]     #   training seed (int >= 0)
      reward_goal: 1.0          #   reward for reaching the move's target (float)
      reward_stay: [0.0, -0.05] #   reward for a curve that leaves the topology unchanged (float)
      reward_other: -1.0        #   reward for any other topology change (float)
      M: 7                      #   curves per episode at most (int >= 1)
                                #   (the last four are train.TrainConfig fields, under their names)
      rewards:                  #   or named reward settings, one axis (instead of the reward_* axes):
        paper: {reward_goal: 1.0, reward_stay: 0.0, reward_other: -1.0}
    train:                      # required: fixed settings of every trial's `knot train`
      steps: 4000               #   real curves per level (int >= 1), or one per level as a list
      levels: [0, 1]            #   curriculum levels trained in order (default [0])
      single_run: [G, A]        #   optional: these partitions train once, on the last level (its
                                #   sources 0..K, from level 0's start), for the sum of the steps
      workers: 1                #   simulator processes inside the trial (default: resources.cpu)
      max_time: 20m             #   optional wall-time cap per level (a single run: times the levels)
      n_envs: 8                 #   ... and any other field of train.TrainConfig (her, random_steps,
                                #   eval_every, eval_episodes, ...) except the grid's
    sac:                        # optional: overrides of sac.SACConfig's defaults
      hidden: [256, 256]        #   (any field of sac.SACConfig)
    eval:                       # optional: the evaluations after training (omit: train only)
      set: [3-medium, 3-hard]   #   one or several sets of evaluate.set_names() for `knot eval`
      seeds: [0, 7]             #   planner seeds (int or list of ints, default [0])
      cap: 2m                   #   wall-time cap per goal and seed (default: each set's own cap)
      max_curves: 2500          #   optional curve budget per run (int, or a word evaluate.parse_max_curves knows)
      goals: 3                  #   optional: only the first N goals of each set
      executor: skills          #   skills (the trial's trained policies, default) or random
      workers: 1                #   simulator processes (default: resources.cpu)
      skill_episodes: 100       #   `knot skill-eval` episodes per trained level (default 100, 0: none)
    resources:                  # optional
      cpu: 1                    #   CPUs per trial (default 1, at most 256); Tune runs as many trials at once as fit

Numbers: YAML 1.1 reads `1e-3` as a string; write `1.0e-3`. Integers are accepted for floats.
Limits: at most 10,000 trials (the grid's product), seeds in 0..2^32-1 as `train --seed`, names of
1 to 100 letters, digits, '_', '.', '-'. SIGTERM stops a sweep as Ctrl-C does (exit 130).

Run folder (`OUT/NAME/`, OUT defaults to runs/sweeps; large, never committed):
    sweep.json              the validated sweep
    results.csv             one row per trial, sorted by eval success rate (then train success)
    results.json            the same rows
    trials/<key>/           per trial: trial.json (its settings), trial.log (its output),
                            train/ (the `knot train` folder: level*/...), eval/ (the `knot eval`
                            folder), and result.json (done) or error.json (failed, with traceback)
    tune/<stamp>/           Ray Tune's own experiment folder for each invocation (progress.csv and
                            result.json per trial hold every report: each skill evaluation of
                            training as it happens (phase train_eval), each level, each eval run)
Results folder (`RESULTS/NAME/`; `knot sweep` defaults RESULTS to OUT/results; small, committed): one JSON
file and one learning curve per finished trial, written as each trial ends, and table.md,
table.json, success.png (mean and 95 % bootstrap interval over seeds): see sweeps/report.py.
A trial's key names its grid values and ends with a hash of all its settings, so editing the YAML
makes new trials instead of reusing stale ones.

Resume: rerunning the same sweep skips every trial whose result.json exists in the run folder or
whose record exists in the results folder (so a fresh clone finishes a sweep that another machine
began), and reruns the others; a trial interrupted in training (Ctrl-C, or the driver killed with
kill -9) continues from its last checkpoint (`train.train(resume=True)`), and its evaluation skips
the runs already recorded.

Failures: a trial that raises is recorded in error.json and reported in the table with its error;
the other trials go on. Failed trials are run again on the next invocation.

Modules: this one validates the file and drives Tune; each trial runs `sweeps.trial` in its Tune
worker; `sweeps.report` writes the results folder (the driver does, as each trial ends).

Ray: imported only inside `run_sweep` (and `cluster`, `sweeps.trial`). Locally a private instance starts
with this machine's CPUs, quiet, with its session files in a short folder of the system temp
directory that is removed afterwards (or, after a killed driver, by the next sweep); `address`
joins an existing cluster instead (see cluster.py: the code is shipped to it; with several
nodes, OUT must be on storage that all of them share; the driver writes the results folder).
"""
from __future__ import annotations

import csv
import dataclasses
import hashlib
import io
import itertools
import json
import math
import os
import re
import shutil
import signal
import time
import types
import typing
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import util
from sweeps.report import METRIC_COLUMNS, read_result  # the table's columns; a whole trial result or None

# ---------------------------------------------------------------------------------------------
# schema
# ---------------------------------------------------------------------------------------------

TOP_KEYS = ("name", "description", "grid", "train", "sac", "eval", "resources")
# grid axis -> its type; this order is the order of the CSV columns and of the trial key's parts
GRID_AXES = {
    "partition": str,
    "seed": int,
    "rewards": str,  # the name of a reward setting of grid.rewards (which then sets the reward_* fields)
    "reward_goal": float,
    "reward_stay": float,
    "reward_other": float,
    "M": int,
}
# the grid axes that are train.TrainConfig fields, under the same names (partition and seed are
# train.train arguments)
GRID_TRAIN_FIELDS = ("reward_goal", "reward_stay", "reward_other", "M")
REWARD_FIELDS = ("reward_goal", "reward_stay", "reward_other")
# a named reward setting may also give this one (TrainConfig.reward_lost: a change that loses
# crossings of the start); without it the trial keeps the train section's (default: reward_other)
REWARD_OPTIONAL = ("reward_lost",)
# the axes' column headers in the rich table, and their tags in trial keys (C_s0_o-0.1_...)
AXIS_HEADER = {"partition": "part", "seed": "seed", "rewards": "rewards", "reward_goal": "goal", "reward_stay": "stay",
               "reward_other": "other", "M": "M"}
AXIS_TAG = {"partition": "", "seed": "s", "rewards": "r", "reward_goal": "g", "reward_stay": "st", "reward_other": "o", "M": "m"}
TRAIN_OWN_KEYS = ("steps", "levels", "single_run", "workers", "max_time")
# train.TrainConfig fields that must be >= 1 (0 would hang or divide by zero); the others >= 0
TRAIN_AT_LEAST_ONE = ("n_envs", "eval_episodes", "archive_cap", "buffer_capacity", "checkpoint_every", "rolling")
EVAL_KEYS = ("set", "seeds", "cap", "max_curves", "goals", "executor", "workers", "skill_episodes")
SKILL_EPISODES = 100  # `knot skill-eval`'s default: the size of a shipped level's goal set
EVAL_EXECUTORS = ("skills", "random")
RESOURCE_KEYS = ("cpu",)
MAX_WORKERS = 64  # simulator processes inside one trial
NAME_RE = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.-]{0,99}")  # a folder name: fullmatch, so never a newline
MAX_TRIALS = 10_000  # trials of one sweep file
MAX_INT = 10**12  # any integer of a sweep file (steps, workers, ...): within what train's options take
MAX_CPU = 256.0  # resources.cpu: CPUs one trial asks for


class SweepError(ValueError):
    """A sweep file that does not follow the schema: a one-line message naming the key."""


@dataclass(frozen=True)
class Trial:
    """One grid point: its key (folder name), grid values and the settings it runs with."""

    key: str
    params: dict
    train: dict
    sac: dict
    eval: dict | None
    cpu: float

    def config(self, root: Path) -> dict:
        """The JSON-able dict a Tune trial receives."""
        return {"key": self.key, "dir": str(root / "trials" / self.key), "params": self.params,
                "train": self.train, "sac": self.sac, "eval": self.eval, "cpu": self.cpu,
                "train_config": {**self.train["config"],
                                 **{k: self.params[k] for k in GRID_TRAIN_FIELDS + REWARD_OPTIONAL if k in self.params}}}


@dataclass(frozen=True)
class Sweep:
    """A validated sweep file."""

    name: str
    grid: dict  # axis -> list of values, in GRID_AXES order
    train: dict
    sac: dict
    eval: dict | None
    resources: dict
    description: str = ""
    source: str = ""
    rewards: dict = dataclasses.field(default_factory=dict)  # grid.rewards: name -> {reward_*: value}

    def trials(self) -> list[Trial]:
        axes = list(self.grid)
        out = []
        for values in itertools.product(*(self.grid[a] for a in axes)):
            params = dict(zip(axes, values))
            params.update(self.rewards.get(params.get("rewards"), {}))
            settings = {"params": params, "train": self.train, "sac": self.sac, "eval": self.eval}
            digest = hashlib.sha1(json.dumps(settings, sort_keys=True).encode()).hexdigest()[:6]
            label = "_".join(f"{AXIS_TAG[a]}{_tag(params[a])}" for a in axes)
            out.append(Trial(f"{label}_{digest}", params, self.train, self.sac, self.eval,
                             self.resources["cpu"]))
        return out

    def to_dict(self) -> dict:
        return {"name": self.name, "description": self.description, "source": self.source, "grid": self.grid,
                **({"rewards": self.rewards} if self.rewards else {}),
                "train": self.train, "sac": self.sac, "eval": self.eval, "resources": self.resources}


def _tag(v) -> str:
    return format(v, "g") if isinstance(v, float) else str(v)


def _type_name(v) -> str:
    return "null" if v is None else type(v).__name__


def _check(key: str, value, kind, *, lo=None, hi=None, choices=None):
    """One scalar of type `kind` (int, float, bool or str); ints pass as floats. Returns it."""
    if kind is float and isinstance(value, int) and not isinstance(value, bool):
        value = float(value)
    if kind is float and isinstance(value, str) and re.fullmatch(r"[-+]?\d+(\.\d*)?[eE][-+]?\d+", value):
        raise SweepError(f"{key}: {value!r} is a string in YAML 1.1; write it with a dot, e.g. 1.0e-3")
    if not isinstance(value, kind) or (kind is not bool and isinstance(value, bool)):
        raise SweepError(f"{key}: expected {kind.__name__}, got {_type_name(value)} {value!r}")
    if kind is float and not math.isfinite(value):
        raise SweepError(f"{key}: {value!r} is not a finite number")
    if kind is int and abs(value) > MAX_INT:
        raise SweepError(f"{key}: {value!r} is out of range (at most {MAX_INT:,})")
    if lo is not None and value < lo:
        raise SweepError(f"{key}: {value!r} must be >= {lo}")
    if hi is not None and value > hi:
        raise SweepError(f"{key}: {value!r} must be <= {hi}")
    if choices is not None and value not in choices:
        raise SweepError(f"{key}: {value!r} is not one of {', '.join(map(str, choices))}")
    return value


def _check_hint(key: str, value, hint):
    """A value against a dataclass field's type hint: int, float, bool, str, X | None, tuple[int, ...]."""
    origin, args = typing.get_origin(hint), typing.get_args(hint)
    if origin in (typing.Union, types.UnionType) and type(None) in args:
        if value is None:
            return None
        rest = [a for a in args if a is not type(None)]
        return _check_hint(key, value, rest[0] if len(rest) == 1 else typing.Union[tuple(rest)])
    if origin is tuple:
        if not isinstance(value, (list, tuple)) or not value:
            raise SweepError(f"{key}: expected a non-empty list, got {_type_name(value)} {value!r}")
        item = args[0] if args else int
        return [_check(f"{key}[{i}]", v, item) for i, v in enumerate(value)]
    if hint in (int, float, bool, str):
        return _check(key, value, hint)
    raise SweepError(f"{key}: this setting cannot be set from a sweep file")


def _mapping(key: str, value) -> dict:
    if not isinstance(value, dict):
        raise SweepError(f"{key}: expected a mapping, got {_type_name(value)}")
    for k in value:
        if not isinstance(k, str):
            raise SweepError(f"{key}: key {k!r} is not a string")
    return value


def _unknown(key: str, given: dict, allowed) -> None:
    for k in given:
        if k not in allowed:
            name = f"{key}.{k}" if key else k
            raise SweepError(f"{name}: unknown key (expected one of {', '.join(allowed)})")


def _list_or_scalar(key: str, value) -> list:
    if isinstance(value, list):
        if not value:
            raise SweepError(f"{key}: empty list")
        return value
    if isinstance(value, dict):
        raise SweepError(f"{key}: expected a value or a list, got a mapping")
    return [value]


def _duration(key: str, value) -> float:
    """`90s`, `10m`, `1h` or a number of seconds (> 0)."""
    if isinstance(value, bool):
        raise SweepError(f"{key}: expected a duration such as 90s, 10m or 1h, got {value!r}")
    if isinstance(value, (int, float)):
        seconds = float(value)
    elif isinstance(value, str):
        try:
            seconds = util.parse_duration(value)
        except util.BadInput:
            raise SweepError(f"{key}: bad duration {value!r} (use e.g. 90s, 10m or 1h)") from None
    else:
        raise SweepError(f"{key}: expected a duration such as 90s, 10m or 1h, got {_type_name(value)}")
    if not math.isfinite(seconds) or seconds <= 0:
        raise SweepError(f"{key}: duration must be > 0, got {value!r}")
    return seconds


def _check_grid(raw) -> tuple[dict, dict]:
    """(axis -> values, the named reward settings of grid.rewards)."""
    import mdp

    grid = _mapping("grid", raw)
    if not grid:
        raise SweepError("grid: empty (give at least partition and seed)")
    _unknown("grid", grid, GRID_AXES)
    for axis in ("partition", "seed"):
        if axis not in grid:
            raise SweepError(f"grid.{axis}: missing (every trial needs one)")
    named = _check_reward_sets(grid["rewards"]) if "rewards" in grid else {}
    out = {}
    for axis, kind in GRID_AXES.items():
        if axis not in grid:
            continue
        if axis == "rewards":
            out[axis] = list(named)
            continue
        if named and axis in REWARD_FIELDS:
            raise SweepError(f"grid.{axis}: set it inside each setting of grid.rewards, not beside it")
        values = _list_or_scalar(f"grid.{axis}", grid[axis])
        lo, hi = {"seed": (0, util.MAX_SEED), "M": (1, 100)}.get(axis, (None, None))  # as train --seed, --M
        choices = mdp.PARTITIONS if axis == "partition" else None
        values = [_check(f"grid.{axis}[{i}]", v, kind, lo=lo, hi=hi, choices=choices) for i, v in enumerate(values)]
        if len(set(values)) != len(values):
            raise SweepError(f"grid.{axis}: repeated values {values}")
        out[axis] = values
    n = math.prod(len(v) for v in out.values())
    if n > MAX_TRIALS:
        raise SweepError(f"grid: {n:,} trials, more than the {MAX_TRIALS:,} a sweep file may ask for")
    return out, named


def _check_reward_sets(raw) -> dict:
    """grid.rewards: a mapping name -> {reward_goal, reward_stay, reward_other} (all three), and
    maybe reward_lost."""
    sets = _mapping("grid.rewards", raw)
    if not sets:
        raise SweepError("grid.rewards: empty (name each setting, e.g. paper: {reward_goal: 1.0, ...})")
    out = {}
    for name, vals in sets.items():
        if not isinstance(name, str) or not NAME_RE.fullmatch(name):
            raise SweepError(f"grid.rewards.{name!r}: the name must be 1 to 100 letters, digits, '_', '.', '-'")
        vals = _mapping(f"grid.rewards.{name}", vals)
        _unknown(f"grid.rewards.{name}", vals, REWARD_FIELDS + REWARD_OPTIONAL)
        for f in REWARD_FIELDS:
            if f not in vals:
                raise SweepError(f"grid.rewards.{name}.{f}: missing (each setting gives all three rewards)")
        out[name] = {f: _check(f"grid.rewards.{name}.{f}", vals[f], float) for f in REWARD_FIELDS + REWARD_OPTIONAL
                     if f in vals}
    return out


def _check_train(raw, cpu) -> dict:
    import train as train_mod

    train = _mapping("train", raw)
    hints = typing.get_type_hints(train_mod.TrainConfig)
    fields = [f.name for f in dataclasses.fields(train_mod.TrainConfig)]
    allowed = list(TRAIN_OWN_KEYS) + [f for f in fields if f not in GRID_TRAIN_FIELDS]
    for k in train:
        if k in GRID_TRAIN_FIELDS:
            raise SweepError(f"train.{k}: set it as grid.{k} (one value or a list)")
    _unknown("train", train, allowed)
    if "steps" not in train:
        raise SweepError("train.steps: missing (real curves per level)")
    levels = _list_or_scalar("train.levels", train.get("levels", [0]))
    levels = [_check(f"train.levels[{i}]", v, int, lo=0) for i, v in enumerate(levels)]
    # level k starts from level k-1's archive: the levels are 0, 1, ..., K
    if levels[0] != 0:
        raise SweepError(f"train.levels: {levels} must start at 0 (level k starts from level k-1's archive)")
    if levels != list(range(len(levels))):
        raise SweepError(f"train.levels: {levels} must be consecutive and increasing (0, 1, 2, ...)")
    steps = train["steps"]
    if isinstance(steps, list):
        steps = _list_or_scalar("train.steps", steps)
        if len(steps) != len(levels):
            raise SweepError(f"train.steps: {len(steps)} values for {len(levels)} levels")
    else:
        steps = [steps] * len(levels)
    steps = [_check(f"train.steps[{i}]" if isinstance(train["steps"], list) else "train.steps", v, int, lo=1)
             for i, v in enumerate(steps)]
    out = {"steps": steps, "levels": levels,
           "workers": _check("train.workers", train.get("workers", max(1, int(cpu))), int, lo=1, hi=MAX_WORKERS)}
    if train.get("single_run") not in (None, []):  # absent: every partition follows the levels
        import mdp

        single = _list_or_scalar("train.single_run", train["single_run"])
        single = [_check(f"train.single_run[{i}]", v, str, choices=mdp.PARTITIONS) for i, v in enumerate(single)]
        if len(set(single)) != len(single):
            raise SweepError(f"train.single_run: repeated values {single}")
        out["single_run"] = single
    if "max_time" in train:
        out["max_seconds"] = _duration("train.max_time", train["max_time"])
    config = {}
    for k, v in train.items():
        if k in TRAIN_OWN_KEYS:
            continue
        v = _check_hint(f"train.{k}", v, hints[k])
        lo = 1 if k in TRAIN_AT_LEAST_ONE else 0
        if hints[k] in (int, float) and v < lo:
            raise SweepError(f"train.{k}: {v!r} must be >= {lo}")
        config[k] = v
    try:
        train_mod.TrainConfig(**config)
    except (TypeError, ValueError) as e:
        raise SweepError(f"train: {e}") from None
    out["config"] = config
    return out


def _check_sac(raw) -> dict:
    sac_over = _mapping("sac", raw)
    if not sac_over:
        return {}
    import sac as sac_mod

    hints = typing.get_type_hints(sac_mod.SACConfig)
    _unknown("sac", sac_over, [f.name for f in dataclasses.fields(sac_mod.SACConfig)])
    out = {k: _check_hint(f"sac.{k}", v, hints[k]) for k, v in sac_over.items()}
    try:
        if "hidden" in out:  # 1 to 16 layers of 1 to 4096 units, as `knot train --hidden`
            util.parse_widths(",".join(map(str, out["hidden"])))
        sac_mod.SACConfig(**_sac_kwargs(out)).validate()
    except (TypeError, ValueError) as e:
        raise SweepError(f"sac: {e}") from None
    return out


def _sac_kwargs(sac_over: dict) -> dict:
    return {k: tuple(v) if isinstance(v, list) else v for k, v in sac_over.items()}


def _check_eval(raw, cpu) -> dict:
    import evaluate

    ev = _mapping("eval", raw)
    _unknown("eval", ev, EVAL_KEYS)
    if "set" not in ev:
        raise SweepError("eval.set: missing (e.g. 3-easy)")
    names = evaluate.set_names()
    if isinstance(ev["set"], list):
        sets = [_check(f"eval.set[{i}]", v, str, choices=names) for i, v in enumerate(_list_or_scalar("eval.set", ev["set"]))]
    else:
        sets = [_check("eval.set", ev["set"], str, choices=names)]
    if len(set(sets)) != len(sets):
        raise SweepError(f"eval.set: repeated values {sets}")
    out = {"sets": sets}
    seeds = _list_or_scalar("eval.seeds", ev.get("seeds", [0]))
    out["seeds"] = [_check(f"eval.seeds[{i}]", v, int, lo=0) for i, v in enumerate(seeds)]
    if len(set(out["seeds"])) != len(out["seeds"]):
        raise SweepError(f"eval.seeds: repeated values {out['seeds']}")
    cap = _duration("eval.cap", ev["cap"]) if "cap" in ev else None
    out["cap_s"] = {s: cap if cap is not None else evaluate.set_goals(s)[1] for s in sets}
    if "max_curves" in ev:
        out["max_curves"] = _max_curves(ev["max_curves"])
    if "goals" in ev:
        out["goals"] = _check("eval.goals", ev["goals"], int, lo=1)
        for s in sets:
            if out["goals"] > len(evaluate.set_goals(s)[0]):
                raise SweepError(f"eval.goals: {out['goals']} but set {s} has {len(evaluate.set_goals(s)[0])} goals")
    out["executor"] = _check("eval.executor", ev.get("executor", "skills"), str, choices=EVAL_EXECUTORS)
    out["workers"] = _check("eval.workers", ev.get("workers", max(1, int(cpu))), int, lo=1, hi=MAX_WORKERS)
    out["skill_episodes"] = _check("eval.skill_episodes", ev.get("skill_episodes", SKILL_EPISODES), int, lo=0, hi=10**5)
    return out


def _max_curves(value) -> int:
    """eval.max_curves: an int >= 1, or a word that evaluate.parse_max_curves resolves (e.g. paper)."""
    if isinstance(value, str):
        import evaluate

        parse = getattr(evaluate, "parse_max_curves", None)
        if parse is None:
            raise SweepError(f"eval.max_curves: {value!r} needs evaluate.parse_max_curves, which this version "
                             "lacks; give a number of curves")
        try:
            value = parse(value)
        except (ValueError, TypeError, util.BadInput) as e:
            raise SweepError(f"eval.max_curves: {util.one_line(e, 200)}") from None
    return _check("eval.max_curves", value, int, lo=1, hi=10**9)


def parse_sweep(raw, default_name: str = "sweep", source: str = "") -> Sweep:
    """Validate a loaded YAML document; SweepError (one line, naming the key) on any problem."""
    doc = _mapping("sweep file", raw) if raw is not None else None
    if not doc:
        raise SweepError("sweep file: empty (it needs at least grid and train)")
    _unknown("", doc, TOP_KEYS)
    name = _check("name", doc.get("name", default_name), str)
    if not NAME_RE.fullmatch(name):
        raise SweepError(f"name: {name!r} must be letters, digits, '_', '.', '-' (a folder name of 1 to 100 characters)")
    description = _check("description", doc.get("description", ""), str)
    res = _mapping("resources", doc.get("resources", {}))
    _unknown("resources", res, RESOURCE_KEYS)
    cpu = _check("resources.cpu", res.get("cpu", 1), float, lo=0.0, hi=MAX_CPU)
    if cpu <= 0:
        raise SweepError(f"resources.cpu: {cpu!r} must be > 0")
    if "grid" not in doc:
        raise SweepError("grid: missing (the axes of the sweep)")
    if "train" not in doc:
        raise SweepError("train: missing (at least train.steps)")
    grid, named = _check_grid(doc["grid"])
    train = _check_train(doc["train"], cpu)
    for f in REWARD_OPTIONAL:
        if f in train["config"] and any(f in v for v in named.values()):
            raise SweepError(f"train.{f}: also set by a setting of grid.rewards (set it in one place)")
    sac_over = _check_sac(doc.get("sac", {}))
    ev = _check_eval(doc["eval"], cpu) if doc.get("eval") is not None else None
    return Sweep(name, grid, train, sac_over, ev, {"cpu": cpu}, description, source, named)


def load_sweep(path) -> Sweep:
    """Read and validate a sweep file. A bare name (`smoke`, `smoke.yaml`) that is not a file is
    looked up among the shipped sweeps/*.yaml."""
    import yaml

    p = Path(path)
    if not p.exists():
        shipped = Path(__file__).parent / (p.name if p.suffix in (".yaml", ".yml") else f"{p.name}.yaml")
        if p.parent == Path(".") and shipped.is_file():
            p = shipped
        else:
            names = ", ".join(sorted(q.stem for q in Path(__file__).parent.glob("*.yaml")))
            raise SweepError(f"{path}: no such sweep file (the shipped sweeps, by name: {names}; e.g. `knot sweep smoke`)")
    try:
        text = util.read_text(p, "sweep file", max_bytes=MAX_SWEEP_BYTES)
        raw = yaml.safe_load(text)  # safe: tags such as !!python/object are refused, never run
        util.check_nesting(raw, str(p), limit=MAX_SWEEP_NESTING)
    except util.BadInput as e:
        raise SweepError(str(e)) from None
    except RecursionError:
        raise SweepError(f"{p}: nested deeper than {MAX_SWEEP_NESTING} levels") from None
    except yaml.YAMLError as e:
        mark = getattr(e, "problem_mark", None)
        where = f" (line {mark.line + 1})" if mark is not None else ""
        problem = " ".join(str(getattr(e, "problem", None) or e).split())[:200]
        raise SweepError(f"{p}: not valid YAML{where}: {problem}") from None
    return parse_sweep(raw, default_name=p.stem, source=str(p.resolve()))


MAX_SWEEP_BYTES = 2**20  # a sweep file is a few hundred bytes
MAX_SWEEP_NESTING = 16  # the schema nests 3 levels


# ---------------------------------------------------------------------------------------------
# the sweep
# ---------------------------------------------------------------------------------------------
def _dirname(trial) -> str:
    return trial.config["trial"]["key"]


def _train_progress_line(key: str, r: dict) -> str:
    """A trial's training, as the sweep's driver shows it: curves, rolling success, rate, time left."""
    num = lambda k: r.get(k) if isinstance(r.get(k), (int, float)) and not math.isnan(r.get(k)) else None  # noqa: E731
    step, steps, rate, roll = int(num("step") or 0), int(num("level_steps") or 0), num("curves_per_s") or 0.0, num("rolling_success")
    left = f"{(steps - step) / rate / 60:.0f} min" if rate > 0 and steps > step else "?"
    return (f"{key}: level {r.get('level')} training, {step:,}/{steps:,} curves, rolling success "
            f"{'-' if roll is None else f'{roll:.2f}'}, {rate:.1f} curves/s, level left ~{left}")


def _progress_callback(log: Callable[[str], None], on_done: Callable[[str], None]):
    from ray import tune

    class Progress(tune.Callback):
        """One line per trial event (start, report, end) through `log`; `on_done(key)` as each
        trial finishes (its result then lands in the results folder)."""

        def __init__(self, log, on_done):
            self.log, self.on_done = log, on_done

        def __getstate__(self):  # Tune pickles its callbacks (tuner.pkl): drop the console
            return {"log": lambda msg: None, "on_done": lambda key: None}

        def on_trial_start(self, iteration, trials, trial, **info):
            self.log(f"{_dirname(trial)}: started")

        def on_trial_result(self, iteration, trials, trial, result, **info):
            if result.get("phase") == "train_progress":
                self.log(_train_progress_line(_dirname(trial), result))
            if result.get("phase") == "eval":
                self.log(f"{_dirname(trial)}: eval {result.get('eval_runs_done')}/{result.get('eval_runs')} runs: "
                         f"{result.get('eval_last')}")
            if result.get("phase") == "train_eval":
                self.log(f"{_dirname(trial)}: level {result.get('level')}, {result.get('step')} curves: "
                         f"skill success {result.get('skill_success', 0):.2f}")
            if result.get("phase") == "train":
                self.log(f"{_dirname(trial)}: level {result.get('level')} trained, {result.get('train_steps')} steps, "
                    f"skill success {result.get('train_success_rate', 0):.2f}, {result.get('seconds', 0):.0f}s")

        def on_trial_complete(self, iteration, trials, trial, **info):
            r = trial.last_result or {}
            ev = r.get("eval_success_rate")
            self.log(f"{_dirname(trial)}: done in {r.get('seconds', 0):.0f}s"
                + (f", eval success {ev:.2f}" if isinstance(ev, float) and not math.isnan(ev) else ""))
            self.on_done(_dirname(trial))

        def on_trial_error(self, iteration, trials, trial, **info):
            err = Path(trial.config["trial"]["dir"]) / "error.json"
            msg = _error_of(err.parent).get("error", "the trial's worker died")
            self.log(f"{_dirname(trial)}: FAILED: {msg}")

    return Progress(log, on_done)


def _remove_stale_ray_dirs() -> None:
    """Remove the private Ray folders (knot-ray-*) of sweeps whose driver was killed (kill -9):
    ours, with sessions, all of whose driver processes (the session name ends in its pid) are gone."""
    import tempfile

    for base in {Path(tempfile.gettempdir()), Path("/tmp")}:
        for d in base.glob("knot-ray-*"):
            try:
                pids = [int(x.name.rsplit("_", 1)[1]) for x in d.glob("session_*_*") if x.name.rsplit("_", 1)[1].isdigit()]
                if d.stat().st_uid != os.getuid() or not pids:
                    continue
            except OSError:
                continue
            if not any(_alive(pid) for pid in pids):
                shutil.rmtree(d, ignore_errors=True)


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except OSError:  # exists, not ours
        return True
    return True


def _run_tune(todo: list[Trial], root: Path, address: str | None, log: Callable[[str], None],
              on_done: Callable[[str], None]) -> None:
    from cluster import connect, short_temp_dir
    from sweeps.trial import error_line, tune_trainable

    if not address:
        _remove_stale_ray_dirs()
    temp_dir = None if address else short_temp_dir()
    owns, old_term = False, None
    try:
        owns = connect(address, temp_dir=temp_dir)
        # SIGTERM (kill, a batch system's stop) stops the sweep as Ctrl-C does: Tune ends its trials,
        # Ray shuts down, the temp folder goes, and the sweep exits 130 with its interrupted trials
        old_term = signal.signal(signal.SIGTERM, lambda *_: os.kill(os.getpid(), signal.SIGINT))
        import logging

        from ray import tune
        from ray.tune.logger import CSVLoggerCallback, JsonLoggerCallback

        # Tune logs every failed trial's traceback at ERROR level; ours goes to error.json and the
        # progress line names the error, so keep Tune's logger for worse than that.
        logging.getLogger("ray.tune").setLevel(logging.CRITICAL)

        trainable = tune.with_resources(tune_trainable, {"cpu": todo[0].cpu})
        stamp = time.strftime("%Y%m%d-%H%M%S")
        tuner = tune.Tuner(
            trainable,
            param_space={"trial": tune.grid_search([t.config(root) for t in todo])},
            tune_config=tune.TuneConfig(trial_dirname_creator=_dirname, trial_name_creator=_dirname,
                                        reuse_actors=False),  # a fresh process per trial (execute_trial chdirs)
            run_config=tune.RunConfig(name=stamp, storage_path=str(root / "tune"), verbose=0,
                                      callbacks=[JsonLoggerCallback(), CSVLoggerCallback(), _progress_callback(log, on_done)],
                                      failure_config=tune.FailureConfig(max_failures=0, fail_fast=False)),
        )
        grid = tuner.fit()
        for res in grid:  # a worker that died (killed, out of memory) wrote nothing itself
            if res.error is None:
                continue
            d = Path(res.config["trial"]["dir"])
            if not (d / "error.json").is_file() and not (d / "result.json").is_file():
                util.write_json(d / "error.json", {"key": res.config["trial"]["key"], "status": "error",
                                                   "error": error_line(res.error), "traceback": str(res.error)})
    finally:
        if old_term is not None:
            signal.signal(signal.SIGTERM, old_term)
        if owns:
            import ray

            ray.shutdown()
        if temp_dir is not None:
            shutil.rmtree(temp_dir, ignore_errors=True)


def _row(trial: Trial, root: Path, record: dict | None, resumed: bool) -> dict:
    """A trial's row: from its result.json in the run folder, or else its record in the results folder."""
    d = root / "trials" / trial.key
    sets = (trial.eval or {}).get("sets", [])
    row = {"trial": trial.key, **trial.params}
    res = read_result(d / "result.json") or record
    if res is not None:
        row.update(status="ok", error="")
        row.update({k: res["metrics"].get(k) for k in METRIC_COLUMNS})
        by_set = res["metrics"].get("eval_by_set") or {}
        row.update({f"eval_success_rate_{s}": (by_set.get(s) or {}).get("success_rate") for s in sets})
    else:
        err = _error_of(d)
        row.update(status=err.get("status", "interrupted"),
                   error=err.get("error", "interrupted: rerun the sweep to resume it"))
        row.update({k: None for k in METRIC_COLUMNS}, **{f"eval_success_rate_{s}": None for s in sets})
    row.update(resumed=resumed, dir=str(d))
    return row


def _error_of(trial_dir: Path) -> dict:
    """A failed trial's error.json ({} when there is none, or it is damaged)."""
    try:
        err = util.read_json(trial_dir / "error.json", "trial error") if (trial_dir / "error.json").is_file() else {}
    except (OSError, ValueError):
        return {}
    return {k: str(v) for k, v in err.items() if k in ("status", "error")} if isinstance(err, dict) else {}


def _sort_key(row: dict):
    def neg(x):
        return -x if isinstance(x, (int, float)) else math.inf

    return (row["status"] != "ok", neg(row.get("eval_success_rate")), neg(row.get("train_success_rate")), row["trial"])


class _Results:
    """The results folder of one sweep (sweeps/report.py), or nothing when `results` is None."""

    def __init__(self, sweep: Sweep, root: Path, results):
        from sweeps import report

        self.report, self.sweep, self.root = report, sweep, root
        self.dir = None if results is None else Path(results).resolve() / sweep.name
        self.trials = sweep.trials()
        if self.dir is not None:
            util.write_json(self.dir / "sweep.json", dict(sweep.to_dict(), source=Path(sweep.source).name))

    def record(self, key: str) -> dict | None:
        return None if self.dir is None else self.report.read_record(self.dir, key)

    def finished(self) -> set:
        """The keys of the finished trials; those finished in the run folder are published first."""
        done = set()
        for t in self.trials:
            in_runs = read_result(self.root / "trials" / t.key / "result.json") is not None
            if in_runs and self.dir is not None and self.record(t.key) is None:
                self.report.publish(self.dir, self.root / "trials" / t.key)
            if in_runs or self.record(t.key) is not None:
                done.add(t.key)
        return done

    def on_done(self, key: str) -> None:
        """A trial finished: its files, and a fresh table and chart (a killed sweep keeps them)."""
        if self.dir is not None and self.report.publish(self.dir, self.root / "trials" / key) is not None:
            self.write()

    def write(self) -> dict | None:
        if self.dir is None:
            return None
        sets = (self.sweep.eval or {}).get("sets", [])
        caption = (f"{self.sweep.description}. eval: `knot eval` success (planner with the trial's skills); "
                   f"skill-eval: `knot skill-eval` success on the fixed goals of every trained level, pooled.")
        return self.report.write_report(self.dir, self.sweep.name, self.sweep.grid,
                                        [(t.key, t.params) for t in self.trials], sets, caption)


def run_sweep(sweep: Sweep, out="runs/sweeps", address: str | None = None,
              log: Callable[[str], None] = print, results: str | os.PathLike | None = "results/sweeps") -> dict:
    """Run every trial of `sweep` not already done (in OUT/NAME or in RESULTS/NAME); returns
    {'out', 'csv', 'results', 'table', 'summary' (the markdown table), 'trials': [row, ...] sorted
    by eval success rate, 'ran', 'resumed', 'failed', 'interrupted', 'seconds'}. A row's status is
    ok, error or interrupted. results=None: no results folder."""
    root = Path(out).resolve() / sweep.name
    root.mkdir(parents=True, exist_ok=True)
    util.write_json(root / "sweep.json", sweep.to_dict())
    res = _Results(sweep, root, results)
    trials = res.trials
    done = res.finished()
    todo = [t for t in trials if t.key not in done]
    if done:
        where = f"{root}" + (f" or {res.dir}" if res.dir is not None else "")
        log(f"{len(done)} of {len(trials)} trials already done in {where}: reusing their results")
    t0 = time.time()
    if todo:
        if address:
            from cluster import _check_reachable

            _check_reachable(address)  # before the line that says the trials run there
        log(f"running {len(todo)} trials on Ray Tune ({'cluster ' + address if address else 'this machine'}), "
            f"{todo[0].cpu:g} CPU each")
        _run_tune(todo, root, address, log, res.on_done)
        res.finished()  # any trial whose end the driver did not see
    rows = sorted((_row(t, root, res.record(t.key), t.key in done) for t in trials), key=_sort_key)
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=list(rows[0]))
    w.writeheader()
    w.writerows(rows)
    util.write_text(root / "results.csv", buf.getvalue())
    util.write_json(root / "results.json", rows)
    rep = res.write()
    return {"out": str(root), "csv": str(root / "results.csv"), "trials": rows, "ran": len(todo),
            "results": None if res.dir is None else str(res.dir), "table": rep and rep["table"],
            "summary": rep and rep["markdown"], "resumed": len(done), "failed": sum(r["status"] == "error" for r in rows),
            "interrupted": sum(r["status"] == "interrupted" for r in rows), "seconds": time.time() - t0}


def results_table(result: dict):
    """The rich table of a `run_sweep` result (already sorted), with the failed trials' errors below."""
    from rich.console import Group
    from rich.markup import escape
    from rich.table import Table
    from rich.text import Text

    rows = result["trials"]
    # the axes that vary get columns; the fixed ones are named in the caption
    axes = [a for a in GRID_AXES if a in rows[0] and len({r[a] for r in rows}) > 1]
    fixed = ", ".join(f"{a}={_tag(rows[0][a])}" for a in GRID_AXES if a in rows[0] and a not in axes)
    tab = Table(title=f"sweep {escape(Path(result['out']).name)}: {len(rows)} trials, sorted by eval success",
                caption=(f"{fixed}; " if fixed else "") + "id: the end of the trial folder's name; skill: "
                "training's own success rate (last level); skill-eval: knot skill-eval's (every level); eval: "
                "knot eval's; reused: done by an earlier run")
    for c in ["id"] + [AXIS_HEADER[a] for a in axes] + ["steps", "skill", "skill-eval", "eval", "time", "status"]:
        tab.add_column(c, justify="left" if c in ("id", "status", "part") else "right", no_wrap=True)

    def f(x, fmt):
        return "–" if x is None else format(x, fmt)

    errors = []
    for r in rows:
        ev = f(r.get("eval_success_rate"), ".2f")
        if r["status"] == "ok":
            status = "[green]reused[/]" if r["resumed"] else "[green]ok[/]"
        else:
            status = "[red]failed[/]" if r["status"] == "error" else "[yellow]interrupted[/]"
            errors.append(Text(f"{r['trial']}: {r['error']}", style="red" if r["status"] == "error" else "yellow"))
        tab.add_row(r["trial"].rsplit("_", 1)[-1], *[_tag(r[a]) for a in axes], f(r["train_steps"], "d"),
                    f(r["train_success_rate"], ".2f"), f(r.get("skill_eval_success_rate"), ".2f"), ev,
                    f(r["seconds"], ".0f") + ("s" if r["seconds"] is not None else ""), status)
    summary = [Text(""), Text(result["summary"].rstrip()), Text(f"written to {result['table']}")] if result.get("summary") else []
    return Group(tab, *errors, *summary)
