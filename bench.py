"""The `knot bench` figures: what each benchmark measures, and the targets knot holds itself to.

* `bench_sim`: the rope simulator (rope_sim.py) on a 2-core machine: a curve's median wall time
  <= 25 ms on one core (`ms_per_curve`), its overhead over bare `mj_step` <= 1.3x
  (`overhead_ratio`), curves/s with 2 workers >= 1.8x one worker's (`scaling_2_workers`), the worst
  overlap of non-adjacent capsules <= 3 mm (`max_overlap_mm`), and >= 95 % of mirrored curve pairs
  from the straight rope giving reversed diagrams (`reversal_agreement`). Beside them, untargeted:
  the same curves with a second hand holding a link (`ms_per_curve_two_hand`, timed interleaved
  with the one-hand curve, and how far the held link drifts from its pinned place).
* `bench_topology`: >= 20,000 P-data conversions from 22 points per second (`pdata_per_s`), and the
  high-level graph to 4 crossings built in <= 10 s (`graph4_seconds`).
* `bench_sac`: our SAC (sac.py) against Stable-Baselines3's on gymnasium Pendulum-v1, 8,000 steps,
  seeds 0,1,2: mean return >= SB3's at the same budget and seeds, in less wall time; updates/s >= 2x
  SB3's for the same network at the rope skills' size.

Each returns a dict of figures (the `--json` object of its command) and has a `*_report` that
renders it for the terminal; knot.py only parses the options and prints. gymnasium and
stable-baselines3 (the test extra) are imported inside the SAC functions only.
"""
from __future__ import annotations

import copy
import dataclasses
import os
import statistics
import time

import mujoco
import numpy as np

import topology
from rope_sim import MID, MIN_HOLD_GAP, N_LINKS, Curve, PhysicsConfig, Pool, RopeSim, random_curve, run_curve
from util import BadInput

# ---- the rope simulator ----
SIM_TARGETS = {  # figure -> (comparison, target)
    "ms_per_curve": ("<=", 25.0),
    "overhead_ratio": ("<=", 1.3),
    "scaling_2_workers": (">=", 1.8),
    "max_overlap_mm": ("<=", 3.0),
    "reversal_agreement": (">=", 0.95),
}


def _walk_jobs(sim: RopeSim, n: int, rng: np.random.Generator, walk_len: int):
    """Random curves from random reachable states: random walks of walk_len curves from the straight
    rope (a walk also restarts after an unusable result). Times each curve as it runs."""

    straight = sim.reset()
    state, depth = straight, 0
    out = []
    for _ in range(n):
        c = random_curve(rng)
        t0, c0 = time.perf_counter(), time.thread_time()
        res = run_curve(sim, state, c)
        cpu = time.thread_time() - c0
        wall = time.perf_counter() - t0
        out.append((state, c, (wall, cpu), res))
        depth += 1
        if not res.ok or depth >= walk_len:
            state, depth = straight, 0
        else:
            state = res.snapshot
    return out


def _bare_step_time(m, probes: list, k: int = 4) -> float:
    """Seconds per bare mj_step from the probed states (CPU time of this thread, so that other
    processes on a busy machine do not distort the ratio; the curves are timed the same way)."""
    work = mujoco.MjData(m)
    t_bare = 0.0
    for p in probes:
        mujoco.mj_copyData(work, m, p)
        c0 = time.thread_time()
        mujoco.mj_step(m, work, k)
        t_bare += time.thread_time() - c0
    return t_bare / (k * max(1, len(probes)))


def _monitored(sim: RopeSim, runs) -> tuple[bool, float, np.ndarray]:
    """Run the timed curves again, monitored: (same physics as unmonitored, bare step s, worst
    overlap per curve in mm)."""
    probes = []
    counter = [0]

    def probe(s):
        counter[0] += 1
        if counter[0] % 7 == 0:
            probes.append(copy.copy(s.data))

    mon = [run_curve(sim, s, c, track_overlap=True, monitor=probe) for s, c, _, _ in runs]
    same_physics = all(np.array_equal(a.points, r.points) for a, (*_, r) in zip(mon, runs))
    return same_physics, _bare_step_time(sim.model, probes), np.array([r.max_overlap_mm for r in mon])


