"""Every picture knot draws (matplotlib, Agg backend): states, trajectories and evaluation plots.

  * `draw_points` / `draw_pdata`: one state as a PNG, from the rope's points (top view) or from its
    P-data alone (a schematic planar layout of the diagram).
  * `draw_strip` / `draw_gif`: a trajectory as a PNG strip or an animated GIF, from its saved points.

Every file is written atomically (`save_fig`, through util).
"""
from __future__ import annotations

import io
import math
import textwrap

import numpy as np

import knots
import util
from topology import PData, crossings_from_points, parse_pdata


def _pyplot():
    """matplotlib.pyplot on the Agg backend (no display needed)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def save_fig(fig, path, **kw) -> None:
    """Write a matplotlib figure atomically; the format is the file's suffix unless ``format=``
    says otherwise, at 110 dpi unless ``dpi=`` does."""
    fmt = kw.pop("format", None) or str(path).rsplit(".", 1)[-1].lower()
    with util.atomic_write(path) as f:
        fig.savefig(f, format=fmt, dpi=kw.pop("dpi", 110), **kw)


# --------------------------------------------------------------------------------------------
# One state: the rope's top view, or a schematic layout of its P-data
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
    """The rope polyline with its crossings (passage positions ``par`` along it) as a PNG."""
    plt = _pyplot()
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
    if subtitle:  # at most two lines that fit the figure (a long P-data string is cut)
        lines = textwrap.wrap(subtitle, 76, break_on_hyphens=False)
        shown = "\n".join(lines[:2]) + ("\u2026" if len(lines) > 2 else "")
        ax.text(0.5, -0.06, shown, transform=ax.transAxes, ha="center", va="top", fontsize=8)
    ax.set_xticks([])
    ax.set_yticks([])
    fig.tight_layout()
    try:
        save_fig(fig, out, format="png")
    finally:
        plt.close(fig)
    return out


def _title(p: PData) -> str:
    k = knots.knot_type(p)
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


# --------------------------------------------------------------------------------------------
# Trajectories
# --------------------------------------------------------------------------------------------
HEAD_COLOUR, TAIL_COLOUR = "#d62728", "#2ca02c"


def _draw_rope(ax, points, title="", half_width=0.3, lw=4.5, marker=4, fontsize=7):
    """The rope seen from above, centred in the panel. Segments are painted from low to high, each
    with a white rim around its middle, so the upper strand visibly hides the lower one."""
    pts = np.asarray(points, dtype=float)
    centre = 0.5 * (pts[:, :2].min(0) + pts[:, :2].max(0))
    xy = pts[:, :2] - centre
    z = 0.5 * (pts[:-1, 2] + pts[1:, 2])
    for rank, i in enumerate(np.argsort(z, kind="stable")):
        a, b = xy[i], xy[i + 1]
        mid = np.stack([a + 0.2 * (b - a), a + 0.8 * (b - a)])
        ax.plot(mid[:, 0], mid[:, 1], color="white", lw=2 * lw, solid_capstyle="butt", zorder=2 * rank)
        ax.plot([a[0], b[0]], [a[1], b[1]], color="#1f77b4", lw=lw, solid_capstyle="round", zorder=2 * rank + 1)
    ax.plot(*xy[0], "o", color=HEAD_COLOUR, ms=marker, zorder=10_000)  # link 0's end
    ax.plot(*xy[-1], "s", color=TAIL_COLOUR, ms=marker, zorder=10_000)  # link 20's end
    ax.set_xlim(-half_width, half_width)
    ax.set_ylim(-half_width, half_width)
    ax.set_aspect("equal")
    ax.set_xticks([])
    ax.set_yticks([])
    ax.set_title(title, fontsize=fontsize)


def _half_width(frames) -> float:
    """Half the side of a square panel that holds every frame's rope."""
    return 0.55 * max(float(np.ptp(np.asarray(f[0])[:, :2], axis=0).max()) for f in frames) + 0.03


def move_made(p: PData, q: PData) -> str:
    """What one curve did to the diagram: `no change`, the move (R1, R2, Cross) that takes ``p`` to
    ``q``, such a move undone, or `2+ moves` (no single move does it) with the crossing counts."""
    from topology import moves_between

    if p == q:
        return "no change"
    if abs(p.n - q.n) <= 2 and max(p.n, q.n) <= 8:
        for a, b, how in ((p, q, "{}"), (q, p, "{} undone")):
            kinds = sorted({m.kind for m in moves_between(a, b)})
            if kinds:
                return how.format("/".join(kinds))
    return f"2+ moves ({p.n}→{q.n} crossings)"


