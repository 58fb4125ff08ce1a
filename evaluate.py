"""The evaluation protocol: goal sets × seeds, a wall-time cap per run, success rate =
solved / (goals × seeds), crashes and runs past the cap count as failures.

Output folder layout (`run_eval(..., out=DIR)`):
  DIR/runs/<set>/<column>/manifest.json      the set's goals, seeds and cap for this column
  DIR/runs/<set>/<column>/g<i>_s<seed>.json   one run: status solved|failed|crash, seconds, curves, ...
  DIR/runs/<set>/<column>/g<i>_s<seed>.traj.json   its trajectory (to the goal, or to the closest state)
  DIR/table.md, DIR/table.json               the success table: rows are sets, columns executors/partitions
  DIR/anytime_<set>.png                      cumulative success vs wall time, one curve per column
A column is what was evaluated: `random`, `inverse`, or `skills-<partition>`.

Resume: a rerun skips every run whose record already settles it under the requested cap and the
same --policies (solved within the cap, or failed under a cap at least as long). Crashed runs are
run again (a crash is a failure in the tables until then).
"""
from __future__ import annotations

import itertools
import os
import time
import traceback
from pathlib import Path

import numpy as np

import knots
import pictures
import topology
import util
from planner import REPO, Executor, Plans, progress_info, tie

DEFAULT_SEEDS = (0, 7, 42, 101, 324)
NAMED_SETS = ("overhand", "overhand-left", "overhand-right", "figure8")


def testsets_path() -> Path:
    """testsets.json: $KNOT_TESTSETS, else the copy shipped in policies/."""
    env = os.environ.get("KNOT_TESTSETS")
    if env:
        if not Path(env).is_file():
            raise util.BadInput(f"KNOT_TESTSETS={env}: no such file")
        return Path(env)
    p = REPO / "policies" / "testsets.json"
    if p.is_file():
        return p
    raise ValueError("testsets.json not found: set KNOT_TESTSETS or reinstall the package")


def _check_testsets(ts) -> None:
    """The shape of a testsets.json: sets of P-data strings, positive caps (ValueError naming the key)."""
    if not isinstance(ts, dict) or not isinstance(ts.get("sets"), dict):
        raise ValueError("not a test-set file (expected an object with a 'sets' mapping)")
    for name, goals in ts["sets"].items():
        if not isinstance(goals, list) or not goals:
            raise ValueError(f"sets.{name}: expected a non-empty list of P-data strings")
        for i, g in enumerate(goals):
            try:
                topology.parse_pdata(g)
            except ValueError as e:
                raise ValueError(f"sets.{name}[{i}]: {util.one_line(e)}") from None
    caps = ts.get("time_cap_minutes", {})
    if not isinstance(caps, dict):
        raise ValueError("time_cap_minutes: expected a mapping of set names to minutes")
    for name, m in caps.items():
        if isinstance(m, bool) or not isinstance(m, (int, float)) or not 0 < m < float("inf"):
            raise ValueError(f"time_cap_minutes.{name}: {m!r} is not a positive number of minutes")


def load_testsets() -> dict:
    """testsets.json, checked (BadInput naming the file when it is damaged)."""
    path = testsets_path()
    ts = util.read_json(path, "test-set file", max_bytes=16 * 2**20)
    try:
        _check_testsets(ts)
    except ValueError as e:
        raise util.BadInput(f"{path}: {e}") from None
    return ts


def set_names() -> list[str]:
    ts = load_testsets()
    return sorted(set(ts["sets"]) | set(ts.get("time_cap_minutes", {}))) + ["knots"] + list(NAMED_SETS)


def set_goals(name: str) -> tuple[list[tuple[str, list]], float]:
    """A set name -> ([(label, goal diagrams)], default cap in seconds). Published sets have one
    diagram per goal; a named knot is one goal with all its diagrams; `knots` = overhand + figure8."""
    ts = load_testsets()
    caps = ts.get("time_cap_minutes", {})
    base = name[:-3] if name.endswith("-1h") and name[:-3] in ts["sets"] else name
    if base in ts["sets"]:
        goals = [(f"{base}#{i + 1}", [topology.parse_pdata(s)]) for i, s in enumerate(ts["sets"][base])]
        return goals, 60.0 * caps.get(name, 30)
    named = knots.named_targets()
    if name == "knots":
        return [(k, list(named[k])) for k in ("overhand", "figure8")], 1800.0
    if name in NAMED_SETS:
        return [(name, list(named[name]))], 1800.0
    raise ValueError(f"unknown set {name!r}: use one of {', '.join(set_names())}")


