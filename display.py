"""What the CLI shows while long commands run (stderr), and its result lines and tables (stdout).

Each progress display is a context manager that yields a callback for the command's `progress=`
hook (`planner.tie`, `evaluate.run_eval`, `inverse.collect_inverse_data`, `train.train`); with
`quiet` the callback does nothing. On a terminal it is a few lines of at most 80 columns, every
field labelled, redrawn at most twice a second; on a pipe or a file it is one plain line every
PIPE_EVERY_S seconds. Either way the last frame, drawn as the display closes, shows the final
numbers. Results go to stdout (`OUT`: never wrapped off a terminal, so one result is one line);
the displays and the logs go to stderr (`ERR`: log lines carry the time, no source path).
"""
from __future__ import annotations

import sys
import time
from contextlib import contextmanager

from rich.console import Console
from rich.markup import escape
from rich.text import Text


class _LogConsole(Console):
    """stderr: `log` without rich's source path, and off a terminal one unwrapped line per message."""

    def log(self, *objects, sep=" ", **kw):
        if self.is_terminal:
            return super().log(*objects, sep=sep, **kw)
        kw.pop("log_locals", None), kw.pop("_stack_offset", None)
        self.print(time.strftime("[%X]"), *objects, sep=sep, soft_wrap=True, **kw)


def _tty(stream) -> bool:
    return stream is not None and stream.isatty()  # None: the descriptor is closed (`knot ... >&-`)


ERR = _LogConsole(stderr=True, log_path=False, soft_wrap=not _tty(sys.stderr))
OUT = Console(soft_wrap=True) if _tty(sys.stdout) else Console(soft_wrap=True, width=100_000)
REDRAW_S = 0.5  # a terminal display's redraws, at most
PIPE_EVERY_S = 30.0  # a plain progress line on a pipe, at most this often
WIDTH = 80  # a display line, at most


def log(msg) -> None:
    """A log line on stderr, shown as given: paths and names in it are never read as rich markup."""
    ERR.log(msg, markup=False, highlight=False, _stack_offset=2)


def plural(n, word: str, many: str | None = None) -> str:
    """`1 crossing`, `2 crossings`, `1,234 curves`."""
    return f"{n:,} {word if n == 1 else many or word + 's'}"


def _clock(seconds) -> str:
    if seconds is None or seconds != seconds or seconds == float("inf"):
        return "?"
    s = int(round(seconds))
    return f"{s // 3600}:{s % 3600 // 60:02d}:{s % 60:02d}"


def _bar(frac: float, width: int = 16) -> str:
    n = round(max(0.0, min(1.0, frac)) * width)
    return "━" * n + "╌" * (width - n)


def _times(elapsed: float, left) -> str:
    return f"elapsed {_clock(elapsed)}  left {_clock(left)}"


def _fit(line: str) -> str:
    return line if len(line) <= WIDTH else line[:WIDTH - 1] + "…"


class Display:
    """A progress display drawn by `render(display, *args) -> lines` from the latest callback's arguments."""

    def __init__(self, render, console: Console = ERR):
        self.render, self.console, self.args = render, console, None
        self.t0, self.drawn, self.live = time.monotonic(), 0.0, None

    def elapsed(self) -> float:
        return time.monotonic() - self.t0

    def __call__(self, *args):
        self.args = args
        now = time.monotonic()
        if now - self.drawn >= (REDRAW_S if self.console.is_terminal else PIPE_EVERY_S):
            self.drawn = now
            self._draw()

    def _draw(self):
        if self.args is None:
            return
        lines = [_fit(x) for x in self.render(self, *self.args)]
        if self.live is not None:
            self.live.update(Text("\n".join(lines), no_wrap=True, overflow="ellipsis"), refresh=True)
        else:
            self.console.print("  ".join(x.strip() for x in lines), soft_wrap=True, markup=False, highlight=False)

    @contextmanager
    def shown(self):
        if self.console.is_terminal:
            from rich.live import Live

            self.live = Live(Text(""), console=self.console, auto_refresh=False, transient=False)
            self.live.start()
        try:
            yield self
        finally:
            self._draw()  # the last frame: the final numbers
            if self.live is not None:
                self.live.stop()


