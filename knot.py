"""knot: the command line. Every command delegates to the module that owns the concept."""
from __future__ import annotations

import json
import sys

import click
from rich.console import Console

console = Console(stderr=True)


def emit_json(obj) -> None:
    """`--json`: one JSON object as the last line of stdout."""
    click.echo(json.dumps(obj, default=float))


def fail(msg: str, code: int = 2):
    """Bad input: a one-line error and a non-zero exit, never a traceback."""
    click.echo(f"error: {msg}", err=True)
    sys.exit(code)


def parse_duration(text: str) -> float:
    """`90s`, `10m`, `1h` or a bare number of seconds -> seconds."""
    t = str(text).strip().lower()
    mult = {"s": 1, "m": 60, "h": 3600}
    try:
        if t and t[-1] in mult:
            return float(t[:-1]) * mult[t[-1]]
        return float(t)
    except ValueError:
        raise click.BadParameter(f"bad duration {text!r}: use e.g. 90s, 10m or 1h")


@click.group(context_settings={"help_option_names": ["-h", "--help"]})
def cli():
    """knot: teach a simulated robot to tie knots with TWISTED-RL skills."""


@cli.group()
def bench():
    """Benchmarks that print the DESIGN §10 figures."""


# ---- rope simulator commands (rope_sim.py) ----

# ---- topology commands (topology.py) ----

# ---- SAC commands (sac.py) ----

# ---- skills commands (skills.py) ----

# ---- planner commands (planner.py) ----
def _planner_executor(name, policies):
    import planner

    try:
        return planner.make_executor(name, policies)
    except ValueError as e:
        fail(str(e))


@cli.command("tie")
@click.option("--target", required=True, help="a named target (see `knot targets`) or a P-data string")
@click.option("--policies", type=click.Path(), default=None, help="trained policies (default: shipped ones)")
@click.option("--executor", type=click.Choice(["skills", "random", "inverse"]), default="skills", show_default=True)
@click.option("--budget", default="30m", show_default=True, help="hard wall-clock limit, e.g. 90s, 10m, 1h")
@click.option("--seed", default=0, show_default=True, type=int)
@click.option("--out", type=click.Path(), default=None, help="output folder (default runs/tie/<target>_<executor>_s<seed>)")
@click.option("--gif", is_flag=True, help="also write an animation of the rope after each curve")
@click.option("--workers", default=None, type=int, help="simulator processes (default: all cores)")
@click.option("--json", "as_json", is_flag=True, help="print a JSON object as the last line")
def tie_cmd(target, policies, executor, budget, seed, out, gif, workers, as_json):
    """Tie a knot: plan in the high-level graph and execute the moves on the simulated rope.

    Writes trajectory.json (the curves from the straight rope and the P-data after each), strip.png
    and with --gif tie.gif.

    Example: knot tie --target overhand --executor random --budget 10m --seed 0
    """
    from pathlib import Path

    import planner

    try:
        label, goals = planner.resolve_goals(target)
    except ValueError as e:
        fail(str(e))
    budget_s = parse_duration(budget)
    ex = _planner_executor(executor, policies)
    out = Path(out) if out else Path("runs") / "tie" / f"{label.replace('/', '_')}_{executor}_s{seed}"
    console.log(f"tie {label} ({len(goals)} diagram(s)) with {ex.describe()}, budget {budget_s:.0f}s, seed {seed}")
    res = planner.tie(goals, ex, budget_s=budget_s, seed=seed, workers=workers, log=console.log, label=label)
    traj_path = out / "trajectory.json"
    planner.write_json_atomic(traj_path, res.trajectory)
    planner.draw_strip(res.trajectory, out / "strip.png")
    if gif:
        planner.draw_gif(res.trajectory, out / "tie.gif")
    msg = "solved" if res.success else "not solved"
    console.print(f"[bold]{msg}[/bold] in {res.seconds:.1f}s after {res.curves} curves; solution "
                  f"{len(res.trajectory['steps'])} curves; final {res.final_pdata.compact() or 'unknot'}; "
                  f"reached {res.stats['reached']}; wrote {out}")
    if as_json:
        emit_json({"success": res.success, "seconds": res.seconds, "curves": res.curves,
                   "solution_curves": len(res.trajectory["steps"]), "final_pdata": str(res.final_pdata),
                   "trajectory": str(traj_path)})


@cli.command("replay")
@click.argument("traj", type=click.Path())
@click.option("--points-out", type=click.Path(), default=None, help="save the final 22x3 rope points (.npy)")
@click.option("--json", "as_json", is_flag=True, help="print a JSON object as the last line")
def replay_cmd(traj, points_out, as_json):
    """Re-execute a trajectory in a fresh simulator and check its final P-data.

    Example: knot replay runs/tie/overhand_random_s0/trajectory.json --points-out final.npy
    """
    import os

    import numpy as np

    import planner

    try:
        t = planner.load_trajectory(traj)
        r = planner.replay(t)
    except ValueError as e:
        fail(str(e))
    if points_out:
        tmp = f"{points_out}.tmp{os.getpid()}.npy"
        np.save(tmp, r.points)
        os.replace(tmp, points_out)
    console.print(f"replayed {len(t['steps'])} curves: final {r.final_pdata.compact() or 'unknot'} "
                  f"{'matches' if r.matches else 'DOES NOT match'} the trajectory")
    if as_json:
        emit_json({"final_pdata": str(r.final_pdata), "matches": r.matches})
    if not r.matches:
        sys.exit(1)