def _knot_name(p: PData) -> str:
    k = knots.knot_type(p)
    return k.name + (f" {k.chirality}" if k.chirality else "") + (" (ambiguous)" if k.ambiguous else "")


def _frames(traj: dict, start_points):
    """(points, title) for the straight rope (``start_points``) and after each curve: the curve's
    number, the move it made, the P-data; the last one also names the knot (its closure's type)."""
    out = [(np.asarray(start_points, dtype=float), "start\nstraight rope, unknot")]
    prev = parse_pdata("")
    for k, s in enumerate(traj["steps"]):
        p = parse_pdata(s["pdata"])
        title = f"curve {k + 1}: {move_made(prev, p)}\n{p.compact() or 'unknot'}"
        if k == len(traj["steps"]) - 1:
            target = traj.get("target") or ""
            tied = f"{target} tied" if traj.get("success") and target else "end"
            title += f"\n= {tied}: knot {_knot_name(p)}"
        out.append((np.asarray(s["points"]), title))
        prev = p
    return out


def _legend(fig, fontsize=8, loc="upper right"):
    """The end markers: link 0's end (circle) and link 20's end (square)."""
    from matplotlib.lines import Line2D

    handles = [Line2D([], [], ls="", marker="o", color=HEAD_COLOUR, label="rope end at link 0"),
               Line2D([], [], ls="", marker="s", color=TAIL_COLOUR, label="rope end at link 20")]
    fig.legend(handles=handles, loc=loc, fontsize=fontsize, frameon=False, ncol=2)


def draw_strip(traj: dict, path, start_points) -> None:
    """A PNG strip of a trajectory: the rope before the first curve (the straight rope's points,
    ``start_points``) and after every curve."""
    plt = _pyplot()
    frames = _frames(traj, start_points)
    cols = min(len(frames), 6)
    rows = math.ceil(len(frames) / cols)
    fig, axes = plt.subplots(rows, cols, figsize=(2.4 * cols, 2.6 * rows + 0.4), squeeze=False)
    for ax in axes.flat:
        ax.axis("off")
    for ax, (pts, title) in zip(axes.flat, frames):  # each panel zoomed on its rope, so knots stay legible
        ax.axis("on")
        head, _, knot = title.partition("\n= ")  # the last panel names the knot below it
        _draw_rope(ax, pts, head, _half_width([(pts, title)]))
        if knot:
            ax.set_xlabel(knot, fontsize=8, fontweight="bold", color=TAIL_COLOUR if traj.get("success") else "black")
    fig.suptitle(f"{traj.get('target') or ''}  {'solved' if traj['success'] else 'not solved'}  "
                 f"({len(traj['steps'])} curves; each panel: the rope at rest after that curve)", fontsize=9,
                 x=0.02, ha="left")
    h = fig.get_figheight()  # room for the two-line panel titles, the legend and the knot's name
    fig.subplots_adjust(left=0.01, right=0.99, top=1 - 0.75 / h, bottom=0.3 / h, wspace=0.08, hspace=0.3)
    _legend(fig)
    try:
        save_fig(fig, path)
    finally:
        plt.close(fig)


GIF_PIXELS = 560  # a GIF frame's side


def draw_gif(traj: dict, path, start_points, seconds_per_frame: float = 0.8) -> None:
    """An animated GIF of the rest configurations, rendered from the saved points (no MuJoCo
    renderer); the first frame is the straight rope, ``start_points``. Each frame is cropped to its
    rope with a margin, GIF_PIXELS square, so the crossings stay visible."""
    from PIL import Image

    plt = _pyplot()
    frames = _frames(traj, start_points)
    images = []
    for pts, title in frames:
        fig = plt.figure(figsize=(GIF_PIXELS / 100, GIF_PIXELS / 100))
        ax = fig.add_axes((0.03, 0.07, 0.94, 0.76))
        _draw_rope(ax, pts, title.replace("\n= ", "\n"), _half_width([(pts, title)]), lw=7, marker=7, fontsize=12)
        _legend(fig, fontsize=10, loc="lower center")
        buf = io.BytesIO()
        fig.savefig(buf, format="png", dpi=100)
        plt.close(fig)
        buf.seek(0)
        images.append(Image.open(buf).convert("P", palette=Image.ADAPTIVE))
    with util.atomic_write(path) as f:
        images[0].save(f, format="GIF", save_all=True, append_images=images[1:],
                       duration=int(1000 * seconds_per_frame), loop=0)