def _held_drift_mm(sim: RopeSim, snap, curve: Curve) -> float:
    """The held link's worst distance (mm) from its pinned place, over every step while it is held."""
    sim.restore(snap)
    cid = mujoco.mj_name2id(sim.model, mujoco.mjtObj.mjOBJ_SITE, f"c{curve.held}")
    place, eq = sim.data.site_xpos[cid].copy(), N_LINKS + curve.held
    worst = [0.0]

    def probe(s):
        if s.data.eq_active[eq]:
            worst[0] = max(worst[0], float(np.linalg.norm(s.data.site_xpos[cid] - place)))

    run_curve(sim, snap, curve, monitor=probe)
    return worst[0] * 1e3


def _two_hand(sim: RopeSim, runs, seed: int) -> dict:
    """The timed curves again, each once as it is and once with a held link drawn uniformly among
    those the second hand may hold, interleaved (same states, same load); then the held links' drift."""
    rng = np.random.default_rng(seed)
    one, two, steps, drift = [], [], [], []
    for snap, c, _, _ in runs:
        ok = [j for j in range(N_LINKS) if abs(j - c.link) >= MIN_HOLD_GAP]
        h = Curve(c.link, c.dx, c.dy, c.z_max, int(ok[rng.integers(len(ok))]))
        for curve, out in ((c, one), (h, two)):
            t0 = time.perf_counter()
            r = run_curve(sim, snap, curve)
            out.append(time.perf_counter() - t0)
        steps.append(r.steps)
        drift.append(_held_drift_mm(sim, snap, h))
    drift = np.array(drift)
    return {"ms_per_curve_two_hand": float(np.median(two) * 1e3), "ms_per_curve_one_hand_interleaved": float(np.median(one) * 1e3),
            "steps_per_curve_two_hand": float(np.median(steps)), "held_drift_mm_median": float(np.median(drift)),
            "held_drift_mm_p90": float(np.percentile(drift, 90)), "held_drift_mm_max": float(drift.max()),
            "held_within_2mm": float((drift <= 2.0).mean())}


def _scaling_and_reversal(jobs, workers: int, cfg: PhysicsConfig, npairs: int, seed: int, say):
    """Wall time of `jobs` on 1 and on `workers` processes, whether they agree, the workers' CPU per
    curve over in-process, and the reversal pairs (run on the worker pool)."""
    with Pool(1, cfg) as p1:
        t0 = time.perf_counter()
        serial = p1.run(jobs)
        t1 = time.perf_counter() - t0
    with Pool(workers, cfg) as pw:
        pw.run(jobs[: 2 * workers])  # start-up and warm-up, not timed
        t0 = time.perf_counter()
        par = pw.run(jobs)
        tw = time.perf_counter() - t0
        pool_equal = all(np.array_equal(a.snapshot, b.snapshot) for a, b in zip(serial, par))
        # CPU per curve inside the workers vs in-process: 1.0 means the pool itself costs nothing and
        # the wall-clock scaling is limited only by free cores
        worker_cpu_ratio = sum(r.cpu_s for r in par) / max(1e-12, sum(r.cpu_s for r in serial))
        say(f"reversal pairs: {npairs}")
        rev = reversal_pairs(npairs, seed, pool=pw, cfg=cfg)
    return t1, tw, pool_equal, worker_cpu_ratio, rev


