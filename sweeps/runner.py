"""Sweeps: a YAML grid of `knot train` + `knot eval` trials, run on Ray Tune.

    knot sweep sweeps/partitions.yaml [--address ADDR] [--out DIR] [--json]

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
    train:                      # required: fixed settings of every trial's `knot train`
      steps: 4000               #   real curves per level (int >= 1), or one per level as a list
      levels: [0, 1]            #   curriculum levels trained in order (default [0])
      workers: 1                #   simulator processes inside the trial (default: resources.cpu)
      max_time: 20m             #   optional wall-time cap per level (90s, 10m, 1h)
      n_envs: 8                 #   ... and any other field of train.TrainConfig (her, random_steps,
                                #   eval_every, eval_episodes, ...) except the grid's
    sac:                        # optional: overrides of sac.SACConfig's defaults
      hidden: [256, 256]        #   (any field of sac.SACConfig)
    eval:                       # optional: the `knot eval` run after training (omit: train only)
      set: 3-easy               #   a set of evaluate.set_names()
      seeds: [0]                #   planner seeds (int or list of ints, default [0])
      cap: 2m                   #   wall-time cap per goal and seed (default: the set's own cap)
      goals: 3                  #   optional: only the first N goals of the set
      executor: skills          #   skills (the trial's trained policies, default) or random
      workers: 1                #   simulator processes (default: resources.cpu)
    resources:                  # optional
      cpu: 1                    #   CPUs per trial (default 1); Tune runs as many trials at once as fit

Numbers: YAML 1.1 reads `1e-3` as a string; write `1.0e-3`. Integers are accepted for floats.

Run folder (`OUT/NAME/`, OUT defaults to runs/sweeps):
    sweep.json              the validated sweep
    results.csv             one row per trial, sorted by eval success rate (then train success)
    results.json            the same rows
    trials/<key>/           per trial: trial.json (its settings), trial.log (its output),
                            train/ (the `knot train` folder: level*/...), eval/ (the `knot eval`
                            folder), and result.json (done) or error.json (failed, with traceback)
    tune/<stamp>/           Ray Tune's own experiment folder for each invocation
A trial's key names its grid values and ends with a hash of all its settings, so editing the YAML
makes new trials instead of reusing stale ones.

Resume: rerunning the same sweep skips every trial whose result.json exists (it is reported from
disk), and reruns the others; a trial interrupted in training continues from its last checkpoint
(`train.train(resume=True)`), and its evaluation skips the runs already recorded.

Failures: a trial that raises is recorded in error.json and reported in the table with its error;
the other trials go on. Failed trials are run again on the next invocation.

Ray: imported only inside `run_sweep` (and `sweeps.cluster`). Locally a private instance starts
with this machine's CPUs, quiet, with its session files in a short folder of the system temp
directory that is removed afterwards; `address` joins an existing cluster instead (see
sweeps/cluster.py: the code is shipped to it; with several nodes, OUT must be on storage that all
of them share).
"""
from __future__ import annotations

import contextlib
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
import time
import traceback
import types
import typing
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import util

# ---------------------------------------------------------------------------------------------
# schema
# ---------------------------------------------------------------------------------------------

TOP_KEYS = ("name", "description", "grid", "train", "sac", "eval", "resources")
# grid axis -> its type; this order is the order of the CSV columns and of the trial key's parts
GRID_AXES = {
    "partition": str,
    "seed": int,
    "reward_goal": float,
    "reward_stay": float,
    "reward_other": float,
    "M": int,
}
# the grid axes that are train.TrainConfig fields, under the same names (partition and seed are
# train.train arguments)
GRID_TRAIN_FIELDS = ("reward_goal", "reward_stay", "reward_other", "M")
# the axes' column headers in the rich table, and their tags in trial keys (C_s0_o-0.1_...)
AXIS_HEADER = {"partition": "part", "seed": "seed", "reward_goal": "goal", "reward_stay": "stay",
               "reward_other": "other", "M": "M"}
