"""Topology of an open rope: P-data, the planar diagram, Reidemeister-type moves, the
high-level graph, symmetries and knot types.  Imports nothing of ours and needs no MuJoCo.

Conventions (DESIGN §4)
-----------------------
* The rope is an oriented arc from the link-0 end (the *head*) to the link-20 end (the *tail*).
* A diagram with n crossings has 2n *passages*, numbered 1..2n along the rope.  Segment k
  (0-based, k = 0..2n) runs from passage k to passage k+1; segment 0 starts at the head and
  segment 2n ends at the tail.
* P-data text: one line per passage, ``i: U j s`` (i is under, passage j lies over it) or
  ``i: O j s``; ``s`` is the crossing sign, ``+`` when (over dir x under dir).z > 0.  The unknot
  is the empty string.  A compact form ``1U4-_2U5+`` is accepted as well.
* Geometric sign: for a crossing whose passages are p < q along the rope,
  eps = sign((d_p x d_q).z).  The P-data sign equals eps when p is over and -eps otherwise.

Half-edge diagram
-----------------
Half-edge 2k runs along segment k in the rope direction and has the face on the *left* of
the segment; half-edge 2k+1 runs backwards and has the face on the *right*.  At a crossing with
passages p < q the outgoing half-edges in counter-clockwise order are
(2p, 2q, 2p-1, 2q-1) when eps = +1 and (2p, 2q-1, 2p-1, 2q) when eps = -1.  The face successor
of a half-edge u->v is the half-edge clockwise-next after v->u at v (at a rope end: v->u
itself).  A P-data string is planar iff this gives n+1 faces (Euler, sphere).  P-data determines
the diagram on the sphere, so equality and hash are by P-data.
"""
from __future__ import annotations

import hashlib
import os
import re
import tempfile
from collections import deque
from dataclasses import dataclass
from functools import lru_cache
from typing import Union

import numpy as np

# --------------------------------------------------------------------------------------------
# Tolerances for reading P-data from points (metres).
# --------------------------------------------------------------------------------------------
#: Degenerate configurations (a crossing through a polyline vertex, collinear overlaps,
#: repeated points, three strands through one point) are resolved by simulation of simplicity
#: done numerically: before the intersection tests the xy coordinates are moved by a fixed,
#: deterministic pseudo-random offset of at most this size (in the units of the input, metres).
#: The result is the diagram of a generic curve within EPS_PERTURB of the input, so it is always
#: planar and consistent: a strand through a vertex is crossed once when the rope passes to the
#: other side and an even number of times (0 or 2) when it only touches; a collinear stretch
#: counts as an odd number of crossings when the strand leaves to the other side, else even.
#: Each point/line orientation is computed once and shared by every test that uses it; when
#: rounding could decide a test, exact rational arithmetic does (an exact zero counts as "left").
EPS_PERTURB = 1e-9
#: Heights closer than this at a crossing are "equal": the later segment along the rope is
#: taken as the over strand (as in the reference code), so the result is deterministic.
EPS_HEIGHT = 1e-9

__all__ = [
    "PData", "parse_pdata", "pdata_from_points", "crossings_from_points", "passage_params",
    "mirror", "reverse", "flip", "Diagram", "R1", "R2", "Cross", "Move", "successors",
    "apply_move", "build_graph", "KnotType", "knot_type", "jones", "named_targets",
    "resolve_target", "draw_pdata", "draw_points", "EPS_PERTURB", "EPS_HEIGHT",
    "segment_spans", "move_segments", "graph_counts", "TARGET_NAMES", "UNKNOT", "moves_between",
    "mirror_move", "reverse_move", "flip_move",
]


# --------------------------------------------------------------------------------------------
# P-data
# --------------------------------------------------------------------------------------------
@dataclass(frozen=True, order=True)
class PData:
    """The ordered passages of a diagram: ``passages[i-1] = (over, partner, sign)`` for
    passage i (1-based), ``partner`` 1-based, ``sign`` +1/-1.  Hashable; ``str`` gives the
    published text format."""

    passages: tuple = ()

    @property
    def n(self) -> int:
        """Number of crossings."""
        return len(self.passages) // 2

    def __len__(self) -> int:
        return len(self.passages)

    def __str__(self) -> str:
        return "\n".join(f"{i}: {'O' if o else 'U'} {j} {'+' if s > 0 else '-'}"
                         for i, (o, j, s) in enumerate(self.passages, 1))

    def __repr__(self) -> str:
        return f"PData({self.compact()!r})"

    def compact(self) -> str:
        """``1U4-_2U5+`` form (empty for the unknot)."""
        return "_".join(f"{i}{'O' if o else 'U'}{j}{'+' if s > 0 else '-'}"
                        for i, (o, j, s) in enumerate(self.passages, 1))

    def crossings(self) -> list[tuple[int, int, int]]:
        """``(over passage, under passage, sign)`` per crossing, by first passage."""
        out = []
        for i, (o, j, s) in enumerate(self.passages, 1):
            if i < j:
                out.append((i, j, s) if o else (j, i, s))
        return out


UNKNOT = PData(())

_LINE_RE = re.compile(r"^\s*(\d+)\s*:?\s*([OUou])\s*(\d+)\s*([+-])\s*$")
_COMPACT_RE = re.compile(r"(\d+)([OUou])(\d+)([+-])")


def _validate(passages: tuple, check_planar: bool = True) -> None:
    m = len(passages)
    if m % 2:
        raise ValueError(f"odd number of passages ({m}): every crossing has two")
    for i, (o, j, s) in enumerate(passages, 1):
        if not 1 <= j <= m:
            raise ValueError(f"passage {i} refers to passage {j}, which does not exist (1..{m})")
        if j == i:
            raise ValueError(f"passage {i} is paired with itself")
        o2, j2, s2 = passages[j - 1]
        if j2 != i:
            raise ValueError(f"unpaired passage: {i} names {j} but {j} names {j2}")
        if o2 == o:
            kind = "over" if o else "under"
            raise ValueError(f"passages {i} and {j} are both {kind}: a crossing needs one O and one U")
        if s2 != s:
            raise ValueError(f"inconsistent sign at crossing ({i}, {j}): "
                             f"{'+' if s > 0 else '-'} vs {'+' if s2 > 0 else '-'}")
    if check_planar and m:
        f = len(_faces(passages)[1])
        n = m // 2
        if f != n + 1:
            raise ValueError(f"non-planar P-data: its diagram has {f} faces where a planar one "
                             f"with {n} crossings has {n + 1}")


