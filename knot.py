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
_SIM_TARGETS = {  # DESIGN §10: key -> (comparison, target)
    "ms_per_curve": ("<=", 25.0),
    "overhead_ratio": ("<=", 1.3),
    "scaling_2_workers": (">=", 1.8),
    "max_overlap_mm": ("<=", 3.0),
    "reversal_agreement": (">=", 0.95),
}


@bench.command("sim")
@click.option("--curves", default=200, show_default=True, type=click.IntRange(min=10),
              help="random curves for the timing, overlap and scaling passes, and mirrored pairs for the reversal test")
@click.option("--workers", default=2, show_default=True, type=click.IntRange(min=2), help="workers for the scaling figure")
@click.option("--seed", default=0, show_default=True, type=int)
@click.option("--json", "as_json", is_flag=True, help="print the figures as one JSON object (last line)")
def bench_sim_cmd(curves, workers, seed, as_json):
    """The rope simulator's DESIGN §10 figures, measured in one run.

    ms_per_curve and steps_per_curve are medians over random curves from states reached by
    short random walks (one process); overhead_ratio = curve wall / (steps x bare mj_step time on
    states probed from the same curves); scaling_2_workers = curves/s with WORKERS processes over 1;
    max_overlap_mm = worst overlap of non-adjacent capsules over every step; reversal_agreement =
    share of mirrored pairs from the straight rope that give reversed diagrams.
    Timings need an otherwise idle machine.

    Example: knot bench sim --curves 200 --json
    """
    import rope_sim

    fig = rope_sim.bench_sim(curves=curves, seed=seed, workers=workers, log=lambda msg: console.log(msg))
    from rich.table import Table

    tab = Table(title=f"rope simulator, {curves} curves (load average {fig['loadavg']})")
    for col in ("figure", "value", "target", ""):
        tab.add_column(col)
    for key, (op, target) in _SIM_TARGETS.items():
        v = fig[key]
        ok = v <= target if op == "<=" else v >= target
        tab.add_row(key, f"{v:.3g}", f"{op} {target:g}", "[green]ok[/]" if ok else "[red]missed[/]")
    tab.add_row("steps_per_curve", f"{fig['steps_per_curve']:.0f}", "", "")
    ph = fig["phase_steps_median"]
    tab.add_row("median steps move/lower/hold/settle", "/".join(f"{ph[k]:.0f}" for k in ("move", "lower", "hold", "settle")), "", "")
    if "ms_per_curve_tangled" in fig:
        tab.add_row("ms_per_curve from states with crossings", f"{fig['ms_per_curve_tangled']:.3g}", "", "")
    console.print(tab)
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
    import topology

    t = topology.named_targets()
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
    console.print(tab)


@cli.command("show")
@click.option("--pdata", "pdata_text", default=None, help="a P-data string ('1: U 4 -\\n2: ...' or 1U4-_2U5+)")
@click.option("--points", "points_file", default=None, type=click.Path(dir_okay=False),
              help="a .npy file of rope points, (N+1) x 3 (22 x 3 for our rope)")