def bench_sim(curves: int = 200, seed: int = 0, workers: int = 2, pairs: int | None = None,
              walk_len: int = 10, cfg: PhysicsConfig | None = None, log=None) -> dict:
    """Measure the rope simulator's figures (SIM_TARGETS) in one run. Returns a dict of figures
    (plus details)."""
    say = log or (lambda *_: None)
    cfg = cfg or PhysicsConfig()
    rng = np.random.default_rng(seed)
    sim = RopeSim(cfg)
    # warm-up
    _walk_jobs(sim, 5, np.random.default_rng(seed + 1000), walk_len)

    # 1. timed curves, one process
    say(f"timing {curves} curves from random-walk states (one process)")
    runs = _walk_jobs(sim, curves, rng, walk_len)
    walls = np.array([w for _, _, (w, _), _ in runs])
    cpus = np.array([c for _, _, (_, c), _ in runs])
    steps = np.array([r.steps for *_, r in runs])
    jobs = [(s, c) for s, c, _, _ in runs]

    # 2. the same curves monitored: overlap at every step, and MjData probes for the bare step time
    say("overlap and bare mj_step time on the same curves")
    same_physics, bare_step, overlaps = _monitored(sim, runs)

    say("the same curves with a second hand holding a link")
    two_hand = _two_hand(sim, runs, seed + 2)

    # 3. scaling with workers, 4. reversal symmetry from the straight rope (on the same pool)
    say(f"throughput with 1 and {workers} workers")
    npairs = curves if pairs is None else pairs
    t1, tw, pool_equal, worker_cpu_ratio, rev = _scaling_and_reversal(jobs, workers, cfg, npairs, seed + 1, say)

    fig = {
        "ms_per_curve": float(np.median(walls) * 1e3),
        "steps_per_curve": float(np.median(steps)),
        "overhead_ratio": float(cpus.sum() / (steps.sum() * bare_step)),
        "scaling_2_workers": float(t1 / tw),
        "max_overlap_mm": float(overlaps.max()),
        "reversal_agreement": rev["reversal_agreement"],
    }
    phases = {k: float(np.median([r.phase_steps.get(k, 0) for *_, r in runs])) for k in ("move", "lower", "hold", "settle")}
    fig.update({
        "curves": curves,
        "workers": workers,
        "ms_per_curve_cpu": float(np.median(cpus) * 1e3),
        "ms_per_curve_mean": float(walls.mean() * 1e3),
        "ms_per_curve_p90": float(np.percentile(walls, 90) * 1e3),
        "steps_per_curve_mean": float(steps.mean()),
        "phase_steps_median": phases,
        "bare_step_us": bare_step * 1e6,
        "curve_step_us": float(cpus.sum() / steps.sum() * 1e6),
        "curve_step_wall_us": float(walls.sum() / steps.sum() * 1e6),
        "settle_cap_hits": int(sum(not r.settled for *_, r in runs)),
        "unstable": int(sum(not r.stable for *_, r in runs)),
        "overlap_p90_mm": float(np.percentile(overlaps, 90)),
        "overlap_curves_over_3mm": int((overlaps > 3.0).sum()),
        "curves_per_s_1_worker": curves / t1,
        f"curves_per_s_{workers}_workers": curves / tw,
        "pool_equals_serial": bool(pool_equal),
        "pool_worker_cpu_ratio": float(worker_cpu_ratio),
        "monitor_same_physics": bool(same_physics),
        "reversal": rev,
        "loadavg": _loadavg(),
        **two_hand,
    })
    # the same figure restricted to start states with crossings
    ncross = np.array([topology.pdata_from_points(_points_of(sim, s)).n for s, *_ in runs])
    tangled = ncross > 0
    fig["start_state_crossings"] = {int(k): int((ncross == k).sum()) for k in np.unique(ncross)}
    if tangled.any():
        fig["ms_per_curve_tangled"] = float(np.median(walls[tangled]) * 1e3)
        fig["steps_per_curve_tangled"] = float(np.median(steps[tangled]))
    return fig


def _points_of(sim: RopeSim, snap: np.ndarray) -> np.ndarray:
    sim.restore(snap)
    return sim.points()


def _loadavg():
    try:
        return [float(x) for x in open("/proc/loadavg").read().split()[:3]]
    except OSError:  # no /proc (not Linux)
        return None


