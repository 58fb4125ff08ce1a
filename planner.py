"""The TWISTED search: plans in the high-level graph, a tree of reached configurations,
low-level executors behind one interface, replanning, random exploration and a hard time budget.

How one run goes (`tie`):
  * `Plans` turns the goal set into a DAG over the high-level graph, once: a reverse BFS from the goal
    diagrams gives every state that can still reach a goal (all moves add crossings, so the DAG is
    finite), and a count of the plans from each state. A plan is drawn uniformly over all plans
    from a state by walking successors with probability ∝ their plan counts; nothing is enumerated.
    Every state of the graph has its plans, so replanning from a state reached mid-way needs no
    search at all (the reference compared search depth with the absolute crossing count and so
    could hardly replan from intermediate states; that bug cannot happen here).
  * `Tree` holds the reached configurations: snapshot, points, P-data, the parent and the parent
    edge (the curves and the P-data after each).
  * Each iteration picks a start state among the reached states that have plans (∝ crossings + 1, as
    the reference), a plan from it and a configuration of it (uniform), then follows the plan: the
    executor proposes a batch of episodes for the plan's next move, they run on the worker pool,
    every configuration an episode passes through (a skill episode's intermediate ones too) that can
    still reach the goal and has at least the source's crossings joins T, and the plan continues
    from a result that hit the planned next state (else it is dropped).
  * With a small probability the iteration explores instead: random curves from a random reached
    configuration until a new useful state appears.
  * The run stops when a goal diagram is in T or the wall-clock budget is spent. The budget is
    checked before every batch, and batches are short, so a run overshoots by at most one batch.

Executors: `random` (random curves), `aimed` (uniform curves in the planned move's frame), `inverse` (TWISTED's single-step inverse model of inverse.py,
trained on random transitions that add one crossing), `skills` (the trained agents of skills.py).
"""
from __future__ import annotations

import hashlib
import os
import time
from collections import Counter
from dataclasses import dataclass
from pathlib import Path

import numpy as np

import evidence
import inverse
import knots
import mdp
import topology
import trajectory
from rope_sim import Curve, PhysicsConfig, Pool, RopeSim, random_curve
from topology import PData, pdata_from_points

MAX_GOAL_CROSSINGS = 4  # the high-level graph is built up to this many crossings (8,541 states)
REPO = Path(__file__).resolve().parent
DEFAULT_POLICIES = REPO / "policies"  # the policies shipped with the package


# ---------------------------------------------------------------------------------------------
# plans: a DAG over the high-level graph
# ---------------------------------------------------------------------------------------------
def resolve_goals(target: str) -> tuple[str, list[PData]]:
    """A target name or P-data string -> (label, goal diagrams). ValueError with a one-line message
    for an unknown name, malformed P-data or a diagram the planner cannot reach."""
    goals = knots.resolve_target(target)
    if not goals:
        raise ValueError(f"target {target!r} has no diagrams")
    Plans.check_goals(goals)
    try:
        label = topology.parse_pdata(target).compact() or "unknot"
    except ValueError:  # a name (or an alias of one)
        label = str(target).strip().lower()
    return label, list(goals)