def _record_path(out: Path, set_name: str, column: str, i: int, seed: int, max_curves: int | None = None) -> Path:
    """A run's record; runs under a curve budget keep their own records beside the wall-cap ones."""
    budget = "" if max_curves is None else f"_c{int(max_curves)}"
    return out / "runs" / set_name / column / f"g{i:02d}_s{seed}{budget}.json"


def _settled(rec: dict, cap_s: float, policies: str | None = None, max_curves: int | None = None) -> bool:
    """Whether an existing record settles the run under `cap_s` (and `max_curves`) with these
    policies, so that resume skips it."""
    if rec.get("policies") != policies or rec.get("max_curves") != max_curves:
        return False
    if rec.get("status") == "solved":
        return rec["seconds"] <= cap_s
    if rec.get("status") == "failed":
        return rec.get("cap_s", 0.0) >= cap_s
    return False


def run_eval(set_name: str, executor: Executor, out, seeds=DEFAULT_SEEDS, cap_s: float | None = None,
             workers: int | None = None, goals=None, pool=None, log=None, policies: str | None = None,
             progress=None, max_curves: int | None = None) -> dict:
    """Evaluate `executor` on a set (or on explicit `goals` = [(label, [PData])] under that name).
    Writes the per-run records, the success table and the anytime plot; returns the summary.
    `progress(state)` is called as runs settle and while one runs: state has 'done', 'total',
    'solved', 'label', 'seed' and, during a run, 'run' (`planner.progress_info` of its search)."""
    from rope_sim import Pool

    out = Path(out)
    if goals is None:
        goals, default_cap = set_goals(set_name)
        cap_s = default_cap if cap_s is None else cap_s
    if cap_s is None:
        raise ValueError("cap_s is needed with explicit goals")
    for _, g in goals:
        Plans.check_goals(g)
    seeds = [int(s) for s in seeds]
    column = executor.describe()
    folder = out / "runs" / set_name / column
    util.write_json(folder / "manifest.json", {"set": set_name, "column": column, "cap_s": cap_s, "seeds": seeds,
                                          "goals": [[lab, [str(p) for p in g]] for lab, g in goals]})
    own_pool = pool is None
    runs = []

    def report(label, seed, search=None):
        if progress is not None:
            progress({"done": len(runs), "total": len(goals) * len(seeds), "label": label, "seed": seed,
                      "solved": sum(bool(r.get("success")) for r in runs), "run": search and progress_info(search)})

    try:
        for i, (label, diagrams) in enumerate(goals):
            for seed in seeds:
                report(label, seed)
                path = _record_path(out, set_name, column, i, seed, max_curves)
                rec = _read_record(path) or {}  # {} when there is none, or it is damaged
                if _settled(rec, cap_s, policies, max_curves):
                    rec = dict(rec, skipped=True)
                    runs.append(rec)
                    if log:
                        log(f"{label} seed {seed}: {rec['status']} (recorded, skipped)")
                    continue
                if pool is None:
                    pool = Pool(workers)
                rec = {"set": set_name, "column": column, "goal": i, "label": label, "seed": seed, "cap_s": cap_s,
                       "max_curves": max_curves, "workers": pool.workers, "policies": policies,
                       "goals": [str(p) for p in diagrams]}
                t0 = time.monotonic()
                try:
                    r = tie(diagrams, executor, budget_s=cap_s, seed=seed, pool=pool, label=label, max_curves=max_curves,
                            progress=lambda search, label=label, seed=seed: report(label, seed, search))
                    traj_path = path.with_suffix(".traj.json")
                    util.write_json(traj_path, r.trajectory)
                    rec.update(status="solved" if r.success else "failed", seconds=r.seconds, curves=r.curves,
                               final_pdata=str(r.final_pdata), solution_curves=len(r.trajectory["steps"]),
                               trajectory=str(traj_path), reached=r.stats["reached"])
                except Exception as e:  # a crash is a failure, reported with its traceback
                    rec.update(status="crash", seconds=time.monotonic() - t0, error=f"{e.__class__.__name__}: {e}",
                               traceback=traceback.format_exc())
                    if own_pool and pool is not None:  # the pool may be broken: start a fresh one
                        pool.close()
                        pool = None
                rec["success"] = rec["status"] == "solved" and rec["seconds"] <= cap_s
                util.write_json(path, rec)
                runs.append(rec)
                if log:
                    log(f"{label} seed {seed}: {rec['status']} in {rec['seconds']:.1f}s"
                        + (f", {rec.get('curves')} curves" if "curves" in rec else f" ({rec.get('error')})"))
    finally:
        if own_pool and pool is not None:
            pool.close()
    solved = [r for r in runs if r.get("success")]
    summary = {"set": set_name, "column": column, "cap_s": cap_s, "seeds": seeds, "goals": len(goals),
               "success_rate": len(solved) / max(1, len(goals) * len(seeds)), "solved": len(solved),
               "total": len(goals) * len(seeds), "crashes": sum(r["status"] == "crash" for r in runs),
               "median_seconds_solved": float(np.median([r["seconds"] for r in solved])) if solved else None,
               "median_curves_solved": float(np.median([r["curves"] for r in solved])) if solved else None,
               "runs": runs}
    write_reports(out)
    return summary


