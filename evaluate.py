"""The evaluation protocol: goal sets × seeds, a budget per run (a wall-time cap and, if given, a
curve budget), success rate = solved / (goals × seeds); crashes and runs past the budget are failures.

Output folder layout (`run_eval(..., out=DIR)`), one folder per budget so that reruns under another
budget add records beside the old ones:
  DIR/runs/<set>/<column>/<budget>/manifest.json      the set's goals, seeds and the budget
  DIR/runs/<set>/<column>/<budget>/g<i>_s<seed>.json   one run: status solved|failed|crash, seconds, curves, ...
  DIR/runs/<set>/<column>/<budget>/g<i>_s<seed>.traj.json   its trajectory (to the goal, or the closest state)
  DIR/table.md, DIR/table.json       the success tables, one per budget (table.md: a row per set and
                                     search, a column per executor)
  DIR/anytime_<set>.png              cumulative success vs wall time and vs curves, one curve per column
A column is what was evaluated: `random`, `inverse`, `aimed` or `skills-<partition>`, then
`+<search>` unless it is the reference search; a budget folder is `cap<seconds>s` or
`cap<seconds>s_c<curves>` (`budget_dir`). Folders of the older layout (records directly in
<column>/, one manifest per column) are still read, each record under its own budget.

Resume: a rerun skips every run whose record settles it under the same budget and the same
--policies (solved within the cap, or failed). Crashed runs are run again (a crash is a failure in
the tables until then). With `parallel` or `address` the runs are Ray tasks, each with its own rope
pool; every record is written (atomically) as soon as its run ends, so a killed eval resumes.
"""
from __future__ import annotations

import itertools
import os
import shutil
import time
import traceback
from collections import Counter
from pathlib import Path

import numpy as np

import knots
import pictures
import topology
import util
from planner import MAX_GOAL_CROSSINGS, REPO, SEARCHES, Executor, Plans, SearchConfig, check_search, progress_info, tie

DEFAULT_SEEDS = (0, 7, 42, 101, 324)
DEFAULT_SEARCH = SearchConfig().search
NAMED_SETS = ("overhand", "overhand-left", "overhand-right", "figure8")

# The curves the reference TWISTED-RL evaluation loop simulates in its 30 minutes (README, "Curve
# budgets"): per planned move 18 parallel episodes of 2 curves on average, paced by the longest (7
# curves), then 6 one-by-one replays: 42 curves per 13 × 0.72 s; 1800 s / 9.4 s × 42 ≈ 8,000.
PAPER_CURVES = 8000
ONE_PROCESS_CURVES = 2500  # one reference process alone for 30 minutes: 1800 s / 0.72 s a curve
REPORT_CURVES = (ONE_PROCESS_CURVES, PAPER_CURVES)  # the tables give success at these curve budgets
MAX_CURVES = 10**9
MAX_SET_GOALS = 1000  # goals in one set of a test-set file


def parse_max_curves(text) -> int | None:
    """`--max-curves`: a positive integer, or `paper` (PAPER_CURVES); None stays None. BadInput otherwise."""
    if text is None:
        return None
    if isinstance(text, bool):
        raise util.BadInput(f"{text!r} is not a positive integer or 'paper'")
    if isinstance(text, int):
        n = text
    elif str(text).strip().lower() == "paper":
        return PAPER_CURVES
    else:
        try:
            n = int(str(text).strip())
        except ValueError:
            raise util.BadInput(f"{text!r} is not a positive integer or 'paper'") from None
    if not 1 <= n <= MAX_CURVES:
        raise util.BadInput(f"{n} is not between 1 and {MAX_CURVES:,} (or 'paper', {PAPER_CURVES:,} curves)")
    return n


def testsets_path() -> Path:
    """testsets.json: $KNOT_TESTSETS, else the copy shipped in policies/."""
    env = os.environ.get("KNOT_TESTSETS")
    if env:
        if not Path(env).exists():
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
        util.check_name(name, "sets: the set name")  # it names a folder under --out/runs
        if not isinstance(goals, list) or not goals or len(goals) > MAX_SET_GOALS:
            raise ValueError(f"sets.{name}: expected a list of 1 to {MAX_SET_GOALS:,} P-data strings")
        for i, g in enumerate(goals):
            try:
                n = topology.parse_pdata(g).n
            except (ValueError, TypeError) as e:
                raise ValueError(f"sets.{name}[{i}]: {util.one_line(e)}") from None
            if n > MAX_GOAL_CROSSINGS:
                raise ValueError(f"sets.{name}[{i}]: {n} crossings; the planner plans up to {MAX_GOAL_CROSSINGS}")
    caps = ts.get("time_cap_minutes", {})
    if not isinstance(caps, dict):
        raise ValueError("time_cap_minutes: expected a mapping of set names to minutes")
    for name, m in caps.items():
        util.check_name(name, "time_cap_minutes: the set name")
        if isinstance(m, bool) or not isinstance(m, (int, float)) or not 0 < m <= util.MAX_DURATION_S / 60:
            raise ValueError(f"time_cap_minutes.{name}: {m!r} is not a number of minutes in (0, {util.MAX_DURATION_S // 60:,}]")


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


