"""The archive of reachable configurations and the curriculum built on it.

An `Archive` keeps, per topological state (P-data), a uniform sample of the rope configurations
that reached it; `knot train` saves the one a level started from and the one it reached (the next
level's start). The curriculum: level 0 starts from the straight rope and random-curve variants of
it (`level0_archive`); level k from the archive level k-1 reached. Partitions C / AC train on
sources with exactly k crossings at level k, G / A on 0..k (`level_sources`); a goal is a
(start configuration, move) pair drawn from the level's sources (`sample_goals`).
"""
from __future__ import annotations

import zipfile
import zlib
from pathlib import Path

import numpy as np

import mdp
import rope_sim
import topology
import util
from mdp import Start, crossings, moves_of
from rope_sim import N_POINTS


MAX_LEVEL = 10  # source states of at most this many crossings


def level_sources(partition: str, level: int) -> tuple[int, int]:
    """Crossing numbers of the source states a level trains on (inclusive range).
    C / AC: exactly `level` (curriculum); G / A: 0..level (one run, sources appear as reached)."""
    mdp.check_partition(partition)
    if not 0 <= level <= MAX_LEVEL:
        raise ValueError(f"level={level} must be in [0, {MAX_LEVEL}]")
    return (level, level) if partition in ("C", "AC") else (0, level)


# ---------------------------------------------------------------------------------------------
# the archive of reachable configurations
# ---------------------------------------------------------------------------------------------