@click.option("--png", "png_out", default=None, type=click.Path(dir_okay=False), help="write a picture here")
@click.option("--json", "as_json", is_flag=True, help="print one JSON object as the last line")
def show_cmd(pdata_text, points_file, png_out, as_json):
    """Show a state: P-data, crossings, knot type (and a PNG picture).

    With --points the picture is the top view of the rope; with --pdata it is a schematic
    planar layout of the diagram (not the rope's geometry).

    Example: knot show --pdata '1U4-_2U5+_3O6+_4O1-_5O2+_6U3+' --png state.png --json
    """
    import numpy as np
    import topology

    if (pdata_text is None) == (points_file is None):
        fail("give exactly one of --pdata or --points")
    params = None
    if points_file is not None:
        try:
            pts = np.load(points_file, allow_pickle=False)
        except OSError as e:
            fail(f"cannot read {points_file}: {e.strerror or e}")
        except ValueError:
            fail(f"cannot read {points_file}: not a numeric .npy array")
        if pts.ndim != 2 or pts.shape[1] != 3 or pts.shape[0] < 2:
            fail(f"{points_file}: expected an (N+1) x 3 array of points, got shape {pts.shape}")
        try:
            p, params = topology.crossings_from_points(pts)
        except ValueError as e:
            fail(str(e))
    else:
        try:
            p = topology.parse_pdata(pdata_text)
        except ValueError as e:
            fail(str(e))
    d = topology.Diagram(p)
    k = topology.knot_type(p)
    out = _topo_state_dict(p, d, k)
    if params is not None:
        out["passage_params"] = [round(float(x), 6) for x in params]
    if png_out:
        try:
            if points_file is not None:
                topology.draw_points(pts, png_out)
            else:
                topology.draw_pdata(p, png_out)
        except OSError as e:
            fail(f"cannot write {png_out}: {e.strerror or e}")
        out["png"] = png_out
    if as_json:
        emit_json(out)
        return
    kn = k.name + (f" ({k.chirality})" if k.chirality else "") + ("  [ambiguous: over|under closure]" if k.ambiguous else "")
    console.print(f"[bold]{p.n} crossings[/bold], closure {kn}, Jones {k.jones}")
    console.print(f"ends {'share a face' if d.ends_share_face else 'lie in different faces'}; {len(d.faces)} faces")
    click.echo(str(p) if p.n else "(no crossings)")
    if png_out:
        console.print(f"picture: {png_out}")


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
    console.print(f"{out['move_set']} move set, up to {max_crossings} crossings, built in {secs:.2f} s")
    for n, c in counts.items():
        console.print(f"  {n} crossings: {c} states")
    console.print(f"  {G.number_of_nodes()} states, {G.number_of_edges()} edges "
                  f"({by_kind['R1']} R1, {by_kind['R2']} R2, {by_kind['Cross']} Cross moves)")


@bench.command("topology")
@click.option("--seconds", default=2.0, show_default=True, type=click.FloatRange(0.1, 60),
              help="time spent measuring P-data conversions")
@click.option("--json", "as_json", is_flag=True, help="print one JSON object as the last line")
def bench_topology(seconds, as_json):
    """P-data conversions per second (22 points) and the graph build time to 4 crossings.

    Example: knot bench topology --json
    """
    import time
    import numpy as np
    import topology

    # rope-like 22-point configurations: 0.04 m links turning randomly (0-8 crossings, most 0-2)
    rng = np.random.default_rng(0)
    ropes = []
    for _ in range(256):
        ang = np.cumsum(rng.normal(0, rng.uniform(0.3, 1.5), 21)) + rng.uniform(0, 2 * np.pi)
        xy = np.concatenate([[[0.0, 0.0]], np.cumsum(0.04 * np.stack([np.cos(ang), np.sin(ang)], 1), 0)])
        z = 0.01 + np.abs(rng.normal(0, 0.02, 22))
        ropes.append(np.column_stack([xy, z]))
    mean_cr = float(np.mean([topology.pdata_from_points(r).n for r in ropes]))
    n, t0 = 0, time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        for r in ropes:
            topology.pdata_from_points(r)
        n += len(ropes)
    pdata_per_s = n / (time.perf_counter() - t0)
    topology._GRAPHS.clear()
    t0 = time.perf_counter()
    G = topology.build_graph(4)
    graph4 = time.perf_counter() - t0
    topology._GRAPHS.clear()
    t0 = time.perf_counter()
    topology.build_graph(4, complete=False)
    graph4_ref = time.perf_counter() - t0
    out = {"pdata_per_s": round(pdata_per_s, 1), "pdata_mean_crossings": round(mean_cr, 2),
           "graph4_seconds": round(graph4, 3), "graph4_reference_seconds": round(graph4_ref, 3),
           "graph4_states": G.number_of_nodes(), "graph4_edges": G.number_of_edges()}
    if as_json:
        emit_json(out)
        return
    console.print(f"P-data from 22 points: {pdata_per_s:,.0f} per second (mean {mean_cr:.2f} crossings; target >= 20,000)")
    console.print(f"graph to 4 crossings: {graph4:.2f} s complete, {graph4_ref:.2f} s reference "
                  f"({G.number_of_nodes()} states; target <= 10 s)")


# ---- SAC commands (sac.py) ----
# `knot bench sac`: our SAC against Stable-Baselines3's on gymnasium Pendulum-v1 (same budget,
# seeds, network, learning rate, batch, gamma, tau, learning_starts; 1 update per env step), then
# updates/s of both at the rope size.  gymnasium and SB3 are imported here only (bench/test deps).