def reversal_pairs(n: int, seed: int, pool: "Pool | None" = None, cfg: PhysicsConfig | None = None) -> dict:
    """The pair test: curve c and its mirror (20-l, -dx, -dy, z) from the straight rope should give
    reversed diagrams."""
    rng = np.random.default_rng(seed)
    sim = RopeSim(cfg)
    straight = sim.reset()
    curves = [random_curve(rng) for _ in range(n)]
    jobs = [(straight, c) for c in curves] + [(straight, c.mirrored()) for c in curves]
    res = pool.run(jobs) if pool is not None else [run_curve(sim, s, c) for s, c in jobs]
    a, b = res[:n], res[n:]
    agree = 0
    valid = 0
    crossed_low = crossed_high = low = high = 0
    disagreements = []
    for c, ra, rb in zip(curves, a, b):
        if not (ra.stable and rb.stable):
            continue
        valid += 1
        pa, pb = topology.pdata_from_points(ra.points), topology.pdata_from_points(rb.points)
        if topology.reverse(pa) == pb:
            agree += 1
        elif len(disagreements) < 5:
            disagreements.append({"curve": c.to_list(), "pdata": pa.compact(), "mirror_pdata": pb.compact()})
        # crossing rates of the two halves: each curve counts for the half its link is in
        for cur, p in ((c, pa), (c.mirrored(), pb)):
            if cur.link < MID:
                low += 1
                crossed_low += p.n > 0
            elif cur.link > MID:
                high += 1
                crossed_high += p.n > 0
    return {
        "reversal_agreement": agree / valid if valid else float("nan"),
        "pairs": n,
        "valid_pairs": valid,
        "crossing_rate_low_half": crossed_low / low if low else 0.0,
        "crossing_rate_high_half": crossed_high / high if high else 0.0,
        "crossings_low_half": crossed_low,
        "crossings_high_half": crossed_high,
        "curves_low_half": low,
        "curves_high_half": high,
        "disagreements": disagreements,
    }


def sim_report(fig: dict):
    """`bench_sim`'s figures against SIM_TARGETS, as a rich Table."""
    from rich.table import Table

    tab = Table(title=f"rope simulator, {fig['curves']} curves (load average {fig['loadavg']})")
    for col in ("figure", "value", "target", ""):
        tab.add_column(col)
    for key, (op, target) in SIM_TARGETS.items():
        v = fig[key]
        ok = v <= target if op == "<=" else v >= target
        tab.add_row(key, f"{v:.3g}", f"{op} {target:g}", "[green]ok[/]" if ok else "[red]missed[/]")
    tab.add_row("steps_per_curve", f"{fig['steps_per_curve']:.0f}", "", "")
    ph = fig["phase_steps_median"]
    tab.add_row("median steps move/lower/hold/settle", "/".join(f"{ph[k]:.0f}" for k in ("move", "lower", "hold", "settle")), "", "")
    if "ms_per_curve_two_hand" in fig:
        tab.add_row("ms_per_curve, one hand / two hands (interleaved)",
                    f"{fig['ms_per_curve_one_hand_interleaved']:.3g} / {fig['ms_per_curve_two_hand']:.3g}", "", "")
        tab.add_row("held link's drift, median / max mm (share within 2 mm)",
                    f"{fig['held_drift_mm_median']:.2f} / {fig['held_drift_mm_max']:.2f} ({100 * fig['held_within_2mm']:.0f} %)", "", "")
    if "ms_per_curve_tangled" in fig:
        tab.add_row("ms_per_curve from states with crossings", f"{fig['ms_per_curve_tangled']:.3g}", "", "")
    return tab


# ---- topology ----
def _rope_like_points(n: int = 256, seed: int = 0) -> list[np.ndarray]:
    """Rope-like 22-point configurations: 0.04 m links turning randomly (0-8 crossings, most 0-2)."""
    rng = np.random.default_rng(seed)
    ropes = []
    for _ in range(n):
        ang = np.cumsum(rng.normal(0, rng.uniform(0.3, 1.5), 21)) + rng.uniform(0, 2 * np.pi)
        xy = np.concatenate([[[0.0, 0.0]], np.cumsum(0.04 * np.stack([np.cos(ang), np.sin(ang)], 1), 0)])
        z = 0.01 + np.abs(rng.normal(0, 0.02, 22))
        ropes.append(np.column_stack([xy, z]))
    return ropes