@cli.command("eval")
@click.option("--set", "set_name", required=True, help="3-easy, 3-medium, 3-medium-1h, 3-hard, 3-eval, 4-eval, knots, overhand, figure8, ...")
@click.option("--seeds", default="0,7,42,101,324", show_default=True)
@click.option("--cap", default=None, help="wall-time cap per run (default: the set's, 30m or 60m)")
@click.option("--executor", type=click.Choice(["skills", "random", "inverse"]), default="skills", show_default=True)
@click.option("--policies", type=click.Path(), default=None, help="trained policies (default: shipped ones)")
@click.option("--out", type=click.Path(), default="runs/eval", show_default=True)
@click.option("--workers", default=None, type=int, help="simulator processes (default: all cores)")
@click.option("--json", "as_json", is_flag=True, help="print a JSON object as the last line")
def eval_cmd(set_name, seeds, cap, executor, policies, out, workers, as_json):
    """The evaluation protocol: every goal of a set × seeds, a cap per run; resumes where it stopped.

    Writes per-run JSON, table.md (Table I layout) and anytime_<set>.png under --out.

    Example: knot eval --set 3-easy --executor random --cap 5m --seeds 0,7
    """
    import evaluate

    try:
        seed_list = [int(s) for s in seeds.split(",") if s.strip()]
    except ValueError:
        fail(f"bad --seeds {seeds!r}: use e.g. 0,7,42")
    try:
        evaluate.set_goals(set_name)
    except ValueError as e:
        fail(str(e))
    ex = _planner_executor(executor, policies)
    summary = evaluate.run_eval(set_name, ex, out, seeds=seed_list, cap_s=parse_duration(cap) if cap else None,
                                workers=workers, log=console.log, policies=policies)
    tab = evaluate.table(out)
    from rich.table import Table

    cols = sorted({c for row in tab.values() for c in row})
    t = Table(title=f"success rate (Table I layout), {out}")
    t.add_column("set")
    for c in cols:
        t.add_column(c)
    for s in sorted(tab):
        t.add_row(s, *[f"{100 * tab[s][c]['success_rate']:.0f}% ({tab[s][c]['solved']}/{tab[s][c]['total']})"
                       if c in tab[s] else "–" for c in cols])
    console.print(t)
    med = summary["median_seconds_solved"]
    console.print(f"{set_name} / {summary['column']}: {summary['solved']}/{summary['total']} solved "
                  f"({100 * summary['success_rate']:.0f}%), median time per solve "
                  f"{'-' if med is None else f'{med:.1f}s'}, crashes {summary['crashes']}")
    if as_json:
        emit_json({"set": set_name, "success_rate": summary["success_rate"], "column": summary["column"],
                   "median_seconds_solved": med, "runs": summary["runs"]})


@cli.command("train-inverse")
@click.option("--samples", default=4000, show_default=True, type=int, help="transitions that add one crossing")
@click.option("--out", type=click.Path(), default="runs/inverse", show_default=True)
@click.option("--workers", default=None, type=int, help="simulator processes (default: all cores)")
@click.option("--seed", default=0, show_default=True, type=int)
@click.option("--epochs", default=300, show_default=True, type=int, help="at most; early stopping on validation")
@click.option("--json", "as_json", is_flag=True, help="print a JSON object as the last line")
def train_inverse_cmd(samples, out, workers, seed, epochs, as_json):
    """Collect random-curve transitions that add one crossing and train TWISTED's inverse model.

    Writes DIR/data.npz and DIR/inverse.pt (use it with --executor inverse --policies DIR).

    Example: knot train-inverse --samples 2000 --out runs/inverse
    """
    import os
    from pathlib import Path

    import numpy as np

    import planner
    from rope_sim import Pool

    if samples < 10:
        fail("--samples must be at least 10")
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    data_path = out / "data.npz"
    with Pool(workers) as pool:
        console.log(f"collecting {samples} transitions with {pool.workers} worker(s)")
        data = planner.collect_inverse_data(samples, pool, seed=seed, log=console.log)
    tmp = out / f".data.tmp{os.getpid()}.npz"
    np.savez(tmp, **data)
    os.replace(tmp, data_path)
    ckpt, info = planner.train_inverse(data, seed=seed, epochs=epochs, log=console.log)
    planner.save_inverse(ckpt, out / "inverse.pt")
    console.print(f"{info['samples']} samples ({int(data['curves_tried'])} curves tried), "
                  f"{info['train_rows']} training rows with symmetric images, val loss {info['val_loss']:.3f}; wrote {out}")
    if as_json:
        emit_json({"out": str(out), "samples": info["samples"], "val_loss": info["val_loss"],
                   "curves_tried": int(data["curves_tried"])})


# ---- sweep commands (sweeps/) ----


def main():
    cli()


if __name__ == "__main__":
    main()