def parse_pdata(text: Union[str, "PData"]) -> PData:
    """Parse the published text format (``'1: U 4 -\\n2: U 5 +...'``; a literal ``\\n``, ``;``
    or ``|`` also separates lines) or the compact form ``1U4-_2U5+``.  The empty string (or
    ``unknot``/``0``) is the unknot.  Raises ValueError with a one-line message."""
    if isinstance(text, PData):
        return text
    if not isinstance(text, str):
        raise ValueError(f"P-data must be a string, got {type(text).__name__}")
    t = text.strip()
    if t.lower() in ("", "unknot", "0", "s0", "trivial"):
        return UNKNOT
    t = t.replace("\\n", "\n").replace(";", "\n").replace("|", "\n")
    lines = [ln for ln in t.split("\n") if ln.strip()]
    parsed = []
    if len(lines) == 1 and ":" not in lines[0] and " " not in lines[0].strip():
        body = lines[0].strip()
        parts = body.split("_")
        for part in parts:
            mm = _COMPACT_RE.fullmatch(part)
            if not mm:
                raise ValueError(f"bad P-data item {part!r}: expected e.g. '1U4-'")
            parsed.append(mm.groups())
    else:
        for ln in lines:
            mm = _LINE_RE.match(ln)
            if not mm:
                raise ValueError(f"bad P-data line {ln.strip()!r}: expected 'i: U j +' or 'i: O j -'")
            parsed.append(mm.groups())
    passages = []
    for k, (i, ou, j, s) in enumerate(parsed, 1):
        if int(i) != k:
            raise ValueError(f"passage numbers must run 1..{len(parsed)} in order; line {k} is numbered {i}")
        passages.append((ou.upper() == "O", int(j), 1 if s == "+" else -1))
    passages = tuple(passages)
    _validate(passages)
    return PData(passages)


def _from_items(items) -> PData:
    """Build P-data from rope-ordered items ``(label, over, sign)`` (two items per label)."""
    pos = {}
    for i, it in enumerate(items, 1):
        pos.setdefault(it[0], []).append(i)
    out = []
    for i, (lab, o, s) in enumerate(items, 1):
        a, b = pos[lab]
        out.append((o, b if a == i else a, s))
    return PData(tuple(out))


def _items(p: PData) -> list:
    """Rope-ordered ``[label, over, sign]`` with label = first passage of the crossing."""
    return [(min(i, j), o, s) for i, (o, j, s) in enumerate(p.passages, 1)]


# --------------------------------------------------------------------------------------------
# Symmetries
# --------------------------------------------------------------------------------------------
def mirror(p: PData) -> PData:
    """Mirror image (reflect the table plane): every sign flips."""
    return PData(tuple((o, j, -s) for o, j, s in p.passages))


def reverse(p: PData) -> PData:
    """The same rope read from the other end: passage i -> 2n+1-i; O/U and signs kept."""
    m = len(p.passages)
    return PData(tuple((o, m + 1 - j, s) for o, j, s in reversed(p.passages)))


def flip(p: PData) -> PData:
    """The rope turned over (seen from below): O and U swap; signs kept."""
    return PData(tuple((not o, j, s) for o, j, s in p.passages))


# --------------------------------------------------------------------------------------------
# Faces of the half-edge diagram
# --------------------------------------------------------------------------------------------
def _faces(passages: tuple):
    """Face successor ``nxt`` (list over half-edges) and the faces (lists of half-edges)."""
    m = len(passages)
    H = 2 * (m + 1)
    cwprev = list(range(H))   # ends: the only outgoing half-edge is its own cw-neighbour
    for p in range(1, m + 1):
        o, q, s = passages[p - 1]
        if q < p:
            continue
        eps = s if o else -s
        if eps > 0:
            ring = (2 * p, 2 * q, 2 * p - 1, 2 * q - 1)
        else:
            ring = (2 * p, 2 * q - 1, 2 * p - 1, 2 * q)
        # clockwise-next of ring[k] is ring[k-1]
        cwprev[ring[0]] = ring[3]
        cwprev[ring[1]] = ring[0]
        cwprev[ring[2]] = ring[1]
        cwprev[ring[3]] = ring[2]
    nxt = [cwprev[e ^ 1] for e in range(H)]
    seen = [False] * H
    faces = []
    for e0 in range(H):
        if seen[e0]:
            continue
        cyc = []
        e = e0
        while not seen[e]:
            seen[e] = True
            cyc.append(e)
            e = nxt[e]
        faces.append(cyc)
    return nxt, faces


class Diagram:
    """The half-edge planar diagram of a P-data.  ``face_of[h]`` is the face on the left of
    half-edge h; ``faces[f]`` the half-edges of face f in boundary order; ``head_face`` and
    ``tail_face`` the faces holding the rope ends."""

    __slots__ = ("pdata", "n", "nxt", "faces", "face_of", "head_face", "tail_face")

    def __init__(self, p: PData):
        self.pdata = p
        self.n = p.n
        self.nxt, self.faces = _faces(p.passages)
        self.face_of = [0] * len(self.nxt)
        for f, cyc in enumerate(self.faces):
            for e in cyc:
                self.face_of[e] = f
        self.head_face = self.face_of[0]
        self.tail_face = self.face_of[2 * (2 * self.n)]

    @property
    def planar(self) -> bool:
        return len(self.faces) == self.n + 1

    @property
    def ends_share_face(self) -> bool:
        return self.head_face == self.tail_face

    def segment_faces(self, k: int) -> tuple[int, int]:
        """(left face, right face) of segment k."""
        return self.face_of[2 * k], self.face_of[2 * k + 1]


# --------------------------------------------------------------------------------------------
# P-data from points
# --------------------------------------------------------------------------------------------
@lru_cache(maxsize=8)
def _perturbation(n_pts: int) -> np.ndarray:
    rng = np.random.default_rng(20240917)
    return rng.uniform(-EPS_PERTURB, EPS_PERTURB, size=(2, n_pts))


@lru_cache(maxsize=8)
def _nonadjacent_mask(n_seg: int) -> np.ndarray:
    i = np.arange(n_seg)
    return (i[None, :] - i[:, None]) >= 2      # upper triangle, j >= i+2