def bench_topology(seconds: float = 2.0) -> dict:
    """P-data conversions per second (22 points, for about `seconds`) and the time to build the
    graph to 4 crossings from scratch, complete and with the reference move set."""
    ropes = _rope_like_points()
    mean_cr = float(np.mean([topology.pdata_from_points(r).n for r in ropes]))
    n, t0 = 0, time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        for r in ropes:
            topology.pdata_from_points(r)
        n += len(ropes)
    pdata_per_s = n / (time.perf_counter() - t0)
    topology.clear_graph_cache()
    t0 = time.perf_counter()
    G = topology.build_graph(4)
    graph4 = time.perf_counter() - t0
    topology.clear_graph_cache()
    t0 = time.perf_counter()
    topology.build_graph(4, complete=False)
    graph4_ref = time.perf_counter() - t0
    return {"pdata_per_s": round(pdata_per_s, 1), "pdata_mean_crossings": round(mean_cr, 2),
            "graph4_seconds": round(graph4, 3), "graph4_reference_seconds": round(graph4_ref, 3),
            "graph4_states": G.number_of_nodes(), "graph4_edges": G.number_of_edges()}


def topology_report(out: dict) -> list[str]:
    """`bench_topology`'s figures against their targets, as lines."""
    return [
        f"P-data from 22 points: {out['pdata_per_s']:,.0f} per second (mean {out['pdata_mean_crossings']:.2f} "
        "crossings; target >= 20,000)",
        f"graph to 4 crossings: {out['graph4_seconds']:.2f} s complete, {out['graph4_reference_seconds']:.2f} s "
        f"reference ({out['graph4_states']} states; target <= 10 s)",
    ]


# ---- SAC ----
# Our SAC against Stable-Baselines3's on gymnasium Pendulum-v1 (same budget, seeds, network, learning
# rate, batch, gamma, tau, learning_starts; 1 update per env step), then updates/s of both at the
# rope size.  gymnasium and SB3 are imported inside these functions only (SB3 is a test extra).
ROPE_OBS_DIM = 115  # skills.OBS_DIM (66 rope coordinates + the move encoding); skills is not imported here
ROPE_ACT_DIM = 4
_SB3_MISSING = ("stable-baselines3 is not installed: install the test extra (pip install -e '.[test]' "
                "in a checkout, or pip install 'knot[test]'), or pass --no-sb3")


def _sac_bench_config(lr: float, hidden: tuple, sequential_update: bool = False):
    """The Pendulum SAC configuration, every hyper-parameter explicit (SB3's defaults where SB3 has one)."""
    from sac import SACConfig

    return SACConfig(hidden=hidden, actor_lr=lr, critic_lr=lr, alpha_lr=lr, batch_size=256,
                     learning_starts=100, gamma=0.99, tau=0.005, utd=1.0, init_alpha=1.0, target_entropy=None,
                     n_critics=2, autotune=True, sequential_update=sequential_update)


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
    import gymnasium as gym
    from stable_baselines3 import SAC as SB3SAC

    model = SB3SAC("MlpPolicy", gym.make("Pendulum-v1"), learning_rate=lr, batch_size=256, learning_starts=100,
                   gamma=0.99, tau=0.005, policy_kwargs=dict(net_arch=list(hidden)), seed=seed, device="cpu", verbose=0)
    t0, c0 = time.perf_counter(), time.process_time()
    model.learn(total_timesteps=steps)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    return wall, cpu, _sac_pendulum_eval(lambda o: model.predict(o, deterministic=True)[0], seed)


def _spaces_only_env(obs_dim: int, act_dim: int):
    """A gymnasium Env with only its spaces: SB3 needs an env to build its model, never steps it."""
    import gymnasium as gym

    env = gym.Env()
    env.observation_space = gym.spaces.Box(-np.inf, np.inf, (obs_dim,), np.float32)
    env.action_space = gym.spaces.Box(-1.0, 1.0, (act_dim,), np.float32)
    return env


