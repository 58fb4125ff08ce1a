"""A sweep's committed results: one small file per finished trial, and a table and a bar chart
that people can judge (mean and 95 % bootstrap interval over seeds).

`knot sweep FILE --results RESULTS` (default OUT/results; `results/sweeps` for the committed ones) keeps,
beside the run folder (`--out`, which holds the checkpoints and replay buffers and is never committed), `RESULTS/NAME/`:

    sweep.json              the validated sweep
    trials/KEY.json         one finished trial: key, params, metrics (training, skill evaluation,
                            `knot eval` per set), seconds, finished (UTC time it was recorded)
    trials/KEY.curve.json   its learning curve: every skill evaluation of training, in order, as
                            {level, step (curves into the level), curves (into the trial),
                            seconds, success_rate, episodes}
    table.md                per partition (or other setting): trials done, then for each eval
                            set and for skill-eval the mean and a 95 % percentile bootstrap
                            interval over seeds, and for partitions the paper's 3-medium figure
    table.json              the same numbers, and every trial's values
    success.png             the table as bars with the intervals as error bars

A trial whose KEY.json is here counts as finished when the sweep is rerun, even on a fresh clone
without the run folder: so a sweep longer than one sitting is finished by rerunning the same
command later. The trial's key ends with a hash of all its settings, so an edited sweep file makes
new trials and the old files are left out of the table.

The bootstrap: BOOT_RESAMPLES resamples of the seeds' values with replacement, drawn with the fixed
seed BOOT_SEED; the interval is the 2.5th and 97.5th percentiles of the resampled means.
"""
from __future__ import annotations

import json
import math
import time
from pathlib import Path

import numpy as np

import pictures
import util

BOOT_RESAMPLES = 10_000
BOOT_SEED = 0
BOOT_LEVEL = 0.95
# The paper's Table I, column 3-medium (success within 30 minutes) of each partition.
PAPER_3_MEDIUM = {"G": 0.28, "A": 0.28, "C": 0.44, "AC": 0.26}
SKILL = "skill-eval"  # the column of the skills' own success on their levels' fixed goals


def bootstrap_ci(values, resamples: int = BOOT_RESAMPLES, seed: int = BOOT_SEED, level: float = BOOT_LEVEL) -> dict:
    """{'n', 'mean', 'lo', 'hi'}: the mean of `values` and its percentile bootstrap interval
    (None for no values; one value gives a zero-width interval). Deterministic under `seed`."""
    x = np.asarray([v for v in values if v is not None], dtype=float)
    if x.size == 0:
        return {"n": 0, "mean": None, "lo": None, "hi": None}
    rng = np.random.default_rng(seed)
    means = x[rng.integers(0, x.size, size=(int(resamples), x.size))].mean(axis=1)
    tail = 100.0 * (1.0 - level) / 2.0
    lo, hi = np.percentile(means, [tail, 100.0 - tail])
    return {"n": int(x.size), "mean": float(x.mean()), "lo": float(lo), "hi": float(hi)}


# ---- the per-trial files ---------------------------------------------------------------------


def trial_path(results: Path, key: str) -> Path:
    return Path(results) / "trials" / f"{key}.json"


def curve_path(results: Path, key: str) -> Path:
    return Path(results) / "trials" / f"{key}.curve.json"


METRIC_COLUMNS = ("train_steps", "train_success_rate", "skill_eval_success_rate", "eval_success_rate", "eval_solved",
                  "eval_runs", "archive_states", "curves_per_s", "seconds")


def _number_or_none(x) -> bool:
    return x is None or (isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x))


def valid_result(res, key: str | None = None) -> bool:
    """A finished trial's result or record, whole: status ok, its key and params, and every number
    the tables read finite (a damaged file means the trial runs again, never a crash)."""
    if not (isinstance(res, dict) and res.get("status") == "ok" and isinstance(res.get("key"), str)
            and (key is None or res["key"] == key) and isinstance(res.get("params"), dict)
            and isinstance(res.get("metrics"), dict)):
        return False
    m = res["metrics"]
    by_set = m.get("eval_by_set")
    return (all(_number_or_none(m.get(k)) for k in METRIC_COLUMNS)
            and (by_set is None or (isinstance(by_set, dict) and all(
                isinstance(v, dict) and _number_or_none(v.get("success_rate")) for v in by_set.values()))))


def read_result(path, what: str = "trial result") -> dict | None:
    """A finished trial's result.json (or record), or None: missing, damaged or not finished."""
    if not Path(path).is_file():
        return None
    try:
        res = util.read_json(path, what)
    except (OSError, ValueError):
        return None
    return res if valid_result(res) else None


