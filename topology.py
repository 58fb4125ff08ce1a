"""Topology of an open rope: P-data, the planar diagram, Reidemeister-type moves, the
high-level graph and symmetries.  Imports nothing of ours and needs no MuJoCo (knot types and
the named targets are in knots.py, pictures in pictures.py).

Conventions
-----------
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

import re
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
    "apply_move", "build_graph", "clear_graph_cache", "EPS_PERTURB", "EPS_HEIGHT",
    "segment_spans", "move_segments", "graph_counts", "UNKNOT", "moves_between",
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


MAX_PDATA_CHARS = 100_000  # a P-data text longer than this is refused (about 7,000 passages)


def parse_pdata(text: Union[str, "PData"]) -> PData:
    """Parse the published text format (``'1: U 4 -\\n2: U 5 +...'``; a literal ``\\n``, ``;``
    or ``|`` also separates lines) or the compact form ``1U4-_2U5+``.  The empty string (or
    ``unknot``/``0``) is the unknot.  Raises ValueError with a one-line message."""
    if isinstance(text, PData):
        return text
    if not isinstance(text, str):
        raise ValueError(f"P-data must be a string, got {type(text).__name__}")
    if len(text) > MAX_PDATA_CHARS:
        raise ValueError(f"P-data of {len(text):,} characters: at most {MAX_PDATA_CHARS:,} are read")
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


#: The most points a points file may hold. Degenerate inputs (collinear stretches) send
#: `crossings_from_points` to exact rational arithmetic, quadratic in the points: about 10 s
#: for 1,000 collinear points, 85 s for 3,000.
MAX_FILE_POINTS = 1000
MAX_COORDINATE = 1e6  # larger coordinates overflow the exact crossing arithmetic's float steps
MAX_POINTS_FILE_BYTES = 2**20  # 1,000 points of float64 and a header are 24 kB


def load_points(path, max_points: int = MAX_FILE_POINTS, file=None) -> np.ndarray:
    """An (N+1, 3) array of finite rope points from a .npy file, 2 <= N+1 <= max_points.
    Pickled objects are never loaded. ValueError (one line, naming the file) otherwise. `file`:
    `path` already opened in binary by the caller (which then never opens a FIFO or a device); it
    is closed here."""
    import os

    try:
        with (open(path, "rb") if file is None else file) as f:
            if f.read(6) != b"\x93NUMPY":
                f.seek(0)
                kind = "an .npz archive" if f.read(4) == b"PK\x03\x04" else "not a .npy file"
                raise ValueError(f"{path}: {kind}; give a .npy file of (N+1) x 3 points")
            f.seek(0)
            version = np.lib.format.read_magic(f)
            if version not in ((1, 0), (2, 0)):
                raise ValueError(f"{path}: .npy format {version[0]}.{version[1]}, not a plain array of numbers")
            read = np.lib.format.read_array_header_1_0 if version == (1, 0) else np.lib.format.read_array_header_2_0
            shape, _, dtype = read(f)
            if dtype.hasobject:
                raise ValueError(f"{path}: holds Python objects (pickled data is never loaded)")
            if dtype.kind not in "iuf":
                raise ValueError(f"{path}: {dtype} values, not real numbers")
            if len(shape) != 2 or shape[1] != 3 or shape[0] < 2:
                raise ValueError(f"{path}: expected an (N+1) x 3 array of points, got shape {shape}")
            if shape[0] > max_points:
                raise ValueError(f"{path}: {shape[0]:,} points, more than the {max_points:,} a points file may hold")
            if os.fstat(f.fileno()).st_size - f.tell() < shape[0] * 3 * dtype.itemsize:
                raise ValueError(f"{path}: truncated (shorter than its header says)")
            f.seek(0)
            pts = np.load(f, allow_pickle=False)
    except FileNotFoundError:
        raise ValueError(f"{path}: no such points file") from None
    except IsADirectoryError:
        raise ValueError(f"{path}: is a folder, not a points file") from None
    except OSError as e:
        raise ValueError(f"{path}: cannot read it ({e.strerror or e})") from None
    except (EOFError, SyntaxError, TypeError, ValueError) as e:
        if isinstance(e, ValueError) and str(e).startswith(f"{path}:"):
            raise
        raise ValueError(f"{path}: not a readable .npy file ({' '.join(str(e).split())[:200]})") from None
    with np.errstate(all="ignore"):  # an int64 or float value too large for float64 is refused below
        pts = np.asarray(pts, dtype=np.float64)
    if not np.isfinite(pts).all():
        raise ValueError(f"{path}: the points contain NaN or inf")
    if np.abs(pts).max() > MAX_COORDINATE:
        raise ValueError(f"{path}: a coordinate of {np.abs(pts).max():.3g}, more than the {MAX_COORDINATE:g} "
                         "a points file may hold")
    return pts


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
#   exactly the 48 + 976 end-crossings the reference move set misses at n = 2 and 3, and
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


def clear_graph_cache() -> None:
    """Forget the graphs ``build_graph`` memoised (for benchmarks that time a fresh build)."""
    _GRAPHS.clear()


def graph_counts(G) -> dict[int, int]:
    """Number of states per crossing count."""
    out: dict[int, int] = {}
    for p in G.nodes:
        out[p.n] = out.get(p.n, 0) + 1
    return dict(sorted(out.items()))