# ---- budgets and records ----
def _num(x: float) -> str:
    """A number for names and labels: 120.0 -> '120', 0.5 -> '0.5' (at most 3 decimals)."""
    return f"{round(float(x), 3):.3f}".rstrip("0").rstrip(".")


def budget_dir(cap_s: float, max_curves: int | None = None) -> str:
    """The folder name of a budget: cap120s, or cap3600s_c8000 with a curve budget."""
    return f"cap{_num(cap_s)}s" + ("" if max_curves is None else f"_c{int(max_curves)}")


def _duration(seconds: float) -> str:
    s = float(seconds)
    for unit, n in (("h", 3600), ("m", 60)):
        if s >= n and s % n == 0:
            return f"{int(s // n)}{unit}"
    return f"{_num(s)}s"


def budget_label(cap_s: float, max_curves: int | None = None) -> str:
    """A budget for people: 'cap 2m', or 'cap 1h, 8,000 curves (paper)'."""
    if max_curves is None:
        return f"cap {_duration(cap_s)}"
    return f"cap {_duration(cap_s)}, {int(max_curves):,} curves" + (" (paper)" if max_curves == PAPER_CURVES else "")


def _budget_order(cap_s: float, max_curves: int | None) -> tuple:
    return (max_curves is not None, max_curves or 0, float(cap_s))


def _record_path(out: Path, set_name: str, column: str, i: int, seed: int, cap_s: float,
                 max_curves: int | None = None) -> Path:
    """A run's record: in its budget's folder, so that no other budget's rerun replaces it."""
    return out / "runs" / set_name / column / budget_dir(cap_s, max_curves) / f"g{i:02d}_s{seed}.json"


def _legacy_record_path(out: Path, set_name: str, column: str, i: int, seed: int, max_curves: int | None) -> Path:
    """Where the older layout kept it (read for resume and the tables, never written)."""
    return out / "runs" / set_name / column / (f"g{i:02d}_s{seed}" + ("" if max_curves is None else f"_c{max_curves}") + ".json")


def _same_weights(rec: dict, weights: str | None) -> bool:
    """A record names the digest of the weights its executor acted with (`Executor.weights`); one
    written before records did is taken to be of the current ones."""
    return rec.get("weights", weights) == weights


def _settled(rec: dict, cap_s: float, policies: str | None = None, max_curves: int | None = None,
             weights: str | None = None) -> bool:
    """Whether an existing record settles the run under this very budget (`cap_s`, `max_curves`)
    with these policies and weights, so that resume skips it: solved within the cap, or failed."""
    if rec.get("policies") != policies or rec.get("max_curves") != max_curves or rec.get("cap_s") != cap_s:
        return False
    if not _same_weights(rec, weights):
        return False
    if rec.get("status") == "solved":
        return rec["seconds"] <= cap_s
    return rec.get("status") == "failed"


def _existing(out: Path, job: dict) -> dict | None:
    """A record that settles `job` already: in its budget folder, else in the older layout."""
    for path in (Path(job["path"]), _legacy_record_path(out, job["set"], job["column"], job["goal"], job["seed"],
                                                        job["max_curves"])):
        rec = _read_record(path) if path.is_file() else None
        if rec is not None and _settled(rec, job["cap_s"], job["policies"], job["max_curves"], job["weights"]):
            return rec
    return None


def column_for(executor: Executor, search: str = DEFAULT_SEARCH) -> str:
    """A column of the tables: the executor, and the search when it is not the reference one (so the
    reference records keep their columns and no search's rerun replaces another's)."""
    return executor.describe() + ("" if search == "reference" else f"+{search}")


def check_policies(out, set_name: str, executor: Executor, cap_s: float | None, max_curves: int | None,
                   policies: str | None, search: str = DEFAULT_SEARCH) -> None:
    """The budget's folder holds no records of other policies or weights (they would be replaced): ValueError."""
    cap_s = set_goals(set_name)[1] if cap_s is None else cap_s
    folder = Path(out) / "runs" / set_name / column_for(executor, search) / budget_dir(float(cap_s), max_curves)
    util.inside(out, folder)  # a link under --out never leads the records elsewhere
    _check_same_policies(folder, policies, executor.weights())


def _check_same_policies(folder: Path, policies: str | None, weights: str | None = None) -> None:
    for p in sorted(folder.glob("g*_s*.json")) if folder.is_dir() else []:
        rec = None if p.name.endswith(".traj.json") else _read_record(p)
        if rec is not None and rec.get("policies") != policies:
            raise util.BadInput(f"{folder} holds records of other policies ({rec.get('policies') or 'the shipped ones'}): "
                             "give this evaluation another --out")
        if rec is not None and not _same_weights(rec, weights):
            raise util.BadInput(f"{folder} holds records of other weights ({rec['weights']}, these are {weights}; "
                                "the policies changed since): give this evaluation another --out")