def crossings_from_points(points) -> tuple[PData, np.ndarray]:
    """P-data of a polyline (N+1, 3) and, per passage in rope order, its position along the
    rope as segment index + t (a float in [0, N]).

    Exact 2D segment intersection of every non-adjacent segment pair of the xy-projection,
    after a fixed perturbation of size EPS_PERTURB that resolves every degenerate case, by
    orientation tests computed once per (point, segment line) and shared.  A floating-point
    filter bounds the rounding error of every orientation and every crossing parameter; when
    a decision or an order along a segment is within that bound, the whole computation is
    redone in exact rational arithmetic on the perturbed coordinates.  Over/under from the
    linearly interpolated z (see EPS_HEIGHT); passages ordered by (segment, t)."""
    P = np.asarray(points, dtype=np.float64)
    if P.ndim != 2 or P.shape[1] != 3 or P.shape[0] < 2:
        raise ValueError(f"points must be an (N+1, 3) array, got shape {P.shape}")
    if not np.isfinite(_add_reduce(P[:, 2])):
        raise ValueError("points contain NaN or inf")
    ns = P.shape[0] - 1
    xy = P[:, :2].T + _perturbation(ns + 1)     # (2, N+1), perturbed coordinates
    d = xy[:, 1:] - xy[:, :-1]                  # segment vectors (2, N)
    D = xy[:, None, :] - xy[:, :-1, None]       # D[:, j, k] = point k - start of segment j
    # O[j, k] = cross(seg j, point k - start of seg j): > 0 when point k is left of line j
    O = d[0][:, None] * D[1]
    O -= d[1][:, None] * D[0]
    # rounding error bound of every O[j, k]: 8 u (|dx_j| + |dy_j|) * (coordinate span), both
    # bounded by the rope's L1 length S.  O[j, j] and O[j, j+1] (never read by a test) are
    # exactly 0, two per row; any other entry within the bound sends us to exact arithmetic.
    S = float(_add_reduce(np.abs(d), axis=None))
    err = _ERR_U * S * S
    if not err < np.inf:
        raise ValueError("points contain NaN or inf")
    if np.count_nonzero(np.abs(O) <= err) > 2 * ns:
        pas = _exact_passages(xy[0].tolist(), xy[1].tolist(), P[:, 2].tolist())
    else:
        left = O > 0.0
        ch = left[:, :-1] != left[:, 1:]      # ch[j, i]: segment i's ends lie on both sides of line j
        ch &= ch.T
        ch &= _nonadjacent_mask(ns)
        ii, jj = ch.nonzero()
        if ii.size == 0:
            return UNKNOT, np.zeros(0)
        zl = P[:, 2].tolist()
        dxl, dyl = d.tolist()
        Oi = O.item
        pas = []      # (segment, t, other segment, other t, crossing id, over, sign, t error)
        for c, (i, j) in enumerate(zip(ii.tolist(), jj.tolist())):
            a, b = Oi(j, i), Oi(j, i + 1)
            ti = a / (a - b)
            ei = 3.0 * err / abs(a - b)
            a, b = Oi(i, j), Oi(i, j + 1)
            tj = a / (a - b)
            ej = 3.0 * err / abs(a - b)
            pas.extend(_passage_pair(c, i, ti, j, tj, zl, dxl[i] * dyl[j] - dyl[i] * dxl[j], ei, ej))
        pas.sort()
        if any(a[0] == b[0] and b[1] - a[1] <= a[7] + b[7] for a, b in zip(pas, pas[1:])):
            pas = _exact_passages(xy[0].tolist(), xy[1].tolist(), zl)
    if not pas:
        return UNKNOT, np.zeros(0)
    where: dict = {}
    for r, q in enumerate(pas, 1):
        where.setdefault(q[4], []).append(r)
    out = []
    par = []
    for r, q in enumerate(pas, 1):
        a, b = where[q[4]]
        out.append((q[5], b if a == r else a, q[6]))
        par.append(q[0] + q[1])
    return PData(tuple(out)), np.array(par, dtype=np.float64)


_ERR_U = 8 * np.finfo(np.float64).eps
_add_reduce = np.add.reduce


def _passage_pair(c, i, ti, j, tj, zl, cr, ei=0.0, ej=0.0):
    """The two passages of the crossing of segments i < j at parameters ti, tj."""
    ti = min(max(ti, 0.0), 1.0)
    tj = min(max(tj, 0.0), 1.0)
    zi = zl[i] + ti * (zl[i + 1] - zl[i])
    zj = zl[j] + tj * (zl[j + 1] - zl[j])
    i_over = zi > zj + EPS_HEIGHT              # tie -> the later segment (j) is over
    sg = 1 if cr >= 0 else -1                  # cr = (d_i x d_j).z
    if not i_over:
        sg = -sg
    return ((i, ti, j, tj, c, i_over, sg, ei), (j, tj, i, ti, c, not i_over, sg, ej))


def _exact_passages(xl: list, yl: list, zl: list) -> list:
    """All passages, computed in exact rational arithmetic on the (perturbed) coordinates
    (an exactly zero orientation counts as "left"), sorted by exact (segment, t)."""
    from fractions import Fraction as Fr

    X = [Fr(v) for v in xl]
    Y = [Fr(v) for v in yl]
    ns = len(X) - 1
    DX = [X[k + 1] - X[k] for k in range(ns)]
    DY = [Y[k + 1] - Y[k] for k in range(ns)]
    O = [[DX[j] * (Y[k] - Y[j]) - DY[j] * (X[k] - X[j]) for k in range(ns + 1)] for j in range(ns)]
    keyed = []
    c = 0
    for i in range(ns):
        for j in range(i + 2, ns):
            a, b = O[j][i], O[j][i + 1]
            if (a >= 0) == (b >= 0):
                continue
            e, f = O[i][j], O[i][j + 1]
            if (e >= 0) == (f >= 0):
                continue
            ti, tj = a / (a - b), e / (e - f)
            cr = DX[i] * DY[j] - DY[i] * DX[j]
            pi, pj = _passage_pair(c, i, float(ti), j, float(tj), zl, 1.0 if cr >= 0 else -1.0)
            keyed.append(((i, ti, j, tj), pi))
            keyed.append(((j, tj, i, ti), pj))
            c += 1
    keyed.sort(key=lambda kq: kq[0])
    return [q for _, q in keyed]


def segment_spans(params, n_links: int = 21) -> list[tuple[float, float]]:
    """Link-coordinate interval [start, end] of each diagram segment k = 0..2n, given the
    passage positions from ``passage_params`` (segment k runs from passage k to passage k+1;
    segment 0 starts at 0, segment 2n ends at ``n_links``)."""
    b = [0.0] + [float(v) for v in params] + [float(n_links)]
    return list(zip(b[:-1], b[1:]))


def move_segments(move) -> tuple[int, ...]:
    """The diagram segments a move acts on (R1: one; R2 and Cross: over, under)."""
    if isinstance(move, R1):
        return (move.idx,)
    return (move.over_idx, move.under_idx)


def pdata_from_points(points) -> PData:
    """P-data of a rope given as (N+1, 3) points (see ``crossings_from_points``)."""
    return crossings_from_points(points)[0]


def passage_params(points) -> np.ndarray:
    """Per passage in rope order, its position along the rope: segment index + t in [0, N]."""
    return crossings_from_points(points)[1]