def _sac_bench_config(lr: float, hidden: tuple, threads: int):
    from sac import SACConfig

    return SACConfig(hidden=hidden, actor_lr=lr, critic_lr=lr, alpha_lr=lr, batch_size=256,
                     learning_starts=100, gamma=0.99, tau=0.005, utd=1.0, torch_threads=threads)


def _sac_pendulum_eval(policy, seed: int, episodes: int = 10) -> float:
    """Mean return of `policy(obs) -> env action` over `episodes` episodes seeded 10000+seed+ep."""
    import gymnasium as gym

    env, total = gym.make("Pendulum-v1"), 0.0
    for ep in range(episodes):
        obs, _ = env.reset(seed=10_000 + seed + ep)
        done = False
        while not done:
            obs, r, term, trunc, _ = env.step(policy(obs))
            total += float(r)
            done = term or trunc
    return total / episodes


def _sac_pendulum_own(seed: int, steps: int, cfg) -> tuple[float, float, float]:
    """Train our SAC for `steps` env steps: (train wall s, train CPU s, deterministic eval return)."""
    import time

    import gymnasium as gym
    from sac import SAC, ReplayBuffer

    env = gym.make("Pendulum-v1")
    low, high = env.action_space.low, env.action_space.high
    scale = lambda a: low + (a + 1.0) * 0.5 * (high - low)  # noqa: E731  [-1,1] -> env bounds
    agent, buf = SAC(3, 1, cfg, seed=seed), ReplayBuffer(3, 1, capacity=max(steps, 1), seed=seed)
    t0, c0 = time.perf_counter(), time.process_time()
    obs, _ = env.reset(seed=seed)
    for t in range(steps):
        act = agent.random_action() if t < cfg.learning_starts else agent.act(obs)
        next_obs, r, term, trunc, _ = env.step(scale(act))
        buf.add(obs, act, r, next_obs, term)  # a time-out (trunc) is not terminal: it bootstraps
        obs = env.reset()[0] if term or trunc else next_obs
        agent.update(buf)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    return wall, cpu, _sac_pendulum_eval(lambda o: scale(agent.act(o, deterministic=True)), seed)


def _sac_pendulum_sb3(seed: int, steps: int, lr: float, hidden: tuple) -> tuple[float, float, float]:
    """The same with Stable-Baselines3's SAC (defaults except lr and net_arch)."""
    import time

    import gymnasium as gym
    from stable_baselines3 import SAC as SB3SAC

    model = SB3SAC("MlpPolicy", gym.make("Pendulum-v1"), learning_rate=lr, batch_size=256, learning_starts=100,
                   gamma=0.99, tau=0.005, policy_kwargs=dict(net_arch=list(hidden)), seed=seed, device="cpu", verbose=0)
    t0, c0 = time.perf_counter(), time.process_time()
    model.learn(total_timesteps=steps)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    return wall, cpu, _sac_pendulum_eval(lambda o: model.predict(o, deterministic=True)[0], seed)