# ---- reports over everything evaluated in a folder ----
def collect(out) -> dict:
    """{set: {column: {"manifest": ..., "records": [...]}}} from an output folder."""
    out = Path(out)
    res: dict = {}
    for man in sorted((out / "runs").glob("*/*/manifest.json")):
        m = read_manifest(man)
        if not m["seeds"] or not m["goals"]:  # left by an old run with no seeds: nothing to report
            continue
        recs = []
        for p in sorted(man.parent.glob("g*_s*.json")):
            if p.name.endswith(".traj.json"):
                continue
            r = _read_record(p)
            if r is not None and r["seed"] in m["seeds"] and 0 <= r["goal"] < len(m["goals"]):
                recs.append(r)
        for budget in sorted({r.get("max_curves") for r in recs} or {None}, key=lambda b: (b is not None, b or 0)):
            column = m["column"] if budget is None else f"{m['column']} ({budget:,} curves)"
            res.setdefault(m["set"], {})[column] = {"manifest": m, "records": [r for r in recs
                                                                                if r.get("max_curves") == budget]}
    return res


def read_manifest(path) -> dict:
    """One column's manifest.json, checked (BadInput naming it when it is damaged)."""
    m = util.read_json(path, "eval manifest")
    ok = (isinstance(m, dict) and isinstance(m.get("set"), str) and isinstance(m.get("column"), str)
          and isinstance(m.get("seeds"), list) and all(isinstance(x, int) and not isinstance(x, bool) for x in m["seeds"])
          and isinstance(m.get("goals"), list) and isinstance(m.get("cap_s"), (int, float))
          and not isinstance(m.get("cap_s"), bool) and m["cap_s"] > 0)
    if not ok:
        raise util.BadInput(f"{path}: not an eval manifest (set, column, cap_s, seeds, goals); "
                            "delete its folder to drop that column")
    return m


def _read_record(path) -> dict | None:
    """One run's record, or None when it is damaged (the run is then run again)."""
    try:
        r = util.read_json(path, "run record")
    except util.BadInput:
        return None
    num = (lambda x: isinstance(x, (int, float)) and not isinstance(x, bool))  # noqa: E731
    if (isinstance(r, dict) and isinstance(r.get("seed"), int) and isinstance(r.get("goal"), int)
            and isinstance(r.get("status"), str) and num(r.get("seconds")) and num(r.get("cap_s", 0))
            and (r["status"] != "solved" or num(r.get("curves")))):
        return r
    return None


def check_folder(out) -> None:
    """Before a run: every manifest already in the output folder OUT can be read (BadInput naming
    the first that cannot), so that the reports at the end do not fail after the work."""
    collect(out)


def _solved(entry) -> list:
    """The records of one column that solved within its cap."""
    return [r for r in entry["records"] if r.get("status") == "solved" and r["seconds"] <= entry["manifest"]["cap_s"]]


def _cell(entry) -> dict:
    m, recs = entry["manifest"], entry["records"]
    total = len(m["goals"]) * len(m["seeds"])
    solved = _solved(entry)
    med = (lambda k: float(np.median([r[k] for r in solved])) if solved else None)
    return {"success_rate": len(solved) / max(total, 1), "solved": len(solved), "done": len(recs), "total": total,
            "cap_s": m["cap_s"], "seeds": list(m["seeds"]), "median_seconds_solved": med("seconds"),
            "median_curves_solved": med("curves"), "crashes": sum(r.get("status") == "crash" for r in recs)}