# --------------------------------------------------------------------------------------------
# Moves
# --------------------------------------------------------------------------------------------
# Move sets.  A move is feasible exactly when its result is a planar diagram whose new
# crossings undo by the inverse move (an end retracted, a kink or an empty bigon removed).
# * Reference (TWISTED, ``complete=False``): Cross only from the crossed segment's left face
#   where both of its sides lie in the end's face; R2 only when both ends share a face, within a
#   face of the curve closed through it.  From the unknot it reaches 1/4/40/528/7,968 diagrams at
#   0-4 crossings through 25,708 edges, and reproduces the reference's per-state successor
#   counts (tests/test_topology.py).
# * Complete (default): an end crosses any half-edge of its face from either side, and R2
#   pushes a finger along any chord of any face, i.e. between any two half-edges of a face
#   (ends anywhere; including the two sides of one segment, a bight swept around a free end).
#   Same 8,541 states to 4 crossings, 28,108 edges (+2,400: +1,024 from Cross on either side,
#   exactly the 48 + 976 end-crossings the reference notes find missing at n = 2 and 3, and
#   +1,376 from R2 in any face); distinct children per state at
#   n = 0/1/2/3: 12/52/97.3/141.6 (reference 8/36/63.4/85.3).
# Every R2 result is checked to hold a bigon face, every result to be planar.

@dataclass(frozen=True)
class R1:
    """A kink on segment ``idx``: two new adjacent passages of one crossing with P-data sign
    ``sign``; ``left`` puts the loop in the face on the left of the segment (True) or its right."""
    idx: int
    sign: int
    left: bool

    kind = "R1"


@dataclass(frozen=True)
class R2:
    """Segment ``over_idx`` pushed as a finger over segment ``under_idx`` (two crossings, a bigon).
    ``left``: the finger leaves the over segment into its left face (else its right face).
    ``under_left``: it reaches the under segment from that segment's left side (else its right);
    ``None`` = the reference's reading: on one segment the same side as ``left``, on two
    segments the side the shared face determines (unique unless the under segment has the face
    on both sides).  ``over_before_under``: for one segment, whether the over stretch comes
    first along the rope; for two segments it only states their order (``over_idx < under_idx``)."""
    over_idx: int
    under_idx: int
    left: bool
    over_before_under: bool
    under_left: bool | None = None

    kind = "R2"


@dataclass(frozen=True)
class Cross:
    """A rope end laid over (``over_idx`` is an end segment) or under (``under_idx`` is one) the
    segment ``under_idx``/``over_idx``, creating one crossing of P-data sign ``sign``.  When both
    are end segments, the over end moves."""
    over_idx: int
    under_idx: int
    sign: int

    kind = "Cross"


Move = Union[R1, R2, Cross]


def _insert(items, k, new):
    """Insert ``new`` items into segment k (between passages k and k+1)."""
    return items[:k] + new + items[k:]


def successors(p: PData, complete: bool = True, max_crossings: int | None = None):
    """Every feasible (move, next state) from ``p``.

    ``complete=False`` is the reference move set (TWISTED): Cross only from the crossed
    segment's left face where both of its sides lie in the end's face, and R2 only when the
    two ends share a face, in a face of the curve closed through that face.  ``complete=True``
    (default) closes both gaps: an end crosses any half-edge of its face from either side, and
    R2 pushes a finger between any two half-edges of any face (a chord of the face's disk), so
    the ends may lie anywhere.  Every result is a planar diagram (n+1 faces)."""
    return _successors(p, complete, complete, max_crossings)


def _successors(p, cross_all: bool, r2_all: bool, max_crossings=None):
    d = p if isinstance(p, Diagram) else Diagram(parse_pdata(p))
    p = d.pdata
    n = p.n
    m = 2 * n
    last = m
    items = _items(p)
    out = []
    cap = 10 ** 9 if max_crossings is None else max_crossings
    X1, X2 = -1, -2
    if n + 1 <= cap:
        # R1: 4 kinks per segment
        for k in range(m + 1):
            for sign in (1, -1):
                for left in (True, False):
                    second_over = (sign > 0) == left
                    new = [(X1, not second_over, sign), (X1, second_over, sign)]
                    out.append((R1(k, sign, left), _from_items(_insert(items, k, new))))
        # Cross: an end moves across a half-edge of its face
        for e in ((0, last) if m else ()):
            F = d.head_face if e == 0 else d.tail_face
            other_end = last if e == 0 else 0
            for h in d.faces[F]:
                s = h >> 1
                if s == e:
                    continue
                side_left = not (h & 1)
                both_ends = s == other_end
                if (not cross_all and not both_ends and not side_left
                        and d.face_of[h ^ 1] == F):
                    continue
                eps = -1 if side_left else 1
                for over_e in ((True,) if both_ends else (True, False)):
                    if e == last:
                        first_over = not over_e
                        sign = eps if first_over else -eps
                        new_items = (items[:s] + [(X1, not over_e, sign)] + items[s:]
                                     + [(X1, over_e, sign)])
                    else:
                        sign = eps if over_e else -eps
                        new_items = ([(X1, over_e, sign)] + items[:s] + [(X1, not over_e, sign)]
                                     + items[s:])
                    mv = Cross(e, s, sign) if over_e else Cross(s, e, sign)
                    out.append((mv, _from_items(new_items)))
    if n + 2 <= cap and (r2_all or d.ends_share_face):
        end_face = d.head_face
        for F, hs in enumerate(d.faces):
            arc = None
            if not r2_all and F == end_face:
                # the closing arc splits the end face at the two tips: 0..4n | 4n+1..1
                arc = {}
                a = 0
                i0 = hs.index(0)
                for h in hs[i0:] + hs[:i0]:
                    arc[h] = a
                    if h == 2 * last:
                        a = 1
            for ho in hs:
                a = ho >> 1
                la = not (ho & 1)
                for hu in hs:
                    if arc is not None and arc[ho] != arc[hu]:
                        continue
                    b = hu >> 1
                    lb = not (hu & 1)
                    f = 1 if la == lb else -1
                    op = [(X1, True, f), (X2, True, -f)] if la else [(X2, True, -f), (X1, True, f)]
                    up = [(X2, False, -f), (X1, False, f)] if lb else [(X1, False, f), (X2, False, -f)]
                    if a != b:
                        if a < b:
                            new_items = _insert(_insert(items, b, up), a, op)
                        else:
                            new_items = _insert(_insert(items, a, op), b, up)
                        out.append((R2(a, b, la, a < b, lb), _from_items(new_items)))
                    else:
                        for obu in (True, False):
                            new_items = _insert(items, a, op + up if obu else up + op)
                            out.append((R2(a, b, la, obu, lb), _from_items(new_items)))
    return out


def mirror_move(move: Move, n: int) -> Move:
    """The move in ``mirror(p)`` that gives ``mirror(child)`` (n = crossings of p): sides
    and signs flip."""
    if isinstance(move, R1):
        return R1(move.idx, -move.sign, not move.left)
    if isinstance(move, R2):
        ul = None if move.under_left is None else not move.under_left
        return R2(move.over_idx, move.under_idx, not move.left, move.over_before_under, ul)
    return Cross(move.over_idx, move.under_idx, -move.sign)


