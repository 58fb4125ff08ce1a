"""Is a column's lead in runs solved beyond chance? For each set and seed of Table I's records
(8,000-curve budget), runs solved by each column, and for each pair of columns the two-sided
Fisher exact test's p on (solved, failed) — the probability, if both columns solved each run with
the same odds, of a split at least as uneven as the one recorded. Pure standard library.
With --columns, any columns of the records (say random,random+evidence: one executor under the two
searches), counted over the (goal, seed) runs that all of them have recorded, so that a column still
running is compared on the same runs.
With --searches (say reference,scored), each search is one arm: the paper's three executors'
columns under it, pooled over the (executor, goal, seed) runs that every search has recorded.
With --curves N, each arm also gets the median curves of its solved runs and how many it solved within
N curves, over the same runs.
Run from the repository root:
python results/eval-paper/fisher.py [--seeds 0] [--columns A,B | --searches A,B] [--curves 2500]"""
import argparse
import json
import statistics
from itertools import combinations
from math import comb
from pathlib import Path

RUNS = Path(__file__).resolve().parent / "runs"
BUDGET = "cap1800s_c8000"
COLUMNS = ("skills-C", "inverse", "random")


def fisher_p(a: int, n1: int, b: int, n2: int) -> float:
    """Two-sided Fisher exact test: a of n1 against b of n2; sums the tables at most as likely."""
    k, n = a + b, n1 + n2
    prob = [comb(n1, x) * comb(n2, k - x) / comb(n, k) for x in range(max(0, k - n2), min(n1, k) + 1)]
    seen = comb(n1, a) * comb(n2, b) / comb(n, k)
    return min(1.0, sum(q for q in prob if q <= seen * (1 + 1e-9)))


def _p(p: float) -> str:
    """Two decimals, or two significant figures below 0.01 (a p that small is not "0.00")."""
    return f"{p:.2f}" if p >= 0.01 else f"{p:.1e}"


def records(set_name: str, column: str, seeds: list[int]) -> dict:
    """{(goal, seed): curves to the goal, or None if unsolved} of one column's records at these seeds."""
    out = {}
    for s in seeds:
        for f in sorted((RUNS / set_name / column / BUDGET).glob(f"g*_s{s}.json")):
            if not f.name.endswith(".traj.json"):
                r = json.loads(f.read_text())
                out[r["goal"], r["seed"]] = r["curves"] if r["status"] == "solved" else None
    return out


def solved(set_name: str, column: str, seeds: list[int], runs=None) -> list:
    """Curves to the goal (None if unsolved) of each of one column's runs, over `runs` (goal, seed)
    pairs if given."""
    recs = records(set_name, column, seeds)
    return [recs[k] for k in (recs if runs is None else [k for k in runs if k in recs])]


def arm(curves: list, within: int | None) -> str:
    """Runs solved of runs, and with `within` the median curves of the solved ones and how many
    were solved within that many curves."""
    ok = [c for c in curves if c is not None]
    if within is None:
        return f"{len(ok)}/{len(curves)}"
    med = f"{statistics.median(ok):,.0f}" if ok else "-"
    return f"{len(ok)}/{len(curves)} (median {med} curves, {sum(c <= within for c in ok)} within {within:,})"


def line(arms: dict, within: int | None = None) -> str:
    """Each column's runs solved, then p for each pair of columns; with `within`, p again on the runs
    solved within that many curves (the same runs at a smaller budget)."""
    def pairs(budget):
        counts = {a: (sum(c is not None and c <= budget for c in cs), len(cs)) for a, cs in arms.items()}
        return ", ".join(f"{a} vs {b} p={_p(fisher_p(*counts[a], *counts[b]))}" for a, b in combinations(counts, 2))
    cols = ", ".join(f"{a} {arm(cs, within)}" for a, cs in arms.items())
    return f"{cols}; {pairs(float('inf'))}" + (f"; within {within:,}: {pairs(within)}" if within else "")


def column(executor: str, search: str) -> str:
    """A record folder's name: the executor alone under the reference search, else executor+search
    (evaluate.column_for's rule, spelled here so that this script needs only the standard library)."""
    return executor if search == "reference" else f"{executor}+{search}"


def searches_solved(set_name: str, searches: tuple, seeds: list[int], executors=COLUMNS) -> dict:
    """{search: curves of each run (None if unsolved)}, the executors (the paper's three) pooled, over
    the runs every search has."""
    recs = {(e, s): records(set_name, column(e, s), seeds) for e in executors for s in searches}
    return {s: [recs[e, s][run] for e in executors
                for run in sorted(set.intersection(*(set(recs[e, t]) for t in searches)))] for s in searches}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seeds", default="0", help="comma-separated seeds to pool (default 0)")
    ap.add_argument("--sets", default="3-easy,3-medium,3-hard,3-eval,4-eval")
    ap.add_argument("--columns", default=None, help="comma-separated columns, compared on the runs all of them have "
                    f"(default: {','.join(COLUMNS)}, each set only when complete)")
    ap.add_argument("--searches", default=None, help="comma-separated searches (reference, evidence, scored), "
                    f"each pooling {','.join(COLUMNS)} over the runs all of them have")
    ap.add_argument("--curves", type=int, default=None, metavar="N",
                    help="also each arm's median curves over its solved runs, and its runs solved within N curves")
    args = ap.parse_args()
    seeds = [int(s) for s in args.seeds.split(",")]
    if args.searches:
        arms = tuple(args.searches.split(","))
        print(f"seeds {seeds}; arms: {','.join(COLUMNS)} pooled; p: two-sided Fisher exact test on runs solved")
    else:
        arms = tuple(args.columns.split(",")) if args.columns else COLUMNS
        print(f"seeds {seeds}; p: two-sided Fisher exact test on runs solved")
    pooled = {a: [] for a in arms}
    for s in args.sets.split(","):
        if args.searches:
            runs = searches_solved(s, arms, seeds)
            skip = "no run that every search has" if not next(iter(runs.values())) else None
        else:
            common = set.intersection(*(set(records(s, c, seeds)) for c in arms)) if args.columns else None
            runs = {c: solved(s, c, seeds, common) for c in arms}
            complete = len({len(cs) for cs in runs.values()}) == 1 and all(runs.values())
            skip = None if complete else ("columns not complete at these seeds "
                                          f"{ {c: (sum(x is not None for x in cs), len(cs)) for c, cs in runs.items()} }")
        if skip:
            print(f"{s}: {skip}, skipped")
            continue
        for a, cs in runs.items():
            pooled[a] += cs
        print(f"{s}: {line(runs, args.curves)}")
    print(f"pooled: {line(pooled, args.curves)}")


if __name__ == "__main__":
    main()