class Plans:
    """All plans from any state to a goal set, memoised as a DAG.

    `dist[s]` is the number of moves from s to the nearest goal (reverse BFS), `count[s]` the number
    of distinct move sequences (state paths) from s to a goal; goals are terminal. `edge_ok(s, t)`
    restricts the moves an executor can attempt (e.g. the inverse model knows only +1 moves).
    """

    def __init__(self, goals, graph=None, edge_ok=None):
        goals = list(dict.fromkeys(goals))
        self.check_goals(goals)
        n_max = max(g.n for g in goals)
        self.graph = graph if graph is not None else topology.build_graph(max(n_max, 1))
        self.goals = frozenset(g for g in goals if g in self.graph)
        if not self.goals:
            raise ValueError("target is not reachable: no goal diagram is a state of the high-level graph")
        g = self.graph
        self.dist: dict[PData, int] = {t: 0 for t in self.goals}
        frontier = list(self.goals)
        while frontier:
            nxt = []
            for t in frontier:
                for s in g.predecessors(t):
                    if s in self.goals or (edge_ok is not None and not edge_ok(s, t)):
                        continue
                    if s not in self.dist:
                        self.dist[s] = self.dist[t] + 1
                        nxt.append(s)
            frontier = nxt
        # the DAG: s -> t for every allowed edge into a state that reaches a goal
        self.succ: dict[PData, list[PData]] = {}
        self.count: dict[PData, int] = {t: 1 for t in self.goals}
        for s in sorted((s for s in self.dist if s not in self.goals), key=lambda p: -p.n):
            nexts = [t for t in g.successors(s) if t in self.dist and (edge_ok is None or edge_ok(s, t))]
            self.succ[s] = nexts
            self.count[s] = sum(self.count[t] for t in nexts)  # successors have more crossings: done

    @staticmethod
    def check_goals(goals) -> None:
        if not goals:
            raise ValueError("no goal diagrams")
        n = max(g.n for g in goals)
        if n > MAX_GOAL_CROSSINGS:
            raise ValueError(f"target has {n} crossings; the planner plans up to {MAX_GOAL_CROSSINGS}")

    def is_goal(self, p: PData) -> bool:
        return p in self.goals

    def useful(self, p: PData) -> bool:
        """p is a goal or has a plan to one."""
        return p in self.dist

    def sample(self, s: PData, rng: np.random.Generator) -> list[PData]:
        """A plan from s, uniform over all plans: the state sequence s, ..., goal."""
        if s not in self.dist:
            raise ValueError(f"no plan from {s.compact() or 'the unknot'}")
        path = [s]
        while path[-1] not in self.goals:
            nexts = self.succ[path[-1]]
            w = np.array([self.count[t] for t in nexts], dtype=float)
            path.append(nexts[int(rng.choice(len(nexts), p=w / w.sum()))])
        return path

    def moves(self, s: PData, t: PData) -> list:
        return list(self.graph.edges[s, t].get("moves", []))


# ---------------------------------------------------------------------------------------------
# the tree of reached configurations
# ---------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Step:
    """One executed curve and the state after it."""

    curve: Curve
    pdata: PData
    points: np.ndarray  # (22, 3) after the curve


@dataclass
class Node:
    pdata: PData
    snapshot: np.ndarray
    points: np.ndarray
    parent: int  # -1 for the root
    steps: tuple  # the parent edge: tuple[Step, ...]
    seconds: float  # when it was reached, since the start of the run


class Tree:
    """T: every reached configuration, with its parent edge."""

    def __init__(self, root_snapshot: np.ndarray, root_points: np.ndarray):
        self.nodes: list[Node] = []
        self.add(pdata_from_points(root_points), root_snapshot, root_points, -1, (), 0.0)

    def add(self, pdata, snapshot, points, parent, steps, seconds) -> int:
        self.nodes.append(Node(pdata, snapshot, np.asarray(points, dtype=np.float32), parent, tuple(steps), seconds))
        return len(self.nodes) - 1

    def __len__(self):
        return len(self.nodes)

    def path(self, i: int) -> list[int]:
        out = []
        while i >= 0:
            out.append(i)
            i = self.nodes[i].parent
        return out[::-1]

    def steps_to(self, i: int) -> list[Step]:
        return [s for j in self.path(i) for s in self.nodes[j].steps]


# ---------------------------------------------------------------------------------------------
# executors
# ---------------------------------------------------------------------------------------------
@dataclass
class Episode:
    """What an executor ran from one configuration: its curves and the P-data, points and snapshot
    after each. An unstable episode (a blown-up curve) holds only the curves before that one, each of
    which the planner keeps like any other."""

    curves: list
    pdatas: list  # P-data after each curve
    points: list  # (22, 3) after each curve
    snapshots: list  # snapshot after each curve
    stable: bool = True

    @property
    def snapshot(self) -> np.ndarray | None:
        return self.snapshots[-1] if self.snapshots else None