# ---- running the runs ----
def _run_one(job: dict, executor: Executor, pool, progress=None) -> tuple[dict, dict | None]:
    """One (goal, seed) run on `pool`: (its record, its trajectory or None after a crash). Writes nothing."""
    rec = {k: job[k] for k in ("set", "column", "goal", "label", "seed", "cap_s", "max_curves")}
    rec.update(workers=pool.workers, policies=job["policies"], weights=job["weights"],
               goals=[str(p) for p in job["diagrams"]])
    t0 = time.monotonic()
    traj = None
    try:
        r = tie(job["diagrams"], executor, budget_s=job["cap_s"], seed=job["seed"], pool=pool, label=job["label"],
                max_curves=job["max_curves"], progress=progress, cfg=SearchConfig(search=job["search"]))
        traj = r.trajectory
        rec.update(status="solved" if r.success else "failed", seconds=r.seconds, curves=r.curves,
                   final_pdata=str(r.final_pdata), solution_curves=len(r.trajectory["steps"]),
                   trajectory=Path(job["path"]).with_suffix(".traj.json").name,  # beside the record
                   reached=r.stats["reached"], search=job["search"], breakdown=r.stats["breakdown"],
                   edges=r.stats["edges"], search_s=r.stats["search_s"], sim_s=r.stats["sim_s"])
    except Exception as e:  # a crash is a failure, reported with its traceback
        rec.update(status="crash", seconds=time.monotonic() - t0, error=f"{e.__class__.__name__}: {e}",
                   traceback=traceback.format_exc())
    rec["success"] = rec["status"] == "solved" and rec["seconds"] <= job["cap_s"]
    return rec, traj


def _task_run(job: dict, executor: Executor, workers: int) -> tuple[dict, dict | None]:
    """A Ray task: one run on a rope pool of its own."""
    from rope_sim import Pool

    with Pool(workers) as pool:
        return _run_one(job, executor, pool)


def _store(job: dict, rec: dict, traj: dict | None) -> None:
    """A finished run's trajectory, then its record (each written atomically)."""
    if traj is not None:
        util.write_json(Path(job["path"]).with_suffix(".traj.json"), traj)
    util.write_json(job["path"], rec)


def _run_sequential(jobs, executors, workers, pool, report, done) -> None:
    from cluster import make_pool

    own_pool = pool is None
    try:
        for job in jobs:
            report(job)
            if pool is None:
                pool = make_pool(workers)
            rec, traj = _run_one(job, executors[job["executor"]], pool,
                                 progress=lambda search, job=job: report(job, search))
            if rec["status"] == "crash" and own_pool:  # the pool may be broken: start a fresh one
                pool.close()
                pool = None
            done(job, rec, traj)
    finally:
        if own_pool and pool is not None:
            pool.close()


def check_parallel(parallel: int | None, workers: int | None, address: str | None) -> None:
    """Before any work (BadInput, one line): without an address, --parallel × --workers processes
    fit this machine's bound; with one, the cluster accepts connections."""
    import cluster

    if address is None and (parallel or 1) > 1 and parallel * (workers or 1) > util.max_local_workers():
        raise util.BadInput(f"--parallel {parallel} × --workers {workers or 1}: more than {util.max_local_workers()} "
                            f"processes (4 x the {util.usable_cpus()} cores this process may use); use --address for a cluster")
    if address is not None:
        try:
            cluster._check_reachable(address)  # the check `cluster.connect` makes
        except RuntimeError as e:
            raise util.BadInput(util.one_line(e)) from None


def _run_ray(jobs, executors, workers: int, parallel: int | None, address: str | None, report, done, log=None) -> None:
    """The runs as Ray tasks (`workers` CPUs each), at most `parallel` at a time (None: all), on a
    private local Ray of parallel × workers CPUs, or on the cluster at `address`."""
    from cluster import connect, short_temp_dir

    temp_dir = None if address else short_temp_dir()
    owns = False
    try:
        owns = connect(address, num_cpus=(parallel or 1) * workers, temp_dir=temp_dir)
        if address is not None and log is not None:
            log(f"eval on the Ray cluster {address}")
        import ray

        task = ray.remote(num_cpus=workers, max_retries=0)(_task_run)
        ex_refs = [ray.put(ex) for ex in executors]
        todo, pending = iter(jobs), {}

        def submit() -> None:
            job = next(todo, None)
            if job is not None:
                pending[task.remote(job, ex_refs[job["executor"]], workers)] = job
                report(job)

        for _ in range(parallel or len(jobs)):
            submit()
        while pending:
            (ref,), _ = ray.wait(list(pending), num_returns=1)
            job = pending.pop(ref)
            try:
                rec, traj = ray.get(ref)
            except Exception as e:  # the task itself died (its worker killed, out of memory)
                rec, traj = {**{k: job[k] for k in ("set", "column", "goal", "label", "seed", "cap_s", "max_curves")},
                             "workers": workers, "policies": job["policies"], "weights": job["weights"],
                             "goals": [str(p) for p in job["diagrams"]], "status": "crash", "seconds": 0.0,
                             "error": util.one_line(e), "traceback": str(e), "success": False}, None
            done(job, rec, traj)
            submit()
    finally:
        if owns:
            import ray

            ray.shutdown()
        if temp_dir is not None:
            shutil.rmtree(temp_dir, ignore_errors=True)


