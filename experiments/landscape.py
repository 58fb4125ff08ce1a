"""The landscape of one move: from fixed starts, how often does a uniform curve aimed at the
requested move make it, with one hand and with a second hand holding a link?

From each start (a level's shipped skill-eval goals, `policies/levelK/goals.npz`, or the last-move
configurations that Table I's searches reached, `--last-move`), N curves are drawn uniformly in a
4-number action space written relative to the requested move's segments:

    a0 -> the grasped link, by its place along the over segment (for R1, its one segment);
    a1 -> the aim link, along the under segment (for R1, that segment's links at least 3 from the
          grasped one);
    a2 -> where past the aim link it lands, along the aim link's normal: -1 is mdp.AIM_REACH on
          the grasped link's side, +1 on the far side;
    a3 -> z_max, over rope_sim.Z_RANGE;

and the two-hand family adds a4, the held link, read as `mdp.held_link` reads it (21 equal shares
of the rope; a link within rope_sim.MIN_HOLD_GAP - 1 of the grasped one means no second hand).
Both families use the same a0..a3 (generators [level, 78, k], as the first landscape probe), so
each two-hand curve is a one-hand curve plus a held link (a4 from [level, 79, k]): the comparison
is paired. Counted per curve: a hit (stable, and the P-data is the move's target), a loss (fewer
crossings than the start), unstable.

    python -m experiments.landscape --level 1 --curves 192 --out results/landscape/level1.json
    python -m experiments.landscape --last-move 3-medium,3-hard --curves 24 --out results/landscape/last-move.json
"""
from __future__ import annotations

import argparse
import glob
import sys
import time

import numpy as np

import mdp
import rope_sim
import util

FAMILIES = ("one-hand", "two-hand")


def probe(pool, starts, n: int, seed_key: int, log=None) -> list[dict]:
    """starts: [(Start, [moves], target, label)]. For each, n curves of each family (the moves taken
    in turn); returns one row per start with per-family counts."""
    rows = []
    for k, (s, moves, target, label) in enumerate(starts):
        acts = np.random.default_rng([seed_key, 78, k]).uniform(-1, 1, (n, 4))
        a4 = np.random.default_rng([seed_key, 79, k]).uniform(-1, 1, n)
        segs = [mdp.move_segments(s, m) for m in moves]
        one = [mdp.aimed_curve(s.points, *segs[j % len(segs)], a) for j, a in enumerate(acts)]
        two = [mdp.aimed_curve(s.points, *segs[j % len(segs)], np.append(a, a4[j])) for j, a in enumerate(acts)]
        res = pool.run([(s.snapshot, c) for c in one + two])
        row = {"start": k, "label": label, "move_type": mdp.move_type(moves[0]), "crossings": int(s.pdata.n)}
        for f, curves, rs in (("one-hand", one, res[:n]), ("two-hand", two, res[n:])):
            got = [mdp.crossings(r.points)[0] if r.stable else None for r in rs]
            hit = [g == target for g in got]
            row[f] = {"hits": int(sum(hit)), "lost": int(sum(g is not None and g.n < s.pdata.n for g in got)),
                      "unstable": int(sum(g is None for g in got))}
            if f == "two-hand":
                held = [c.held is not None for c in curves]
                row[f]["held"] = int(sum(held))
                row[f]["hits_held"] = int(sum(h and x for h, x in zip(hit, held)))
        rows.append(row)
        if log and (k % 10 == 9 or k == len(starts) - 1):
            log(f"{k + 1}/{len(starts)} starts, " + ", ".join(
                f"{f} {sum(r[f]['hits'] for r in rows)} hits" for f in FAMILIES))
    return rows


def summary(rows: list[dict], n: int) -> dict:
    """Per family: starts with a hit, hit rate, loss rate, unstable rate; and per move type."""
    def fam(rs, f):
        curves = n * len(rs)
        out = {"starts": len(rs), "starts_with_a_hit": sum(r[f]["hits"] > 0 for r in rs),
               "hit_rate": sum(r[f]["hits"] for r in rs) / curves,
               "lost_rate": sum(r[f]["lost"] for r in rs) / curves,
               "unstable_rate": sum(r[f]["unstable"] for r in rs) / curves}
        if f == "two-hand":
            held = sum(r[f]["held"] for r in rs)
            out["held_share"] = held / curves
            out["hit_rate_held"] = sum(r[f]["hits_held"] for r in rs) / max(held, 1)
            out["hit_rate_none"] = (sum(r[f]["hits"] - r[f]["hits_held"] for r in rs)) / max(curves - held, 1)
        return out

    types = [t for t in mdp.MOVE_TYPES if any(r["move_type"] == t for r in rows)]
    return {f: {**fam(rows, f), "per_type": {t: fam([r for r in rows if r["move_type"] == t], f) for t in types}}
            for f in FAMILIES}