def read_record(results: Path, key: str) -> dict | None:
    """A finished trial's record, or None (missing, damaged, or not a finished trial)."""
    rec = read_result(trial_path(results, key), "trial record")
    return rec if rec is not None and rec["key"] == key else None


def _level_lines(train_dir: Path):
    """(level, [metrics.jsonl records]) of each level folder of a training run, by level."""
    dirs = sorted((d for d in Path(train_dir).glob("level*") if d.name[5:].isdigit()), key=lambda d: int(d.name[5:]))
    for d in dirs:
        lines = []
        p = d / "metrics.jsonl"
        text = util.read_bytes(p, "metrics log", util.MAX_METRICS_BYTES).decode("utf-8", "replace") if p.is_file() else ""
        for ln in text.splitlines():
            try:
                rec = json.loads(ln)
            except ValueError:
                continue
            if isinstance(rec, dict):  # a damaged line is skipped
                lines.append(rec)
        yield int(d.name[5:]), lines


def learning_curve(train_dir) -> list:
    """Training's skill evaluations of every level, in order (see the module docstring)."""
    points, base_curves, base_seconds = [], 0, 0.0
    for level, lines in _level_lines(Path(train_dir)):
        by_step = {}
        for rec in lines:
            if rec.get("kind") == "eval" and isinstance(rec.get("step"), int) and _number_or_none(rec.get("seconds")) \
                    and _number_or_none(rec.get("success_rate")):
                by_step[rec["step"]] = rec  # a resumed level may repeat one: keep the last
        for step, rec in sorted(by_step.items()):
            points.append({"level": level, "step": step, "curves": base_curves + step,
                           "seconds": base_seconds + float(rec.get("seconds") or 0.0),
                           "success_rate": float(rec.get("success_rate") or 0.0), "episodes": rec.get("episodes")})
        ends = [r for r in lines if r.get("kind") == "end" and isinstance(r.get("steps"), int)
                and _number_or_none(r.get("seconds"))]
        base_curves += int(ends[-1]["steps"]) if ends else max(by_step, default=0)
        base_seconds += float(ends[-1].get("seconds", 0.0)) if ends else 0.0
    return points


def publish(results: Path, trial_dir: Path) -> dict | None:
    """Copy a finished trial (its result.json in the run folder) into the results folder: the
    curve first, then the record, whose presence marks the trial as done. None if not finished."""
    res = read_result(Path(trial_dir) / "result.json")
    if res is None:
        return None
    util.write_json(curve_path(results, res["key"]), learning_curve(trial_dir / "train"))
    rec = {"key": res["key"], "status": "ok", "params": res["params"], "metrics": res["metrics"],
           "seconds": res.get("seconds"), "finished": res.get("finished")
           or time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())}
    util.write_json(trial_path(results, res["key"]), rec)
    return rec


# ---- the table --------------------------------------------------------------------------------


def _fmt(x) -> str:
    return "–" if x is None else format(x, "g") if isinstance(x, float) else str(x)


def _group_axes(grid: dict) -> list:
    """The axes that tell settings apart: every axis with several values but the seed."""
    axes = [a for a, vals in grid.items() if a != "seed" and len(vals) > 1]
    return axes or ["partition"]


def _values(rec: dict, sets: list) -> dict:
    """One trial's values per column: eval success on each set, and skill-eval success."""
    m = rec["metrics"]
    by_set = m.get("eval_by_set") or {}
    out = {s: (by_set.get(s) or {}).get("success_rate") for s in sets}
    out[SKILL] = m.get("skill_eval_success_rate")
    return out


def summarize(grid: dict, trials: list, records: dict, sets: list) -> dict:
    """The table's numbers. trials: [(key, params)] in sweep order; records: {key: record}."""
    axes = _group_axes(grid)
    columns = list(sets) + [SKILL]
    groups: dict = {}
    for key, params in trials:
        label = tuple(params[a] for a in axes)
        g = groups.setdefault(label, {"setting": dict(zip(axes, label)), "trials": 0, "keys": [], "seeds": [],
                                      "values": {c: [] for c in columns}})
        g["trials"] += 1
        if key in records:
            g["keys"].append(key)
            g["seeds"].append(params.get("seed"))
            for c, v in _values(records[key], sets).items():
                g["values"][c].append(v)
    rows = []
    for g in groups.values():
        g["stats"] = {c: bootstrap_ci(vs) for c, vs in g["values"].items()}
        if axes == ["partition"]:
            g["paper_3_medium"] = PAPER_3_MEDIUM.get(g["setting"]["partition"])
        rows.append(g)
    return {"axes": axes, "columns": columns, "groups": rows, "bootstrap": {
        "resamples": BOOT_RESAMPLES, "seed": BOOT_SEED, "level": BOOT_LEVEL, "interval": "percentile"}}