def reverse_move(move: Move, n: int) -> Move:
    """The move in ``reverse(p)`` that gives ``reverse(child)``: segment k -> 2n - k, sides
    flip (the rope runs the other way), signs kept."""
    L = 2 * n
    if isinstance(move, R1):
        return R1(L - move.idx, move.sign, not move.left)
    if isinstance(move, R2):
        o, u = L - move.over_idx, L - move.under_idx
        obu = (not move.over_before_under) if o == u else o < u
        ul = None if move.under_left is None else not move.under_left
        return R2(o, u, not move.left, obu, ul)
    return Cross(L - move.over_idx, L - move.under_idx, move.sign)


def flip_move(move: Move, n: int) -> Move:
    """The move in ``flip(p)`` that gives ``flip(child)``: over and under swap, sides flip,
    signs kept."""
    if isinstance(move, R1):
        return R1(move.idx, move.sign, not move.left)
    if isinstance(move, R2):
        o, u = move.under_idx, move.over_idx
        obu = (not move.over_before_under) if o == u else o < u
        if move.under_left is None:
            if o != u:
                raise ValueError("flip_move needs R2.under_left for two segments")
            return R2(o, u, not move.left, obu, None)
        return R2(o, u, not move.under_left, obu, not move.left)
    return Cross(move.under_idx, move.over_idx, move.sign)


def moves_between(p, q, complete: bool = True) -> list:
    """Every move that takes state ``p`` to state ``q`` (empty if none does)."""
    q = parse_pdata(q)
    return [mv for mv, c in successors(p, complete) if c == q]


def apply_move(p: PData, move: Move, complete: bool = True) -> PData:
    """The state after ``move``; ValueError if the move is infeasible in ``p``."""
    p = parse_pdata(p)
    if isinstance(move, R2) and move.under_left is None and move.over_idx == move.under_idx:
        move = R2(move.over_idx, move.under_idx, move.left, move.over_before_under, move.left)
    if isinstance(move, R2) and move.under_left is None:
        hits = [q for mv, q in successors(p, complete)
                if isinstance(mv, R2) and (mv.over_idx, mv.under_idx, mv.left) ==
                (move.over_idx, move.under_idx, move.left)
                and (mv.over_idx != mv.under_idx or mv.over_before_under == move.over_before_under)]
        hits = list(dict.fromkeys(hits))
        if len(hits) == 1:
            return hits[0]
        if len(hits) > 1:
            raise ValueError(f"{move} is ambiguous in {p.compact() or 'the unknot'}: give under_left")
        raise ValueError(f"{move} is not feasible in {p.compact() or 'the unknot'}")
    if isinstance(move, R2) and move.over_idx != move.under_idx:
        move = R2(move.over_idx, move.under_idx, move.left, move.over_idx < move.under_idx,
                  move.under_left)
    for mv, q in successors(p, complete):
        if mv == move:
            return q
    raise ValueError(f"{move} is not feasible in {p.compact() or 'the unknot'}")


# --------------------------------------------------------------------------------------------
# The high-level graph
# --------------------------------------------------------------------------------------------
_GRAPHS: dict = {}


def build_graph(max_crossings: int = 4, complete: bool = True):
    """The graph of diagrams reachable from the unknot with at most ``max_crossings``
    crossings: a networkx DiGraph whose nodes are PData (attribute ``crossings``) and whose
    edges carry ``moves``, every move that realises them.  Built by BFS in about 0.5-2 s to 4
    crossings on this machine, so no disk cache is needed; the result is memoised in-process,
    treat it as read-only (copy it before mutating)."""
    import networkx as nx

    if not isinstance(max_crossings, int) or max_crossings < 0:
        raise ValueError(f"max_crossings must be an integer >= 0, got {max_crossings!r}")
    key = (max_crossings, bool(complete))
    if key in _GRAPHS:
        return _GRAPHS[key]
    G = nx.DiGraph()
    G.add_node(UNKNOT, crossings=0)
    q = deque([UNKNOT])
    edges: dict = {}
    while q:
        p = q.popleft()
        if p.n >= max_crossings:
            continue
        for mv, c in successors(p, complete, max_crossings):
            if c not in G:
                G.add_node(c, crossings=c.n)
                q.append(c)
            edges.setdefault((p, c), []).append(mv)
    G.add_edges_from((a, b, {"moves": mvs}) for (a, b), mvs in edges.items())
    _GRAPHS[key] = G
    return G


def graph_counts(G) -> dict[int, int]:
    """Number of states per crossing count."""
    out: dict[int, int] = {}
    for p in G.nodes:
        out[p.n] = out.get(p.n, 0) + 1
    return dict(sorted(out.items()))


# --------------------------------------------------------------------------------------------
# Knot type: Jones polynomial of the closure, from the Kauffman bracket
# --------------------------------------------------------------------------------------------
#: Closed diagrams with more crossings than this (after removing kinks) are not evaluated.
MAX_BRACKET_CROSSINGS = 16

#: Jones polynomials of the knots we name ({t exponent: coefficient} as sorted tuples).  The
#: right-handed trefoil (positive crossings) has V = t + t^3 - t^4; for the other chiral knots
#: "right" is the mirror image whose polynomial has positive exponents, like that trefoil.
#: 0_1, 3_1, 4_1, 5_1 and the connected sums are checked in ``tests/test_topology.py`` against
#: diagrams of those knots; 5_2 is the Knot Atlas polynomial.
_JONES_NAMES = {
    ((0, 1),): ("0_1", None),
    ((1, 1), (3, 1), (4, -1)): ("3_1", "right"),
    ((-4, -1), (-3, 1), (-1, 1)): ("3_1", "left"),
    ((-2, 1), (-1, -1), (0, 1), (1, -1), (2, 1)): ("4_1", None),
    ((2, 1), (4, 1), (5, -1), (6, 1), (7, -1)): ("5_1", "right"),
    ((-7, -1), (-6, 1), (-5, -1), (-4, 1), (-2, 1)): ("5_1", "left"),
    ((1, 1), (2, -1), (3, 2), (4, -1), (5, 1), (6, -1)): ("5_2", "right"),
    ((-6, -1), (-5, 1), (-4, -1), (-3, 2), (-2, -1), (-1, 1)): ("5_2", "left"),
    ((2, 1), (4, 2), (5, -2), (6, 1), (7, -2), (8, 1)): ("3_1#3_1", "right"),    # granny
    ((-8, 1), (-7, -2), (-6, 1), (-5, -2), (-4, 2), (-2, 1)): ("3_1#3_1", "left"),
    ((-3, -1), (-2, 1), (-1, -1), (0, 3), (1, -1), (2, 1), (3, -1)): ("3_1#3_1*", None),  # square
}


@dataclass(frozen=True)
class KnotType:
    """Knot type of a state's closure.  ``name``: '0_1', '3_1', '4_1', a Jones polynomial
    string for other knots, 'unknown' (too many crossings), or 'A|B' (the over and under
    closures) when ``ambiguous``.  ``chirality``: 'left'/'right' for chiral named knots."""
    name: str
    chirality: str | None
    ambiguous: bool
    jones: str
    closures: tuple = ()

    def to_dict(self) -> dict:
        return {"knot": self.name, "chirality": self.chirality, "ambiguous": self.ambiguous,
                "jones": self.jones}