def _sac_updates_per_s(obs_dim: int, act_dim: int, cfg, rounds: int, n: int) -> dict:
    """Updates/s (critic + actor + alpha + Polyak, one minibatch) of ours (as configured, with
    float32 matmuls, and with the sequential update order of SB3) and of SB3 with the same network,
    in one process with the same threads:
    `rounds` alternating bursts of `n` updates each, best burst per contestant, by wall and by
    CPU clock (the CPU figure is robust to other jobs on a shared machine)."""
    import dataclasses
    import time

    import gymnasium as gym
    import numpy as np
    from stable_baselines3 import SAC as SB3SAC
    from stable_baselines3.common.logger import configure
    from sac import SAC, ReplayBuffer

    class Box(gym.Env):  # spaces only: SB3 needs an env to build its model
        observation_space = gym.spaces.Box(-np.inf, np.inf, (obs_dim,), np.float32)
        action_space = gym.spaces.Box(-1.0, 1.0, (act_dim,), np.float32)

    size, rng = 10_000, np.random.default_rng(0)
    obs, nobs = rng.normal(size=(2, size, obs_dim)).astype(np.float32)
    act = rng.uniform(-1, 1, (size, act_dim)).astype(np.float32)
    rew, done = rng.normal(size=size).astype(np.float32), rng.random(size) < 0.05
    buf = ReplayBuffer(obs_dim, act_dim, size, seed=0)
    buf.add(obs, act, rew, nobs, done)
    ours = SAC(obs_dim, act_dim, cfg, seed=0)
    ours_fp32 = SAC(obs_dim, act_dim, dataclasses.replace(cfg, bf16_matmul=False), seed=0)
    ours_seq = SAC(obs_dim, act_dim, dataclasses.replace(cfg, sequential_update=True), seed=0)
    sb3 = SB3SAC("MlpPolicy", Box(), learning_rate=cfg.critic_lr, batch_size=cfg.batch_size, buffer_size=size,
                 policy_kwargs=dict(net_arch=list(cfg.hidden)), seed=0, device="cpu", verbose=0)
    sb3.set_logger(configure(None, []))
    for i in range(size):
        sb3.replay_buffer.add(obs[i:i + 1], nobs[i:i + 1], act[i:i + 1], rew[i:i + 1], done[i:i + 1], [{}])
    steps = {"own": lambda: ours.update(buf), "own_fp32": lambda: ours_fp32.update(buf),
             "own_sequential": lambda: ours_seq.update(buf),
             "sb3": lambda: sb3.train(gradient_steps=1, batch_size=cfg.batch_size)}  # what SB3's learn() calls
    best = {k: [0.0, 0.0] for k in steps}  # wall rate, CPU rate
    for step in steps.values():
        for _ in range(5):
            step()  # warm-up
    for _ in range(rounds):
        for name, step in steps.items():
            t0, c0 = time.perf_counter(), time.process_time()
            for _ in range(n):
                step()
            wall, cpu = time.perf_counter() - t0, time.process_time() - c0
            best[name] = [max(best[name][0], n / wall), max(best[name][1], n / max(cpu, 1e-9))]
    return {"bf16_matmul": ours.bf16_matmul, **{f"{k}_updates_per_s": v[0] for k, v in best.items()},
            **{f"{k}_updates_per_cpu_s": v[1] for k, v in best.items()}}


@bench.command("sac")
@click.option("--steps", default=8000, show_default=True, type=click.IntRange(min=200), help="env steps per run")
@click.option("--seeds", default="0,1,2", show_default=True, help="comma-separated seeds")
@click.option("--lr", default=1e-3, show_default=True, type=click.FloatRange(min=0, min_open=True),
              help="learning rate of both (rl-zoo Pendulum setting)")
@click.option("--hidden", default="256,256", show_default=True, help="hidden widths of both")
@click.option("--threads", default=1, show_default=True, type=click.IntRange(min=1), help="torch threads")
@click.option("--rope-obs", default=115, show_default=True, type=click.IntRange(min=1),
              help="observation size for the updates/s figure (skills.OBS_DIM: 66 rope coordinates + move encoding)")
@click.option("--update-rounds", default=12, show_default=True, type=click.IntRange(min=1),
              help="alternating timing bursts of 40 updates per contestant")