def _sac_updates_per_s(obs_dim: int, act_dim: int, cfg, rounds: int, n: int) -> dict:
    """Updates/s (critic + actor + alpha + Polyak, one minibatch) of ours (as configured, with
    float32 matmuls, and with the sequential update order of SB3) and of SB3 with the same network,
    in one process with the same threads:
    `rounds` alternating bursts of `n` updates each, best burst per contestant, by wall and by
    CPU clock (the CPU figure is robust to other jobs on a shared machine)."""
    import dataclasses

    from stable_baselines3 import SAC as SB3SAC
    from stable_baselines3.common.logger import configure

    from sac import SAC, ReplayBuffer

    size, rng = 10_000, np.random.default_rng(0)
    obs, nobs = rng.normal(size=(2, size, obs_dim)).astype(np.float32)
    act = rng.uniform(-1, 1, (size, act_dim)).astype(np.float32)
    rew, done = rng.normal(size=size).astype(np.float32), rng.random(size) < 0.05
    buf = ReplayBuffer(obs_dim, act_dim, size, seed=0)
    buf.add(obs, act, rew, nobs, done)
    ours = SAC(obs_dim, act_dim, cfg, seed=0)
    ours_fp32 = SAC(obs_dim, act_dim, dataclasses.replace(cfg, bf16_matmul=False), seed=0)
    ours_seq = SAC(obs_dim, act_dim, dataclasses.replace(cfg, sequential_update=True), seed=0)
    sb3 = SB3SAC("MlpPolicy", _spaces_only_env(obs_dim, act_dim), learning_rate=cfg.critic_lr,
                 batch_size=cfg.batch_size, buffer_size=size, policy_kwargs=dict(net_arch=list(cfg.hidden)),
                 seed=0, device="cpu", verbose=0)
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


def bench_sac(steps: int = 8000, seeds=(0, 1, 2), lr: float = 1e-3, hidden=(256, 256), threads: int = 1,
              rope_obs: int = ROPE_OBS_DIM, update_rounds: int = 12, no_sb3: bool = False,
              sequential_update: bool = False, log=None) -> dict:
    """Our SAC vs SB3's on Pendulum-v1 (each seed: ours, then SB3's), then updates/s at the rope
    size (observation `rope_obs`, action 4; bursts of 40 updates). Returns the figures.
    Raises BadInput when SB3 is needed (no_sb3 False) and not installed."""
    import importlib.util

    import torch

    say = log or (lambda *_: None)
    seeds, hidden = [int(s) for s in seeds], tuple(int(h) for h in hidden)
    if not seeds or not hidden or any(h < 1 for h in hidden):
        raise BadInput(f"bench_sac needs at least one seed and positive hidden widths, got {seeds} and {hidden}")
    if not no_sb3 and importlib.util.find_spec("stable_baselines3") is None:
        raise BadInput(_SB3_MISSING)
    torch.set_num_threads(threads)
    cfg = _sac_bench_config(lr, hidden, sequential_update)
    load_start = os.getloadavg()[0]
    rows = []
    for seed in seeds:
        own = _sac_pendulum_own(seed, steps, cfg)
        say(f"seed {seed}: ours {own[2]:8.1f} in {own[0]:6.1f} s ({own[1]:.1f} CPU s)")
        sb3 = (float("nan"),) * 3
        if not no_sb3:
            sb3 = _sac_pendulum_sb3(seed, steps, lr, hidden)
            say(f"seed {seed}: SB3  {sb3[2]:8.1f} in {sb3[0]:6.1f} s ({sb3[1]:.1f} CPU s)")
        rows.append((seed, own, sb3))
    ups = {} if no_sb3 else _sac_updates_per_s(rope_obs, ROPE_ACT_DIM, cfg, update_rounds, 40)
    nan = float("nan")

    mean = statistics.fmean
    res = {
        "steps": steps, "seeds": seeds, "lr": lr, "hidden": list(hidden), "threads": threads,
        "sequential_update": sequential_update,
        "own_return": [o[2] for _, o, _ in rows], "sb3_return": [s[2] for _, _, s in rows],
        "own_wall_s": mean(o[0] for _, o, _ in rows), "sb3_wall_s": mean(s[0] for _, _, s in rows),
        "own_cpu_s": mean(o[1] for _, o, _ in rows), "sb3_cpu_s": mean(s[1] for _, _, s in rows),
        "own_wall_s_per_seed": [o[0] for _, o, _ in rows], "sb3_wall_s_per_seed": [s[0] for _, _, s in rows],
        "rope_obs_dim": rope_obs, "rope_act_dim": ROPE_ACT_DIM, "batch_size": cfg.batch_size,
        "own_updates_per_s": ups.get("own_updates_per_s", nan), "sb3_updates_per_s": ups.get("sb3_updates_per_s", nan),
        **{k: v for k, v in ups.items() if k not in ("own_updates_per_s", "sb3_updates_per_s")},
        "loadavg_start": load_start, "loadavg_end": os.getloadavg()[0],
    }
    res["own_mean_return"], res["sb3_mean_return"] = mean(res["own_return"]), mean(res["sb3_return"])
    res["updates_ratio"] = res["own_updates_per_s"] / res["sb3_updates_per_s"]
    res["pass"] = bool(res["own_mean_return"] >= res["sb3_mean_return"] and res["own_wall_s"] < res["sb3_wall_s"]
                       and res["updates_ratio"] >= 2)
    return res