def run_eval(set_name: str, executor, out, seeds=DEFAULT_SEEDS, cap_s: float | None = None,
             workers: int | None = None, goals=None, pool=None, log=None, policies: str | None = None,
             progress=None, max_curves: int | None = None, parallel: int | None = 1,
             address: str | None = None, search: str = DEFAULT_SEARCH):
    """Evaluate `executor` on a set (or on explicit `goals` = [(label, [PData])] under that name)
    under one budget (`cap_s`, `max_curves`). Writes the per-run records, the success tables and the
    anytime plots; returns the summary. `executor` may be a list: then every (goal, seed) runs with
    each executor in turn, side by side in one queue, and the result is the list of their summaries.
    `parallel=1` without `address` runs in this process (on `pool`, or a `make_pool(workers)` of its own);
    otherwise each run is a Ray task with a rope pool of `workers` (default 1) processes, at most
    `parallel` at a time (None: as many as the cluster fits). `progress(state)` is called as runs
    settle and while one runs in this process: state has 'done', 'total', 'solved', 'label', 'seed'
    and maybe 'run' (`planner.progress_info` of its search). `search` names the search loop
    (planner.SEARCHES); its records go to their own columns (`column_for`)."""
    many = isinstance(executor, (list, tuple))
    executors = list(executor) if many else [executor]
    out = Path(out)
    if goals is None:
        goals, default_cap = set_goals(set_name)
        cap_s = default_cap if cap_s is None else cap_s
    if cap_s is None:
        raise ValueError("cap_s is needed with explicit goals")
    for _, g in goals:
        Plans.check_goals(g)
    in_process = parallel == 1 and address is None
    if pool is not None and not in_process:
        raise ValueError("a pool is for the in-process path (parallel=1, no address)")
    cap_s, seeds = float(cap_s), [int(s) for s in seeds]
    check_search(search)
    columns = [column_for(ex, search) for ex in executors]
    weights = [ex.weights() for ex in executors]
    for column, w in zip(columns, weights):
        folder = out / "runs" / set_name / column / budget_dir(cap_s, max_curves)
        _check_same_policies(folder, policies, w)
        util.write_json(folder / "manifest.json", _merged_manifest(folder, {
            "set": set_name, "column": column, "cap_s": cap_s, "max_curves": max_curves, "seeds": seeds,
            "goals": [[lab, [str(p) for p in g]] for lab, g in goals]}))
    jobs = [{"set": set_name, "column": column, "executor": e, "goal": i, "label": label, "seed": seed, "search": search,
             "cap_s": cap_s, "max_curves": max_curves, "policies": policies, "weights": weights[e],
             "diagrams": list(diagrams),
             "path": str(_record_path(out, set_name, column, i, seed, cap_s, max_curves))}
            for i, (label, diagrams) in enumerate(goals) for seed in seeds for e, column in enumerate(columns)]
    runs: dict = {}
    key = (lambda job: (job["executor"], job["goal"], job["seed"]))  # noqa: E731

    def report(job, search=None):
        if progress is not None:
            progress({"done": len(runs), "total": len(jobs), "label": job["label"], "seed": job["seed"],
                      "solved": sum(bool(r.get("success")) for r in runs.values()),
                      "run": search and progress_info(search)})

    def done(job, rec, traj):
        _store(job, rec, traj)
        runs[key(job)] = rec
        report(job)
        if log:
            log(f"{job['label']} seed {job['seed']}{_who(job, columns)}: {_said(rec)} in {rec['seconds']:.1f}s"
                + (f", {rec.get('curves')} curves" if "curves" in rec else f" ({rec.get('error')})"))

    todo = []
    for job in jobs:
        rec = _existing(out, job)
        if rec is None:
            todo.append(job)
            continue
        runs[key(job)] = dict(rec, skipped=True)
        if log:
            log(f"{job['label']} seed {job['seed']}{_who(job, columns)}: {_said(rec)} (recorded, skipped)")
    if todo and in_process:
        _run_sequential(todo, executors, workers, pool, report, done)
    elif todo:
        _run_ray(todo, executors, workers or 1, parallel, address, report, done, log)
    write_reports(out)
    summaries = [_summary(set_name, column, cap_s, max_curves, seeds, goals,
                          [runs[job_key] for job_key in map(key, jobs) if job_key[0] == e])
                 for e, column in enumerate(columns)]
    return summaries if many else summaries[0]


def _said(rec: dict) -> str:
    """A record's status in a log line: a run that ran out of budget is `unsolved` (its record says failed)."""
    return "unsolved" if rec.get("status") == "failed" else str(rec.get("status"))


def _merged_manifest(folder: Path, m: dict) -> dict:
    """The manifest a run writes into a budget folder that may hold earlier runs: a rerun with other
    seeds (say seed 7 after seed 0) or more of the same goals adds them to the earlier manifest, so
    that the tables keep counting the earlier records. Another goal list replaces it."""
    path = folder / "manifest.json"
    old = read_manifest(path) if path.is_file() else None
    if old is None or old["set"] != m["set"]:
        return m
    short, long_ = sorted((old["goals"], m["goals"]), key=len)
    if long_[:len(short)] != short:
        return m
    return dict(m, goals=long_, seeds=sorted(set(old["seeds"]) | set(m["seeds"])))


def _who(job: dict, columns: list) -> str:
    return f" ({job['column']})" if len(columns) > 1 else ""


def _summary(set_name, column, cap_s, max_curves, seeds, goals, runs) -> dict:
    solved = [r for r in runs if r.get("success")]
    med = (lambda k: float(np.median([r[k] for r in solved])) if solved else None)  # noqa: E731
    return {"set": set_name, "column": column, "cap_s": cap_s, "max_curves": max_curves,
            "budget": budget_label(cap_s, max_curves), "seeds": seeds, "goals": len(goals),
            "success_rate": len(solved) / max(1, len(runs)), "solved": len(solved), "total": len(runs),
            "crashes": sum(r["status"] == "crash" for r in runs), "median_seconds_solved": med("seconds"),
            "median_curves_solved": med("curves"), "runs": runs}