@click.option("--no-sb3", is_flag=True, help="our SAC only (no comparison, no updates/s)")
@click.option("--sequential-update", is_flag=True, help="train ours with SB3's update order (critic step first)")
@click.option("--json", "as_json", is_flag=True, help="print one JSON object as the last line")
def bench_sac(steps, seeds, lr, hidden, threads, rope_obs, update_rounds, no_sb3, sequential_update, as_json):
    """Our SAC vs Stable-Baselines3's on Pendulum-v1, and updates/s at the rope size (DESIGN §10).

    Same env steps, seeds, network, lr, batch 256, gamma, tau, learning_starts and one update per
    env step for both; each evaluated on 10 deterministic episodes.  Takes about 6 min per seed
    pair on one idle core (SB3 ~113 s per run).  Example: knot bench sac --json
    """
    import dataclasses
    import os
    import statistics

    import torch
    from rich.table import Table

    try:
        seed_list = [int(s) for s in seeds.split(",") if s.strip()]
        hidden_t = tuple(int(h) for h in hidden.split(","))
        assert seed_list and all(h > 0 for h in hidden_t)
    except (ValueError, AssertionError):
        fail(f"bad --seeds {seeds!r} or --hidden {hidden!r}: use comma-separated integers, e.g. 0,1,2 and 256,256")
    torch.set_num_threads(threads)
    cfg = dataclasses.replace(_sac_bench_config(lr, hidden_t, threads), sequential_update=sequential_update)
    load_start = os.getloadavg()[0]
    rows = []
    for seed in seed_list:
        own = _sac_pendulum_own(seed, steps, cfg)
        console.print(f"seed {seed}: ours {own[2]:8.1f} in {own[0]:6.1f} s ({own[1]:.1f} CPU s)")
        sb3 = (float("nan"),) * 3
        if not no_sb3:
            sb3 = _sac_pendulum_sb3(seed, steps, lr, hidden_t)
            console.print(f"seed {seed}: SB3  {sb3[2]:8.1f} in {sb3[0]:6.1f} s ({sb3[1]:.1f} CPU s)")
        rows.append((seed, own, sb3))
    ups = {} if no_sb3 else _sac_updates_per_s(rope_obs, 4, cfg, update_rounds, 40)
    nan = float("nan")

    mean = statistics.fmean
    res = {
        "steps": steps, "seeds": seed_list, "lr": lr, "hidden": list(hidden_t), "threads": threads,
        "sequential_update": sequential_update,
        "own_return": [o[2] for _, o, _ in rows], "sb3_return": [s[2] for _, _, s in rows],
        "own_wall_s": mean(o[0] for _, o, _ in rows), "sb3_wall_s": mean(s[0] for _, _, s in rows),
        "own_cpu_s": mean(o[1] for _, o, _ in rows), "sb3_cpu_s": mean(s[1] for _, _, s in rows),
        "own_wall_s_per_seed": [o[0] for _, o, _ in rows], "sb3_wall_s_per_seed": [s[0] for _, _, s in rows],
        "rope_obs_dim": rope_obs, "rope_act_dim": 4, "batch_size": cfg.batch_size,
        "own_updates_per_s": ups.get("own_updates_per_s", nan), "sb3_updates_per_s": ups.get("sb3_updates_per_s", nan),
        **{k: v for k, v in ups.items() if k not in ("own_updates_per_s", "sb3_updates_per_s")},
        "loadavg_start": load_start, "loadavg_end": os.getloadavg()[0],
    }
    res["own_mean_return"], res["sb3_mean_return"] = mean(res["own_return"]), mean(res["sb3_return"])
    res["updates_ratio"] = res["own_updates_per_s"] / res["sb3_updates_per_s"]
    res["pass"] = bool(res["own_mean_return"] >= res["sb3_mean_return"] and res["own_wall_s"] < res["sb3_wall_s"]
                       and res["updates_ratio"] >= 2)
    table = Table(title=f"SAC on Pendulum-v1, {steps} steps, lr {lr:g}, {'x'.join(map(str, hidden_t))}, "
                        f"{threads} thread(s), load {load_start:.1f}")
    for col in ("seed", "ours: return", "SB3: return", "ours: wall s", "SB3: wall s"):
        table.add_column(col, justify="right")
    for seed, o, s in rows:
        table.add_row(str(seed), f"{o[2]:.1f}", f"{s[2]:.1f}", f"{o[0]:.1f}", f"{s[0]:.1f}")
    table.add_row("mean", f"{res['own_mean_return']:.1f}", f"{res['sb3_mean_return']:.1f}",
                  f"{res['own_wall_s']:.1f}", f"{res['sb3_wall_s']:.1f}")
    console.print(table)
    if ups:
        console.print(f"updates/s at obs {rope_obs}, act 4, batch {cfg.batch_size}, {'x'.join(map(str, hidden_t))}: "
                      f"ours {res['own_updates_per_s']:.1f} (float32 matmuls {res['own_fp32_updates_per_s']:.1f}, "
                      f"sequential update {res['own_sequential_updates_per_s']:.1f}), "
                      f"SB3 {res['sb3_updates_per_s']:.1f}: x{res['updates_ratio']:.2f}; per CPU second "
                      f"ours {res['own_updates_per_cpu_s']:.1f}, SB3 {res['sb3_updates_per_cpu_s']:.1f}")
    console.print("[green]pass[/]" if res["pass"] else "[red]not all targets met[/]")
    if as_json:
        emit_json(res)


# ---- skills commands (skills.py) ----


@cli.command("train")
@click.option("--partition", type=click.Choice(["G", "A", "C", "AC"]), default="C", show_default=True,
              help="How transitions are split among agents: G one agent, A by move type, C by crossings, AC both.")
@click.option("--level", type=int, default=0, show_default=True,
              help="Curriculum level: source states with this many crossings (C, AC) or up to it (G, A).")