def _poly_mul(a: dict, b: dict) -> dict:
    out: dict = {}
    for ea, ca in a.items():
        for eb, cb in b.items():
            out[ea + eb] = out.get(ea + eb, 0) + ca * cb
    return {e: c for e, c in out.items() if c}


def _poly_str(poly: dict, var: str = "t") -> str:
    if not poly:
        return "0"
    terms = []
    for e in sorted(poly):
        c = poly[e]
        mon = "" if e == 0 else (var if e == 1 else f"{var}^{e}")
        if mon:
            coef = "" if abs(c) == 1 else str(abs(c))
        else:
            coef = str(abs(c))
        terms.append(("-" if c < 0 else "+") + coef + mon)
    s = "".join(terms)
    return s[1:] if s[0] == "+" else s


def _reduce_kinks(items: list) -> list:
    """Remove crossings whose two passages are cyclically adjacent (R1 kinks) of a closed curve."""
    items = list(items)
    changed = True
    while changed and items:
        changed = False
        m = len(items)
        for i in range(m):
            j = (i + 1) % m
            if items[i][0] == items[j][0]:
                if j == 0:
                    items = items[1:i]
                else:
                    items = items[:i] + items[j + 1:]
                changed = True
                break
    return items


def _bracket_jones(items: list) -> dict | None:
    """Jones polynomial {t exponent: coefficient} of a closed single-component diagram given
    as cyclic items (label, over, sign); None if it has too many crossings."""
    items = _reduce_kinks(items)
    M = len(items)
    if M == 0:
        return {0: 1}
    N = M // 2
    if N > MAX_BRACKET_CROSSINGS:
        return None
    pos: dict = {}
    for i, (lab, o, s) in enumerate(items):
        pos.setdefault(lab, []).append(i)
    pA = np.empty(2 * M, dtype=np.int64)
    pB = np.empty(2 * M, dtype=np.int64)
    cr_of = np.empty(2 * M, dtype=np.int64)
    w = 0
    for c, (lab, (i, j)) in enumerate(pos.items()):
        o, u = (i, j) if items[i][1] else (j, i)
        s = items[i][2]
        w += s
        oi = 2 * ((o - 1) % M) + 1
        oo = 2 * o
        ui = 2 * ((u - 1) % M) + 1
        uo = 2 * u
        if s > 0:
            a_pairs, b_pairs = ((uo, oi), (ui, oo)), ((uo, oo), (ui, oi))
        else:
            a_pairs, b_pairs = ((uo, oo), (ui, oi)), ((uo, oi), (ui, oo))
        for (x, y) in a_pairs:
            pA[x], pA[y] = y, x
        for (x, y) in b_pairs:
            pB[x], pB[y] = y, x
        for e in (oi, oo, ui, uo):
            cr_of[e] = c
    S = 1 << N
    bits = ((np.arange(S)[:, None] >> np.arange(N)[None, :]) & 1).astype(bool)
    f = np.where(bits[:, cr_of], pA[None, :], pB[None, :]) ^ 1
    ar = np.arange(2 * M)
    lab = np.broadcast_to(ar, f.shape).copy()
    for _ in range(int(np.ceil(np.log2(2 * M))) + 1):
        lab = np.minimum(lab, np.take_along_axis(lab, f, 1))
        f = np.take_along_axis(f, f, 1)
    loops = (lab == ar).sum(1) // 2
    nA = bits.sum(1)
    key = nA * (N + 2) + loops
    uk, cnt = np.unique(key, return_counts=True)
    d = {2: -1, -2: -1}
    dpow = [{0: 1}]
    bracket: dict = {}
    for k, c in zip(uk.tolist(), cnt.tolist()):
        a, lp = divmod(k, N + 2)
        while len(dpow) < lp:
            dpow.append(_poly_mul(dpow[-1], d))
        term = _poly_mul({2 * a - N: c}, dpow[lp - 1])
        for e, v in term.items():
            bracket[e] = bracket.get(e, 0) + v
    norm = {-3 * w: (-1) ** (w % 2)}          # (-A^3)^(-w)
    vA = _poly_mul(norm, {e: v for e, v in bracket.items() if v})
    if any(e % 4 for e in vA):
        raise AssertionError("Jones polynomial of a knot with non-integral t exponents")
    return {-e // 4: v for e, v in vA.items()}


def _closure_items(p: PData, d: Diagram, over: bool) -> list:
    """Cyclic items of the closed curve: the ends joined inside their face if they share one,
    else by an arc from the tail to the head along a shortest path of faces that passes over
    (``over=True``) or under every strand it meets."""
    items = _items(p)
    if d.head_face == d.tail_face:
        return items
    # BFS over faces from the tail's face to the head's
    prev = {d.tail_face: None}
    q = deque([d.tail_face])
    while q:
        f = q.popleft()
        if f == d.head_face:
            break
        for h in d.faces[f]:
            g = d.face_of[h ^ 1]
            if g not in prev:
                prev[g] = (f, h)
                q.append(g)
    path = []
    f = d.head_face
    while prev[f] is not None:
        f, h = prev[f]
        path.append(h)
    path.reverse()
    m = len(items)
    seg_new: dict = {}
    tail_new = []
    for j, h in enumerate(path):
        s = h >> 1
        eps = -1 if not (h & 1) else 1           # crossing s from its left face: eps = -1
        sign = -eps if over else eps             # the segment's passage comes first
        lab = ("c", j)
        seg_new.setdefault(s, []).append((lab, not over, sign))
        tail_new.append((lab, over, sign))
    out = []
    for k in range(m + 1):
        if k > 0:
            out.append(items[k - 1])
        out.extend(seg_new.get(k, ()))
    return out + tail_new


def jones(p: PData, over: bool = True) -> dict | None:
    """Jones polynomial {t exponent: coefficient} of the closure of ``p`` (over or under arc)."""
    p = parse_pdata(p)
    return _bracket_jones(_closure_items(p, Diagram(p), over))


def _name_of(poly: dict | None) -> tuple[str, str | None]:
    if poly is None:
        return "unknown", None
    key = tuple(sorted(poly.items()))
    if key in _JONES_NAMES:
        return _JONES_NAMES[key]
    return "V=" + _poly_str(poly), None


def knot_type(p) -> KnotType:
    """Knot type of the closure of a state (P-data, its text, or an (N+1, 3) point array).
    With the ends in different faces both closures are computed (an arc over everything and
    one under everything); the state is ``ambiguous`` when they differ."""
    if isinstance(p, np.ndarray):
        p = pdata_from_points(p)
    p = parse_pdata(p)
    d = Diagram(p)
    jo = _bracket_jones(_closure_items(p, d, True))
    if d.head_face == d.tail_face:
        ju = jo
    else:
        ju = _bracket_jones(_closure_items(p, d, False))
    no, co = _name_of(jo)
    if jo == ju:
        return KnotType(no, co, False, _poly_str(jo) if jo is not None else "?",
                        (f"{no}({co})" if co else no,))
    nu, cu = _name_of(ju)
    js = f"{_poly_str(jo) if jo is not None else '?'} | {_poly_str(ju) if ju is not None else '?'}"
    lo = f"{no}({co})" if co else no
    lu = f"{nu}({cu})" if cu else nu
    return KnotType(f"{lo}|{lu}", None, True, js, (lo, lu))


# --------------------------------------------------------------------------------------------
# Named targets
# --------------------------------------------------------------------------------------------
TARGET_NAMES = ("unknot", "overhand", "overhand-left", "overhand-right", "figure8")
_TARGETS: dict | None = None


def _cache_dir() -> str:
    return os.environ.get("KNOT_CACHE", os.path.join(os.path.expanduser("~"), ".cache", "knot"))


def _source_hash() -> str:
    with open(__file__, "rb") as fh:
        return hashlib.sha1(fh.read()).hexdigest()[:12]


def _compute_targets() -> dict[str, list[PData]]:
    G = build_graph(4)
    over: dict[str, list] = {"overhand-left": [], "overhand-right": []}
    fig8 = []
    for p in G.nodes:
        if p.n not in (3, 4):
            continue
        k = knot_type(p)
        if k.ambiguous:
            continue
        if p.n == 3 and k.name == "3_1":
            over[f"overhand-{k.chirality}"].append(p)
        elif p.n == 4 and k.name == "4_1":
            fig8.append(p)
    out = {"unknot": [UNKNOT],
           "overhand": sorted(over["overhand-left"] + over["overhand-right"], key=str),
           "overhand-left": sorted(over["overhand-left"], key=str),
           "overhand-right": sorted(over["overhand-right"], key=str),
           "figure8": sorted(fig8, key=str)}
    return out


def named_targets(use_cache: bool = True) -> dict[str, list[PData]]:
    """The named targets, computed from the knot types of the graph's diagrams:
    ``overhand`` = the 3-crossing diagrams whose closures are all trefoils (``overhand-left``/
    ``-right`` by chirality), ``figure8`` = the 4-crossing diagrams whose closures are all 4_1,
    and ``unknot``.  About 4 s to compute; cached in memory and on disk (``$KNOT_CACHE`` or
    ~/.cache/knot, keyed by a hash of this file, written atomically).  A missing or unreadable
    cache is recomputed."""
    global _TARGETS
    if _TARGETS is not None and use_cache:
        return {k: list(v) for k, v in _TARGETS.items()}
    path = os.path.join(_cache_dir(), f"targets-{_source_hash()}.json")
    res = None
    if use_cache and os.path.exists(path):
        try:
            import json
            with open(path) as fh:
                raw = json.load(fh)
            res = {k: [parse_pdata(s) for s in raw[k]] for k in TARGET_NAMES}
        except Exception:
            res = None
    if res is None:
        res = _compute_targets()
        if use_cache:
            try:
                import json
                os.makedirs(os.path.dirname(path), exist_ok=True)
                fd, tmp = tempfile.mkstemp(dir=os.path.dirname(path), suffix=".tmp")
                with os.fdopen(fd, "w") as fh:
                    json.dump({k: [str(p) for p in v] for k, v in res.items()}, fh)
                os.replace(tmp, path)
            except OSError:
                pass
    _TARGETS = res
    return {k: list(v) for k, v in res.items()}


def resolve_target(name_or_pdata) -> list[PData]:
    """A target name (see TARGET_NAMES) or a P-data string -> the list of goal diagrams."""
    if isinstance(name_or_pdata, PData):
        return [name_or_pdata]
    t = str(name_or_pdata).strip()
    key = t.lower().replace("_", "-")
    aliases = {"figure-eight": "figure8", "figure-8": "figure8", "4-1": "figure8",
               "trefoil": "overhand", "3-1": "overhand", "0-1": "unknot"}
    key = aliases.get(key, key)
    if key in TARGET_NAMES:
        return named_targets()[key]
    try:
        return [parse_pdata(t)]
    except ValueError as e:
        raise ValueError(f"unknown target {t!r}: use one of {', '.join(TARGET_NAMES)} "
                         f"or a P-data string ({e})") from None


# --------------------------------------------------------------------------------------------
# Drawing (matplotlib, Agg)
# --------------------------------------------------------------------------------------------
def _schematic_layout(p: PData):
    """A planar straight-line layout of the diagram of ``p``, from its rotation system (every
    segment subdivided twice, networkx's Chrobak-Payne embedding).  Returns the rope as a
    polyline (K, 2) from head to tail and, per passage, its vertex index on that polyline."""
    import networkx as nx

    m = len(p.passages)
    E = nx.PlanarEmbedding()

    def nb(h):                       # the neighbour an outgoing half-edge leads to
        k = h >> 1
        return ("s", k, 0) if not (h & 1) else ("s", k, 1)

    def vert(i):                     # passage i (1-based) -> its crossing vertex
        o, j, s = p.passages[i - 1]
        return ("c", min(i, j))

    def start(k):
        return ("head",) if k == 0 else vert(k)

    def end(k):
        return ("tail",) if k == m else vert(k + 1)

    rings: dict = {}
    for i in range(1, m + 1):
        o, q, s = p.passages[i - 1]
        if q < i:
            continue
        eps = s if o else -s
        ring = (2 * i, 2 * q, 2 * i - 1, 2 * q - 1) if eps > 0 else (2 * i, 2 * q - 1, 2 * i - 1, 2 * q)
        rings[("c", i)] = [nb(h) for h in ring]
    rings[("head",)] = [("s", 0, 0)]
    rings[("tail",)] = [("s", m, 1)]
    for k in range(m + 1):
        a, b = ("s", k, 0), ("s", k, 1)
        rings[a] = [start(k), b]
        rings[b] = [a, end(k)]
    for v, ring in rings.items():
        E.add_half_edge(v, ring[0])
        for w_prev, w in zip(ring, ring[1:]):
            E.add_half_edge(v, w, cw=w_prev)
    E.check_structure()
    pos = _relax(nx.combinatorial_embedding_to_pos(E), list(E.to_undirected().edges))
    poly = [pos[("head",)]]
    vidx = []
    for k in range(m + 1):
        poly.append(pos[("s", k, 0)])
        poly.append(pos[("s", k, 1)])
        if k < m:
            vidx.append(len(poly))
            poly.append(pos[vert(k + 1)])
    poly.append(pos[("tail",)])
    return np.asarray(poly, dtype=float), np.asarray(vidx, dtype=float)


def _segments_cross(a, b, c, d) -> np.ndarray:
    """Proper intersection of segments a-b (arrays (K, 2)) with c-d (arrays (K, 2))."""
    def orient(p, q, r):
        return (q[..., 0] - p[..., 0]) * (r[..., 1] - p[..., 1]) - (q[..., 1] - p[..., 1]) * (r[..., 0] - p[..., 0])
    o1, o2 = orient(a, b, c), orient(a, b, d)
    o3, o4 = orient(c, d, a), orient(c, d, b)
    return (o1 * o2 < 0) & (o3 * o4 < 0)


def _relax(pos: dict, edges: list, iters: int = 150, seed: int = 0) -> dict:
    """Tidy a planar straight-line drawing by a spring-electrical layout whose steps are
    rejected whenever they would make two edges cross, so the embedding is kept."""
    nodes = list(pos)
    idx = {v: i for i, v in enumerate(nodes)}
    X = np.array([pos[v] for v in nodes], dtype=float)
    X -= X.mean(0)
    X /= (np.abs(X).max() or 1.0)
    E = np.array([(idx[a], idx[b]) for a, b in edges], dtype=int)
    V = len(nodes)
    inc = [np.nonzero((E[:, 0] == v) | (E[:, 1] == v))[0] for v in range(V)]
    k = 1.6 / np.sqrt(V)
    temp = 0.08
    for it in range(iters):
        for v in range(V):
            dvec = X[v] - X
            dist = np.maximum(np.linalg.norm(dvec, axis=1), 1e-3)
            force = ((k * k / dist ** 2)[:, None] * dvec).sum(0)
            for e in inc[v]:
                w = E[e, 1] if E[e, 0] == v else E[e, 0]
                dv = X[w] - X[v]
                force += np.linalg.norm(dv) * dv / k
            fn = np.linalg.norm(force)
            if fn < 1e-12:
                continue
            new = X[v] + force / fn * min(fn, temp)
            # edges at v (moved) against every edge not sharing an endpoint with them
            ok = True
            for e in inc[v]:
                w = E[e, 1] if E[e, 0] == v else E[e, 0]
                others = np.nonzero((E[:, 0] != v) & (E[:, 1] != v) & (E[:, 0] != w) & (E[:, 1] != w))[0]
                if others.size and _segments_cross(np.broadcast_to(new, (others.size, 2)),
                                                   np.broadcast_to(X[w], (others.size, 2)),
                                                   X[E[others, 0]], X[E[others, 1]]).any():
                    ok = False
                    break
            if ok:
                X[v] = new
        temp *= 0.97
    return {v: X[i] for i, v in enumerate(nodes)}


def _interp(poly: np.ndarray, u: float) -> np.ndarray:
    i = int(min(max(np.floor(u), 0), len(poly) - 2))
    t = u - i
    return poly[i] * (1 - t) + poly[i + 1] * t


def _draw(poly, par, p: PData, title: str, out: str, subtitle: str = "") -> str:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib import patheffects

    poly = np.asarray(poly, float)[:, :2]
    span = float(np.ptp(poly, axis=0).max()) or 1.0
    lw = 7.0
    fig, ax = plt.subplots(figsize=(6, 6), dpi=110)
    ax.plot(poly[:, 0], poly[:, 1], "-", color="#8a5a2b", lw=lw, solid_capstyle="round", zorder=1)
    seglen = np.linalg.norm(np.diff(poly, axis=0), axis=1)
    cum = np.concatenate([[0.0], np.cumsum(seglen)])
    r = 0.06 * span
    labels = {}
    k = 0
    for i, (o, j, s) in enumerate(p.passages, 1):
        if i < j:
            k += 1
            labels[i] = labels[j] = k
    for i, (o, j, s) in enumerate(p.passages, 1):
        if not o:
            continue
        u = float(par[i - 1])
        iu = int(min(max(np.floor(u), 0), len(poly) - 2))
        a = cum[iu] + (u - iu) * seglen[iu]
        ss = np.linspace(max(a - r, 0), min(a + r, cum[-1]), 25)
        us = np.interp(ss, cum, np.arange(len(cum)))
        piece = np.array([_interp(poly, x) for x in us])
        ax.plot(piece[:, 0], piece[:, 1], "-", color="#c98a4b", lw=lw, zorder=3,
                solid_capstyle="butt",
                path_effects=[patheffects.Stroke(linewidth=lw + 6, foreground="white"),
                              patheffects.Normal()])
        c = _interp(poly, u)
        ax.annotate(f"{labels[i]}{'+' if s > 0 else '-'}", c, xytext=(9, 9),
                    textcoords="offset points", fontsize=10, color="#1f3b73", zorder=5,
                    bbox=dict(boxstyle="round,pad=0.15", fc="white", ec="#1f3b73", lw=0.6))
    ax.plot(*poly[0], "o", color="#2a9d8f", ms=10, zorder=4)
    ax.plot(*poly[-1], "s", color="#e76f51", ms=10, zorder=4)
    ax.annotate("head (link 0)", poly[0], xytext=(-10, -16), textcoords="offset points",
                fontsize=8, color="#2a9d8f")
    ax.annotate("tail", poly[-1], xytext=(-10, -16), textcoords="offset points", fontsize=8,
                color="#e76f51")
    ax.set_aspect("equal")
    ax.margins(0.12)
    ax.set_title(title, fontsize=11)
    if subtitle:
        ax.text(0.5, -0.06, subtitle, transform=ax.transAxes, ha="center", va="top", fontsize=8)
    ax.set_xticks([])
    ax.set_yticks([])
    fig.tight_layout()
    d = os.path.dirname(os.path.abspath(out))
    os.makedirs(d, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=d, suffix=".png")
    os.close(fd)
    fig.savefig(tmp, format="png")
    plt.close(fig)
    os.replace(tmp, out)
    return out


def _title(p: PData) -> str:
    k = knot_type(p)
    kn = k.name + (f" ({k.chirality})" if k.chirality else "") + (" ambiguous" if k.ambiguous else "")
    return f"{p.n} crossings, closure {kn}"


def draw_points(points, out: str, title: str | None = None) -> str:
    """Top view of a rope (N+1, 3) as PNG: the rope from its head (circle) to its tail
    (square), the over strand drawn on top at each crossing, crossings numbered by their first
    passage along the rope, with their sign.  Written atomically; returns ``out``."""
    P = np.asarray(points, dtype=float)
    p, par = crossings_from_points(P)
    return _draw(P[:, :2], par, p, title or _title(p), out,
                 "top view of the rope points; " + (p.compact() or "no crossings"))


def draw_pdata(p, out: str, title: str | None = None) -> str:
    """A schematic PNG of a diagram given only its P-data: a planar straight-line layout of its
    rotation system (not the rope's geometry), the over strand on top at each crossing,
    crossings numbered as in ``draw_points``.  Returns ``out``."""
    p = parse_pdata(p)
    poly, vidx = _schematic_layout(p)
    return _draw(poly, vidx, p, title or _title(p), out,
                 "schematic layout from the P-data (not the rope geometry); "
                 + (p.compact() or "no crossings"))