AXIS_TAG = {"partition": "", "seed": "s", "reward_goal": "g", "reward_stay": "st", "reward_other": "o", "M": "m"}
TRAIN_OWN_KEYS = ("steps", "levels", "workers", "max_time")
# train.TrainConfig fields that must be >= 1 (0 would hang or divide by zero); the others >= 0
TRAIN_AT_LEAST_ONE = ("n_envs", "eval_episodes", "archive_cap", "buffer_capacity", "checkpoint_every", "rolling")
EVAL_KEYS = ("set", "seeds", "cap", "goals", "executor", "workers")
EVAL_EXECUTORS = ("skills", "random")
RESOURCE_KEYS = ("cpu",)
MAX_WORKERS = 64  # simulator processes inside one trial
NAME_RE = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]*$")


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
                "train": self.train, "sac": self.sac, "eval": self.eval, "cpu": self.cpu}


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

    def trials(self) -> list[Trial]:
        axes = list(self.grid)
        out = []
        for values in itertools.product(*(self.grid[a] for a in axes)):
            params = dict(zip(axes, values))
            settings = {"params": params, "train": self.train, "sac": self.sac, "eval": self.eval}
            digest = hashlib.sha1(json.dumps(settings, sort_keys=True).encode()).hexdigest()[:6]
            label = "_".join(f"{AXIS_TAG[a]}{_tag(v)}" for a, v in params.items())
            out.append(Trial(f"{label}_{digest}", params, self.train, self.sac, self.eval,
                             self.resources["cpu"]))
        return out

    def to_dict(self) -> dict:
        return {"name": self.name, "description": self.description, "source": self.source, "grid": self.grid,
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


def _check_grid(raw) -> dict:
    import mdp

    grid = _mapping("grid", raw)
    if not grid:
        raise SweepError("grid: empty (give at least partition and seed)")
    _unknown("grid", grid, GRID_AXES)
    for axis in ("partition", "seed"):
        if axis not in grid:
            raise SweepError(f"grid.{axis}: missing (every trial needs one)")
    out = {}
    for axis, kind in GRID_AXES.items():
        if axis not in grid:
            continue
        values = _list_or_scalar(f"grid.{axis}", grid[axis])
        lo = {"seed": 0, "M": 1}.get(axis)
        choices = mdp.PARTITIONS if axis == "partition" else None
        values = [_check(f"grid.{axis}[{i}]", v, kind, lo=lo, choices=choices) for i, v in enumerate(values)]
        if len(set(values)) != len(values):
            raise SweepError(f"grid.{axis}: repeated values {values}")
        out[axis] = values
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
    out = {"set": _check("eval.set", ev["set"], str, choices=evaluate.set_names())}
    seeds = _list_or_scalar("eval.seeds", ev.get("seeds", [0]))
    out["seeds"] = [_check(f"eval.seeds[{i}]", v, int, lo=0) for i, v in enumerate(seeds)]
    if len(set(out["seeds"])) != len(out["seeds"]):
        raise SweepError(f"eval.seeds: repeated values {out['seeds']}")
    goals, default_cap = evaluate.set_goals(out["set"])
    out["cap_s"] = _duration("eval.cap", ev["cap"]) if "cap" in ev else default_cap
    if "goals" in ev:
        out["goals"] = _check("eval.goals", ev["goals"], int, lo=1)
        if out["goals"] > len(goals):
            raise SweepError(f"eval.goals: {out['goals']} but set {out['set']} has {len(goals)} goals")
    out["executor"] = _check("eval.executor", ev.get("executor", "skills"), str, choices=EVAL_EXECUTORS)
    out["workers"] = _check("eval.workers", ev.get("workers", max(1, int(cpu))), int, lo=1, hi=MAX_WORKERS)
    return out


def parse_sweep(raw, default_name: str = "sweep", source: str = "") -> Sweep:
    """Validate a loaded YAML document; SweepError (one line, naming the key) on any problem."""
    doc = _mapping("sweep file", raw) if raw is not None else None
    if not doc:
        raise SweepError("sweep file: empty (it needs at least grid and train)")
    _unknown("", doc, TOP_KEYS)
    name = _check("name", doc.get("name", default_name), str)
    if not NAME_RE.match(name):
        raise SweepError(f"name: {name!r} must be letters, digits, '_', '.', '-' (a folder name)")
    description = _check("description", doc.get("description", ""), str)
    res = _mapping("resources", doc.get("resources", {}))
    _unknown("resources", res, RESOURCE_KEYS)
    cpu = _check("resources.cpu", res.get("cpu", 1), float, lo=0.0)
    if cpu <= 0:
        raise SweepError(f"resources.cpu: {cpu!r} must be > 0")
    if "grid" not in doc:
        raise SweepError("grid: missing (the axes of the sweep)")
    if "train" not in doc:
        raise SweepError("train: missing (at least train.steps)")
    grid = _check_grid(doc["grid"])
    train = _check_train(doc["train"], cpu)
    sac_over = _check_sac(doc.get("sac", {}))
    ev = _check_eval(doc["eval"], cpu) if doc.get("eval") is not None else None
    return Sweep(name, grid, train, sac_over, ev, {"cpu": cpu}, description, source)


def load_sweep(path) -> Sweep:
    """Read and validate a sweep file. A bare name (`smoke`, `smoke.yaml`) that is not a file is
    looked up among the shipped sweeps/*.yaml."""
    import yaml

    p = Path(path)
    if not p.is_file():
        shipped = Path(__file__).parent / (p.name if p.suffix in (".yaml", ".yml") else f"{p.name}.yaml")
        if p.parent == Path(".") and shipped.is_file():
            p = shipped
        else:
            raise SweepError(f"{path}: no such sweep file")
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
# one trial: knot train (each level) then knot eval
# ---------------------------------------------------------------------------------------------


def run_trial(config: dict, trial_dir: Path, report: Callable[[dict], None]) -> dict:
    """Train the trial's skills level by level, then evaluate them; returns the final metrics.

    `report(metrics)` is called after each level, after each evaluation run and at the end (Tune's
    progress; `phase` says which)."""
    import sac
    import train

    trial_dir = Path(trial_dir)
    params, tr = config["params"], config["train"]
    cfg = train.TrainConfig(**tr["config"], **{k: params[k] for k in GRID_TRAIN_FIELDS if k in params})
    sac_cfg = sac.SACConfig(**_sac_kwargs(config["sac"])).validate()
    train_dir = trial_dir / "train"
    metrics: dict = {"train_steps": 0, "train_seconds": 0.0}
    t0 = time.time()
    for level, steps in zip(tr["levels"], tr["steps"]):
        resume = (train.level_dir(train_dir, level) / "checkpoint.pt").exists()
        r = train.train(params["partition"], level, steps, tr["workers"], params["seed"], out=train_dir,
                         resume=resume, cfg=cfg, sac_cfg=sac_cfg, progress=False,
                         max_seconds=tr.get("max_seconds"))
        if r.get("interrupted"):
            raise RuntimeError(f"training of level {level} was interrupted (checkpoint saved)")
        metrics.update(level=level, train_steps=metrics["train_steps"] + r["steps"],
                       train_seconds=metrics["train_seconds"] + r["seconds"],
                       train_success_rate=r["success_rate"], curves_per_s=r["curves_per_s"],
                       archive_states=r["archive"].get("states", 0))
        report(dict(metrics, phase="train", seconds=time.time() - t0))
    ev = config.get("eval")
    if ev is not None:
        import evaluate
        import planner

        goals, _ = evaluate.set_goals(ev["set"])
        goals = goals[: ev["goals"]] if ev.get("goals") else goals
        policies = str(train_dir) if ev["executor"] == "skills" else None
        executor = planner.make_executor(ev["executor"], policies)
        te = time.time()
        runs_done = []

        def eval_log(msg: str) -> None:  # one call per finished (goal, seed) run
            runs_done.append(msg)
            report(dict(metrics, phase="eval", eval_runs_done=len(runs_done), eval_runs=len(goals) * len(ev["seeds"]),
                        eval_last=msg, seconds=time.time() - t0))

        summary = evaluate.run_eval(ev["set"], executor, trial_dir / "eval", seeds=ev["seeds"], cap_s=ev["cap_s"],
                                    workers=ev["workers"], goals=goals, policies=policies, log=eval_log)
        metrics.update(eval_success_rate=summary["success_rate"], eval_solved=summary["solved"],
                       eval_runs=summary["total"], eval_crashes=summary["crashes"],
                       eval_median_seconds=summary["median_seconds_solved"], eval_seconds=time.time() - te)
    metrics["seconds"] = time.time() - t0
    report(dict(metrics, phase="done"))
    return metrics


def _write_json(path: Path, obj) -> None:
    util.write_json(path, obj)


def _error_line(e: BaseException) -> str:
    text = str(e).strip().splitlines()
    return f"{type(e).__name__}: {text[0]}" if text else type(e).__name__


def execute_trial(config: dict, report: Callable[[dict], None]) -> dict:
    """`run_trial` with its bookkeeping: trial.json, output into trial.log, and result.json on
    success or error.json (then re-raised) on failure. Tune's trainable calls this."""
    trial_dir = Path(config["dir"])
    trial_dir.mkdir(parents=True, exist_ok=True)
    for stale in ("result.json", "error.json"):
        (trial_dir / stale).unlink(missing_ok=True)
    _write_json(trial_dir / "trial.json", config)
    # Every path of a trial is absolute; running in its own folder keeps stray files (MuJoCo's
    # MUJOCO_LOG.TXT) there. Each trial is a fresh worker process (Tune's reuse_actors=False).
    os.chdir(trial_dir)
    try:
        import torch

        torch.set_num_threads(max(1, int(config["cpu"])))
    except ImportError:
        pass
    t0 = time.time()
    with open(trial_dir / "trial.log", "a", buffering=1) as log, \
            contextlib.redirect_stdout(log), contextlib.redirect_stderr(log):
        print(f"--- {time.strftime('%Y-%m-%d %H:%M:%S')} trial {config['key']} (pid {os.getpid()})")
        try:
            metrics = run_trial(config, trial_dir, report)
        except BaseException as e:
            tb = traceback.format_exc()
            print(tb)
            # Tune stops a trial (Ctrl-C on the sweep) by raising SystemExit in it
            stopped = isinstance(e, (SystemExit, KeyboardInterrupt))
            _write_json(trial_dir / "error.json", {
                "key": config["key"], "status": "interrupted" if stopped else "error",
                "error": "interrupted: rerun the sweep to resume it" if stopped else _error_line(e),
                "traceback": tb, "seconds": time.time() - t0})
            raise
    result = {"key": config["key"], "status": "ok", "params": config["params"], "metrics": metrics,
              "seconds": time.time() - t0}
    _write_json(trial_dir / "result.json", result)
    return result


def tune_trainable(config: dict) -> None:
    """The Ray Tune function trainable: one trial, reporting its metrics to Tune."""
    from ray import tune

    def report(metrics: dict) -> None:
        tune.report({k: v for k, v in metrics.items() if isinstance(v, (int, float, str))})

    execute_trial(config["trial"], report)


# ---------------------------------------------------------------------------------------------
# the sweep
# ---------------------------------------------------------------------------------------------

METRIC_COLUMNS = ("train_steps", "train_success_rate", "eval_success_rate", "eval_solved", "eval_runs",
                  "archive_states", "curves_per_s", "seconds")


def _dirname(trial) -> str:
    return trial.config["trial"]["key"]


def _progress_callback(log: Callable[[str], None]):
    from ray import tune

    class Progress(tune.Callback):
        """One line per trial event (start, report, end) through `log`."""

        def __init__(self, log):
            self.log = log

        def __getstate__(self):  # Tune pickles its callbacks (tuner.pkl): drop the console
            return {"log": lambda msg: None}

        def on_trial_start(self, iteration, trials, trial, **info):
            self.log(f"{_dirname(trial)}: started")

        def on_trial_result(self, iteration, trials, trial, result, **info):
            if result.get("phase") == "train":
                self.log(f"{_dirname(trial)}: level {result.get('level')} trained, {result.get('train_steps')} steps, "
                    f"skill success {result.get('train_success_rate', 0):.2f}, {result.get('seconds', 0):.0f}s")

        def on_trial_complete(self, iteration, trials, trial, **info):
            r = trial.last_result or {}
            ev = r.get("eval_success_rate")
            self.log(f"{_dirname(trial)}: done in {r.get('seconds', 0):.0f}s"
                + (f", eval success {ev:.2f}" if ev is not None else ""))

        def on_trial_error(self, iteration, trials, trial, **info):
            err = Path(trial.config["trial"]["dir"]) / "error.json"
            msg = json.loads(err.read_text())["error"] if err.is_file() else "the trial's worker died"
            self.log(f"{_dirname(trial)}: FAILED: {msg}")

    return Progress(log)


def _run_tune(todo: list[Trial], root: Path, address: str | None, log: Callable[[str], None]) -> None:
    from sweeps.cluster import connect, short_temp_dir

    temp_dir = None if address else short_temp_dir()
    owns = False
    try:
        owns = connect(address, temp_dir=temp_dir)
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
                                      callbacks=[JsonLoggerCallback(), CSVLoggerCallback(), _progress_callback(log)],
                                      failure_config=tune.FailureConfig(max_failures=0, fail_fast=False)),
        )
        grid = tuner.fit()
        for res in grid:  # a worker that died (killed, out of memory) wrote nothing itself
            if res.error is None:
                continue
            d = Path(res.config["trial"]["dir"])
            if not (d / "error.json").is_file() and not (d / "result.json").is_file():
                _write_json(d / "error.json", {"key": res.config["trial"]["key"], "status": "error",
                                               "error": _error_line(res.error), "traceback": str(res.error)})
    finally:
        if owns:
            import ray

            ray.shutdown()
        if temp_dir is not None:
            shutil.rmtree(temp_dir, ignore_errors=True)