class CurveBudget:
    """The pool a search runs on, with a hard limit on the curves it simulates in all (None: no
    limit). A batch that would pass the limit runs only its first jobs. Every executor's curves go
    through `run`, so they all count the same way: each curve sent to the simulator is one."""

    def __init__(self, pool, limit: int | None = None):
        self.pool, self.limit, self.used = pool, limit, 0
        self.cfg, self.workers = pool.cfg, pool.workers
        self.sim_s = 0.0  # wall time inside the simulator pool

    def exhausted(self) -> bool:
        return self.limit is not None and self.used >= self.limit

    def run(self, jobs) -> list:
        jobs = list(jobs) if self.limit is None else list(jobs)[: max(0, self.limit - self.used)]
        self.used += len(jobs)
        if not jobs:
            return []
        t = time.monotonic()
        try:
            return self.pool.run(jobs)
        finally:
            self.sim_s += time.monotonic() - t


def single_curve_episodes(pool: Pool, snapshot: np.ndarray, curves) -> list[Episode]:
    """Run each curve once from `snapshot` on the pool: one one-curve episode per curve."""
    out = []
    for c, r in zip(curves, pool.run([(snapshot, c) for c in curves])):
        if r.stable:
            out.append(Episode([c], [pdata_from_points(r.points)], [r.points], [r.snapshot]))
        else:
            out.append(Episode([], [], [], [], stable=False))
    return out


def one_torch_thread() -> None:
    """Network inference in the search runs on one torch thread: torch's float reductions depend on
    the thread count (outputs differ by ~1e-7, and the rope turns that into another curve), so a
    seeded search gives the same result in this process, in a Ray task or beside other work."""
    import torch

    if torch.get_num_threads() != 1:
        torch.set_num_threads(1)


class Executor:
    """The low level: proposes and runs a batch of episodes for one planned transition src -> dst."""

    name = "base"
    DEFAULT_BATCH = 6  # episodes per call; the reference executes 6 per transition
    batch = DEFAULT_BATCH
    blind = False  # whether its curves ignore the planned move (then a batch tries every next state at once)

    def edge_ok(self, src: PData, dst: PData) -> bool:
        """Whether this executor can attempt the move src -> dst (restricts the plans)."""
        return True

    def episodes(self, node: Node, dst: PData, moves: list, rng: np.random.Generator, pool: Pool,
                 deadline: float) -> list[Episode]:
        raise NotImplementedError

    def describe(self) -> str:
        # a non-default batch is its own column, so that its records never settle the default's
        return self.column_name() + ("" if self.batch == self.DEFAULT_BATCH else f"-b{self.batch}")

    def column_name(self) -> str:
        """The executor's column at its default batch."""
        return self.name

    def weights(self) -> str | None:
        """A digest of the learned weights this executor acts with (None: it has none), so that an
        evaluation never counts runs of other weights under the same column."""
        return None


def weights_digest(modules: dict) -> str:
    """sha1 (12 hex digits) of the named torch modules' parameters and buffers, in key order."""
    h = hashlib.sha1()
    for key in sorted(modules):
        for name, t in modules[key].state_dict().items():
            h.update(f"{key}.{name}:{tuple(t.shape)}".encode())
            h.update(t.detach().cpu().contiguous().numpy().tobytes())
    return h.hexdigest()[:12]


class RandomExecutor(Executor):
    """Random curves, uniform over the curve ranges, blind to the planned move."""

    name = "random"
    blind = True

    def __init__(self, batch: int = Executor.DEFAULT_BATCH):
        self.batch = int(batch)

    def episodes(self, node, dst, moves, rng, pool, deadline):
        return single_curve_episodes(pool, node.snapshot, [random_curve(rng) for _ in range(self.batch)])


class AimedExecutor(Executor):
    """Uniform curves aimed at the planned move: each reads 4 uniform numbers in the frame of one
    of the edge's moves (drawn uniformly), grasping a link of its over segment and landing past a
    link of its under segment (mdp.aimed_curve). No learning: the baseline of what the move's frame
    alone gives."""

    name = "aimed"

    def __init__(self, batch: int = Executor.DEFAULT_BATCH):
        self.batch = int(batch)

    def episodes(self, node, dst, moves, rng, pool, deadline):
        start = mdp.Start(node.snapshot, node.points, node.pdata)
        per_move = [mdp.move_segments(start, m) for m in moves]
        segs = [per_move[int(rng.integers(len(moves)))] for _ in range(self.batch)]
        curves = [mdp.aimed_curve(node.points, *s, rng.uniform(-1.0, 1.0, 4)) for s in segs]
        return single_curve_episodes(pool, node.snapshot, curves)


