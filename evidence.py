"""Evidence for the search: where moves succeed, learned within a run.

The reference TWISTED loop picks its start state, plan and configuration by fixed rules and learns
nothing from what it tried. The evidence search keeps counts instead, and chooses by Thompson
sampling from them:

  * `EdgeModel`: per high-level edge src -> dst, the batches tried, the batches with a hit (a result
    in dst) and the curves they cost. Each batch is a Bernoulli trial with an unknown hit rate under
    a Beta prior. Every iteration draws one rate per edge and picks the start state and plan with the
    best drawn success per expected curve, by a backward pass over the plan DAG (all moves add
    crossings, so the DAG is acyclic and small). An edge that keeps failing is drawn low, and the
    search turns to the plans through the goal's other predecessors, or to making more
    configurations upstream.
  * `ConfigEvidence`: per (configuration, planned next state), the batches tried and the hits.
    Untried configurations go first; one that hit competes with them by its posterior draw, and once
    all are tried, one that keeps failing gets drawn low. With a configuration scorer (the `scored`
    search), an untried configuration is the best-scored of a few uniform draws (a tournament).

Nothing here touches the rope: states and configurations are opaque keys (P-data, node ids).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass
class EdgeCounts:
    batches: int = 0
    hits: int = 0
    curves: int = 0


class EdgeModel:
    """Beta-Bernoulli hit rates per edge of a plan DAG, and plan choice by Thompson sampling.

    `succ[s]` lists the DAG successors of every non-goal state s; `goals` are terminal. `prior` is the
    Beta(a, b) of an edge's per-batch hit rate before any evidence."""

    def __init__(self, succ: dict, goals, prior=(1.0, 1.0)):
        self.succ, self.goals = succ, frozenset(goals)
        self.a0, self.b0 = float(prior[0]), float(prior[1])
        self.counts: dict = {}
        # most crossings first: every successor of a state comes before it
        self.order = sorted(succ, key=lambda s: -s.n)

    def record(self, src, dst, hit: bool, curves: int) -> None:
        c = self.counts.setdefault((src, dst), EdgeCounts())
        c.batches += 1
        c.hits += int(bool(hit))
        c.curves += int(curves)

    def _ab(self, edge) -> tuple[float, float]:
        c = self.counts.get(edge)
        return (self.a0, self.b0) if c is None else (self.a0 + c.hits, self.b0 + c.batches - c.hits)

    def to_json(self) -> dict:
        """The counts, as {"src>dst" (compact P-data): [batches, hits, curves]}."""
        return {f"{s.compact() or 'unknot'}>{t.compact()}": [c.batches, c.hits, c.curves]
                for (s, t), c in sorted(self.counts.items(), key=lambda kv: (kv[0][0].n, str(kv[0][0]), str(kv[0][1])))}

    def mean(self, src, dst) -> float:
        a, b = self._ab((src, dst))
        return a / (a + b)

    def cost(self, src, dst, default: float) -> float:
        """Expected curves of one batch on this edge: its own mean, shrunk towards `default` by one batch."""
        c = self.counts.get((src, dst))
        return (default + (c.curves if c else 0)) / (1 + (c.batches if c else 0))

    def draw(self, rng: np.random.Generator, default_cost: float) -> tuple[dict, dict]:
        """One Thompson draw: (value, next) where value[s] = (success, curves) of the best plan from s
        under the drawn rates (best by success per expected curve) and next[s] its first step."""
        edges = [(s, t) for s in self.order for t in self.succ[s]]
        ab = np.array([self._ab(e) for e in edges], dtype=float).reshape(-1, 2)
        rates = dict(zip(edges, rng.beta(ab[:, 0], ab[:, 1]))) if edges else {}
        value = {g: (1.0, 0.0) for g in self.goals}
        nxt = {}
        for s in self.order:
            best = None
            for t in self.succ[s]:
                if t not in value:
                    continue
                p, (w, c) = rates[(s, t)], value[t]
                cand = (p * w, self.cost(s, t, default_cost) + p * c, t)
                if best is None or cand[0] * best[1] > best[0] * cand[1]:
                    best = cand
            if best is not None:
                value[s], nxt[s] = best[:2], best[2]
        return value, nxt


class ConfigEvidence:
    """Batches tried and hits per (configuration, planned next state), and configuration choice."""

    def __init__(self, strength: float = 2.0):
        self.strength = float(strength)  # pseudo-batches the edge's rate counts for a configuration
        self.tried: dict = {}  # (src, dst) -> {node: [batches, hits]}

    def record(self, src, dst, node: int, hit: bool) -> None:
        n = self.tried.setdefault((src, dst), {}).setdefault(node, [0, 0])
        n[0] += 1
        n[1] += int(bool(hit))

    def choose(self, src, dst, configs: list, edge_mean: float, rng: np.random.Generator,
               score=None, draws: int = 1) -> int:
        """A configuration of src to try dst from. Untried configurations go first: the untried pool is
        one arm, drawn from the edge's mean rate, against each tried configuration that has hit; the
        best draw wins (from the pool: a uniform untried configuration, or with `score`, the best-scored
        of `draws` uniform ones). With none untried, every tried configuration is an arm, so one that
        keeps failing is drawn low."""
        tried = self.tried.get((src, dst), {})
        k, m = self.strength, min(max(edge_mean, 1e-6), 1 - 1e-6)
        members = set(configs) if tried else set()
        known = [i for i in tried if i in members]
        untried = len(configs) > len(known)
        if untried:
            known = [i for i in known if tried[i][1] > 0]
        if not known:
            return _pick_untried(configs, tried, rng, score, draws)
        arms = np.array([[m * k + tried[i][1], (1 - m) * k + tried[i][0] - tried[i][1]] for i in known]
                        + ([[m * k, (1 - m) * k]] if untried else []))
        j = int(np.argmax(rng.beta(arms[:, 0], arms[:, 1])))
        return known[j] if j < len(known) else _pick_untried(configs, tried, rng, score, draws)


def _pick_untried(configs: list, tried: dict, rng: np.random.Generator, score=None, draws: int = 1) -> int:
    """An untried configuration: uniform, or with `score` the best-scored of `draws` uniform ones (the
    first drawn among equals)."""
    if score is None or draws <= 1:
        return _one_untried(configs, tried, rng)
    return max((_one_untried(configs, tried, rng) for _ in range(draws)), key=score)


def _one_untried(configs: list, tried: dict, rng: np.random.Generator) -> int:
    """A uniform configuration of `configs` not in `tried` (a few rejection draws, then an exact pick)."""
    for _ in range(8):
        i = configs[int(rng.integers(len(configs)))]
        if i not in tried:
            return i
    rest = [i for i in configs if i not in tried]
    return rest[int(rng.integers(len(rest)))]
