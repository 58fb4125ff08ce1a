"""knot: the command line. Every command delegates to the module that owns the concept."""
from __future__ import annotations

import json
import os
import signal
import sys

import click
from rich.markup import escape

import display
import util
from options import (CLUSTER_WORKERS, DEFAULT_SEARCH, DURATION, EXECUTORS, SEARCHES, SEED, SEEDS, WIDTHS, WORKERS,
                     ConfigCommand, FiniteRange, Parsed, apply_recipe, build_config)

console = display.ERR  # logs and progress: stderr
report = display.OUT  # results and tables: stdout, so that `knot targets | less` shows them


def emit_json(obj) -> None:
    """`--json`: one JSON object as the last line of stdout."""
    click.echo(json.dumps(obj, default=float))


def fail(msg: str, code: int = 2):
    """Bad input: a one-line error and a non-zero exit, never a traceback (the code stands even when
    stderr cannot take the line, e.g. on a full disk)."""
    try:
        click.echo(f"error: {' '.join(str(msg).split())}", err=True)
    except OSError:
        pass
    sys.exit(code)


def interrupted(how_to_resume: str):
    """Ctrl-C: one line saying how to resume, exit 130."""
    click.echo(f"interrupted: {how_to_resume}", err=True)
    sys.exit(130)


one_line = util.one_line


def _local_workers(workers, address) -> None:
    if workers is not None and address is None and workers > util.max_local_workers():
        fail(f"--workers {workers}: more than {util.max_local_workers()} (4 x the {util.usable_cpus()} cores this "
             "process may use); use --address to run more on a cluster")


def _checked(check, *args):
    """One of util's checks (check_out_dir, check_out_file, check_address), bad input as one line, exit 2."""
    try:
        return check(*args)
    except util.BadInput as e:
        fail(str(e))


def _address(address):
    """--address, checked before anything starts."""
    if address is not None:
        try:
            util.check_address(address)
        except util.BadInput as e:
            fail(f"--address {e}")
    return address


NOT_REACHED = 3  # the exit code of a run that did not reach its goal (see `knot --help`)


