"""One trial of a sweep, inside its Ray Tune worker: train the skills, evaluate them, report.

`tune_trainable(config)` is the Tune function trainable that `sweeps.runner` hands to Tune;
`config["trial"]` is `sweeps.runner.Trial.config()`: the trial's key, folder and every setting it
runs with (`train_config`: the train.TrainConfig fields, `sac`: sac.SACConfig overrides). The
trial writes, in its folder, trial.json, trial.log, train/, eval/ and result.json or error.json
(sweeps/runner.py's docstring has the layout), and reports to Tune as it goes, from the first
skill evaluation of training to the end.
"""
from __future__ import annotations

import contextlib
import dataclasses
import json
import math
import os
import threading
import time
import traceback
from pathlib import Path
from typing import Callable

import util

# ---------------------------------------------------------------------------------------------
# one trial: knot train (each level) then knot eval
# ---------------------------------------------------------------------------------------------


def train_plan(partition: str, tr: dict) -> list:
    """[(level, steps, max_seconds)] a trial trains in order: the levels, or for a partition of
    train.single_run one run on the last level for the sum of the steps (and of the time caps), so
    that every partition gets the same curves."""
    cap = tr.get("max_seconds")
    if partition in tr.get("single_run", ()):
        n = len(tr["levels"])
        return [(tr["levels"][-1], sum(tr["steps"]), None if cap is None else cap * n)]
    return [(level, steps, cap) for level, steps in zip(tr["levels"], tr["steps"])]


def _level0_start(train_dir: Path, cfg, workers: int, seed: int) -> str:
    """The start of a single run above level 0: what level 0 would start from (the straight rope
    and its random-curve variants, `train.level0_archive`), built once into train/start_archive.npz."""
    import rope_sim
    import train

    path = train_dir / "start_archive.npz"
    if not path.is_file():
        with rope_sim.Pool(workers) as pool:
            train.level0_archive(pool, cfg.level0_variants, seed=seed, cap=cfg.archive_cap).save(path)
    return str(path)


class _EvalTail:
    """While a level trains, a thread reads the new lines of its metrics.jsonl and passes each
    `eval` line (one per skill evaluation of training) to `emit`, so Tune records the learning curve
    as it grows, and a `train` line (curves, rolling success, rate) at most every PROGRESS_S to
    `progress`, so a person watching the sweep sees each trial move. A resumed run rewrites the
    file: it is then read from the start again, and the steps already passed on are skipped."""

    POLL_S = 1.0
    PROGRESS_S = 30.0

    def __init__(self, path: Path, emit: Callable[[dict], None], progress: Callable[[dict], None] | None = None):
        self.path, self.emit, self.progress = Path(path), emit, progress
        self.offset, self.inode, self.last, self.shown = 0, None, -1, 0.0
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self._run, name="eval-tail", daemon=True)

    def __enter__(self):
        self.thread.start()
        return self

    def __exit__(self, kind, *_):
        self.stop.set()
        self.thread.join(timeout=10)
        if kind is None:
            self.poll()  # the level's last evaluation

    def _run(self) -> None:
        while not self.stop.wait(self.POLL_S):
            self.poll()

    def poll(self) -> None:
        try:
            with open(self.path, "rb") as f:
                st = os.fstat(f.fileno())
                if st.st_ino != self.inode or st.st_size < self.offset:
                    self.inode, self.offset = st.st_ino, 0
                f.seek(self.offset)
                chunk = f.read()
        except OSError:
            return
        end = chunk.rfind(b"\n") + 1  # complete lines only
        self.offset += end
        for line in chunk[:end].splitlines():
            try:
                rec = json.loads(line)
            except ValueError:
                continue
            if isinstance(rec, dict) and rec.get("kind") == "eval" and int(rec.get("step", -1)) > self.last:
                self.last = int(rec["step"])
                self.emit(rec)
            elif (isinstance(rec, dict) and rec.get("kind") == "train" and self.progress is not None
                  and time.monotonic() - self.shown >= self.PROGRESS_S):
                self.shown = time.monotonic()
                self.progress(rec)


TRIAL_CHECKPOINT_S = 120.0


