"""Which configurations of a goal's predecessor state make the last move? Each solved run given is
replayed (the same seed and curve budget, so it repeats curve for curve: checked), and every
configuration the search kept of a state one move from the goal is listed with simple features of
its planned move and whether it is the one the goal was reached from (the winner). For each
feature, the winner's percentile among the configurations the search tried for the last move
(0.5: the feature says nothing), and, since a hit ends the run (so the winner is tried last), its
percentile among the last fifth of them (at least 10), which takes out any drift over the run.

Features of a configuration for the move (the longest over its variants; distances in metres):
n_under (links of the move's under segment; for R1 its one segment), n_over, dmin (the closest
links of the two segments), zmax (the rope's highest point), extent (the rope's xy diagonal) and
end_dist (between the rope's ends).

    python -m experiments.configurations --runs 3-hard/aimed+evidence,3-medium/inverse+evidence,3-medium/skills-C+evidence --seed 0 --out results/landscape/configurations.json
"""
from __future__ import annotations

import argparse
import glob
import sys
import time

import numpy as np

import mdp
import planner
import util
from topology import parse_pdata

RECORDS = "results/eval-paper/runs"
BUDGET = "cap1800s_c8000"
FEATURES = ("n_under", "n_over", "dmin", "zmax", "extent", "end_dist")


def features(node: planner.Node, moves: list) -> dict:
    start = mdp.Start(node.snapshot, node.points, node.pdata)
    p = np.asarray(node.points)
    centre = 0.5 * (p[:-1, :2] + p[1:, :2])
    segs = [mdp.move_segments(start, m) for m in moves]
    ext = p[:, :2].max(0) - p[:, :2].min(0)
    return {"n_under": max(len(u) for _, u in segs), "n_over": max(len(o) for o, _ in segs),
            "dmin": float(min(np.linalg.norm(centre[o][:, None] - centre[u][None], axis=-1).min() for o, u in segs)),
            "zmax": float(p[:, 2].max()), "extent": float(np.hypot(*ext)), "end_dist": float(np.linalg.norm(p[0, :2] - p[-1, :2]))}


def replay(path: str, rec: dict) -> list[dict]:
    """The last-move configurations of one solved record's run (read from `path`), replayed."""
    executor = rec["column"].split("+")[0].replace("skills-C", "skills")
    search = rec.get("search", "reference")  # records from before the evidence search name none
    held = {}
    r = planner.tie([parse_pdata(g) for g in rec["goals"]], executor, budget_s=rec["cap_s"], seed=rec["seed"], workers=1,
                    max_curves=rec["max_curves"], cfg=planner.SearchConfig(search=search),
                    progress=lambda s: held.setdefault("search", s))
    if (r.success, r.curves) != (rec["success"], rec["curves"]):
        raise ValueError(f"{path}: the replay ended after {r.curves} curves, the record after {rec['curves']}")
    s = held["search"]
    rows = []
    for (src, dst), tried in s.config_evidence.tried.items():
        if dst not in s.plans.goals:
            continue
        moves = s.plans.moves(src, dst)
        for node in sorted(set(s._configs.get(src, [])) | set(tried)):
            b, h = tried.get(node, [0, 0])
            rows.append({"src": src.compact(), "node": node, "batches": b, "winner": h > 0,
                         **features(s.tree.nodes[node], moves)})
    return rows


def percentile(w: float, others: np.ndarray) -> float:
    return float(((others < w).sum() + 0.5 * (others == w).sum()) / max(len(others), 1))


def summarise(runs: dict) -> dict:
    out = {}
    for f in FEATURES:
        every, late = [], []
        for rows in runs.values():
            tried = sorted((r for r in rows if r["batches"] > 0), key=lambda r: r["node"])
            win = [r for r in tried if r["winner"]]
            others = [r for r in tried if not r["winner"]]
            if not win or not others:
                continue
            v = np.array([r[f] for r in others])
            every.append(percentile(win[0][f], v))
            late.append(percentile(win[0][f], v[-max(10, len(v) // 5):]))
        out[f] = {"runs": len(every), "winner_percentile": float(np.mean(every)), "among_the_last_fifth": float(np.mean(late)),
                  "per_run": [round(x, 3) for x in every]}
    pools = []
    for rows in runs.values():
        win = [r for r in rows if r["winner"]]
        if win:
            v = np.array([r["n_under"] for r in rows])
            pools.append({"winner": win[0]["n_under"], "pool_median": float(np.median(v)),
                          "pool_share_at_least": round(float((v >= win[0]["n_under"]).mean()), 3)})
    out["n_under_pools"] = pools
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m experiments.configurations", description=__doc__.split("\n\n")[0])
    ap.add_argument("--runs", required=True, help="comma-separated SET/COLUMN of Table I's records (8,000-curve budget)")
    ap.add_argument("--seed", type=int, default=0, help="the records' seed (0: the tuning split)")
    ap.add_argument("--cheapest", type=int, default=None, help="replay only this many solved records, those of fewest curves")
    ap.add_argument("--out", required=True, help="the JSON file to write")
    a = ap.parse_args(argv)
    t0 = time.time()
    try:
        out = util.check_out_file(a.out, "--out")
        recs = {}
        for sc in a.runs.split(","):
            found = sorted(p for p in glob.glob(f"{RECORDS}/{sc}/{BUDGET}/g*_s{a.seed}.json") if not p.endswith(".traj.json"))
            if not found:
                raise ValueError(f"--runs {sc}: no records at seed {a.seed} under {RECORDS}")
            recs.update((p, util.read_json(p, "eval record")) for p in found)
        paths = [p for p, r in recs.items() if r["status"] == "solved"]
        if a.cheapest is not None:
            paths = sorted(paths, key=lambda p: recs[p]["curves"])[:max(a.cheapest, 0)]
        runs = {}
        for i, p in enumerate(paths):
            runs[p] = replay(p, recs[p])
            print(f"{time.time() - t0:6.0f}s {i + 1}/{len(paths)} {p}: {len(runs[p])} configurations", file=sys.stderr, flush=True)
    except ValueError as e:
        print(f"error: {util.one_line(e)}", file=sys.stderr)
        return 2
    res = {"runs": a.runs, "seed": a.seed, "seconds": round(time.time() - t0, 1), "summary": summarise(runs), "configurations": runs}
    util.write_json(out, res)
    for f in FEATURES:
        s = res["summary"][f]
        print(f"{f:9s} the winner's percentile among the tried: {s['winner_percentile']:.2f} "
              f"(among the last fifth: {s['among_the_last_fifth']:.2f}) over {s['runs']} runs")
    return 0


if __name__ == "__main__":
    sys.exit(main())