# ---- reports over everything evaluated in a folder ----
def _folder_records(folder: Path, m: dict) -> list:
    """The readable records in a folder that belong to its manifest's goals and seeds."""
    recs = []
    for p in sorted(folder.glob("g*_s*.json")):
        if p.name.endswith(".traj.json"):
            continue
        r = _read_record(p)
        if r is not None and r["seed"] in m["seeds"] and 0 <= r["goal"] < len(m["goals"]):
            recs.append(r)
    return recs


def collect(out) -> dict:
    """{budget label: {set: {column: entry}}}, budgets in order (wall caps first, then by curves),
    entry = {"manifest", "records", "cap_s", "max_curves"}. Older-layout folders give one entry per
    budget their records were run under; a budget folder's records replace theirs run by run."""
    out = Path(out)
    found: dict = {}  # (set, column, cap_s, max_curves) -> (manifest, {(goal, seed): record})
    for man in sorted((out / "runs").glob("*/*/manifest.json")):  # the older layout
        m = read_manifest(man)
        if m["seeds"] and m["goals"]:  # an old run with no seeds left nothing to report
            for r in _folder_records(man.parent, m):
                key = (m["set"], m["column"], float(r.get("cap_s") or m["cap_s"]), r.get("max_curves"))
                found.setdefault(key, (m, {}))[1][r["goal"], r["seed"]] = r
    for man in sorted((out / "runs").glob("*/*/*/manifest.json")):
        m = read_manifest(man)
        if m["seeds"] and m["goals"]:
            key = (m["set"], m["column"], float(m["cap_s"]), m.get("max_curves"))
            recs = {k: r for k, r in found.get(key, (m, {}))[1].items() if k[1] in m["seeds"] and k[0] < len(m["goals"])}
            recs.update({(r["goal"], r["seed"]): r for r in _folder_records(man.parent, m)})
            found[key] = (m, recs)
    res: dict = {}
    for (s, column, cap, mc), (m, recs) in sorted(found.items(), key=lambda kv: _budget_order(*kv[0][2:]) + kv[0][:2]):
        res.setdefault(budget_label(cap, mc), {}).setdefault(s, {})[column] = {
            "manifest": m, "records": [recs[k] for k in sorted(recs)], "cap_s": cap, "max_curves": mc}
    return res


def read_manifest(path) -> dict:
    """One manifest.json, checked (BadInput naming it when it is damaged)."""
    m = util.read_json(path, "eval manifest")
    integer = (lambda x, hi: isinstance(x, int) and not isinstance(x, bool) and 0 <= x <= hi)  # noqa: E731
    goal = (lambda g: isinstance(g, list) and len(g) == 2 and isinstance(g[0], str)  # noqa: E731
            and isinstance(g[1], list) and all(isinstance(c, str) for c in g[1]))
    ok = (isinstance(m, dict) and isinstance(m.get("set"), str) and isinstance(m.get("column"), str)
          and isinstance(m.get("seeds"), list) and all(integer(x, util.MAX_SEED) for x in m["seeds"])
          and isinstance(m.get("goals"), list) and all(goal(g) for g in m["goals"])
          and isinstance(m.get("cap_s"), (int, float)) and not isinstance(m["cap_s"], bool)
          and 0 < m["cap_s"] <= util.MAX_DURATION_S
          and (m.get("max_curves") is None or (integer(m["max_curves"], util.MAX_COUNT) and m["max_curves"] > 0)))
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
    num = (lambda x: isinstance(x, (int, float)) and not isinstance(x, bool) and 0 <= x <= util.MAX_COUNT)  # noqa: E731
    if (isinstance(r, dict) and isinstance(r.get("seed"), int) and isinstance(r.get("goal"), int)
            and isinstance(r.get("status"), str) and num(r.get("seconds")) and num(r.get("cap_s", 0))
            and num(r.get("curves", 0)) and (r["status"] != "solved" or num(r.get("curves")))):
        return r
    return None


def check_folder(out, set_name: str | None = None) -> None:
    """Before a run: every manifest already in the output folder OUT can be read, and the reports'
    files (table.md, table.json, the anytime plots) can be written (BadInput naming the first that
    cannot), so that the reports at the end do not fail after the work."""
    out = Path(out)
    sets = {p.parent.name for p in out.glob("runs/*/*")} | ({set_name} if set_name else set())
    for name in ["table.md", "table.json", *(f"anytime_{s}.png" for s in sorted(sets))]:
        if os.path.lexists(out / name):
            util.check_out_file(out / name, "report file", regular=True)
    collect(out)


def _solved(entry) -> list:
    """The records of one column that solved within its cap."""
    return [r for r in entry["records"] if r.get("status") == "solved" and r["seconds"] <= entry["cap_s"]]