@click.group(context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(package_name="knot", prog_name="knot", message="%(prog)s %(version)s")
def cli():
    """knot: teach a simulated robot to tie knots with TWISTED-RL skills.

    \b
    Exit codes:
      0    done
      1    internal error (a bug: set KNOT_TRACEBACK=1 for the traceback)
      2    bad input: one line on stderr naming the value or file
      3    ran to the end without reaching its goal: `tie` not solved within --budget,
           `eval` with a crashed run, `replay` ending in another state than its trajectory,
           `sweep` with a failed trial, `train` stopped by --max-time before --steps
      4    the machine's state: a full disk or quota (no half-written file left), a closed stdout
      130  interrupted (Ctrl-C): a line on stderr says how to resume
    Results and tables go to stdout; logs and progress go to stderr.
    """


@cli.group()
def bench():
    """Benchmarks that measure knot's performance figures against their targets (bench.py)."""


# ---- rope simulator commands (rope_sim.py) ----
@bench.command("sim")
@click.option("--curves", default=200, show_default=True, type=click.IntRange(min=10),
              help="random curves for the timing, overlap and scaling passes, and mirrored pairs for the reversal test")
@click.option("--workers", default=2, show_default=True, type=Parsed("integer", util.parse_workers, lo=2), help="workers for the scaling figure")
@click.option("--seed", default=0, show_default=True, type=SEED)
@click.option("--json", "as_json", is_flag=True, help="print the figures as one JSON object (last line)")
def bench_sim_cmd(curves, workers, seed, as_json):
    """The rope simulator's performance figures, measured in one run, against their targets.

    ms_per_curve (target <= 25) and steps_per_curve are medians over random curves from states
    reached by short random walks (one process); overhead_ratio (<= 1.3) = curve wall / (steps x
    bare mj_step time on states probed from the same curves); scaling_2_workers (>= 1.8) = curves/s
    with WORKERS processes over 1; max_overlap_mm (<= 3) = worst overlap of non-adjacent capsules over
    every step; reversal_agreement (>= 0.95) = share of mirrored pairs from the straight rope that give
    reversed diagrams. Beside them, ms_per_curve_two_hand: the same curves with a second hand holding
    a link, timed interleaved with the one-hand curve, and the held link's drift from its place.
    Timings need an otherwise idle machine.

    Example: knot bench sim --curves 200 --json
    """
    import bench as bench_mod

    fig = bench_mod.bench_sim(curves=curves, seed=seed, workers=workers, log=lambda msg: display.log(msg))
    report.print(bench_mod.sim_report(fig))
    if as_json:
        emit_json(fig)


# ---- topology commands (topology.py) ----
def _topo_state_dict(p, d, k) -> dict:
    return {"pdata": str(p), "compact": p.compact(), "crossings": p.n, "knot": k.name,
            "chirality": k.chirality, "ambiguous": k.ambiguous, "jones": k.jones,
            "ends_share_face": d.ends_share_face, "faces": len(d.faces)}


@cli.command("targets")
@click.option("--json", "as_json", is_flag=True, help="print one JSON object as the last line")
def targets_cmd(as_json):
    """List the named targets (computed from knot types) and their diagrams.

    Example: knot targets --json
    """
    import knots

    t = knots.named_targets()
    if as_json:
        out = {name: [str(p) for p in ps] for name, ps in t.items()}
        out["counts"] = {name: len(ps) for name, ps in t.items()}
        emit_json(out)
        return
    from rich.table import Table
    tab = Table(title="named targets")
    tab.add_column("name")
    tab.add_column("diagrams", justify="right")
    tab.add_column("P-data (compact)")
    for name, ps in t.items():
        tab.add_row(name, str(len(ps)), "\n".join(p.compact() or "(no crossings)" for p in ps))
    report.print(tab)


MAX_SHOW_CROSSINGS = 1000  # a diagram with more is refused by `knot show`
MAX_DRAWN_CROSSINGS = 40  # ... and the schematic picture of one with more (its layout would take minutes)


@cli.command("show")
@click.option("--pdata", "pdata_text", default=None, help="a P-data string ('1: U 4 -\\n2: ...' or 1U4-_2U5+)")
@click.option("--points", "points_file", default=None,
              help="a .npy file of rope points, (N+1) x 3 (22 x 3 for our rope; at most 1,000 points)")
@click.option("--png", "png_out", default=None, type=click.Path(dir_okay=False), help="write a picture here")
@click.option("--json", "as_json", is_flag=True, help="print one JSON object as the last line")
def show_cmd(pdata_text, points_file, png_out, as_json):
    """Show a state: P-data, crossings, knot type (and a PNG picture).

    With --points the picture is the top view of the rope; with --pdata it is a schematic
    planar layout of the diagram (not the rope's geometry).

    Example: knot show --pdata '1U4-_2U5+_3O6+_4O1-_5O2+_6U3+' --png state.png --json
    """
    import knots
    import pictures
    import topology

    if (pdata_text is None) == (points_file is None):
        fail("give exactly one of --pdata or --points")
    if png_out:
        _checked(util.check_out_file, png_out, "--png")
        if util.is_stdout(png_out) and as_json:
            fail("--png - and --json both write to stdout: give --png a file name, or leave out --json")
        if points_file is not None and util.same_file(png_out, points_file):
            fail(f"--png {png_out}: is the --points file itself; give another name")
    params = None
    if points_file is not None:
        try:
            pts = topology.load_points(points_file, file=util.open_input(points_file, "points file", topology.MAX_POINTS_FILE_BYTES))
            p, params = topology.crossings_from_points(pts)
        except ValueError as e:
            fail(one_line(e))
    else:
        try:
            p = topology.parse_pdata(pdata_text)
        except ValueError as e:
            shown = pdata_text if len(pdata_text) <= 60 else pdata_text[:57] + "..."
            fail(f"--pdata {shown!r}: {one_line(e)}")
    if p.n > MAX_SHOW_CROSSINGS:
        fail(f"{points_file or '--pdata'}: {p.n:,} crossings, more than the {MAX_SHOW_CROSSINGS:,} knot show reads")
    if png_out and points_file is None and p.n > MAX_DRAWN_CROSSINGS:
        fail(f"--pdata: {p.n:,} crossings, more than the {MAX_DRAWN_CROSSINGS} whose schematic picture knot draws; "
             "leave out --png")
    d = topology.Diagram(p)
    k = knots.knot_type(p)
    out = _topo_state_dict(p, d, k)
    if params is not None:
        out["passage_params"] = [round(float(x), 6) for x in params]
    if png_out:
        try:
            if points_file is not None:
                pictures.draw_points(pts, png_out)
            else:
                pictures.draw_pdata(p, png_out)
        except OSError as e:
            fail(f"cannot write {png_out}: {e.strerror or e}")
        out["png"] = png_out
    if as_json:
        emit_json(out)
        return
    kn = k.name + (f" ({k.chirality})" if k.chirality else "") + ("  [ambiguous: over|under closure]" if k.ambiguous else "")
    text = console if png_out and util.is_stdout(png_out) else report  # a picture on stdout comes alone
    text.print(f"[bold]{display.plural(p.n, 'crossing')}[/bold], closure {escape(kn)}, Jones {k.jones}")
    text.print(f"ends {'share a face' if d.ends_share_face else 'lie in different faces'}; {len(d.faces)} faces")
    click.echo(str(p) if p.n else "(no crossings)", err=text is console)
    if png_out:
        text.print(f"picture: {escape(png_out)}")


@cli.command("graph")
@click.option("--max-crossings", type=click.IntRange(0, 5), default=4, show_default=True,
              help="largest crossing count (5: 130,304 states, about 30 s and 1 GB)")
@click.option("--list", "list_states", is_flag=True, help="also list every state's P-data")
@click.option("--reference", is_flag=True, help="the reference (TWISTED) move set instead of the complete one")
@click.option("--json", "as_json", is_flag=True, help="print one JSON object as the last line")
def graph_cmd(max_crossings, list_states, reference, as_json):
    """Enumerate the high-level graph of diagrams reachable from the unknot.

    Example: knot graph --max-crossings 4 --json
    """
    import time
    import topology

    t0 = time.perf_counter()
    G = topology.build_graph(max_crossings, complete=not reference)
    secs = time.perf_counter() - t0
    counts = topology.graph_counts(G)
    by_kind = {"R1": 0, "R2": 0, "Cross": 0}
    for _, _, mv in G.edges(data="moves"):
        for m in mv:
            by_kind[m.kind] += 1
    out = {"max_crossings": max_crossings, "move_set": "reference" if reference else "complete",
           "counts": {str(n): c for n, c in counts.items()}, "n_states": G.number_of_nodes(),
           "edges": G.number_of_edges(), "moves": by_kind, "seconds": round(secs, 3)}
    if list_states:
        out["states"] = [str(p) for p in sorted(G.nodes, key=lambda q: (q.n, str(q)))]
        if not as_json:
            for s in out["states"]:
                click.echo(s.replace("\n", "  ") if s else "(no crossings)")
    if as_json:
        emit_json(out)
        return
    report.print(f"{out['move_set']} move set, up to {display.plural(max_crossings, 'crossing')}, built in {secs:.2f} s")
    for n, c in counts.items():
        report.print(f"  {display.plural(int(n), 'crossing')}: {display.plural(c, 'state')}")
    report.print(f"  {G.number_of_nodes()} states, {G.number_of_edges()} edges "
                  f"({by_kind['R1']} R1, {by_kind['R2']} R2, {by_kind['Cross']} Cross moves)")


@bench.command("topology")
@click.option("--seconds", default=2.0, show_default=True, type=FiniteRange(0.1, 60),
              help="time spent measuring P-data conversions")
@click.option("--json", "as_json", is_flag=True, help="print one JSON object as the last line")
def bench_topology(seconds, as_json):
    """P-data conversions per second (22 points; target >= 20,000) and the graph build time to 4
    crossings (target <= 10 s).

    Example: knot bench topology --json
    """
    import bench as bench_mod

    out = bench_mod.bench_topology(seconds)
    if as_json:
        emit_json(out)
        return
    for line in bench_mod.topology_report(out):
        report.print(line)


# ---- SAC commands (sac.py) ----
@bench.command("sac")
@click.option("--steps", default=8000, show_default=True, type=click.IntRange(min=200), help="env steps per run")
@click.option("--seeds", default="0,1,2", show_default=True, type=SEEDS, help="comma-separated seeds")
@click.option("--lr", default=1e-3, show_default=True, type=FiniteRange(min=0, min_open=True),
              help="learning rate of both (rl-zoo Pendulum setting)")
@click.option("--hidden", default="256,256", show_default=True, type=WIDTHS, help="hidden widths of both")
@click.option("--threads", default=1, show_default=True, type=click.IntRange(1, 256), help="torch threads")
@click.option("--rope-obs", default=115, show_default=True, type=click.IntRange(1, 10_000),  # = mdp.OBS_DIM
              help="observation size for the updates/s figure (mdp.OBS_DIM: 66 rope coordinates + the 49-number move encoding)")
@click.option("--update-rounds", default=12, show_default=True, type=click.IntRange(min=1),
              help="alternating timing bursts of 40 updates per contestant")
@click.option("--no-sb3", is_flag=True, help="our SAC only (no comparison, no updates/s)")
@click.option("--sequential-update", is_flag=True, help="train ours with SB3's update order (critic step first)")
@click.option("--json", "as_json", is_flag=True, help="print one JSON object as the last line")
def bench_sac(steps, seeds, lr, hidden, threads, rope_obs, update_rounds, no_sb3, sequential_update, as_json):
    """Our SAC vs Stable-Baselines3's on Pendulum-v1, and updates/s at the rope size.

    Same env steps, seeds, network, lr, batch 256, gamma, tau, learning_starts and one update per
    env step for both; each evaluated on 10 deterministic episodes.  Targets: our mean return >=
    SB3's in less wall time, and >= 2x SB3's updates/s.  Takes about 6 min per seed pair on one
    idle core (SB3 ~113 s per run); needs the test extra (stable-baselines3) unless --no-sb3.
    Example: knot bench sac --json
    """
    import bench as bench_mod

    try:
        res = bench_mod.bench_sac(steps, seeds, lr, hidden, threads, rope_obs, update_rounds, no_sb3,
                                  sequential_update, log=display.log)
    except util.BadInput as e:  # stable-baselines3 missing: one line, exit 2
        fail(one_line(e))
    for item in bench_mod.sac_report(res):
        report.print(item)
    if as_json:
        emit_json(res)


@bench.command("train")
@click.option("--steps", default=1500, show_default=True, type=click.IntRange(100, 10**6), help="curves a loop")
@click.option("--workers", default=2, show_default=True, type=WORKERS, help="rope processes")
@click.option("--seed", default=0, show_default=True, type=SEED)
@click.option("--json", "as_json", is_flag=True, help="print one JSON object as the last line")
def bench_train_cmd(steps, workers, seed, as_json):
    """Training's loop, sequential and overlapped (--staleness 0, 1), in one run: curves/s, updates/s,
    the learner's idle share; and the rope alone (the G0 recipe, no prior data; a temporary folder).
    Example: knot bench train --json"""
    import bench as bench_mod

    res = bench_mod.bench_train(steps, workers, seed, log=display.log)
    for item in bench_mod.train_report(res):
        report.print(item)
    if as_json:
        emit_json(res)


# ---- skills commands (train.py, skills.py, skill_eval.py) ----
# `knot train`'s settings are options generated from train.TrainConfig and sac.SACConfig (options.py).


def _train_classes():
    import sac
    import train

    return train.TrainConfig, sac.SACConfig


@cli.command("train", cls=ConfigCommand, config_classes=lambda: _train_classes())
@click.option("--partition", type=click.Choice(["G", "A", "C", "AC"]), default="C", show_default=True,
              help="How transitions are split among agents: G one agent, A by move type, C by crossings, AC both.")
@click.option("--level", type=click.IntRange(0, 10), default=0, show_default=True,
              help="Curriculum level: source states with this many crossings (C, AC) or up to it (G, A).")
@click.option("--steps", type=click.IntRange(min=1), default=20000, show_default=True,
              help="Real curves to train for (in total, with --resume).")
@click.option("--workers", type=CLUSTER_WORKERS, default=1, show_default=True,
              help="Simulator worker processes (at most 4 per core; with --address, Ray actors).")
@click.option("--seed", type=SEED, default=0, show_default=True)
@click.option("--config", "recipe", default=None, metavar="FILE",
              help="A recipe (recipes/*.yaml, or a shipped one's bare name): its partition, level and settings; "
                   "options given on the command line override it.")
@click.option("--out", default=None,
              help="Policies folder (default runs/skills-PARTITION); the level writes OUT/levelK/.")
@click.option("--resume", is_flag=True, help="Continue OUT/levelK/checkpoint.pt.")
@click.option("--force", is_flag=True, help="Clear a non-empty OUT/levelK/ first (without it such a folder is refused).")
@click.option("--archive", default=None,
              help="Archive .npz to start from (default: level 0 builds one, level k reads OUT/level{k-1}/archive.npz).")
@click.option("--max-time", type=DURATION, default=None,
              help="Stop (saving) after this wall time, e.g. 55m (exit code 3 if --steps were not reached).")
@click.option("--quiet", is_flag=True, help="No progress display.")
@click.option("--address", default=None, help="Run the --workers rope workers as Ray actors on this existing cluster.")
@click.option("--json", "as_json", is_flag=True, help="Print a JSON summary as the last line.")
def train_cmd(partition, level, steps, workers, seed, recipe, out, resume, force, archive, max_time, quiet, address,
              as_json, **settings):
    """Train TWISTED-RL skills (SAC, multi-step episodes, hindsight) for one curriculum level.

    Every option from --M on is a field of train.TrainConfig or sac.SACConfig, with its default
    (or, with --config, the recipe's value).

    Example: knot train --config recipes/skills-C-level0.yaml --steps 20000 --out runs/skills-C
    """
    import train

    tcls, scls = _train_classes()
    if recipe is not None:
        partition, level = apply_recipe(_checked(train.load_recipe, recipe), settings, partition, level)
    _local_workers(workers, _address(address))
    out = f"runs/skills-{partition}" if out is None else out
    _checked(util.check_out_dir, out)
    run_dir = _checked(train.check_run_dir, out, level, resume, force, {"--archive": archive, "--config": recipe})
    try:
        cfg, sac_cfg = build_config(tcls, settings), build_config(scls, settings).validate()
        train.check_args(partition, level, steps, workers, cfg)
        util.clear_dir(run_dir) if force else None
        pool = _make_pool(workers, address) if address else None
        try:
            with display.train_progress(quiet) as progress:
                res = train.train(partition, level, steps, workers, seed, out, resume, archive, cfg, sac_cfg,
                                  progress=progress, max_seconds=max_time, pool=pool, recipe=recipe)
        finally:
            if pool is not None:
                pool.close()
    except (ValueError, KeyError, FileNotFoundError, TypeError) as e:
        fail(one_line(e))
    report.print(display.train_result(res))
    if as_json:
        emit_json(res)
    if res.get("interrupted"):
        interrupted(f"checkpoint saved in {res['dir']}; continue with the same command and --resume")
    if res["steps"] < steps:
        console.print(f"stopped by --max-time at {res['steps']} of {steps} steps; continue with --resume")
        sys.exit(NOT_REACHED)


@cli.command("skill-eval")
@click.option("--policies", default="shipped", show_default=True,
              help="A `knot train` output folder (or one of its level folders), or `shipped`: the skills that ship with knot.")
@click.option("--level", type=click.IntRange(0, 100), default=0, show_default=True)
@click.option("--episodes", type=click.IntRange(1, 100_000), default=100, show_default=True,
              help="Goals in the fixed set (one episode each).")
@click.option("--executor", type=click.Choice(["skills", "random", "inverse", "both", "all"]), default="skills",
              show_default=True, help="both: skills and random curves; all: skills, random curves and the inverse model")
@click.option("--inverse", "inverse_path", type=click.Path(dir_okay=False), default=None,
              help="the inverse model for --executor inverse/all (default: the shipped policies/inverse.pt)")
@click.option("--workers", type=WORKERS, default=1, show_default=True, help="Simulator worker processes.")
@click.option("--stochastic", is_flag=True, help="Sample skill actions instead of the deterministic mean.")
@click.option("--which", type=click.Choice(["best", "last"]), default="best", show_default=True)
@click.option("--json", "as_json", is_flag=True, help="Print the result as JSON on the last line.")
def skill_eval_cmd(policies, level, episodes, executor, inverse_path, workers, stochastic, which, as_json):
    """Success rate of trained skills, random curves or the inverse model (same M) on a level's fixed goals.

    The goals come from the level's start archive (a `knot train` folder) or from the goal set
    shipped beside the policies (levelK/goals.npz), so the default checks the shipped skills.

    Example: knot skill-eval --policies runs/skills-C --level 0 --episodes 200 --executor both --json
    """
    import planner
    import skill_eval

    policies = _policies(policies) or planner.DEFAULT_POLICIES
    if not os.path.isdir(policies):
        fail(f"--policies {policies}: no such folder (`shipped` names the skills that ship with knot)")
    try:
        res = skill_eval.skill_eval(policies, level, episodes, executor, workers, deterministic=not stochastic,
                                    which=which, inverse_path=inverse_path)
    except (ValueError, KeyError, FileNotFoundError) as e:
        fail(one_line(e))
    report.print(display.skill_eval_table(res, level))
    if as_json:
        emit_json(res)


@cli.command("export-policies")
@click.argument("src", type=click.Path(exists=True, file_okay=False))
@click.argument("dst")
@click.option("--which", type=click.Choice(["best", "last"]), default="best", show_default=True)
@click.option("--force", is_flag=True, help="Write into a non-empty DST (its other levels are kept).")
@click.option("--json", "as_json", is_flag=True, help="Print the manifest as JSON on the last line.")
def export_policies_cmd(src, dst, which, force, as_json):
    """Write a trained run's actors as a small policies folder (what ships in policies/).

    DST/MANIFEST.json is written from the level folders DST then holds.

    Example: knot export-policies runs/skills-C runs/policies-C
    """
    import skill_eval

    _checked(util.check_out_dir, dst, "DST")
    s, t = os.path.realpath(src), os.path.realpath(dst)
    if s == t or (util.within(s, t) and os.path.relpath(t, s).startswith("level")):
        fail(f"DST {dst}: is SRC {src} or one of its level folders, which the export would overwrite; "
             "export into another folder")
    try:
        m = skill_eval.export_policies(src, dst, which, force=force)
    except (ValueError, KeyError, FileNotFoundError) as e:
        fail(one_line(e))
    for name, lv in m["levels"].items():
        report.print(f"{escape(name)}: {', '.join(f'{k} ({b / 1e3:.0f} kB)' for k, b in lv['bytes'].items())}")
    if as_json:
        emit_json(m)


@cli.command("archive")
@click.argument("path", type=click.Path(exists=True))
@click.option("--json", "as_json", is_flag=True, help="Print the counts as JSON on the last line.")
def archive_cmd(path, as_json):
    """What an archive of reachable configurations holds (counts per crossing number and per state).

    Example: knot archive runs/skills-C/level0 --json
    """
    import train

    try:
        s = train.archive_summary(path)
    except (ValueError, KeyError) as e:
        fail(one_line(e))
    report.print(display.archive_table(s))
    if as_json:
        emit_json(s)

# ---- planner commands (planner.py) ----
def _make_pool(workers, address):
    """The rope worker pool: local processes, or Ray actors on the cluster at `address`."""
    from cluster import make_pool

    try:
        return make_pool(workers, address)
    except (ValueError, ConnectionError, RuntimeError) as e:
        msg = one_line(e)
        fail(msg if address is None or address in msg else f"--address {address}: {msg}")


def _policies(path):
    """--policies: `shipped` (or left out) is the policies that ship with knot (None below), else a folder."""
    return None if path in (None, "shipped") else path


def _planner_executor(name, policies):
    import planner

    try:
        return planner.make_executor(name, policies)
    except ValueError as e:
        fail(one_line(e))


def _max_curves(text):
    import evaluate

    return evaluate.parse_max_curves(text)


CURVES = Parsed("curves", _max_curves)  # --max-curves: N or `paper`
SEARCH = click.option("--search", type=click.Choice(SEARCHES), default=DEFAULT_SEARCH, show_default=True,
                      help="evidence: start, plan, configuration from the run's hit counts; scored: evidence, fresh "
                           "configurations by the move's under-segment length; reference: the paper's loop")


@cli.command("tie")
@click.option("--target", required=True, help="a named target (see `knot targets`) or a P-data string")
@click.option("--policies", default="shipped", show_default=True, help="trained policies: a folder, or `shipped`")
@click.option("--executor", type=click.Choice(EXECUTORS), default="skills", show_default=True,
              help="aimed: uniform curves in the planned move's frame (no learning)")
@click.option("--budget", "budget_s", default="30m", show_default=True, type=DURATION,
              help="hard wall-clock limit, e.g. 90s, 10m, 1h")
@click.option("--seed", default=0, show_default=True, type=SEED)
@click.option("--out", default=None,
              help="output folder, new or empty (see --force); default runs/tie/<target>_<executor>_s<seed>, "
                   "or with -2, -3, ... added when an earlier run has that one")
@click.option("--force", is_flag=True, help="clear a non-empty --out first (a symbolic link is refused)")
@click.option("--gif", is_flag=True, help="also write an animation of the rope after each curve")
@click.option("--workers", default=None, type=CLUSTER_WORKERS,
              help="simulator processes (default: one per core this process may use; at most 4 per core; with --address, Ray actors)")
@click.option("--address", default=None, help="run the simulator workers as Ray actors on this existing cluster")
@click.option("--max-curves", type=CURVES, default=None, help="also stop after this many simulated curves, or "
              "`paper` (the reference's 30 minutes); a hard limit: with it alone a seeded run does not depend on the load")
@SEARCH
@click.option("--quiet", is_flag=True, help="no progress display (the log lines stay on stderr)")
@click.option("--json", "as_json", is_flag=True, help="print a JSON object as the last line")
def tie_cmd(target, policies, executor, budget_s, seed, out, force, gif, workers, address, max_curves, search, quiet,
            as_json):
    """Tie a knot: plan in the high-level graph and execute the moves on the simulated rope.

    Writes trajectory.json (the curves from the straight rope and the P-data after each), strip.png
    and with --gif tie.gif. Exits 3 when the knot was not tied within the budget.

    Example: knot tie --target overhand --executor random --budget 10m --seed 0
    """
    from pathlib import Path

    import pictures
    import planner
    import trajectory

    _local_workers(workers, _address(address))
    policies = _policies(policies)
    if len(target) > 1000:  # a target is a name or a P-data string of a few crossings
        fail(f"--target of {len(target):,} characters: a target name or a P-data string has at most 1,000")
    try:
        label, goals = planner.resolve_goals(target)
    except ValueError as e:
        fail(one_line(e))
    default = Path("runs") / "tie" / f"{label.replace('/', '_')}_{executor}_s{seed}"
    _checked(*((util.check_fresh_dir, out, force, "--out", None, {"--policies": policies}) if out is not None
               else (util.check_out_dir, default.parent)))
    ex = _planner_executor(executor, policies)
    pool = _make_pool(workers, address)
    try:
        out = Path(out) if out is not None else util.claim_out_dir(default)
        util.clear_dir(out) if force else None
        display.log(f"tie {label} ({display.plural(len(goals), 'diagram')}) with {ex.describe()}, budget {budget_s:g}s, seed {seed}")
        with display.tie_progress(label, budget_s, quiet, max_curves) as progress:
            res = planner.tie(goals, ex, budget_s=budget_s, seed=seed, pool=pool, log=display.log, label=label,
                              progress=progress, max_curves=max_curves, cfg=planner.SearchConfig(search=search))
    finally:
        pool.close()
    traj_path = out / "trajectory.json"
    util.write_json(traj_path, res.trajectory)
    start = trajectory.straight_points(res.trajectory)
    pictures.draw_strip(res.trajectory, out / "strip.png", start)
    if gif:
        pictures.draw_gif(res.trajectory, out / "tie.gif", start)
    report.print(display.tie_result(res, out))
    if as_json:
        emit_json(display.tie_json(res, ex.describe(), traj_path))
    if not res.success:
        sys.exit(NOT_REACHED)


@cli.command("replay")
@click.argument("traj", type=click.Path())
@click.option("--points-out", type=click.Path(), default=None, help="save the final 22x3 rope points (.npy)")
@click.option("--json", "as_json", is_flag=True, help="print a JSON object as the last line")
def replay_cmd(traj, points_out, as_json):
    """Re-execute a trajectory in a fresh simulator and check its final P-data.

    Exits 3 when the replay ends in another state than the trajectory says.

    Example: knot replay runs/tie/overhand_random_s0/trajectory.json --points-out final.npy
    """
    import trajectory

    if points_out:
        _checked(util.check_out_file, points_out, "--points-out")
        if as_json and util.is_stdout(points_out):
            fail(f"--points-out {points_out} is stdout, where --json writes too: give one of them")
        if util.same_file(points_out, traj):
            fail(f"--points-out {points_out}: is the trajectory itself; give another name")
    try:
        t = trajectory.load_trajectory(traj)
        r = trajectory.replay(t)
    except ValueError as e:
        msg = one_line(e)
        fail(msg if msg.startswith(str(traj)) else f"{traj}: {msg}")
    if points_out:
        util.save_npy(points_out, r.points)
    (console if points_out and util.is_stdout(points_out) else report).print(  # the .npy alone on stdout
        f"replayed {len(t['steps'])} curves: final {r.final_pdata.compact() or 'unknot'} "
        f"{'matches' if r.matches else 'DOES NOT match'} the trajectory")
    if not r.same_code:
        click.echo("warning: the trajectory was recorded with a different rope_sim.py/topology.py "
                   f"({str(t.get('code'))[:40]!r} vs {trajectory.CODE_DIGEST})", err=True)
    if as_json:
        emit_json({"final_pdata": str(r.final_pdata), "matches": r.matches, "same_code": r.same_code})
    if not r.matches:
        sys.exit(NOT_REACHED)


@cli.command("eval")
@click.option("--set", "set_name", required=True, help="3-easy, 3-medium, 3-medium-1h, 3-hard, 3-eval, 4-eval, knots, overhand, figure8, ...")
@click.option("--seeds", default="0,7,42,101,324", show_default=True, type=SEEDS)
@click.option("--cap", default=None, type=DURATION, help="wall-time cap per run (default: the set's, 30m or 60m)")
@click.option("--executor", type=click.Choice(("all",) + EXECUTORS), default="all", show_default=True,
              help="all: skills, random and inverse (the paper's three) side by side; aimed: uniform curves in the move's frame")
@click.option("--policies", default="shipped", show_default=True,
              help="trained policies for skills and inverse: a folder, or `shipped`")
@click.option("--out", default="runs/eval", show_default=True, help="records folder: a rerun resumes there")
@click.option("--workers", default=None, type=WORKERS,
              help="simulator processes (default: one per core this process may use, or 1 per run with --parallel/--address; at most 4 per core)")
@click.option("--max-curves", type=CURVES, default=None,
              help="also stop each run after this many simulated curves, or `paper` (the reference's 30 minutes)")
@click.option("--parallel", type=click.IntRange(1, 1024), default=None,
              help="runs at a time, each a Ray task with its own --workers (default 1: in this process, no Ray; "
                   "with --address: as many as the cluster fits)")
@click.option("--address", default=None, help="run the runs as Ray tasks on this existing cluster (HOST:PORT)")
@SEARCH
@click.option("--quiet", is_flag=True, help="no progress display (the log lines stay on stderr)")
@click.option("--json", "as_json", is_flag=True, help="print a JSON object as the last line")
def eval_cmd(set_name, seeds, cap, executor, policies, out, workers, max_curves, parallel, address, search, quiet,
             as_json):
    """The evaluation protocol: every goal of a set × seeds, a budget per run; resumes where it stopped.

    Writes per-run JSON (one folder per budget and executor: reruns under another --cap or
    --max-curves add records beside the old ones), table.md (Table I layout, one table per budget)
    and anytime_<set>.png under --out. Exits 0 when every run finished (solved or not), 3 when a
    run crashed (a rerun runs it again).

    Example: knot eval --set 3-eval --seeds 0,7 --parallel 2 --max-curves paper
    """
    import evaluate

    _address(address)
    policies = _policies(policies)
    try:
        evaluate.set_goals(set_name)
        _checked(util.check_out_dir, out)
        evaluate.check_folder(out, set_name)
    except ValueError as e:
        fail(one_line(e))
    _checked(evaluate.check_parallel, parallel, workers, address)
    exs = [_planner_executor(x, policies) for x in (("skills", "random", "inverse") if executor == "all" else (executor,))]
    for ex in exs:
        _checked(evaluate.check_policies, out, set_name, ex, cap, max_curves, policies, search)
    try:
        with display.eval_progress(set_name, ", ".join(evaluate.column_for(ex, search) for ex in exs), quiet) as progress:
            summaries = evaluate.run_eval(set_name, exs, out, seeds=seeds, cap_s=cap, workers=workers, log=display.log,
                                          policies=policies, progress=progress, max_curves=max_curves,
                                          parallel=parallel if parallel or address else 1, address=address,
                                          search=search)
    except (ConnectionError, RuntimeError) as e:  # the cluster cannot be reached
        if address is None:
            raise
        fail(one_line(e) if address in str(e) else f"--address {address}: {one_line(e)}")
    report.print(display.eval_table(evaluate.table(out), out))
    keys = ("set", "success_rate", "column", "budget", "median_seconds_solved", "runs")
    report.print("\n".join(map(display.eval_summary, summaries)))
    if as_json:  # the first executor's summary (all: the skills'), and with all one per executor
        picked = [{k: x[k] for k in keys} for x in summaries]
        emit_json(picked[0] if len(picked) == 1 else {**picked[0], "executors": picked})
    if any(x["crashes"] for x in summaries):
        sys.exit(NOT_REACHED)


@cli.command("train-inverse")
@click.option("--samples", default=4000, show_default=True, type=click.IntRange(10, 10**7),
              help="transitions that add one crossing")
@click.option("--out", default="runs/inverse", show_default=True, help="output folder, new or empty (see --force)")
@click.option("--force", is_flag=True, help="clear a non-empty --out first (a symbolic link is refused)")
@click.option("--workers", default=None, type=WORKERS, help="simulator processes (default: one per core this process may use; at most 4 per core)")
@click.option("--seed", default=0, show_default=True, type=SEED)
@click.option("--epochs", default=300, show_default=True, type=click.IntRange(1, 10**6),
              help="at most; early stopping on validation")
@click.option("--quiet", is_flag=True, help="no progress display (the log lines stay on stderr)")
@click.option("--json", "as_json", is_flag=True, help="print a JSON object as the last line")
def train_inverse_cmd(samples, out, force, workers, seed, epochs, quiet, as_json):
    """Collect random-curve transitions that add one crossing and train TWISTED's inverse model.

    Writes DIR/data.npz and DIR/inverse.pt (use it with --executor inverse --policies DIR).

    Example: knot train-inverse --samples 2000 --out runs/inverse
    """
    import inverse

    out = _checked(util.check_fresh_dir, out, force)
    util.clear_dir(out) if force else None
    out.mkdir(parents=True, exist_ok=True)
    data_path = out / "data.npz"
    with _make_pool(workers, None) as pool:
        display.log(f"collecting {samples} transitions with {display.plural(pool.workers, 'worker')}")
        with display.samples_progress(samples, quiet) as progress:
            data = inverse.collect_inverse_data(samples, pool, seed=seed, log=display.log, progress=progress)
    util.save_npz(data_path, **data)
    ckpt, info = inverse.train_inverse(data, seed=seed, epochs=epochs, log=display.log)
    inverse.save_inverse(ckpt, out / "inverse.pt")
    report.print(display.inverse_result(info, int(data["curves_tried"]), out))
    if as_json:
        emit_json({"out": str(out), "samples": info["samples"], "val_loss": info["val_loss"],
                   "val_link_nll": info["val_link_nll"], "curves_tried": int(data["curves_tried"])})


# ---- sweep commands (sweeps/) ----


@cli.command("sweep")
@click.argument("file")
@click.option("--address", default=None,
              help="Run on an existing Ray cluster (its head's HOST:PORT, or auto) instead of a private local one.")
@click.option("--out", default="runs/sweeps", show_default=True,
              help="Trial folders (checkpoints, buffers): OUT/NAME/ (NAME from the file); a rerun resumes there.")
@click.option("--results", default=None, help="The small files to commit go to RESULTS/NAME/ (default OUT/results): "
              "one per finished trial (a rerun skips it), learning curves, table.md, success.png.")
@click.option("--json", "as_json", is_flag=True, help="Print {out, csv, results, table, trials: [...]} as JSON on the last line.")
def sweep_cmd(file, address, out, results, as_json):
    """Run the Ray Tune sweep FILE.yaml: every grid point trains skills then evaluates them.

    FILE is a path, or the name of a shipped sweep (smoke, partitions, rewards). The schema is in
    sweeps/runner.py. Writes OUT/NAME/ and RESULTS/NAME/ (sweeps/report.py); rerunning the same
    sweep skips the trials done in either, even after a killed driver. Exits 3 if a trial failed
    (the others still run), 130 if trials were interrupted (rerun to resume them), 2 on a bad file
    or an unreachable cluster.

    Example: knot sweep smoke --out runs/sweeps
    """
    from sweeps.runner import SweepError, load_sweep, results_table, run_sweep

    _address(address)
    try:
        sweep = load_sweep(file)
    except (SweepError, util.BadInput) as e:
        fail(one_line(e))
    _checked(util.check_out_dir, out)
    results = _checked(util.check_out_dir, results or os.path.join(out, "results"), "--results")
    try:
        res = run_sweep(sweep, out, address=address, log=lambda msg: console.print(msg, markup=False, highlight=False),
                        results=results)
    except RuntimeError as e:  # e.g. the cluster cannot be reached
        fail(one_line(e))
    report.print(results_table(res))
    report.print(display.sweep_result(res))
    if as_json:
        emit_json({k: res[k] for k in ("out", "csv", "results", "table", "trials")})
    if res["interrupted"]:
        interrupted(f"{display.plural(res['interrupted'], 'trial')} did not finish; rerun the same command to resume them")
    if res["failed"]:
        sys.exit(NOT_REACHED)


RESUME = {"train": "rerun the same command with --resume to continue from the last checkpoint",
          "eval": "rerun the same command to resume: the runs already recorded are skipped",
          "sweep": "rerun the same command to resume: finished trials are reused"}


def main():
    """`_main`; a kill (SIGTERM) or a closed terminal (SIGHUP) ends the work as Ctrl-C does."""
    with util.as_ctrl_c(signal.SIGINT, signal.SIGTERM, signal.SIGHUP):
        _main()


def _main():
    """The entry point: bad usage is one line and exit 2, Ctrl-C is exit 130 with a line on
    resuming, the machine's state (a full disk, a closed stdout) exit 4, and anything unexpected
    one line and exit 1 (KNOT_TRACEBACK=1: the traceback)."""
    try:
        util.check_stdout()  # `knot ... >&-`: the results would be lost, and a later file would be fd 1
        try:
            os.getcwd()
        except FileNotFoundError:
            raise util.BadInput("the working folder was deleted: cd into an existing folder and rerun") from None
        code = cli.main(prog_name="knot", standalone_mode=False)
        sys.stdout.flush()  # a stdout on a full disk or /dev/full fails here, not silently at exit
    except click.ClickException as e:  # a usage error: exit 2
        click.echo(f"error: {' '.join(e.format_message().split())}", err=True)
        sys.exit(e.exit_code)
    except (click.Abort, KeyboardInterrupt):
        command = next((a for a in sys.argv[1:] if a in cli.commands), None)
        interrupted(RESUME.get(command, "rerun the same command to start again"))
    except util.BadInput as e:  # bad input found below the command's own checks
        fail(one_line(e))
    except (Exception, SystemExit) as e:  # the machine's state (exit 4); else a bug, never a traceback unless asked
        known = util.known_exit(e)
        if known or isinstance(e, SystemExit):
            fail(*known) if known else sys.exit(e.code)
        if os.environ.get("KNOT_TRACEBACK", "0").strip() not in ("", "0"):
            raise
        click.echo(f"error: internal error: {type(e).__name__}: {one_line(e)} (set KNOT_TRACEBACK=1 for the traceback)",
                   err=True)
        sys.exit(1)
    sys.exit(code if isinstance(code, int) else 0)


if __name__ == "__main__":
    main()