class SkillsExecutor(Executor):
    """The trained skills of one partition (skills.py): a batch of episodes of up to M curves for
    the planned move, run in lockstep on the pool, with the agent the partition maps the
    transition to. Each episode's move is one of the edge's parameter variants, drawn uniformly."""

    name = "skills"
    DEFAULT_BATCH = 3

    def __init__(self, skills, batch: int = DEFAULT_BATCH, deterministic: bool = False):
        self.skills, self.batch, self.deterministic = skills, int(batch), deterministic

    @classmethod
    def load(cls, policies=None, batch: int = DEFAULT_BATCH) -> "SkillsExecutor":
        import skills as skills_mod  # loads torch and the agents: only when asked for

        return cls(skills_mod.Skills.load(Path(policies) if policies is not None else DEFAULT_POLICIES), batch)

    def _servable(self, src, moves):
        ok = []
        for m in moves:
            try:
                self.skills.key_for(src, m)
                ok.append(m)
            except KeyError:
                pass
        return ok

    def episodes(self, node, dst, moves, rng, pool, deadline):
        moves = self._servable(node.pdata, moves)
        if not moves:
            return []
        one_torch_thread()
        self.skills.reseed(int(rng.integers(2**62)))  # each agent samples with its own generator
        start = mdp.Start(node.snapshot, node.points, node.pdata)
        mv = [moves[int(rng.integers(len(moves)))] for _ in range(self.batch)]
        eps = mdp.run_episodes(pool, [start] * self.batch, mv, self.skills.policy(self.deterministic),
                               self.skills.M, rewards=self.skills.rewards, spaces=self.skills.space_for)
        # an episode ends at its first topology change (mdp.step_outcome): every step before the
        # last is a configuration of the source state; an unstable curve leaves the steps before it
        return [Episode(list(e.curves), list(e.pdatas), list(e.points), list(e.snapshots),
                        stable=e.outcome != "invalid") for e in eps]

    def column_name(self):
        return f"skills-{self.skills.partition}"

    def weights(self):
        return weights_digest({k: a.actor for k, a in self.skills.agents.items()})


class InverseExecutor(Executor):
    """TWISTED's baseline: sample a batch of single curves from the inverse model conditioned on the
    configuration and the planned next state. It was trained on +1 transitions only, so the plans
    it follows are restricted to R1 and Cross moves."""

    name = "inverse"

    def __init__(self, net, batch: int = Executor.DEFAULT_BATCH, path: str = ""):
        self.net, self.batch, self.path = net, int(batch), str(path)

    @classmethod
    def load(cls, policies=None, batch: int = Executor.DEFAULT_BATCH) -> "InverseExecutor":
        path = Path(policies) if policies is not None else DEFAULT_POLICIES
        if path.is_dir() or not path.suffix:
            path = path / "inverse.pt"
        net, _ = inverse.load_inverse(path)
        return cls(net, batch, path)

    def edge_ok(self, src, dst):
        return dst.n == src.n + 1

    def weights(self):
        return weights_digest({"inverse": self.net})

    def episodes(self, node, dst, moves, rng, pool, deadline):
        one_torch_thread()
        curves = inverse.sample_curves(self.net, node.points, node.pdata, dst, self.batch, rng)
        return single_curve_episodes(pool, node.snapshot, curves)


EXECUTORS = ("skills", "random", "aimed", "inverse")


def make_executor(name: str, policies: str | os.PathLike | None = None, **kw) -> Executor:
    """`random`, `aimed`, `inverse` or `skills` -> an Executor. ValueError for an unknown name or missing policies."""
    if name == "random":
        return RandomExecutor(**kw)
    if name == "aimed":
        return AimedExecutor(**kw)
    if name == "inverse":
        return InverseExecutor.load(policies, **kw)
    if name == "skills":
        return SkillsExecutor.load(policies, **kw)
    raise ValueError(f"unknown executor {name!r}: use {_one_of(EXECUTORS)}")


# ---------------------------------------------------------------------------------------------
# the search
# ---------------------------------------------------------------------------------------------
SEARCHES = ("evidence", "scored", "reference")