def sac_report(res: dict) -> list:
    """`bench_sac`'s figures for the terminal: a rich Table per seed, the updates/s line, pass or not."""
    from rich.table import Table

    width = "x".join(map(str, res["hidden"]))
    table = Table(title=f"SAC on Pendulum-v1, {res['steps']} steps, lr {res['lr']:g}, {width}, "
                        f"{res['threads']} thread(s), load {res['loadavg_start']:.1f}")
    for col in ("seed", "ours: return", "SB3: return", "ours: wall s", "SB3: wall s"):
        table.add_column(col, justify="right")
    for seed, o_ret, s_ret, o_wall, s_wall in zip(res["seeds"], res["own_return"], res["sb3_return"],
                                                   res["own_wall_s_per_seed"], res["sb3_wall_s_per_seed"]):
        table.add_row(str(seed), f"{o_ret:.1f}", f"{s_ret:.1f}", f"{o_wall:.1f}", f"{s_wall:.1f}")
    table.add_row("mean", f"{res['own_mean_return']:.1f}", f"{res['sb3_mean_return']:.1f}",
                  f"{res['own_wall_s']:.1f}", f"{res['sb3_wall_s']:.1f}")
    out = [table]
    if "own_fp32_updates_per_s" in res:
        out.append(f"updates/s at obs {res['rope_obs_dim']}, act {res['rope_act_dim']}, batch {res['batch_size']}, "
                   f"{width}: ours {res['own_updates_per_s']:.1f} (float32 matmuls {res['own_fp32_updates_per_s']:.1f}, "
                   f"sequential update {res['own_sequential_updates_per_s']:.1f}), "
                   f"SB3 {res['sb3_updates_per_s']:.1f}: x{res['updates_ratio']:.2f}; per CPU second "
                   f"ours {res['own_updates_per_cpu_s']:.1f}, SB3 {res['sb3_updates_per_cpu_s']:.1f}")
    out.append("[green]pass[/]" if res["pass"] else "[red]not all targets met[/]")
    return out