@click.option("--steps", type=int, default=20000, show_default=True, help="Real curves to train for (in total, with --resume).")
@click.option("--workers", type=int, default=1, show_default=True, help="Simulator worker processes.")
@click.option("--seed", type=int, default=0, show_default=True)
@click.option("--out", type=click.Path(file_okay=False), default=None,
              help="Policies folder (default runs/skills-PARTITION); the level writes OUT/levelK/.")
@click.option("--resume", is_flag=True, help="Continue OUT/levelK/checkpoint.pt.")
@click.option("--archive", type=click.Path(dir_okay=False), default=None,
              help="Archive .npz to start from (default: level 0 builds one, level k reads OUT/level{k-1}/archive.npz).")
@click.option("--max-time", default=None, help="Stop (saving) after this wall time, e.g. 55m.")
@click.option("--M", "M", type=int, default=7, show_default=True, help="Curves per episode at most.")
@click.option("--reward-goal", type=float, default=1.0, show_default=True)
@click.option("--reward-stay", type=float, default=0.0, show_default=True)
@click.option("--reward-other", type=float, default=-1.0, show_default=True)
@click.option("--no-her", is_flag=True, help="Switch hindsight relabelling off.")
@click.option("--no-augment", is_flag=True, help="Do not also store episodes under the mirror/reversal symmetries.")
@click.option("--n-envs", type=int, default=8, show_default=True, help="Episodes run in lockstep per round.")
@click.option("--random-steps", type=int, default=1000, show_default=True, help="Uniform random actions for the first N curves.")
@click.option("--random-frac", type=float, default=0.2, show_default=True, help="Share of later episodes run with random actions.")
@click.option("--warm-start", is_flag=True, help="C/AC, level > 0: new agents start from the previous level's best agent.")
@click.option("--target-entropy", type=float, default=-2.0, show_default=True, help="SAC entropy target.")
@click.option("--init-alpha", type=float, default=0.1, show_default=True, help="SAC initial entropy coefficient.")
@click.option("--utd", type=float, default=2.0, show_default=True, help="SAC gradient steps per real curve.")
@click.option("--lr", type=float, default=1e-3, show_default=True, help="Actor, critic and alpha learning rate.")
@click.option("--hidden", default="256,256", show_default=True, help="Hidden layer widths.")
@click.option("--batch", type=int, default=256, show_default=True)
@click.option("--gamma", type=float, default=0.95, show_default=True)
@click.option("--sequential-update", is_flag=True,
              help="SAC: step the critic before the actor's loss runs it (as SB3; how the shipped policies were trained).")
@click.option("--eval-every", type=int, default=2000, show_default=True, help="Evaluate every N steps (0: at the end).")
@click.option("--eval-episodes", type=int, default=64, show_default=True)
@click.option("--quiet", is_flag=True, help="No progress display.")
@click.option("--address", default=None, help="Run the --workers rope workers as Ray actors on this existing cluster.")
@click.option("--json", "as_json", is_flag=True, help="Print a JSON summary as the last line.")
def train_cmd(partition, level, steps, workers, seed, out, resume, archive, max_time, M, reward_goal, reward_stay,
              reward_other, no_her, no_augment, n_envs, random_steps, random_frac, warm_start, target_entropy, init_alpha, utd, lr, hidden, batch, gamma, sequential_update, eval_every, eval_episodes,
              quiet, address, as_json):
    """Train TWISTED-RL skills (SAC, multi-step episodes, hindsight) for one curriculum level.

    Example: knot train --partition C --level 0 --steps 20000 --out runs/skills-C
    """
    import skills

    try:
        widths = tuple(int(h) for h in hidden.split(",") if h.strip())
        cfg = skills.TrainConfig(M=M, reward_goal=reward_goal, reward_stay=reward_stay, reward_other=reward_other,
                                 her=not no_her, augment=not no_augment, n_envs=n_envs, random_steps=random_steps, random_frac=random_frac, eval_every=eval_every,
                                 eval_episodes=eval_episodes, warm_start=warm_start)
        if M < 1 or n_envs < 1 or eval_episodes < 1 or batch < 1:
            raise ValueError("--M, --n-envs, --eval-episodes and --batch must be >= 1")
        sac_cfg = skills.default_sac_config(hidden=widths, actor_lr=lr, critic_lr=lr, alpha_lr=lr, utd=utd,
                                            batch_size=batch, gamma=gamma, sequential_update=sequential_update,
                                            target_entropy=target_entropy, init_alpha=init_alpha)
        pool = _make_pool(workers, address) if address else None
        try:
            res = skills.train(partition, level, steps, workers, seed, out or f"runs/skills-{partition}", resume,
                               archive, cfg, sac_cfg, progress=not quiet,
                               max_seconds=parse_duration(max_time) if max_time else None, pool=pool)
        finally:
            if pool is not None:
                pool.close()
    except (ValueError, KeyError, FileNotFoundError) as e:
        fail(str(e).splitlines()[0] if str(e) else type(e).__name__)
    if res.get("interrupted"):
        console.print("[yellow]interrupted: checkpoint saved; continue with --resume")
    console.print(f"[bold]{res['dir']}[/]: {res['steps']} steps, eval success {res['success_rate']:.3f}, "
                  f"{res['curves_per_s']:.1f} curves/s, {res['updates_per_s']:.1f} updates/s")
    if as_json:
        emit_json(res)