def paired_speedups(cols: dict) -> dict:
    """For every two columns of a set: over the (goal, seed) runs both solved within their caps, the
    median of (time of the first / time of the second): how many times faster the second solved.
    {"a/b": {"pairs": n, "median_speedup": x}}."""
    solved = {c: {(r["goal"], r["seed"]): r["seconds"] for r in _solved(e)} for c, e in cols.items()}
    out = {}
    for a, b in itertools.combinations(sorted(solved), 2):
        both = sorted(set(solved[a]) & set(solved[b]))
        if both:
            out[f"{a}/{b}"] = {"pairs": len(both), "median_speedup": float(np.median(
                [solved[a][k] / max(solved[b][k], 1e-9) for k in both]))}
    return out


def table(out, collected: dict | None = None) -> dict:
    """The success table: {set: {column: cell}}; a cell gives the success rate over goals × seeds.
    `collected`: the output of `collect(out)`, if the caller has read it already."""
    collected = collect(out) if collected is None else collected
    return {s: {c: _cell(e) for c, e in cols.items()} for s, cols in collected.items()}


def table_markdown(tab: dict, speedups: dict | None = None) -> str:
    cols = sorted({c for row in tab.values() for c in row})
    lines = ["| set | " + " | ".join(cols) + " |", "|---" * (len(cols) + 1) + "|"]
    for s in sorted(tab):
        cells = []
        for c in cols:
            x = tab[s].get(c)
            if x is None:
                cells.append("–")
                continue
            txt = f"{100 * x['success_rate']:.0f}% ({x['solved']}/{x['total']})"
            if x["median_seconds_solved"] is not None:
                txt += f", median {x['median_seconds_solved']:.1f}s / {x['median_curves_solved']:.0f} curves"
            txt += f"; cap {x['cap_s'] / 60:g}m, seeds {','.join(map(str, x.get('seeds', [])))}"
            if x["done"] < x["total"]:
                txt += f" [{x['done']}/{x['total']} run]"
            cells.append(txt)
        lines.append(f"| {s} | " + " | ".join(cells) + " |")
    lines.append("")
    lines.append("Success = solved within the cap / (goals × seeds); crashes and runs past the cap are failures; "
                 "medians are over the solved runs (wall time, and curves simulated by the whole search).")
    if speedups:
        lines += ["", "Paired: over the (goal, seed) runs both columns solved, the median of (time of A / time of B),",
                  "i.e. how many times faster B solved.",
                  "", "| set | A / B | pairs | B's median speedup over A |", "|---|---|---|---|"]
        for s in sorted(speedups):
            for k, v in speedups[s].items():
                lines.append(f"| {s} | {k.replace('/', ' / ')} | {v['pairs']} | {v['median_speedup']:.2f}× |")
    return "\n".join(lines) + "\n"


def _anytime_curve(entry) -> tuple[list, int, float]:
    """One column's input to `pictures.anytime_plot`: (wall times of the runs solved within the
    cap, goals × seeds, the cap)."""
    m = entry["manifest"]
    return [r["seconds"] for r in _solved(entry)], len(m["goals"]) * len(m["seeds"]), m["cap_s"]


def write_reports(out) -> dict:
    out = Path(out)
    collected = collect(out)  # every record, read once
    tab = table(out, collected)
    speedups = {s: paired_speedups(cols) for s, cols in collected.items()}
    util.write_json(out / "table.json", {"table": tab, "paired_speedups": speedups})
    util.write_text(out / "table.md", table_markdown(tab, speedups))
    for s, cols in collected.items():
        pictures.anytime_plot({c: _anytime_curve(e) for c, e in cols.items()}, s, out / f"anytime_{s}.png")
    return tab


# ---- skill evaluation: the skills, random curves and the inverse model on a level's fixed goals ----
SKILL_EXECUTORS = ("skills", "random", "inverse", "both", "all")  # both: skills and random; all: the three