@contextmanager
def _display(render, quiet: bool):
    if quiet:
        yield lambda *args: None
        return
    with Display(render).shown() as d:
        yield d


def _left(done: float, total: float, since: float, elapsed: float):
    """Time left at the rate of the work done since the display started (None: no rate yet)."""
    rate = (done - since) / elapsed if elapsed > 0 else 0.0
    return max(0.0, total - done) / rate if rate > 0 else None


def _tie_lines(label: str, budget_s: float, max_curves, d: Display, search):
    import planner

    info = planner.progress_info(search)
    frac, left = info["seconds"] / budget_s, max(0.0, budget_s - info["seconds"])
    if max_curves and info["curves"] / max_curves > frac:  # the curve budget binds first: its pace
        frac = info["curves"] / max_curves
        left = info["seconds"] * (1 - frac) / frac
    title = label if len(label) <= 16 else label[:15] + "…"
    head = f"tie {title} {_bar(frac)} {100 * min(frac, 1):3.0f}%  {_times(info['seconds'], left)} of {_clock(budget_s)}"
    return [head, "  " + _tie_stats(info, max_curves), f"  best state: {info['best']}"]


def _tie_stats(info: dict, max_curves=None) -> str:
    n = info["moves_left"]
    togo = "moves to go: ?" if n is None else "solved" if n == 0 else f"{plural(n, 'move')} to go"
    curves = plural(info["curves"], "curve") + (f" of {max_curves:,}" if max_curves else "")
    return f"{curves}, {plural(info['nodes'], 'node')}; best: {plural(info['best_crossings'], 'crossing')}, {togo}"


@contextmanager
def tie_progress(label: str, budget_s: float, quiet: bool = False, max_curves: int | None = None):
    """Progress of one `planner.tie`: the budget used (time, and curves under --max-curves), the
    curves simulated, the tree's size and the best state reached."""
    with _display(lambda d, search: _tie_lines(label, budget_s, max_curves, d, search), quiet) as d:
        yield d


def _eval_lines(set_name: str, column: str, start: list, d: Display, state: dict):
    if not start:
        start.append(state["done"])
    done, total = state["done"], state["total"]
    head = (f"eval {set_name if len(set_name) <= 14 else set_name[:13] + '…'} {_bar(done / max(total, 1))} "
            f"{done}/{total} runs  {_times(d.elapsed(), _left(done, total, start[0], d.elapsed()))}")
    lines = [head, f"  solved: {state['solved']} of {done} runs settled ({column})"]
    run = state.get("run")
    if run and done < total:
        lines.append(f"  running: {state['label']} seed {state['seed']}, {run['seconds']:.0f}s, "
                     f"{plural(run['curves'], 'curve')}, best {run['best']}")
    return lines


@contextmanager
def eval_progress(set_name: str, column: str, quiet: bool = False):
    """Progress of `evaluate.run_eval`: runs settled (solved so far), and the current run's time
    and curves."""
    start: list = []  # the runs settled when the display started (records found), for the time left
    with _display(lambda d, state: _eval_lines(set_name, column, start, d, state), quiet) as d:
        yield d


@contextmanager
def samples_progress(n_samples: int, quiet: bool = False):
    """Progress of `inverse.collect_inverse_data`: samples found of those asked for, curves tried."""
    def lines(d, samples, tried):
        return [f"collect {_bar(samples / n_samples)} {samples:,}/{n_samples:,} samples  "
                f"{_times(d.elapsed(), _left(samples, n_samples, 0, d.elapsed()))}",
                f"  random curves tried: {tried:,}"]

    with _display(lines, quiet) as d:
        yield d