def _row(trial: Trial, root: Path, resumed: bool) -> dict:
    d = root / "trials" / trial.key
    row = {"trial": trial.key, **trial.params}
    if (d / "result.json").is_file():
        res = json.loads((d / "result.json").read_text())
        row.update(status="ok", error="")
        row.update({k: res["metrics"].get(k) for k in METRIC_COLUMNS})
    else:
        err = json.loads((d / "error.json").read_text()) if (d / "error.json").is_file() else {}
        row.update(status=err.get("status", "interrupted"),
                   error=err.get("error", "interrupted: rerun the sweep to resume it"))
        row.update({k: None for k in METRIC_COLUMNS})
    row.update(resumed=resumed, dir=str(d))
    return row


def _sort_key(row: dict):
    def neg(x):
        return -x if isinstance(x, (int, float)) else math.inf

    return (row["status"] != "ok", neg(row.get("eval_success_rate")), neg(row.get("train_success_rate")), row["trial"])


def run_sweep(sweep: Sweep, out="runs/sweeps", address: str | None = None,
              log: Callable[[str], None] = print) -> dict:
    """Run every trial of `sweep` not already done under OUT/NAME; returns
    {'out', 'csv', 'trials': [row, ...] sorted by eval success rate, 'ran', 'resumed', 'failed',
    'interrupted', 'seconds'}. A row's status is ok, error or interrupted."""
    root = Path(out).resolve() / sweep.name
    root.mkdir(parents=True, exist_ok=True)
    _write_json(root / "sweep.json", sweep.to_dict())
    trials = sweep.trials()
    done = {t.key for t in trials if (root / "trials" / t.key / "result.json").is_file()}
    todo = [t for t in trials if t.key not in done]
    if done:
        log(f"{len(done)} of {len(trials)} trials already done in {root}: reusing their results")
    t0 = time.time()
    if todo:
        log(f"running {len(todo)} trials on Ray Tune ({'cluster ' + address if address else 'this machine'}), "
            f"{todo[0].cpu:g} CPU each")
        _run_tune(todo, root, address, log)
    rows = sorted((_row(t, root, t.key in done) for t in trials), key=_sort_key)
    columns = list(rows[0])
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=columns)
    w.writeheader()
    w.writerows(rows)
    util.write_text(root / "results.csv", buf.getvalue())
    _write_json(root / "results.json", rows)
    return {"out": str(root), "csv": str(root / "results.csv"), "trials": rows, "ran": len(todo),
            "resumed": len(done), "failed": sum(r["status"] == "error" for r in rows),
            "interrupted": sum(r["status"] == "interrupted" for r in rows), "seconds": time.time() - t0}


def results_table(result: dict):
    """The rich table of a `run_sweep` result (already sorted), with the failed trials' errors below."""
    from rich.console import Group
    from rich.table import Table
    from rich.text import Text

    rows = result["trials"]
    # the axes that vary get columns; the fixed ones are named in the caption
    axes = [a for a in GRID_AXES if a in rows[0] and len({r[a] for r in rows}) > 1]
    fixed = ", ".join(f"{a}={_tag(rows[0][a])}" for a in GRID_AXES if a in rows[0] and a not in axes)
    tab = Table(title=f"sweep {Path(result['out']).name}: {len(rows)} trials, sorted by eval success",
                caption=(f"{fixed}; " if fixed else "") + "id: the end of the trial folder's name; skill: "
                "training's own success rate (last level); eval: knot eval's; reused: done by an earlier run")
    for c in ["id"] + [AXIS_HEADER[a] for a in axes] + ["steps", "skill", "eval", "time", "status"]:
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
                    f(r["train_success_rate"], ".2f"), ev,
                    f(r["seconds"], ".0f") + ("s" if r["seconds"] is not None else ""), status)
    return Group(tab, *errors)