def level_starts(level: int, limit: int | None = None) -> list:
    import skill_eval

    goals = skill_eval.load_goals(f"policies/level{level}/goals.npz")[:limit]
    return [(s, [m], mdp.target_of(s.pdata, m), f"level{level}#{k}") for k, (s, m) in enumerate(goals)]


def last_move_starts(sets, per_goal: int, records: str = "results/eval-paper*") -> list:
    """The last-move configurations: each Table I trajectory of seed 0 (cap 1800 s, 8000 curves) of
    the goal, replayed from the straight rope; its last 2-crossing state one move from the goal is
    kept, at most per_goal a goal, the first in path order."""
    import evaluate
    import planner
    from topology import pdata_from_points

    sim, out = rope_sim.RopeSim(), []
    for set_name in sets:
        for i, (label, g) in enumerate(evaluate.set_goals(set_name)[0]):
            plans, found = planner.Plans(g), 0
            for path in sorted(glob.glob(f"{records}/runs/{set_name}/*/cap1800s_c8000/g{i:02d}_s0.traj.json")):
                last = None
                sim.reset()
                for st in util.read_json(path, "trajectory file")["steps"]:
                    r = sim.execute(rope_sim.Curve.from_list(st["curve"]))
                    if not r.stable:
                        break
                    p = pdata_from_points(r.points)
                    nexts = [t for t in plans.succ.get(p, []) if t in plans.goals]
                    if p.n == 2 and nexts:
                        last = (sim.snapshot(), np.asarray(r.points), nexts[0])
                if last is None:
                    continue
                snap, pts, goal = last
                s = mdp.Start(snap, pts)
                out.append((s, plans.moves(s.pdata, goal), goal, f"{label} c{found}"))
                found += 1
                if found >= per_goal:
                    break
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m experiments.landscape", description=__doc__.split("\n\n")[0])
    ap.add_argument("--level", type=int, default=None, help="probe this level's shipped skill-eval goals")
    ap.add_argument("--last-move", default=None, help="probe the last-move configurations of these sets (comma-separated)")
    ap.add_argument("--per-goal", type=int, default=3, help="with --last-move: configurations per goal")
    ap.add_argument("--curves", type=int, default=192, help="curves of each family per start")
    ap.add_argument("--starts", type=int, default=None, help="only the first this many starts (smoke runs)")
    ap.add_argument("--workers", type=int, default=1, help="rope worker processes")
    ap.add_argument("--out", required=True, help="the JSON file to write")
    a = ap.parse_args(argv)
    try:
        if (a.level is None) == (a.last_move is None):
            raise ValueError("give exactly one of --level and --last-move")
        if a.curves < 1 or a.workers < 1:
            raise ValueError(f"--curves {a.curves} and --workers {a.workers} must be >= 1")
        out = util.check_out_file(a.out, "--out")
        t0 = time.time()
        if a.level is not None:
            starts, key = level_starts(a.level, a.starts), a.level
        else:
            starts, key = last_move_starts(a.last_move.split(","), a.per_goal)[:a.starts], 100
        with rope_sim.Pool(a.workers) as pool:
            rows = probe(pool, starts, a.curves, key, log=lambda m: print(f"{time.time() - t0:6.0f}s {m}", file=sys.stderr, flush=True))
    except ValueError as e:
        print(f"error: {util.one_line(e)}", file=sys.stderr)
        return 2
    res = {"level": a.level, "last_move": a.last_move, "curves_per_start": a.curves, "workers": a.workers,
           "seconds": round(time.time() - t0, 1), "summary": summary(rows, a.curves), "rows": rows}
    util.write_json(out, res)
    for f, s in res["summary"].items():
        print(f"{f}: {s['starts_with_a_hit']}/{s['starts']} starts with a hit, hit rate {100 * s['hit_rate']:.2f} %, "
              f"lost {100 * s['lost_rate']:.1f} %, " + ", ".join(f"{t} {100 * v['hit_rate']:.2f} %" for t, v in s["per_type"].items()))
    return 0


if __name__ == "__main__":
    sys.exit(main())
