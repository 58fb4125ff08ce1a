"""What the CLI shows while long commands run: rich progress displays on stderr.

Each display is a context manager that yields a callback for the command's `progress=` hook
(`planner.tie`, `evaluate.run_eval`, `inverse.collect_inverse_data`); with `quiet` the callback
does nothing. Redraws are throttled, so a callback made after every batch costs next to nothing.
Results and tables go to stdout; these displays and the logs go to stderr.
"""
from __future__ import annotations

import time
from contextlib import contextmanager

from rich.console import Console
from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn

ERR = Console(stderr=True)
REDRAW_S = 0.5


def _progress(*columns) -> Progress:
    return Progress(TextColumn("[bold]{task.description}"), BarColumn(), *columns, console=ERR, transient=False,
                    refresh_per_second=2)


def _throttled(update):
    last = [0.0]

    def call(*args):
        now = time.monotonic()
        if now - last[0] >= REDRAW_S:
            last[0] = now
            update(*args)

    return call


@contextmanager
def tie_progress(label: str, budget_s: float, quiet: bool = False):
    """Progress of one `planner.tie`: the budget used (with the time left as ETA), the curves
    simulated, the tree's size and the best state reached."""
    if quiet:
        yield lambda search: None
        return
    import planner

    prog = _progress(TimeElapsedColumn(), TextColumn("of {task.fields[budget]}"), TimeRemainingColumn(),
                     TextColumn("{task.fields[stats]}"))
    task = prog.add_task(f"tie {label}", total=budget_s, budget=_clock(budget_s), stats="")

    def update(search):
        info = planner.progress_info(search)
        prog.update(task, completed=min(info["seconds"], budget_s), stats=_tie_stats(info))

    with prog:
        yield _throttled(update)


def _tie_stats(info: dict) -> str:
    left = "?" if info["moves_left"] is None else info["moves_left"]
    return (f"{info['curves']} curves, {info['nodes']} nodes, best {info['best']} "
            f"({info['best_crossings']} crossings, {left} moves to go)")


def _clock(seconds: float) -> str:
    s = int(round(seconds))
    return f"{s // 3600}:{s % 3600 // 60:02d}:{s % 60:02d}"


@contextmanager
def eval_progress(set_name: str, column: str, quiet: bool = False):
    """Progress of `evaluate.run_eval`: runs settled (solved so far), and the current run's time
    and curves."""
    if quiet:
        yield lambda state: None
        return
    prog = _progress(TextColumn("{task.fields[runs]} runs"), TimeElapsedColumn(), TimeRemainingColumn(),
                     TextColumn("{task.fields[stats]}"))
    task = prog.add_task(f"eval {set_name} / {column}", total=None, runs="", stats="")

    def update(state):
        run = state.get("run")
        now = f" | {state['label']} seed {state['seed']}" + (
            f": {run['seconds']:.0f}s, {run['curves']} curves, best {run['best']}" if run else "")
        prog.update(task, total=state["total"], completed=state["done"], runs=f"{state['done']}/{state['total']}",
                    stats=f"{state['solved']} solved{now}")

    with prog:
        yield _throttled(update)


@contextmanager
def samples_progress(n_samples: int, quiet: bool = False):
    """Progress of `inverse.collect_inverse_data`: samples found of those asked for, curves tried."""
    if quiet:
        yield lambda samples, tried: None
        return
    prog = _progress(TextColumn("{task.completed:.0f}/{task.total:.0f} samples"), TimeElapsedColumn(),
                     TimeRemainingColumn(), TextColumn("{task.fields[stats]}"))
    task = prog.add_task("collect", total=n_samples, stats="")

    def update(samples, tried):
        prog.update(task, completed=samples, stats=f"{tried} curves tried")

    with prog:
        yield _throttled(update)


# ---------------------------------------------------------------------------------------------
# result tables (printed on stdout by the CLI)
# ---------------------------------------------------------------------------------------------
def skill_eval_table(res: dict, level: int):
    """The table of `evaluate.skill_eval`'s result, and one line per executor and move type on what the
    failed episodes did instead."""
    from rich.console import Group
    from rich.table import Table

    t = Table(title=f"level {level} goals ({res['episodes']} episodes, M={res['M']})")
    for col, just in (("executor", "left"), ("success", "right"), ("per move type", "left")):
        t.add_column(col, justify=just)
    names = [n for n in ("skills", "random", "inverse") if n in res and isinstance(res[n], dict)]
    runs = [(n, res[n]) for n in names] or [(res["executor"], res)]
    for name, r in runs:
        t.add_row(name, f"{r['success_rate']:.3f} ({r['successes']}/{r['episodes']})",
                  " ".join(f"{k} {v:.2f}" for k, v in r["per_move_type"].items()))
    lines = [f"{name}, failed {mtype}: " + ", ".join(f"{k} {v}" for k, v in kinds.items())
             for name, r in runs for mtype, kinds in r["failures"].items()]
    return Group(t, *lines)


