"""Knot types and the named targets.

The knot type of a state is the Jones polynomial of its closure, computed by the Kauffman bracket:
the rope's ends are joined inside their face when they share one, else by an arc over everything
and by one under everything (the state is *ambiguous* when the two closures differ).  The named
targets (``overhand``, ``figure8``, ...) are the diagrams of the high-level graph whose closures
are all of one knot type.
"""
from __future__ import annotations

import hashlib
import json
import os
from collections import deque
from dataclasses import dataclass

import numpy as np

import topology
import util
from topology import UNKNOT, Diagram, PData, build_graph, parse_pdata, pdata_from_points

__all__ = ["KnotType", "knot_type", "jones", "named_targets", "resolve_target", "TARGET_NAMES",
           "MAX_BRACKET_CROSSINGS"]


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
    items = topology._items(p)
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
    return os.environ.get("KNOT_CACHE") or os.path.join(os.path.expanduser("~"), ".cache", "knot")


def _checked_targets(res: dict) -> bool:
    """Every cached diagram is what its name says (crossings, knot type, chirality): a damaged or
    planted cache file is recomputed, never believed."""
    want = {"overhand-left": (3, "3_1", "left"), "overhand-right": (3, "3_1", "right"), "figure8": (4, "4_1", None)}
    for name, (n, kname, chir) in want.items():
        for p in res[name]:
            k = knot_type(p)
            if p.n != n or k.ambiguous or k.name != kname or (chir and k.chirality != chir):
                return False
    both = sorted(res["overhand-left"] + res["overhand-right"], key=str)
    return res["unknot"] == [UNKNOT] and res["overhand"] == both and all(res[k] for k in want)


def _source_hash() -> str:
    """A hash of the code the targets are computed by: topology.py and this file."""
    h = hashlib.sha1()
    for path in (topology.__file__, __file__):
        with open(path, "rb") as fh:
            h.update(fh.read())
    return h.hexdigest()[:12]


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
    ~/.cache/knot, keyed by a hash of topology.py and this file, written atomically).  A missing or unreadable
    cache is recomputed."""
    global _TARGETS
    if _TARGETS is not None and use_cache:
        return {k: list(v) for k, v in _TARGETS.items()}
    path = os.path.join(_cache_dir(), f"targets-{_source_hash()}.json")
    res = None
    if use_cache and os.path.exists(path):
        try:
            raw = util.read_json(path, "targets cache", 2**20)
            res = {k: [parse_pdata(s) for s in raw[k]] for k in TARGET_NAMES}
            res = res if _checked_targets(res) else None
        except Exception:
            res = None
    if res is None:
        res = _compute_targets()
        if use_cache and not os.path.islink(path):  # the cache is never written through a link
            try:
                util.write_text(path, json.dumps({k: [str(p) for p in v] for k, v in res.items()}))
            except (OSError, ValueError, util.MachineState):  # a cache that cannot be written is skipped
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