@dataclass
class SearchConfig:
    """Knobs of the TWISTED loop. `search` picks the loop: `reference` is the paper's (start state,
    plan and configuration by fixed rules, random exploration), `evidence` chooses all three by
    Thompson sampling from the hit counts of the run so far (evidence.py) and does not explore apart,
    and `scored` is `evidence` with a configuration scorer: a fresh configuration is the one of
    `scorer_draws` uniform draws whose planned move has the longest under segment (`segment_score`)."""

    search: str = "scored"
    explore_prob: float = 0.05  # chance that an iteration explores with random curves (reference: 0.05)
    explore_curves: int = 100  # random curves per exploration at most (reference: 100)
    explore_batch: int = 6  # random curves per exploration batch
    max_configs: int = 4000  # configurations per state kept for sampling (older ones stay in T)
    start_weight: str = "crossings+1"  # start state ∝ crossings + 1 (reference); or "uniform"
    edge_prior: tuple = (1.0, 1.0)  # evidence: Beta(a, b) prior of an edge's hit rate per batch
    config_strength: float = 2.0  # evidence: pseudo-batches the edge's rate counts for in a fresh configuration
    scorer_draws: int = 8  # scored: untried configurations drawn per choice, the best-scored one tried


class Search:
    """The state of one TWISTED run. `tie` drives it; tests poke at it."""

    def __init__(self, plans: Plans, executor: Executor, pool: Pool, seed: int = 0,
                 cfg: SearchConfig | None = None, sim: RopeSim | None = None):
        self.plans, self.executor = plans, executor
        self.pool = pool if isinstance(pool, CurveBudget) else CurveBudget(pool)
        self.cfg = cfg or SearchConfig()
        self.rng = np.random.default_rng(seed)
        self.t0 = time.monotonic()
        sim = sim or RopeSim(pool.cfg)
        snap = sim.reset()
        self.tree = Tree(snap, sim.points())
        self.stats = Counter()  # curves, batches, iterations, explorations, plan_hits
        self.spent = {"by_crossings": Counter(), "by_moves_left": Counter(), "last_move": 0, "exploring": 0}
        self.search_s = 0.0  # wall time of the search's own choices and bookkeeping
        self.edges = evidence.EdgeModel(plans.succ, plans.goals, self.cfg.edge_prior)
        self.config_evidence = evidence.ConfigEvidence(self.cfg.config_strength)
        self.starts = Counter()  # crossings of the chosen start states
        self.first_reached: dict[PData, float] = {self.tree.nodes[0].pdata: 0.0}
        self._configs: dict[PData, list[int]] = {self.tree.nodes[0].pdata: [0]}
        self._start_states: list[PData] = []
        self._scores: dict = {}  # scored: (node, dst) -> segment_score
        self.last_batch_s: float | None = None  # elapsed seconds when the last batch of curves began
        self.goal_node: int | None = 0 if plans.is_goal(self.tree.nodes[0].pdata) else None
        if self.goal_node is None:
            self._note_state(self.tree.nodes[0].pdata)

    # -- bookkeeping --
    def elapsed(self) -> float:
        return time.monotonic() - self.t0

    def _note_state(self, p: PData):
        if not self.plans.is_goal(p) and self.plans.count.get(p, 0) > 0:
            self._start_states.append(p)

    def absorb(self, parent: int, episodes) -> list[tuple[int, bool]]:
        """Add every useful configuration an episode passed through to T, each curve's result a node
        whose parent is the one before it (the first's: `parent`), so each node's path replays to it.
        A dropped result's curve joins the next kept node's edge. (node id, whether its state is
        new) per added node, in order."""
        src = self.tree.nodes[parent].pdata
        out = []
        now = self.elapsed()
        for ep in episodes:
            if not ep.stable:
                self.stats["unstable"] += 1
            at, pending = parent, []
            for c, p, x, snap in zip(ep.curves, ep.pdatas, ep.points, ep.snapshots):
                pending.append(Step(c, p, np.asarray(x, dtype=np.float32)))
                if p.n < src.n or not self.plans.useful(p):
                    self.stats["off_plan"] += 1
                    continue
                at = self.tree.add(p, snap, x, at, pending, now)
                pending = []
                out.append((at, self._keep(p, at, now)))
        return out

    def _keep(self, p: PData, i: int, now: float) -> bool:
        """Node i of state p joins p's configurations (at most max_configs: then it replaces a random
        one); whether p is a new state."""
        new = p not in self._configs
        if new:
            self._configs[p] = []
            self.first_reached[p] = now
            self._note_state(p)
        cfgs = self._configs[p]
        if len(cfgs) < self.cfg.max_configs:
            cfgs.append(i)
        else:
            cfgs[int(self.rng.integers(len(cfgs)))] = i
        if self.goal_node is None and self.plans.is_goal(p):
            self.goal_node = i
        return new

    def pick_start(self) -> PData:
        states = self._start_states
        if self.cfg.start_weight == "uniform":
            return states[int(self.rng.integers(len(states)))]
        w = np.array([p.n + 1.0 for p in states])
        return states[int(self.rng.choice(len(states), p=w / w.sum()))]

    def pick_config(self, p: PData) -> int:
        cfgs = self._configs[p]
        return cfgs[int(self.rng.integers(len(cfgs)))]

    # -- one iteration --
    def step(self, deadline: float) -> None:
        self.stats["iterations"] += 1
        if self.rng.random() < self.cfg.explore_prob:
            self.explore(deadline)
        else:
            self.follow_plan(deadline)
        self.stats["curves"] = self.pool.used

    def _spend(self, src: PData, used_before: int, last_move: bool = False, exploring: bool = False) -> int:
        """Account the curves of the batch just run from a configuration of src; returns them."""
        k = self.pool.used - used_before
        self.spent["by_crossings"][src.n] += k
        self.spent["by_moves_left"][self.plans.dist.get(src, -1)] += k
        self.spent["last_move"] += k if last_move else 0
        self.spent["exploring"] += k if exploring else 0
        return k

    def breakdown(self) -> dict:
        """Where the curves went: by the source's crossings and moves left to the goal, on last-move
        attempts, on exploration; and the distinct configurations kept per reached state."""
        configs = Counter(n.pdata for n in self.tree.nodes)
        return {"by_crossings": {str(k): v for k, v in sorted(self.spent["by_crossings"].items())},
                "by_moves_left": {str(k): v for k, v in sorted(self.spent["by_moves_left"].items())},
                "last_move": self.spent["last_move"], "exploring": self.spent["exploring"],
                "configs": {p.compact() or "unknot": configs[p] for p in sorted(configs, key=lambda p: (p.n, str(p)))}}

    def out_of_budget(self, deadline: float) -> bool:
        return time.monotonic() >= deadline or self.pool.exhausted()

    def choose(self) -> tuple[list[PData], int]:
        """A plan and the configuration to start it from: start state ∝ crossings + 1, a uniform plan
        and a uniform configuration (the reference)."""
        s = self.pick_start()
        plan = self.plans.sample(s, self.rng)
        return plan, self.pick_config(s)

    def follow_plan(self, deadline: float) -> None:
        t0 = time.monotonic()
        plan, node = self.choose()
        self.starts[plan[0].n] += 1
        self.search_s += time.monotonic() - t0
        for dst in plan[1:]:
            if self.goal_node is not None or self.out_of_budget(deadline):
                return
            src = self.tree.nodes[node].pdata
            self.last_batch_s = self.elapsed()
            used = self.pool.used
            eps = self.executor.episodes(self.tree.nodes[node], dst, self.plans.moves(src, dst), self.rng,
                                         self.pool, deadline)
            t0 = time.monotonic()
            curves = self._spend(src, used, last_move=self.plans.is_goal(dst))
            self.stats["batches"] += 1
            added = self.absorb(node, eps)
            hits = [i for i, _ in added if self.tree.nodes[i].pdata == dst]
            self._record(node, dst, {self.tree.nodes[i].pdata for i, _ in added}, curves)
            self.search_s += time.monotonic() - t0
            if not hits:
                return  # plan dropped; the next iteration replans from whatever T holds now
            self.stats["plan_hits"] += 1
            node = hits[-1]  # the reference continues from the last hit

    def _record(self, node: int, dst: PData, reached: set, curves: int) -> None:
        """The evidence of one batch from `node` aimed at dst (kept by both searches; only the
        evidence search chooses by it). A blind executor's batch tries every next state at once."""
        src = self.tree.nodes[node].pdata
        for t in (self.plans.succ[src] if self.executor.blind else [dst]):
            self.edges.record(src, t, t in reached, curves)
        self.config_evidence.record(src, dst, node, dst in reached)

    def explore(self, deadline: float) -> None:
        """Random curves from a random reached configuration, until a new useful state appears."""
        self.stats["explorations"] += 1
        states = list(self._configs)
        node = self.pick_config(states[int(self.rng.integers(len(states)))])
        left = self.cfg.explore_curves
        while left > 0 and self.goal_node is None and not self.out_of_budget(deadline):
            k = min(left, self.cfg.explore_batch)
            left -= k
            self.last_batch_s = self.elapsed()
            used = self.pool.used
            eps = single_curve_episodes(self.pool, self.tree.nodes[node].snapshot, [random_curve(self.rng) for _ in range(k)])
            self._spend(self.tree.nodes[node].pdata, used, exploring=True)
            self.stats["batches"] += 1
            if any(new for _, new in self.absorb(node, eps)):
                return

    # -- results --
    def best_node(self) -> int:
        """The goal node, else the reached configuration closest to the goal (fewest moves left,
        then most crossings, then earliest)."""
        if self.goal_node is not None:
            return self.goal_node
        best = min(self._configs, key=lambda p: (self.plans.dist[p], -p.n, self.first_reached[p]))
        return self._configs[best][0] if best != self.tree.nodes[0].pdata else 0

    def reached(self) -> dict[int, int]:
        """Distinct useful states reached, by crossing count."""
        return dict(sorted(Counter(p.n for p in self._configs).items()))


