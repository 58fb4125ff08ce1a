"""The searches side by side on the same runs: for each of the paper's three executors, and for the
three pooled, the share of the (goal, seed) runs that every search has recorded (Table I's records,
8,000-curve budget) that were solved within n curves, one step curve per search. The search reads
no budget, so the height at n is what a run given n curves would at least solve. Reads the
committed records only (seconds).

    python -m experiments.searches --seeds 7 --sets 3-medium,3-hard,3-eval,4-eval --searches reference,scored --out results/eval-paper/searches_s7.png
"""
import argparse
import importlib.util
import sys
from pathlib import Path

from pictures import _pyplot, save_fig

EXECUTORS = {"skills-C": "skills (C)", "inverse": "inverse model (TWISTED)", "random": "random curves"}
MARKS = (2500, 8000)  # the two budgets Table I reports
STYLES = {"reference": ("tab:grey", ":"), "evidence": ("tab:blue", "--"), "scored": ("tab:red", "-")}


def _fisher():
    """results/eval-paper/fisher.py, whose record reading (`records`, `column`) this plots from, so
    that the picture and the test count the same runs."""
    path = Path(__file__).resolve().parents[1] / "results" / "eval-paper" / "fisher.py"
    spec = importlib.util.spec_from_file_location("fisher", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def common_runs(sets: list, searches: list, seeds: list) -> dict:
    """{executor: {search: [curves or None, one per run every search has]}}."""
    return {e: {se: [c for s in sets for c in FISHER.searches_solved(s, searches, seeds, (e,))[se]] for se in searches}
            for e in EXECUTORS}


FISHER = _fisher()


def panel(ax, title: str, arms: dict) -> None:
    """One step curve per search: the share of the runs solved within n curves."""
    for se, cs in arms.items():
        ok = sorted(c for c in cs if c is not None)
        n = len(cs)
        color, ls = STYLES.get(se, ("tab:green", "-."))
        label = f"{se} search: {len(ok)}/{n}, {sum(c <= MARKS[0] for c in ok)} within {MARKS[0]:,}"
        ax.step([0] + ok + [MARKS[-1]], [0] + [(i + 1) / n for i in range(len(ok))] + [len(ok) / n], where="post",
                color=color, ls=ls, label=label)
    for m in MARKS:
        ax.axvline(m, color="grey", lw=0.8, ls=":")
    ax.set_title(f"{title} ({len(next(iter(arms.values())))} runs)", fontsize=10)
    ax.set_xlabel("curves simulated")
    ax.set_xlim(0, MARKS[-1] * 1.02)
    ax.set_ylim(0, 1.02)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, loc="upper left")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m experiments.searches", description=__doc__.split("\n\n")[0])
    ap.add_argument("--seeds", default="7", help="comma-separated seeds (default 7, the test split)")
    ap.add_argument("--sets", default="3-medium,3-hard,3-eval,4-eval", help="comma-separated sets, pooled")
    ap.add_argument("--searches", default="reference,scored", help="comma-separated searches, one curve each")
    ap.add_argument("--out", default="results/eval-paper/searches_s7.png", help="the PNG to write")
    a = ap.parse_args(argv)
    try:
        seeds = [int(s) for s in a.seeds.split(",")]
    except ValueError:
        print(f"error: --seeds {a.seeds!r}: not comma-separated integers", file=sys.stderr)
        return 2
    sets, searches = a.sets.split(","), a.searches.split(",")
    for s in sets:
        if not (FISHER.RUNS / s).is_dir():
            print(f"error: --sets: no records of {s!r} in Table I's records", file=sys.stderr)
            return 2
    runs = common_runs(sets, searches, seeds)
    if not any(next(iter(arms.values())) for arms in runs.values()):
        print(f"error: no run that every search of {a.searches!r} has recorded at seeds {a.seeds}", file=sys.stderr)
        return 2
    pooled = {se: [c for e in EXECUTORS for c in runs[e][se]] for se in searches}
    plt = _pyplot()
    fig, axes = plt.subplots(1, 4, figsize=(16, 4.2), sharey=True)
    for ax, (title, arms) in zip(axes, [("the three pooled", pooled)] + [(EXECUTORS[e], runs[e]) for e in EXECUTORS]):
        panel(ax, title, arms)
    axes[0].set_ylabel("share of the runs solved")
    fig.suptitle(f"{', '.join(sets)} at seed{'s' if len(seeds) > 1 else ''} {a.seeds}: runs solved within n curves, "
                 "over the runs every search has (grey: 2,500 and 8,000 curves)", fontsize=10)
    fig.tight_layout()
    try:
        save_fig(fig, Path(a.out))
    except OSError as e:
        print(f"error: --out {a.out}: {e.strerror or e}", file=sys.stderr)
        return 2
    finally:
        plt.close(fig)
    print(a.out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