def _at_curves(entry, total: int) -> dict:
    """Success within n curves for each n of REPORT_CURVES the budget allows, read from the same
    runs: a run solved in at most n curves counts. `lower_bound`: some unsolved run stopped (at its
    cap) before n curves, so it might have been solved within n."""
    out = {}
    for n in REPORT_CURVES:
        if entry["max_curves"] is not None and n > entry["max_curves"]:
            continue
        k = sum(r["curves"] <= n for r in _solved(entry))
        cut = any(r.get("status") == "failed" and r.get("curves", n) < n for r in entry["records"])
        out[str(n)] = {"solved": k, "success_rate": k / max(total, 1), "lower_bound": cut}
    return out


def _cell(entry) -> dict:
    m, recs = entry["manifest"], entry["records"]
    total = len(m["goals"]) * len(m["seeds"])
    solved = _solved(entry)
    med = (lambda k: float(np.median([r[k] for r in solved])) if solved else None)  # noqa: E731
    return {"success_rate": len(solved) / max(total, 1), "solved": len(solved), "done": len(recs), "total": total,
            "cap_s": entry["cap_s"], "max_curves": entry["max_curves"],
            "budget": budget_label(entry["cap_s"], entry["max_curves"]), "seeds": list(m["seeds"]),
            "median_seconds_solved": med("seconds"), "median_curves_solved": med("curves"),
            "crashes": sum(r.get("status") == "crash" for r in recs), "at_curves": _at_curves(entry, total)}


def paired_speedups(cols: dict) -> dict:
    """For every two columns of a set (at one budget): over the (goal, seed) runs both solved within
    their caps, the median of (time of the first / time of the second): how many times faster the
    second solved, and the same ratio of the curves they simulated (the measure that does not depend
    on the machine's load), with a 95 % bootstrap interval of the latter over the pairs.
    {"a/b": {"pairs": n, "median_speedup": x, "median_curve_speedup": y, "curve_speedup_ci": [lo, hi]}}."""
    solved = {c: {(r["goal"], r["seed"]): r for r in _solved(e)} for c, e in cols.items()}
    out = {}
    for a, b in itertools.combinations(sorted(solved), 2):
        both = sorted(set(solved[a]) & set(solved[b]))
        if both:
            ratios = (lambda k: np.array([solved[a][g][k] / max(solved[b][g][k], 1e-9) for g in both]))  # noqa: E731
            curves = ratios("curves")
            out[f"{a}/{b}"] = {"pairs": len(both), "median_speedup": float(np.median(ratios("seconds"))),
                               "median_curve_speedup": float(np.median(curves)),
                               "curve_speedup_ci": bootstrap_median_ci(curves)}
    return out


def bootstrap_median_ci(x, resamples: int = 2000, seed: int = 0) -> list[float]:
    """95 % percentile-bootstrap interval of the median of x (fixed seed: the same table every time)."""
    x = np.asarray(x, dtype=float)
    idx = np.random.default_rng(seed).integers(0, len(x), (resamples, len(x)))
    lo, hi = np.percentile(np.median(x[idx], axis=1), [2.5, 97.5])
    return [float(lo), float(hi)]


def paper_success() -> dict:
    """The paper's Table I (30 minutes a goal), from the shipped test sets: {set: {column: percent}}
    with columns G, A, C, AC (TWISTED-RL's partitions) and TWISTED."""
    paper = load_testsets().get("paper_success_percent", {})
    cols = paper.get("columns", [])
    return {s: dict(zip(cols, v)) for s, v in paper.items() if s != "columns"}


def table(out, collected: dict | None = None) -> dict:
    """The success tables: {budget label: {set: {column: cell}}}; a cell gives the success rate over
    goals × seeds, and at each of REPORT_CURVES within the budget. `collected`: `collect(out)`'s output."""
    collected = collect(out) if collected is None else collected
    return {b: {s: {c: _cell(e) for c, e in cols.items()} for s, cols in sets.items()} for b, sets in collected.items()}


def _cell_text(x: dict) -> str:
    txt = f"{100 * x['success_rate']:.0f}% ({x['solved']}/{x['total']})"
    if x["median_seconds_solved"] is not None:
        txt += f", median {x['median_seconds_solved']:.1f}s / {x['median_curves_solved']:.0f} curves"
    at = [f"{'≥' if v['lower_bound'] else ''}{100 * v['success_rate']:.0f}% at {int(n):,} curves"
          for n, v in x.get("at_curves", {}).items()]
    if at:
        txt += "; " + ", ".join(at)
    txt += f"; seeds {','.join(map(str, x.get('seeds', [])))}"
    if x["done"] < x["total"]:
        txt += f" [{x['done']}/{x['total']} run]"
    return txt


def breakdown_summary(collected: dict) -> dict:
    """Where the curves went, per budget, set and column, over the runs whose records hold a
    breakdown: the shares of all their curves spent exploring, on last-move attempts and by moves
    left to the goal, the mean distinct states reached, and the search's own time against the
    simulator's."""
    out: dict = {}
    for budget, sets in collected.items():
        for s, cols in sets.items():
            for c, entry in cols.items():
                recs = [r for r in entry["records"] if isinstance(r.get("breakdown"), dict)]
                total = sum(r.get("curves", 0) for r in recs)
                if not recs or not total:
                    continue
                left: Counter = Counter()
                for r in recs:
                    left.update({int(k): v for k, v in r["breakdown"]["by_moves_left"].items()})
                sim = sum(r.get("sim_s", 0.0) for r in recs)
                last = np.sum([last_move_counts(r) for r in recs], axis=0)
                out.setdefault(budget, {}).setdefault(s, {})[c] = {
                    "runs": len(recs), "curves": total,
                    "last_move_batches": int(last[0]), "last_move_hits": int(last[1]),
                    "exploring": sum(r["breakdown"]["exploring"] for r in recs) / total,
                    "last_move": sum(r["breakdown"]["last_move"] for r in recs) / total,
                    "by_moves_left": {str(k): v / total for k, v in sorted(left.items())},
                    "states": float(np.mean([len(r["breakdown"]["configs"]) for r in recs])),
                    "search_share": sum(r.get("search_s", 0.0) for r in recs) / sim if sim else None}
    return out


