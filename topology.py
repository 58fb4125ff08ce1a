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
from typing import Iterable, Union

import numpy as np

# --------------------------------------------------------------------------------------------
# Tolerances for reading P-data from points (metres).
# --------------------------------------------------------------------------------------------
#: A point closer than this to the line of a segment counts as lying on the segment's *left*.
#: Every point/line orientation is computed once and shared by all the tests that use it, so
#: this rule is a consistent symbolic perturbation: a crossing through a polyline vertex is
#: counted exactly once when the rope passes to the other side (on the segment after the
#: vertex or before it), twice or not at all when it only touches; a collinear overlap is
#: counted as the single crossing of wherever the rope leaves to the other side.
EPS_DIST = 1e-9
#: Heights closer than this at a crossing are "equal": the later segment along the rope is
#: taken as the over strand (as in the reference code), so the result is deterministic.
EPS_HEIGHT = 1e-9

__all__ = [
    "PData", "parse_pdata", "pdata_from_points", "crossings_from_points", "passage_params",
    "mirror", "reverse", "flip", "Diagram", "R1", "R2", "Cross", "Move", "successors",
    "apply_move", "build_graph", "KnotType", "knot_type", "jones", "named_targets",
    "resolve_target", "draw_pdata", "draw_points", "EPS_DIST", "EPS_HEIGHT",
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
def _nonadjacent_mask(n_seg: int) -> np.ndarray:
    i = np.arange(n_seg)
    return (i[None, :] - i[:, None]) >= 2      # upper triangle, j >= i+2


def crossings_from_points(points) -> tuple[PData, np.ndarray]:
    """P-data of a polyline (N+1, 3) and, per passage in rope order, its position along the
    rope as segment index + t (a float in [0, N]).

    Exact 2D segment intersection of every non-adjacent segment pair of the xy-projection,
    by orientation tests that are computed once per (point, segment line) and shared (see
    EPS_DIST for the degenerate cases); over/under from the linearly interpolated z (see
    EPS_HEIGHT); passages ordered by (segment, t), ties by the other strand's (segment, t)."""
    P = np.asarray(points, dtype=np.float64)
    if P.ndim != 2 or P.shape[1] != 3 or P.shape[0] < 2:
        raise ValueError(f"points must be an (N+1, 3) array, got shape {P.shape}")
    if not np.isfinite(P).all():
        raise ValueError("points contain NaN or inf")
    ns = P.shape[0] - 1
    x = P[:, 0]
    y = P[:, 1]
    dx = x[1:] - x[:-1]
    dy = y[1:] - y[:-1]
    # O[j, k] = cross(seg j, point k - start of seg j): > 0 when point k is left of line j
    O = dx[:, None] * (y[None, :] - y[:-1, None]) - dy[:, None] * (x[None, :] - x[:-1, None])
    tol = EPS_DIST * np.sqrt(dx * dx + dy * dy)
    left = O >= -tol[:, None]
    ch = left[:, :-1] != left[:, 1:]          # ch[j, i]: segment i's ends lie on both sides of line j
    hit = ch & ch.T & _nonadjacent_mask(ns)
    ii, jj = np.nonzero(hit)
    if ii.size == 0:
        return UNKNOT, np.zeros(0)
    # parameters along i (where it meets line j) and along j (where it meets line i)
    Oj_i0 = O[jj, ii]
    Oj_i1 = O[jj, ii + 1]
    ti = np.clip(Oj_i0 / (Oj_i0 - Oj_i1), 0.0, 1.0)
    Oi_j0 = O[ii, jj]
    Oi_j1 = O[ii, jj + 1]
    tj = np.clip(Oi_j0 / (Oi_j0 - Oi_j1), 0.0, 1.0)
    z = P[:, 2]
    zi = z[ii] + ti * (z[ii + 1] - z[ii])
    zj = z[jj] + tj * (z[jj + 1] - z[jj])
    i_over = zi > zj + EPS_HEIGHT              # tie -> the later segment (j) is over
    cr = dx[ii] * dy[jj] - dy[ii] * dx[jj]     # (d_i x d_j).z
    sgn = np.where(cr >= 0, 1, -1)
    sgn = np.where(i_over, sgn, -sgn)
    k = ii.size
    seg = np.concatenate([ii, jj]).astype(np.float64)
    par = np.concatenate([ti, tj])
    oseg = np.concatenate([jj, ii]).astype(np.float64)
    opar = np.concatenate([tj, ti])
    order = np.lexsort((opar, oseg, par, seg))
    rank = np.empty(2 * k, dtype=np.int64)
    rank[order] = np.arange(1, 2 * k + 1)
    over = np.concatenate([i_over, ~i_over])
    partner = np.concatenate([rank[k:], rank[:k]])
    sg = np.concatenate([sgn, sgn])
    o_l = over[order].tolist()
    p_l = partner[order].tolist()
    s_l = sg[order].tolist()
    pd = PData(tuple(zip(o_l, p_l, s_l)))
    return pd, seg[order] + par[order]


def pdata_from_points(points) -> PData:
    """P-data of a rope given as (N+1, 3) points (see ``crossings_from_points``)."""
    return crossings_from_points(points)[0]


def passage_params(points) -> np.ndarray:
    """Per passage in rope order, its position along the rope: segment index + t in [0, N]."""
    return crossings_from_points(points)[1]