@contextmanager
def train_progress(quiet: bool = False):
    """Progress of `train.train` (its `progress(state)` hook): real curves of --steps, the rates,
    each agent's rolling success, the last evaluation and the archive's size."""
    start: list = []  # the step the run started (or resumed) at, for the time left

    def lines(d, s):
        if not start:
            start.append(s["step"])
        head = (f"train {s['tag']} {_bar(s['step'] / s['steps'])} {s['step']:,}/{s['steps']:,} curves  "
                f"{_times(d.elapsed(), _left(s['step'], s['steps'], start[0], d.elapsed()))}")
        rolling = " ".join(f"{k} {v:.2f}" for k, v in sorted(s["rolling"].items())) or "-"
        last = "-" if s["eval"] is None else f"{s['eval']:.2f}"
        return [head, f"  {s['curves_per_s']:.1f} curves/s, {s['updates_per_s']:.0f} updates/s; archive: "
                      f"{plural(s['archive_states'], 'state')}",
                f"  success: rolling {rolling}; last eval {last}"]

    with _display(lines, quiet) as d:
        yield d


# ---------------------------------------------------------------------------------------------
# result tables (printed on stdout by the CLI)
# ---------------------------------------------------------------------------------------------
def skill_eval_table(res: dict, level: int):
    """The table of `skill_eval.skill_eval`'s result, and one line per executor and move type on what the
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

    t = Table(title=f"{escape(str(s['path']))}: {s['states']} states, {s['configurations']} configurations (cap {s['cap']})")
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
        t = Table(title=f"success rate (Table I layout) at {budget}, {escape(str(out))}")
        t.add_column("set")
        for c in cols:
            t.add_column(f"{escape(str(c))} ({budget})")
        for s in sorted(rows):
            t.add_row(escape(str(s)), *[_eval_cell(rows[s][c]) if c in rows[s] else "–" for c in cols])
        tables.append(t)
    return Group(*tables)


def _eval_cell(x: dict) -> str:
    at = "".join(f"\n{'≥' if v['lower_bound'] else ''}{100 * v['success_rate']:.0f}% at {int(n):,} curves"
                 for n, v in x.get("at_curves", {}).items())
    return f"{100 * x['success_rate']:.0f}% ({x['solved']}/{x['total']}){at}"


def eval_summary(summary: dict) -> str:
    """The last line of `knot eval`: one set, column and budget."""
    med = summary["median_seconds_solved"]
    return (f"{escape(str(summary['set']))} / {escape(str(summary['column']))} at {summary['budget']}: {summary['solved']}/{summary['total']} "
            f"solved ({100 * summary['success_rate']:.0f}%), median time per solve "
            f"{'-' if med is None else f'{med:.1f}s'}, crashes {summary['crashes']}")


def tie_result(res, out) -> str:
    """The result line of `knot tie` (rich markup)."""
    msg = "solved" if res.success else "not solved"
    return (f"[bold]{msg}[/bold] in {res.seconds:.1f}s after {res.curves} curves; solution "
            f"{len(res.trajectory['steps'])} curves; final {res.final_pdata.compact() or 'unknot'}; "
            f"reached {res.stats['reached']}; wrote {escape(str(out))}")


def tie_json(res, executor: str, traj_path) -> dict:
    """`knot tie --json`'s object."""
    return {"success": res.success, "executor": executor, "seconds": res.seconds, "curves": res.curves,
            "solution_curves": len(res.trajectory["steps"]), "final_pdata": str(res.final_pdata),
            "trajectory": str(traj_path), "max_curves": res.trajectory.get("max_curves")}


def train_result(res: dict) -> str:
    """The result line of `knot train` (rich markup)."""
    return (f"[bold]{escape(str(res['dir']))}[/]: {res['steps']:,} steps, eval success {res['success_rate']:.3f}, "
            f"{res['curves_per_s']:.1f} curves/s, {res['updates_per_s']:.1f} updates/s")


def inverse_result(info: dict, curves_tried: int, out) -> str:
    """The result line of `knot train-inverse`."""
    return (f"{info['samples']} samples ({curves_tried} curves tried), {info['train_rows']} training rows with "
            f"symmetric images, val loss {info['val_loss']:.3f} (link part {info['val_link_nll']:.3f} vs "
            f"{info['uniform_link_nll']:.3f} for a uniform link); wrote {escape(str(out))}")


def sweep_result(res: dict) -> str:
    """The last line of `knot sweep`."""
    return (f"results: {escape(str(res['csv']))}  ({res['ran']} run now, {res['resumed']} reused, {res['failed']} failed, "
            f"{res['interrupted']} interrupted, {res['seconds']:.0f}s)")