def archive_table(s: dict):
    from rich.table import Table

    t = Table(title=f"{s['path']}: {s['states']} states, {s['configurations']} configurations (cap {s['cap']})")
    for col in ("crossings", "states", "configurations"):
        t.add_column(col, justify="right")
    for n, v in sorted(s["by_crossings"].items(), key=lambda kv: int(kv[0])):
        t.add_row(n, str(v["states"]), str(v["configurations"]))
    return t


def eval_table(tab: dict, out):
    """`evaluate.table(out)` as rich tables, one per budget: success per set and executor column,
    and at the reference curve budgets that budget allows."""
    from rich.console import Group
    from rich.table import Table

    tables = []
    for budget, rows in tab.items():
        cols = sorted({c for row in rows.values() for c in row})
        t = Table(title=f"success rate (Table I layout) at {budget}, {out}")
        t.add_column("set")
        for c in cols:
            t.add_column(f"{c} ({budget})")
        for s in sorted(rows):
            t.add_row(s, *[_eval_cell(rows[s][c]) if c in rows[s] else "–" for c in cols])
        tables.append(t)
    return Group(*tables)


def _eval_cell(x: dict) -> str:
    at = "".join(f"\n{'≥' if v['lower_bound'] else ''}{100 * v['success_rate']:.0f}% at {int(n):,} curves"
                 for n, v in x.get("at_curves", {}).items())
    return f"{100 * x['success_rate']:.0f}% ({x['solved']}/{x['total']}){at}"


def eval_summary(summary: dict) -> str:
    """The last line of `knot eval`: one set, column and budget."""
    med = summary["median_seconds_solved"]
    return (f"{summary['set']} / {summary['column']} at {summary['budget']}: {summary['solved']}/{summary['total']} "
            f"solved ({100 * summary['success_rate']:.0f}%), median time per solve "
            f"{'-' if med is None else f'{med:.1f}s'}, crashes {summary['crashes']}")


def tie_result(res, out) -> str:
    """The result line of `knot tie` (rich markup)."""
    msg = "solved" if res.success else "not solved"
    return (f"[bold]{msg}[/bold] in {res.seconds:.1f}s after {res.curves} curves; solution "
            f"{len(res.trajectory['steps'])} curves; final {res.final_pdata.compact() or 'unknot'}; "
            f"reached {res.stats['reached']}; wrote {out}")


def tie_json(res, executor: str, traj_path) -> dict:
    """`knot tie --json`'s object."""
    return {"success": res.success, "executor": executor, "seconds": res.seconds, "curves": res.curves,
            "solution_curves": len(res.trajectory["steps"]), "final_pdata": str(res.final_pdata),
            "trajectory": str(traj_path), "max_curves": res.trajectory.get("max_curves")}


def train_result(res: dict) -> str:
    """The result line of `knot train` (rich markup)."""
    return (f"[bold]{res['dir']}[/]: {res['steps']:,} steps, eval success {res['success_rate']:.3f}, "
            f"{res['curves_per_s']:.1f} curves/s, {res['updates_per_s']:.1f} updates/s")


def inverse_result(info: dict, curves_tried: int, out) -> str:
    """The result line of `knot train-inverse`."""
    return (f"{info['samples']} samples ({curves_tried} curves tried), {info['train_rows']} training rows with "
            f"symmetric images, val loss {info['val_loss']:.3f} (link part {info['val_link_nll']:.3f} vs "
            f"{info['uniform_link_nll']:.3f} for a uniform link); wrote {out}")


def sweep_result(res: dict) -> str:
    """The last line of `knot sweep`."""
    return (f"results: {res['csv']}  ({res['ran']} run now, {res['resumed']} reused, {res['failed']} failed, "
            f"{res['interrupted']} interrupted, {res['seconds']:.0f}s)")