def _setting_label(setting: dict) -> str:
    return ", ".join(_fmt(v) if a in ("partition", "rewards") else f"{a}={_fmt(v)}" for a, v in setting.items())


def _cell(st: dict) -> str:
    if st["mean"] is None:
        return "–"
    return f"{100 * st['mean']:.0f} % [{100 * st['lo']:.0f}, {100 * st['hi']:.0f}]"


def table_markdown(name: str, summary: dict, caption: str = "") -> str:
    """The markdown table of `summarize`'s numbers."""
    paper = summary["axes"] == ["partition"]
    head = ["setting", "trials done"] + [f"eval {c}" if c != SKILL else SKILL for c in summary["columns"]]
    head += ["paper 3-medium (30 min)"] if paper else []
    lines = [f"Sweep {name}: success, mean over seeds [95 % bootstrap interval, "
             f"{BOOT_RESAMPLES:,} resamples, seed {BOOT_SEED}]", "",
             "| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for g in summary["groups"]:
        cells = [_setting_label(g["setting"]), f"{len(g['keys'])} of {g['trials']}"]
        cells += [_cell(g["stats"][c]) for c in summary["columns"]]
        if paper:
            cells.append("–" if g.get("paper_3_medium") is None else f"{100 * g['paper_3_medium']:.0f} %")
        lines.append("| " + " | ".join(cells) + " |")
    if caption:
        lines += ["", caption]
    return "\n".join(lines) + "\n"


def bar_chart(path, name: str, summary: dict) -> None:
    """success.png: one group of bars per setting, one bar per column, the intervals as error bars
    (and the paper's 3-medium figure as a hatched bar for partitions)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    groups, columns = summary["groups"], list(summary["columns"])
    paper = summary["axes"] == ["partition"]
    n = len(columns) + paper
    width = 0.8 / n
    fig, ax = plt.subplots(figsize=(max(5.0, 1.1 + 1.3 * len(groups) * n / 3), 3.6))
    x = np.arange(len(groups))
    for j, c in enumerate(columns):
        st = [g["stats"][c] for g in groups]
        mean = np.array([math.nan if s["mean"] is None else 100 * s["mean"] for s in st])
        err = np.array([[0.0 if s["mean"] is None else 100 * (s["mean"] - s["lo"]) for s in st],
                        [0.0 if s["mean"] is None else 100 * (s["hi"] - s["mean"]) for s in st]])
        ax.bar(x + (j - (n - 1) / 2) * width, np.nan_to_num(mean), width, yerr=err, capsize=3,
               label=f"eval {c}" if c != SKILL else SKILL)
    if paper:
        vals = [100 * (g.get("paper_3_medium") or 0.0) for g in groups]
        ax.bar(x + (n - 1 - (n - 1) / 2) * width, vals, width, color="white", edgecolor="0.3", hatch="//",
               label="paper 3-medium (30 min)")
    ax.set_xticks(x, [_setting_label(g["setting"]) for g in groups], fontsize=8)
    ax.set_ylabel("success (%)")
    ax.set_ylim(0, 100)
    ax.set_title(f"sweep {name}: mean over seeds, 95 % bootstrap interval", fontsize=9)
    ax.legend(fontsize=7, loc="upper right")
    fig.tight_layout()
    pictures.save_fig(fig, path)
    plt.close(fig)


def write_report(results: Path, name: str, grid: dict, trials: list, sets: list, caption: str = "") -> dict:
    """table.md, table.json and success.png in the results folder from the trial records there;
    trials: [(key, params)] of the sweep. Returns {'markdown', 'table', 'plot', 'summary'}."""
    results = Path(results)
    records = {k: r for k, _ in trials if (r := read_record(results, k)) is not None}
    summary = summarize(grid, trials, records, sets)
    md = table_markdown(name, summary, caption)
    util.write_text(results / "table.md", md)
    per_trial = [{"key": k, "params": p, **({"values": _values(records[k], sets)} if k in records else {})}
                 for k, p in trials]
    util.write_json(results / "table.json", {"name": name, **summary, "trials": per_trial})
    bar_chart(results / "success.png", name, summary)
    return {"markdown": md, "table": str(results / "table.md"), "plot": str(results / "success.png"),
            "summary": summary}