class EvidenceSearch(Search):
    """The search that chooses from evidence (evidence.py): each iteration draws a hit rate per plan
    edge from its Beta posterior, starts from the reached state whose best plan has the most drawn
    success per expected curve, tries its first move from the configuration with the best draw, and
    follows the plan while it hits. A blind executor's batch (random curves) counts as a try of every
    next state of its source at once."""

    def step(self, deadline: float) -> None:
        self.stats["iterations"] += 1
        self.follow_plan(deadline)
        self.stats["curves"] = self.pool.used

    def choose(self) -> tuple[list[PData], int]:
        b = self.stats["batches"]
        value, nxt = self.edges.draw(self.rng, self.pool.used / b if b else float(self.executor.batch))
        starts = [p for p in self._start_states if p in nxt]
        s = max(starts, key=lambda p: value[p][0] / max(value[p][1], 1e-9))
        plan = [s]
        while plan[-1] not in self.plans.goals:
            plan.append(nxt[plan[-1]])
        score = self._scorer(s, plan[1]) if self.cfg.search == "scored" else None
        node = self.config_evidence.choose(s, plan[1], self._configs[s], self.edges.mean(s, plan[1]), self.rng,
                                           score, self.cfg.scorer_draws)
        return plan, node

    def _scorer(self, src: PData, dst: PData):
        """node -> `segment_score` of its configuration for the move src -> dst (cached per node)."""
        cache = self._scores
        moves = self.plans.moves(src, dst)

        def score(i: int) -> int:
            if (i, dst) not in cache:
                cache[i, dst] = segment_score(self.tree.nodes[i], moves)
            return cache[i, dst]
        return score