@cli.command("skill-eval")
@click.option("--policies", type=click.Path(exists=True, file_okay=False), required=True,
              help="A `knot train` output folder (or one of its level folders).")
@click.option("--level", type=int, default=0, show_default=True)
@click.option("--episodes", type=int, default=100, show_default=True, help="Goals in the fixed set (one episode each).")
@click.option("--executor", type=click.Choice(["skills", "random", "both"]), default="skills", show_default=True)
@click.option("--workers", type=int, default=1, show_default=True)
@click.option("--stochastic", is_flag=True, help="Sample skill actions instead of the deterministic mean.")
@click.option("--which", type=click.Choice(["best", "last"]), default="best", show_default=True)
@click.option("--json", "as_json", is_flag=True, help="Print the result as JSON on the last line.")
def skill_eval_cmd(policies, level, episodes, executor, workers, stochastic, which, as_json):
    """Success rate of trained skills, or of random curves with the same M, on a level's fixed goals.

    Example: knot skill-eval --policies runs/skills-C --level 0 --episodes 200 --executor both --json
    """
    import skills

    try:
        res = skills.skill_eval(policies, level, episodes, executor, workers, deterministic=not stochastic, which=which)
    except (ValueError, KeyError, FileNotFoundError) as e:
        fail(str(e).splitlines()[0] if str(e) else type(e).__name__)
    from rich.table import Table

    t = Table(title=f"level {level} goals ({res['episodes']} episodes, M={res['M']})")
    t.add_column("executor")
    t.add_column("success", justify="right")
    t.add_column("per move type")
    runs = [(n, res[n]) for n in ("skills", "random")] if executor == "both" else [(executor, res)]
    for name, r in runs:
        t.add_row(name, f"{r['success_rate']:.3f} ({r['successes']}/{r['episodes']})",
                  " ".join(f"{k} {v:.2f}" for k, v in r["per_move_type"].items()))
    console.print(t)
    for name, r in runs:
        for mtype, kinds in r["failures"].items():
            console.print(f"{name}, failed {mtype}: " + ", ".join(f"{k} {v}" for k, v in kinds.items()))
    if as_json:
        emit_json(res)


@cli.command("export-policies")
@click.argument("src", type=click.Path(exists=True, file_okay=False))
@click.argument("dst", type=click.Path(file_okay=False))
@click.option("--which", type=click.Choice(["best", "last"]), default="best", show_default=True)
@click.option("--json", "as_json", is_flag=True, help="Print the manifest as JSON on the last line.")
def export_policies_cmd(src, dst, which, as_json):
    """Write a trained run's actors as a small policies folder (what ships in policies/).

    Example: knot export-policies runs/C policies
    """
    import skills

    try:
        m = skills.export_policies(src, dst, which)
    except (ValueError, KeyError, FileNotFoundError) as e:
        fail(str(e).splitlines()[0] if str(e) else type(e).__name__)
    for name, lv in m["levels"].items():
        console.print(f"{name}: {', '.join(f'{k} ({b / 1e3:.0f} kB)' for k, b in lv['bytes'].items())}")
    if as_json:
        emit_json(m)