def skill_eval(policies, level: int, episodes: int = 100, executor: str = "skills", workers: int = 1,
               deterministic: bool = True, which: str = "best", inverse_path=None) -> dict:
    """Success on a level's fixed goal set: `episodes` (start configuration, move) pairs, one episode
    of up to M curves each, drawn with a fixed seed from the archive the level started with
    (DIR/level{K}/archive_start.npz) or read from the goal set shipped beside the policies
    (DIR/level{K}/goals.npz). Each executor runs the same goals: the skills, uniform random curves,
    or the inverse model (one sampled curve per step for the move's target; `inverse_path`, default
    the shipped policies/inverse.pt). With several executors the result holds one entry each."""
    import inverse
    import rope_sim
    import skills
    import train

    if executor not in SKILL_EXECUTORS:
        raise ValueError(f"executor must be one of {', '.join(SKILL_EXECUTORS)}, got {executor!r}")
    if episodes < 1:
        raise ValueError(f"episodes={episodes} must be >= 1")
    found = [(d, c) for d in skills.level_dirs(Path(policies)) for c in [skills.read_config(d)] if int(c["level"]) == level]
    if not found:
        raise ValueError(f"{policies}: no level {level} run (expected level{level}/config.json)")
    d, conf = found[0]
    partition, M, rewards = conf["partition"], int(conf["train"]["M"]), skills.config_rewards(conf)
    if (d / "archive_start.npz").is_file():
        goals, source = train.eval_goals(train.Archive.load(d / "archive_start.npz"), partition, level, episodes), "archive_start.npz"
    else:
        goals, source = skills.load_goals(d / skills.GOALS_FILE)[:episodes], skills.GOALS_FILE
    names = {"both": ["skills", "random"], "all": ["skills", "random", "inverse"]}.get(executor, [executor])
    rngs = [np.random.default_rng([skills.EVAL_SEED, 2, i]) for i in range(len(goals))]
    make = {"skills": lambda: skills.Skills.load(policies, which=which).policy(deterministic),
            "random": lambda: None,
            "inverse": lambda: inverse.episode_policy(inverse.load_inverse(
                Path(inverse_path) if inverse_path else REPO / "policies" / "inverse.pt")[0], rngs)}
    chosen = {n: make[n]() for n in names}  # load everything before the simulator starts
    out = {"level": level, "partition": partition, "episodes": len(goals), "M": M, "policies": str(policies),
           "goals": str(d / source), "executor": executor}
    with rope_sim.Pool(workers) as pool:
        for name, policy in chosen.items():
            t = time.time()
            out[name] = skills.evaluate_goals(pool, goals, policy, M, rewards, partition)
            out[name]["seconds"] = time.time() - t
    if len(names) == 1:
        out.update(out.pop(names[0]))
    else:
        out["success_rate"] = out["skills"]["success_rate"]
        for n in names[1:]:
            rate = out[n]["success_rate"]
            out[f"{n}_success_rate"] = rate
            out[f"ratio_to_{n}"] = out["skills"]["success_rate"] / rate if rate > 0 else float("inf")
    return out


GOAL_SET_SIZE = 100  # the goals a shipped level carries for `knot skill-eval`


def export_policies(src, dst, which: str = "best", force: bool = False) -> dict:
    """`skills.export_policies`, plus each level's fixed goal set (levelK/goals.npz, the same
    GOAL_SET_SIZE goals `skill_eval` draws from the run's start archive), so that the exported
    folder can be checked with `knot skill-eval --policies DST`."""
    import skills
    import train

    manifest = skills.export_policies(src, dst, which, force=force)
    for d in skills.level_dirs(src):
        conf = skills.read_config(d)
        if (d / "archive_start.npz").is_file() and (Path(dst) / d.name).is_dir():
            goals = train.eval_goals(train.Archive.load(d / "archive_start.npz"), conf["partition"], int(conf["level"]),
                                     GOAL_SET_SIZE)
            skills.save_goals(Path(dst) / d.name / skills.GOALS_FILE, goals)
    return manifest


def random_start_archive(pool, level: int, seed: int = 0, curves: int = 4000, cap: int = 200):
    """Start configurations for `level` when the archive a level was trained from is gone: level 0's
    start (`train.level0_archive`), then, level by level, single random curves from configurations
    with one crossing fewer, keeping the results with exactly k crossings. A stand-in: a skill
    trained from configurations its previous level harvested was trained on other ones."""
    import mdp
    import rope_sim
    import train

    arch = train.level0_archive(pool, 48, seed=seed, cap=cap)
    rng = np.random.default_rng([seed, 31, level])
    for k in range(1, level + 1):
        srcs = arch.states(k - 1, k - 1)
        for _ in range(0, curves, 64):
            picks = [arch.sample(srcs[int(rng.integers(len(srcs)))], rng) for _ in range(64)]
            jobs = [(snap, rope_sim.random_curve(rng)) for snap, _ in picks]
            for r in pool.run(jobs):
                if r.ok:
                    p, _ = mdp.crossings(r.points)
                    if p.n == k:
                        arch.add(p, r.snapshot, r.points)
    return arch