def segment_score(node: Node, moves: list) -> int:
    """The configuration scorer: links in the longest under segment of `moves` from this configuration
    (for R1, the segment that makes the loop). Where the crossings fall along the rope differs between
    configurations of one state, and a move lands more often across a longer segment."""
    start = mdp.Start(node.snapshot, node.points, node.pdata)
    return max(len(mdp.move_segments(start, m)[1]) for m in moves)


def make_search(plans: Plans, executor: Executor, pool, seed: int = 0, cfg: SearchConfig | None = None) -> Search:
    """The search `cfg.search` names. ValueError for an unknown name."""
    cfg = cfg or SearchConfig()
    check_search(cfg.search)
    return (Search if cfg.search == "reference" else EvidenceSearch)(plans, executor, pool, seed=seed, cfg=cfg)


def check_search(name: str) -> None:
    if name not in SEARCHES:
        raise ValueError(f"unknown search {name!r}: use {_one_of(SEARCHES)}")


def _one_of(names) -> str:
    """('a', 'b', 'c') -> 'a, b or c', for the errors that list the known names."""
    return f"{', '.join(names[:-1])} or {names[-1]}"


def progress_info(search: Search) -> dict:
    """What a progress display shows of a running search: time, curves, tree size, the best state."""
    best = search.tree.nodes[search.best_node()].pdata
    return {"seconds": search.elapsed(), "curves": int(search.stats["curves"]), "nodes": len(search.tree),
            "best": best.compact() or "unknot", "best_crossings": best.n, "moves_left": search.plans.dist.get(best),
            "solved": search.goal_node is not None}