@cli.command("archive")
@click.argument("path", type=click.Path(exists=True))
@click.option("--json", "as_json", is_flag=True, help="Print the counts as JSON on the last line.")
def archive_cmd(path, as_json):
    """What an archive of reachable configurations holds (counts per crossing number and per state).

    Example: knot archive runs/skills-C/level0 --json
    """
    import skills

    try:
        s = skills.archive_summary(path)
    except (ValueError, KeyError) as e:
        fail(str(e).splitlines()[0] if str(e) else type(e).__name__)
    from rich.table import Table

    t = Table(title=f"{s['path']}: {s['states']} states, {s['configurations']} configurations (cap {s['cap']})")
    t.add_column("crossings", justify="right")
    t.add_column("states", justify="right")
    t.add_column("configurations", justify="right")
    for n, v in sorted(s["by_crossings"].items(), key=lambda kv: int(kv[0])):
        t.add_row(n, str(v["states"]), str(v["configurations"]))
    console.print(t)
    if as_json:
        emit_json(s)

# ---- planner commands (planner.py) ----
def _make_pool(workers, address):
    """The rope worker pool: local processes, or Ray actors on the cluster at `address`."""
    from sweeps.cluster import make_pool

    try:
        return make_pool(workers, address)
    except (ValueError, ConnectionError, RuntimeError) as e:
        fail(str(e))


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
@click.option("--address", default=None, help="run the simulator workers as Ray actors on this existing cluster")
@click.option("--json", "as_json", is_flag=True, help="print a JSON object as the last line")
def tie_cmd(target, policies, executor, budget, seed, out, gif, workers, address, as_json):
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
    pool = _make_pool(workers, address)
    try:
        res = planner.tie(goals, ex, budget_s=budget_s, seed=seed, pool=pool, log=console.log, label=label)
    finally:
        pool.close()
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
        emit_json({"success": res.success, "executor": ex.describe(), "seconds": res.seconds, "curves": res.curves,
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
    if not r.same_code:
        console.print("warning: the trajectory was recorded with a different rope_sim.py/topology.py "
                      f"({t.get('code')} vs {planner.CODE_DIGEST})")
    if as_json:
        emit_json({"final_pdata": str(r.final_pdata), "matches": r.matches, "same_code": r.same_code})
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
                  f"{info['train_rows']} training rows with symmetric images, val loss {info['val_loss']:.3f} "
                  f"(link part {info['val_link_nll']:.3f} vs {info['uniform_link_nll']:.3f} for a uniform link); wrote {out}")
    if as_json:
        emit_json({"out": str(out), "samples": info["samples"], "val_loss": info["val_loss"],
                   "val_link_nll": info["val_link_nll"], "curves_tried": int(data["curves_tried"])})


# ---- sweep commands (sweeps/) ----


@cli.command("sweep")
@click.argument("file")
@click.option("--address", default=None,
              help="Run on an existing Ray cluster (its head's HOST:PORT, or auto) instead of a private local one.")
@click.option("--out", type=click.Path(file_okay=False), default="runs/sweeps", show_default=True,
              help="Results go to OUT/NAME/ (NAME from the file); a rerun resumes there.")
@click.option("--json", "as_json", is_flag=True, help="Print {out, csv, trials: [...]} as JSON on the last line.")
def sweep_cmd(file, address, out, as_json):
    """Run the Ray Tune sweep FILE.yaml: every grid point trains skills then evaluates them (DESIGN §8).

    FILE is a path, or the name of a shipped sweep (smoke, partitions, rewards). The schema is in
    sweeps/runner.py. Writes OUT/NAME/results.csv and one folder per trial; rerunning the same sweep
    skips the trials already done. Exits 1 if a trial failed or was interrupted (the others still
    run), 2 on a bad file or an unreachable cluster.

    Example: knot sweep sweeps/smoke.yaml --out runs/sweeps
    """
    from sweeps.runner import SweepError, load_sweep, results_table, run_sweep

    try:
        sweep = load_sweep(file)
    except SweepError as e:
        fail(str(e))
    try:
        res = run_sweep(sweep, out, address=address, log=lambda msg: console.print(msg, markup=False, highlight=False))
    except RuntimeError as e:  # e.g. the cluster cannot be reached
        fail(str(e).splitlines()[0] if str(e) else type(e).__name__)
    console.print(results_table(res))
    console.print(f"results: {res['csv']}  ({res['ran']} run now, {res['resumed']} reused, {res['failed']} failed, "
                  f"{res['interrupted']} interrupted, {res['seconds']:.0f}s)")
    if as_json:
        emit_json({"out": res["out"], "csv": res["csv"], "trials": res["trials"]})
    if res["failed"] or res["interrupted"]:
        sys.exit(1)


def main():
    cli()


if __name__ == "__main__":
    main()