def run_trial(config: dict, trial_dir: Path, report: Callable[[dict], None]) -> dict:
    """Train the trial's skills (`train_plan`), evaluate them on their levels' fixed goals
    (`knot skill-eval`) and with the planner (`knot eval`, each set); returns the final metrics.

    `report(metrics)` is called at each skill evaluation of training (phase train_eval), after each
    level (train), after the skill evaluation (skill_eval), after each eval run (eval) and at the
    end (done): Tune's progress."""
    import sac
    import train

    trial_dir = Path(trial_dir)
    params, tr = config["params"], config["train"]
    cfg = train.TrainConfig(**config["train_config"])
    # a checkpoint at least every TRIAL_CHECKPOINT_S: a stopped sweep loses at most that of a trial
    cfg = dataclasses.replace(cfg, checkpoint_seconds=min(cfg.checkpoint_seconds, TRIAL_CHECKPOINT_S))
    sac_cfg = sac.SACConfig(**{k: tuple(v) if isinstance(v, list) else v for k, v in config["sac"].items()}).validate()
    train_dir = trial_dir / "train"
    metrics: dict = {"train_steps": 0, "train_seconds": 0.0, "levels_trained": []}
    t0 = time.time()
    plan = train_plan(params["partition"], tr)
    for i, (level, steps, cap) in enumerate(plan):
        start = _level0_start(train_dir, cfg, tr["workers"], params["seed"]) if i == 0 and level > 0 else None
        resume = (train.level_dir(train_dir, level) / "checkpoint.pt").exists()

        def curve_point(rec, level=level, base=metrics["train_steps"]):
            report(dict(metrics, phase="train_eval", level=level, step=rec["step"], train_steps=base + rec["step"],
                        skill_success=rec.get("success_rate"), seconds=time.time() - t0))

        def moving(rec, level=level, steps=steps):
            roll = [v for v in (rec.get("rolling_success") or {}).values() if isinstance(v, (int, float))]
            report(dict(metrics, phase="train_progress", level=level, step=rec.get("step"), level_steps=steps,
                        rolling_success=sum(roll) / len(roll) if roll else None,
                        curves_per_s=rec.get("curves_per_s"), seconds=time.time() - t0))

        with _EvalTail(train.level_dir(train_dir, level) / "metrics.jsonl", curve_point, moving):
            r = train.train(params["partition"], level, steps, tr["workers"], params["seed"], out=train_dir,
                            resume=resume, archive=start, cfg=cfg, sac_cfg=sac_cfg, progress=False, max_seconds=cap)
        if r.get("interrupted"):
            raise RuntimeError(f"training of level {level} was interrupted (checkpoint saved)")
        metrics["levels_trained"].append({"level": level, "steps": r["steps"], "success_rate": r["success_rate"],
                                          "seconds": r["seconds"]})
        metrics.update(level=level, train_steps=metrics["train_steps"] + r["steps"],
                       train_seconds=metrics["train_seconds"] + r["seconds"],
                       train_success_rate=r["success_rate"], curves_per_s=r["curves_per_s"],
                       archive_states=r["archive"].get("states", 0))
        report(dict(metrics, phase="train", seconds=time.time() - t0))
    ev = config.get("eval")
    if ev is not None:
        if ev.get("skill_episodes"):
            metrics.update(_skill_eval(train_dir, [level for level, _, _ in plan], ev))
            report(dict(metrics, phase="skill_eval", seconds=time.time() - t0))
        metrics.update(_planner_eval(ev, trial_dir, train_dir, lambda m: report(dict(metrics, **m, seconds=time.time() - t0))))
    metrics["seconds"] = time.time() - t0
    report(dict(metrics, phase="done"))
    return metrics


def _skill_eval(train_dir: Path, levels: list, ev: dict) -> dict:
    """`knot skill-eval` of each trained level (its fixed goals, the best agents), pooled."""
    import skill_eval

    by_level, successes, episodes = {}, 0, 0
    for level in levels:
        r = skill_eval.skill_eval(str(train_dir), level, episodes=ev["skill_episodes"], workers=ev["workers"])
        by_level[str(level)] = r["success_rate"]
        successes += r["successes"]
        episodes += r["episodes"]
    return {"skill_eval_success_rate": successes / max(1, episodes), "skill_eval_episodes": episodes,
            "skill_eval_by_level": by_level}