class Archive:
    """Reachable configurations keyed by P-data, at most `cap` per state (reservoir sampling, so the
    kept set stays a uniform sample of everything offered). Saved atomically as one .npz."""

    def __init__(self, cap: int = 200, seed: int = 0):
        if cap < 1:
            raise ValueError(f"cap={cap} must be >= 1")
        self.cap = int(cap)
        self._rng = np.random.default_rng(seed)
        self._snaps: dict = {}  # PData -> list of snapshots
        self._points: dict = {}  # PData -> list of (22,3) points
        self._seen: dict = {}  # PData -> number offered

    def add(self, p, snapshot: np.ndarray, points: np.ndarray) -> bool:
        """Offer a configuration of state p; returns True if it was stored."""
        snaps = self._snaps.setdefault(p, [])
        pts = self._points.setdefault(p, [])
        seen = self._seen.get(p, 0) + 1
        self._seen[p] = seen
        s = np.asarray(snapshot, dtype=np.float64).copy()
        q = np.asarray(points, dtype=np.float64).reshape(N_POINTS, 3).copy()
        if len(snaps) < self.cap:
            snaps.append(s)
            pts.append(q)
            return True
        j = int(self._rng.integers(0, seen))
        if j < self.cap:
            snaps[j] = s
            pts[j] = q
            return True
        return False

    def states(self, lo: int = 0, hi: int | None = None) -> list:
        """States with at least one configuration and lo <= crossings <= hi, in a stable order."""
        out = [p for p, s in self._snaps.items() if s and p.n >= lo and (hi is None or p.n <= hi)]
        return sorted(out, key=lambda p: (p.n, p.compact()))

    def count(self, p) -> int:
        return len(self._snaps.get(p, []))

    def __len__(self) -> int:
        return sum(len(v) for v in self._snaps.values())

    def __contains__(self, p) -> bool:
        return self.count(p) > 0

    def get(self, p, i: int):
        return self._snaps[p][i], self._points[p][i]

    def sample(self, p, rng: np.random.Generator):
        """(snapshot, points) uniformly among the stored configurations of p."""
        n = self.count(p)
        if n == 0:
            raise KeyError(f"no configuration of state {p.compact()!r} in the archive")
        return self.get(p, int(rng.integers(0, n)))

    def summary(self) -> dict:
        """{'configurations', 'states', 'by_crossings': {n: {'states', 'configurations'}},
        'per_state': {compact pdata: configurations}}."""
        by: dict = {}
        per = {}
        for p in self.states():
            c = self.count(p)
            d = by.setdefault(str(p.n), {"states": 0, "configurations": 0})
            d["states"] += 1
            d["configurations"] += c
            per[p.compact() or "S0"] = c
        return {"configurations": len(self), "states": len(per), "cap": self.cap, "by_crossings": by, "per_state": per}

    def save(self, path) -> None:
        """Atomic write (tmp + os.replace) of an .npz holding snapshots, points, state keys and counts."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        states = self.states()
        keys = [p.compact() for p in states]
        snaps, pts, idx = [], [], []
        for k, p in enumerate(states):
            snaps += self._snaps[p]
            pts += self._points[p]
            idx += [k] * len(self._snaps[p])
        dim = len(snaps[0]) if snaps else 0
        util.save_npz(
                path,
                snapshots=np.asarray(snaps, dtype=np.float64).reshape(-1, dim),
                points=np.asarray(pts, dtype=np.float64).reshape(-1, N_POINTS, 3),
                state_index=np.asarray(idx, dtype=np.int64),
                states=np.asarray(keys, dtype=str),
                seen=np.asarray([self._seen.get(p, 0) for p in states], dtype=np.int64),
                cap=np.asarray(self.cap),
            )

    @classmethod
    def load(cls, path, seed: int = 0) -> "Archive":
        path = Path(path)
        if not path.exists():
            raise ValueError(f"no archive at {path}")
        try:
            with util.open_input(path, "knot archive") as f:
                if f.read(4) != b"PK\x03\x04":
                    raise ValueError("not an .npz file")
            z = util.load_npz(path, "knot archive")  # pickled objects are refused, never loaded
            cap, keys = z["cap"], z["states"]
            snaps, pts, idx, seen = z["snapshots"], z["points"], z["state_index"], z["seen"]
            _check_archive_arrays(cap, keys, snaps, pts, idx, seen)
            a = cls(cap=int(cap), seed=seed)
            states = [topology.parse_pdata(str(k)) for k in keys]
        except (OSError, KeyError, ValueError, EOFError, zipfile.BadZipFile, zlib.error) as e:
            raise ValueError(f"{path} is not a knot archive ({util.one_line(e, 200)})") from None
        for p in states:
            a._snaps[p] = []
            a._points[p] = []
        for s, q, k in zip(snaps, pts, idx):
            p = states[int(k)]
            a._snaps[p].append(np.array(s))
            a._points[p].append(np.array(q))
        for p, s in zip(states, seen):
            a._seen[p] = int(s)
        return a


def _check_archive_arrays(cap, keys, snaps, pts, idx, seen) -> None:
    """The arrays of an archive file fit together (ValueError naming the first that does not)."""
    mdp.check_configurations(snaps, pts)
    n, kind = len(snaps), (lambda a, kinds: a.dtype.kind in kinds)  # noqa: E731
    for name, good in (("cap", cap.shape == () and kind(cap, "iu") and 1 <= int(cap) <= 10**7),
                       ("states", keys.ndim == 1 and kind(keys, "U")), ("seen", seen.shape == keys.shape and kind(seen, "iu")
                                                                    and (seen.size == 0 or 0 <= seen.min() <= seen.max() <= 10**12)),
                       ("state_index", idx.shape == (n,) and kind(idx, "iu") and (n == 0 or 0 <= idx.min() <= idx.max() < len(keys)))):
        if not good:
            raise ValueError(f"its {name} array does not fit the others")


# ---------------------------------------------------------------------------------------------
# the curriculum: goals and level starts
# ---------------------------------------------------------------------------------------------


def goal_space(archive: Archive, partition: str, level: int) -> list:
    """[(src, move)]: the level's transitions whose source has stored configurations."""
    lo, hi = level_sources(partition, level)
    return [(p, m) for p in archive.states(lo, hi) for m in moves_of(p)]


def sample_goals(archive: Archive, partition: str, level: int, n: int, rng: np.random.Generator):
    """n (Start, move) pairs: goal uniform over goal_space, start uniform over the source's configs."""
    space = goal_space(archive, partition, level)
    if not space:
        lo, hi = level_sources(partition, level)
        raise ValueError(f"the archive has no state with {lo}..{hi} crossings to start level {level} from")
    out = []
    for _ in range(n):
        src, m = space[int(rng.integers(0, len(space)))]
        snap, pts = archive.sample(src, rng)
        out.append((Start(snap, pts, src), m))
    return out




def level0_archive(pool, n_variants: int = 48, seed: int = 0, cap: int = 200) -> Archive:
    """Level 0's start: the straight rope plus random-curve variants of it that stayed unknotted
    (and every knotted result, for later levels)."""
    sim = rope_sim.RopeSim()
    snap = sim.reset()
    pts = sim.points()
    arch = Archive(cap=cap, seed=seed)
    p0, _ = crossings(pts)
    arch.add(p0, snap, pts)
    rng = np.random.default_rng([seed, 7])
    curves = [rope_sim.random_curve(rng) for _ in range(n_variants)]
    for r in pool.run([(snap, c) for c in curves]):
        if r.ok:
            p, _ = crossings(r.points)
            arch.add(p, r.snapshot, r.points)
    return arch