def last_move_counts(rec: dict) -> tuple[int, int]:
    """(batches, hits) of a record's last-move attempts: its edges into a goal diagram (a blind
    executor's batch counts for every next state of its source)."""
    goals = {topology.parse_pdata(g).compact() for g in rec.get("goals", [])}
    tried = [(b, h) for e, (b, h, _) in (rec.get("edges") or {}).items() if e.split(">", 1)[-1] in goals]
    return sum(b for b, _ in tried), sum(h for _, h in tried)


def _breakdown_markdown(bd: dict) -> list[str]:
    if not bd:
        return []
    lines = ["", "Where the curves went (runs whose records hold a breakdown): shares of their curves; moves "
             "left counts from the source of each batch; the last-move batches are those from a state one move "
             "from a goal diagram, and the hits those that reached it; search time is the search's own choices "
             "against the simulator's time.", "",
             "| budget | set | column | runs | exploring | last move | last-move batches that hit | 1 / 2 / 3+ moves left | states reached | search / sim time |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    pct = (lambda x: f"{100 * x:.0f} %")  # noqa: E731
    for b, sets in bd.items():
        for s in sorted(sets):
            for c, x in sorted(sets[s].items()):
                ml = x["by_moves_left"]
                three = sum(v for k, v in ml.items() if int(k) >= 3)
                lines.append(f"| {b} | {s} | {c} | {x['runs']} | {pct(x['exploring'])} | {pct(x['last_move'])} | "
                             f"{x['last_move_hits']} of {x['last_move_batches']:,} | "
                             f"{pct(ml.get('1', 0))} / {pct(ml.get('2', 0))} / {pct(three)} | {x['states']:.1f} | "
                             + ("–" if x["search_share"] is None else f"{100 * x['search_share']:.2f} %") + " |")
    return lines


def split_column(column: str) -> tuple[str, str]:
    """(executor, search) of a table column: `column_for`'s inverse."""
    executor, _, search = column.partition("+")
    return executor, search or "reference"


def _column_order(executor: str) -> tuple:
    """The paper's three first, in Table I's order, then the others by name."""
    paper = ["skills", "inverse", "random"]
    first = [i for i, p in enumerate(paper) if executor == p or executor.startswith(p + "-")]
    return (first[0] if first else len(paper), executor)


def table_markdown(tab: dict, speedups: dict | None = None, breakdown: dict | None = None) -> str:
    """table.md: one table per budget (its heading names it), a row per set and search, a column per
    executor; then the paired speedups per budget."""
    lines, paper = [], paper_success()
    searches = ["reference", *(x for x in SEARCHES if x != "reference")]  # the paper's loop first
    for budget, rows in tab.items():
        cells = {(s, *split_column(c)): x for s, row in rows.items() for c, x in row.items()}
        exs = sorted({e for _, e, _ in cells}, key=_column_order)
        lines += [f"### {budget}", "", "| set | search | " + " | ".join(exs)
                  + " | paper, Table I (30 min): C / TWISTED |", "|---" * (len(exs) + 3) + "|"]
        for s in sorted(rows):
            ref = f"{paper[s]['C']} % / {paper[s]['TWISTED']} %" if {"C", "TWISTED"} <= set(paper.get(s, {})) else "–"
            found = {se for (s2, _, se) in cells if s2 == s}
            for se in sorted(found, key=lambda x: (searches.index(x) if x in searches else len(searches), x)):
                lines.append(f"| {s} | {se} | " + " | ".join(_cell_text(cells[s, e, se]) if (s, e, se) in cells else "–"
                                                            for e in exs) + f" | {ref} |")
        lines.append("")
    lines.append("Success = solved within the budget / (goals × seeds); crashes and runs past the budget are failures; "
                 "medians are over the solved runs (wall time, and curves simulated by the whole search). "
                 "'at N curves': the same runs, counting those solved within N curves (≥: some run hit its "
                 "wall cap before N curves). The search reads no budget, so a run given N curves repeats "
                 "these up to its last batch, which it cuts short and may still solve: a lower bound.")
    pairs = [(b, s, k, v) for b, sets in (speedups or {}).items() for s in sorted(sets) for k, v in sets[s].items()]
    if pairs:
        lines += ["", "Paired: over the (goal, seed) runs both columns solved at one budget, the median of "
                  "(time of A / time of B),", "i.e. how many times faster B solved, and the same for the curves simulated.",
                  "The interval is a 95 % bootstrap interval of the curve ratio's median over the pairs.",
                  "", "| budget | set | A / B | pairs | B's median speedup over A (time) | (curves) | 95 % interval (curves) |",
                  "|---|---|---|---|---|---|---|"]
        lines += [f"| {b} | {s} | {k.replace('/', ' / ')} | {v['pairs']} | {v['median_speedup']:.2f}× | "
                  + (f"{v['median_curve_speedup']:.2f}× |" if "median_curve_speedup" in v else "– |")
                  + (" {:.2f}–{:.2f}× |".format(*v["curve_speedup_ci"]) if "curve_speedup_ci" in v else " – |")
                  for b, s, k, v in pairs]
    lines += _breakdown_markdown(breakdown or {})
    return "\n".join(lines) + "\n"


def _curve_end(entry) -> int:
    """Where a column's curves axis ends: its curve budget, else the most curves a run used."""
    if entry["max_curves"] is not None:
        return int(entry["max_curves"])
    return max([int(r.get("curves", 0)) for r in entry["records"]] + [1])


SEARCH_LINES = {"reference": ":", "evidence": "--"}  # any other search: solid


def anytime_styles(labels, palette) -> dict:
    """{"column, budget": {"color", "ls", "name"}}: a colour per executor, a line style per search
    (reference dotted, evidence dashed, others solid), the legend's name (the budget only when the
    labels have more than one), in the order the legend lists them (the executors in Table I's)."""
    parts = {label: (*split_column(column), budget) for label in labels for column, budget in [label.split(", ", 1)]}
    budgets = {b for _, _, b in parts.values()}
    executors = sorted({e for e, _, _ in parts.values()}, key=_column_order)
    return {label: {"color": palette[executors.index(e) % len(palette)], "ls": SEARCH_LINES.get(se, "-"),
                    "name": f"{e}, {se} search" + ("" if len(budgets) == 1 else f", {b}")}
            for label, (e, se, b) in sorted(parts.items(), key=lambda kv: (_column_order(kv[1][0]), kv[0]))}


def anytime_plot(entries: dict, set_name: str, path) -> None:
    """Cumulative success (solved / recorded runs) against wall time and against curves simulated,
    one step curve per {"column, budget": entry} (`anytime_styles`); each ends at its budget (the
    reference budgets in grey). The legend sits below the panels, where it hides no curve."""
    plt = pictures._pyplot()
    fig, (ax_t, ax_c) = plt.subplots(1, 2, figsize=(10, 4.6), sharey=True)
    styles = anytime_styles(list(entries), plt.rcParams["axes.prop_cycle"].by_key()["color"])
    for label, st in styles.items():
        e = entries[label]
        planned = len(e["manifest"]["goals"]) * len(e["manifest"]["seeds"])
        total = len(e["records"]) or planned  # a column still running counts over its recorded runs
        solved = _solved(e)
        ys = [0.0] + [(k + 1) / total for k in range(len(solved))] + [len(solved) / total]
        times = sorted(r["seconds"] for r in solved)
        ax_t.step([0.0] + [t / 60 for t in times] + [e["cap_s"] / 60], ys, where="post", color=st["color"], ls=st["ls"],
                  label=f"{st['name']} ({len(solved)}/{total}" + (f"; {total} of {planned} run)" if total < planned else ")"))
        curves = sorted(int(r["curves"]) for r in solved)
        ax_c.step([0] + curves + [max(curves + [_curve_end(e)])], ys, where="post", color=st["color"], ls=st["ls"])
    for n in REPORT_CURVES:
        ax_c.axvline(n, color="grey", ls=":", lw=0.8)
    ax_t.set_xlabel("wall time (min)")
    ax_c.set_xlabel("curves simulated")
    ax_t.set_ylabel("success rate")
    ax_t.set_ylim(0, 1.02)
    ax_t.set_xlim(left=0)
    ax_c.set_xlim(left=0)
    budgets = {label.split(", ", 1)[-1] for label in entries}
    within = f"; {next(iter(budgets))}" if len(budgets) == 1 else ""
    fig.suptitle(f"{set_name}: cumulative success vs wall time and vs curves (grey: {ONE_PROCESS_CURVES:,} "
                 f"and {PAPER_CURVES:,} curves{within})", fontsize=10)
    for ax in (ax_t, ax_c):
        ax.grid(alpha=0.3)
    rows = -(-len(entries) // 3)
    fig.legend(loc="lower center", ncol=3, fontsize=7, frameon=False)
    fig.tight_layout(rect=(0, 0.035 * rows + 0.02, 1, 1))
    try:
        pictures.save_fig(fig, path)
    finally:
        plt.close(fig)


def write_reports(out) -> dict:
    out = Path(out)
    collected = collect(out)  # every record, read once
    tab = table(out, collected)
    speedups = {b: {s: paired_speedups(cols) for s, cols in sets.items()} for b, sets in collected.items()}
    bd = breakdown_summary(collected)
    util.write_json(out / "table.json", {"table": tab, "paired_speedups": speedups, "breakdown": bd})
    util.write_text(out / "table.md", table_markdown(tab, speedups, bd))
    per_set: dict = {}
    for b, sets in collected.items():
        for s, cols in sets.items():
            per_set.setdefault(s, {}).update({f"{c}, {b}": e for c, e in cols.items()})
    for s, entries in per_set.items():
        anytime_plot(entries, s, out / f"anytime_{s}.png")
    return tab