def _planner_eval(ev: dict, trial_dir: Path, train_dir: Path, report: Callable[[dict], None]) -> dict:
    """`knot eval` on each set (one folder, trial/eval/); per set and pooled."""
    import evaluate
    import planner

    policies = str(train_dir) if ev["executor"] == "skills" else None
    executor = planner.make_executor(ev["executor"], policies)
    te = time.time()
    todo = [(s, evaluate.set_goals(s)[0][: ev.get("goals")]) for s in ev["sets"]]
    total = sum(len(goals) for _, goals in todo) * len(ev["seeds"])
    runs_done, by_set = [], {}
    for set_name, goals in todo:
        def eval_log(msg: str, set_name=set_name) -> None:  # one call per finished (goal, seed) run
            runs_done.append(msg)
            report(dict(phase="eval", eval_set=set_name, eval_runs_done=len(runs_done), eval_runs=total, eval_last=msg))

        summary = evaluate.run_eval(set_name, executor, trial_dir / "eval", seeds=ev["seeds"], cap_s=ev["cap_s"][set_name],
                                    workers=ev["workers"], goals=goals, policies=policies, log=eval_log,
                                    max_curves=ev.get("max_curves"))
        by_set[set_name] = {k: summary[k] for k in ("success_rate", "solved", "total", "crashes", "cap_s",
                                                    "median_seconds_solved", "median_curves_solved")}
        by_set[set_name]["max_curves"] = ev.get("max_curves")
    solved = sum(r["solved"] for r in by_set.values())
    return {"eval_success_rate": solved / max(1, total), "eval_solved": solved, "eval_runs": total,
            "eval_crashes": sum(r["crashes"] for r in by_set.values()), "eval_by_set": by_set,
            "eval_seconds": time.time() - te}


def error_line(e: BaseException) -> str:
    text = str(e).strip().splitlines()
    return f"{type(e).__name__}: {text[0]}" if text else type(e).__name__


def execute_trial(config: dict, report: Callable[[dict], None]) -> dict:
    """`run_trial` with its bookkeeping: trial.json, output into trial.log, and result.json on
    success or error.json (then re-raised) on failure. Tune's trainable calls this."""
    trial_dir = Path(config["dir"])
    trial_dir.mkdir(parents=True, exist_ok=True)
    for stale in ("result.json", "error.json"):
        (trial_dir / stale).unlink(missing_ok=True)
    util.write_json(trial_dir / "trial.json", config)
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
            util.write_json(trial_dir / "error.json", {
                "key": config["key"], "status": "interrupted" if stopped else "error",
                "error": "interrupted: rerun the sweep to resume it" if stopped else error_line(e),
                "traceback": tb, "seconds": time.time() - t0})
            raise
    result = {"key": config["key"], "status": "ok", "params": config["params"], "metrics": metrics,
              "seconds": time.time() - t0, "finished": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())}
    util.write_json(trial_dir / "result.json", result)
    return result


# What every report to Tune holds (NaN or "" until known): Tune's CSV logger takes its columns
# from a trial's first report, so they are all there from the first one.
REPORT_NUMBERS = ("level", "step", "level_steps", "rolling_success", "train_steps", "skill_success", "train_seconds", "train_success_rate",
                  "curves_per_s", "archive_states", "skill_eval_success_rate", "eval_runs_done", "eval_runs",
                  "eval_success_rate", "eval_solved", "seconds")
REPORT_TEXTS = ("phase", "eval_set", "eval_last")


def tune_trainable(config: dict) -> None:
    """The Ray Tune function trainable: one trial, reporting its metrics to Tune (from two threads:
    the trial's and `_EvalTail`'s, one at a time)."""
    from ray import tune

    sets = (config["trial"].get("eval") or {}).get("sets", [])
    template = {**dict.fromkeys(REPORT_NUMBERS, math.nan), **dict.fromkeys(REPORT_TEXTS, ""),
                **{f"eval_success_rate_{s}": math.nan for s in sets}}
    lock = threading.Lock()

    def report(metrics: dict) -> None:
        out = dict(template)
        out.update({k: v for k, v in metrics.items() if isinstance(v, (int, float, str)) and v is not None})
        out.update({f"eval_success_rate_{s}": r["success_rate"] for s, r in (metrics.get("eval_by_set") or {}).items()})
        with lock:
            tune.report(out)

    execute_trial(config["trial"], report)