@dataclass
class TieResult:
    success: bool
    seconds: float  # wall time of the run (to the solution when solved)
    curves: int  # curves simulated by the whole search
    final_pdata: PData  # the goal reached, or the closest state reached
    trajectory: dict  # the curves from the straight rope and the P-data after each (`trajectory_dict`)
    stats: dict


def tie(goals, executor: Executor | str = "random", budget_s: float = 1800.0, seed: int = 0,
        workers: int | None = None, pool: Pool | None = None, policies=None, cfg: SearchConfig | None = None,
        physics: PhysicsConfig | None = None, log=None, log_every_s: float = 10.0, label: str = "",
        progress=None, max_curves: int | None = None) -> TieResult:
    """Tie one of the goal diagrams within `budget_s` seconds of wall time (a hard limit: checked before
    every batch) and, if given, `max_curves` simulated curves (a hard limit: no curve past it runs);
    whichever comes first ends the run. Under a curve budget alone the run depends only on the seed.
    `cfg.search` picks the loop (SearchConfig). Bad goals or an unknown search raise ValueError before
    anything runs; an executor's exception propagates.
    `progress(search)` is called after every iteration (a display reads `progress_info(search)`)."""
    t_start = time.monotonic()
    deadline = t_start + float(budget_s)
    cfg = cfg or SearchConfig()
    check_search(cfg.search)
    if isinstance(executor, str):
        executor = make_executor(executor, policies)
    goals = list(goals)
    plans = Plans(goals, edge_ok=executor.edge_ok)
    own_pool = pool is None
    if own_pool:
        from cluster import make_pool

        pool = make_pool(workers, cfg=physics)
    try:
        search = make_search(plans, executor, CurveBudget(pool, max_curves), seed=seed, cfg=cfg)
        search.t0 = t_start
        next_log = t_start + log_every_s
        while search.goal_node is None and not search.out_of_budget(deadline):
            search.step(deadline)
            if progress is not None:
                progress(search)
            if log is not None and time.monotonic() >= next_log:
                next_log = time.monotonic() + log_every_s
                el = search.elapsed()
                log(f"{el:6.0f}s  curves {search.stats['curves']:6d} ({search.stats['curves'] / el:.1f}/s)  "
                    f"nodes {len(search.tree)}  states by crossings {search.reached()}")
        seconds = search.elapsed()
        success = search.goal_node is not None
        if success:
            seconds = search.tree.nodes[search.goal_node].seconds
            success = seconds <= budget_s
        node = search.best_node()
        stats = dict(search.stats, reached=search.reached(), starts=dict(sorted(search.starts.items())),
                     nodes=len(search.tree), total_seconds=search.elapsed(), last_batch_s=search.last_batch_s,
                     search=cfg.search, breakdown=search.breakdown(), edges=search.edges.to_json(),
                     search_s=round(search.search_s, 3),
                     sim_s=round(search.pool.sim_s, 3))
        search.stats["curves"] = search.pool.used
        traj = trajectory.trajectory_dict(search.tree.steps_to(node), success=success, seconds=seconds, goals=goals,
                               executor=executor.describe(), seed=seed, curves=search.stats["curves"],
                               budget_s=budget_s, physics=pool.cfg, label=label, workers=pool.workers,
                               max_curves=max_curves, search=cfg.search)
        return TieResult(success, seconds, int(search.stats["curves"]), search.tree.nodes[node].pdata, traj, stats)
    finally:
        if own_pool:
            pool.close()