# ---- training: the sequential loop and the overlapped one, side by side ----
def bench_train(steps: int = 1500, workers: int = 2, seed: int = 0, out=None, log=None) -> dict:
    """curves/s, updates/s and the learner's idle share of `knot train`'s SAC loop, for the
    sequential loop (staleness 0) and the overlapped one (staleness 1), in one run: the same seed and
    settings (the shipped G0 recipe's, without its prior data and evaluations), on `workers` rope
    processes; and the rope alone on the same number of workers (random curves, no learner)."""
    import tempfile

    import train

    say = log or (lambda *_: None)
    recipe = train.load_recipe("skills-C-level0")
    res: dict = {"steps": steps, "workers": workers, "seed": seed, "utd": recipe.sac.utd, "loadavg_start": _loadavg()}
    with tempfile.TemporaryDirectory(prefix="knot-bench-train-", dir=out) as tmp:
        for staleness in (0, 1):
            cfg = dataclasses.replace(recipe.train, prior_curves=0, bc_steps=0, eval_every=0, eval_episodes=8,
                                      staleness=staleness)
            say(f"training {steps} curves with staleness {staleness} on {workers} rope workers")
            r = train.train(recipe.partition, recipe.level, steps=steps, workers=workers, seed=seed,
                            out=os.path.join(tmp, f"s{staleness}"), cfg=cfg, sac_cfg=copy.deepcopy(recipe.sac),
                            progress=False)
            loop = r["loop"]
            res[f"staleness_{staleness}"] = {
                "curves_per_s": loop["curves"] / loop["seconds"], "updates_per_s": loop["updates"] / loop["seconds"],
                "learner_idle_share": loop["wait_seconds"] / loop["seconds"],
                "learner_ms_per_curve": 1e3 * (loop["seconds"] - loop["wait_seconds"]) / max(loop["curves"], 1), **loop}
    say("SAC updates alone, the recipe's network and batch, on random data")
    res["ms_per_update_alone"] = _update_ms(recipe.sac, seed)
    say(f"the rope alone: random curves on {workers} workers")
    sim = RopeSim(PhysicsConfig())
    jobs = [(s, c) for s, c, _, _ in _walk_jobs(sim, 16 * workers, np.random.default_rng(seed), 10)]
    with Pool(workers) as pool:
        pool.run(jobs[: 2 * workers])
        t0 = time.perf_counter()
        pool.run(jobs)
        res["rope_alone_curves_per_s"] = len(jobs) / (time.perf_counter() - t0)
    s0, s1 = res["staleness_0"], res["staleness_1"]
    res["overlap_speedup"] = s1["curves_per_s"] / s0["curves_per_s"]
    res["overlap_share_of_rope_alone"] = s1["curves_per_s"] / res["rope_alone_curves_per_s"]
    res["loadavg_end"] = _loadavg()
    return res


def _update_ms(sac_cfg, seed: int, n: int = 200) -> float:
    """ms a SAC gradient step of `sac_cfg`'s network and batch, on a buffer of random rope-sized data."""
    import mdp
    import sac

    act = mdp.act_dim("curve")
    agent = sac.SAC(mdp.OBS_DIM, act, copy.deepcopy(sac_cfg), seed=seed)
    buf = sac.ReplayBuffer(mdp.OBS_DIM, act, 5000, seed=seed)
    rng = np.random.default_rng(seed)
    buf.add(rng.normal(size=(5000, mdp.OBS_DIM)).astype(np.float32), rng.uniform(-1, 1, (5000, act)).astype(np.float32),
            rng.normal(size=5000).astype(np.float32), rng.normal(size=(5000, mdp.OBS_DIM)).astype(np.float32),
            np.zeros(5000, np.float32))
    agent.update(buf, env_steps=10)  # as the loop calls it (bf16 matmuls where the CPU has AMX)
    before, t0 = agent.n_updates, time.perf_counter()
    agent.update(buf, env_steps=n)
    return 1e3 * (time.perf_counter() - t0) / max(agent.n_updates - before, 1)


def train_report(res: dict) -> list:
    """The figures as lines of at most 80 columns."""
    load = ", ".join(f"{x:g}" for x in res["loadavg_start"])
    out = [f"{res['steps']} curves a loop, {res['workers']} rope workers, seed {res['seed']}, UTD {res['utd']:g}",
           f"load average at the start: {load}"]
    for s, name in ((0, "sequential"), (1, "overlapped")):
        r = res[f"staleness_{s}"]
        out.append(f"{name}: {r['curves_per_s']:.1f} curves/s, {r['updates_per_s']:.1f} updates/s, learner idle "
                   f"{100 * r['learner_idle_share']:.0f} %, busy {r['learner_ms_per_curve']:.1f} ms/curve")
    out.append(f"a SAC update alone: {res['ms_per_update_alone']:.1f} ms; the rope alone: "
               f"{res['rope_alone_curves_per_s']:.1f} curves/s")
    out.append(f"overlapped / sequential: {res['overlap_speedup']:.2f}x; overlapped / rope alone: "
               f"{100 * res['overlap_share_of_rope_alone']:.0f} %")
    return out
