"""Tests of topology.py (P-data, diagram, moves, graph) and knots.py (knot types, named targets)."""
import json
import pathlib

import numpy as np
import pytest

import knots as K
import topology as T

# the published test sets, shipped with the repository
TESTSETS = json.loads((pathlib.Path(__file__).resolve().parents[1] / "policies" / "testsets.json").read_text())
TEST_STATES = [s for v in TESTSETS["sets"].values() for s in v]


# ---------------------------------------------------------------- parametric curves
def open_trefoil(n=22, gap=0.15):
    t = np.linspace(gap, 2 * np.pi - gap, n)
    return np.stack([np.sin(t) + 2 * np.sin(2 * t), np.cos(t) - 2 * np.cos(2 * t), -np.sin(3 * t)], 1)


def open_figure8(n=22, gap=0.12):
    t = np.linspace(gap, 2 * np.pi - gap, n)
    return np.stack([(2 + np.cos(2 * t)) * np.cos(3 * t), (2 + np.cos(2 * t)) * np.sin(3 * t),
                     np.sin(4 * t)], 1)


def loop_curve(n=22):
    # a straight rope with one planar loop: one crossing, an unknot
    t = np.linspace(-1.0, 1.0, n)
    x = t + 0.6 * np.sin(np.pi * (t + 1))
    y = 0.3 * (1 - np.cos(np.pi * (t + 1)))
    return np.stack([x, y, 0.01 * t], 1)


def straight(n=22):
    return np.stack([np.linspace(0, 0.84, n), np.zeros(n), np.zeros(n)], 1)


# ---------------------------------------------------------------- P-data text
def test_text_round_trip_test_sets():
    assert len(TEST_STATES) == 70
    for s in TEST_STATES:
        p = T.parse_pdata(s)
        assert str(p) == s
        assert T.parse_pdata(p.compact()) == p
        assert hash(T.parse_pdata(s)) == hash(p)


def test_unknot_text():
    assert str(T.parse_pdata("")) == ""
    assert T.parse_pdata("").n == 0
    assert T.parse_pdata("  ") == T.UNKNOT


def test_literal_backslash_n_accepted():
    s = TEST_STATES[0]
    assert T.parse_pdata(s.replace("\n", "\\n")) == T.parse_pdata(s)


@pytest.mark.parametrize("text, words", [
    ("1: U 2 -\n2: O 3 -\n3: U 2 -", "odd number"),
    ("1: U 2 -\n2: O 1 -\n3: U 1 +\n4: O 3 +", "unpaired passage"),
    ("1: U 2 -\n2: O 1 +", "inconsistent sign"),
    ("1: U 2 -\n2: U 1 -", "both under"),
    ("1: U 5 -\n2: O 1 -", "does not exist"),
    ("1: U 1 -\n2: O 2 -", "paired with itself"),
    ("1: X 2 -\n2: O 1 -", "bad P-data line"),
    ("2: U 1 -\n1: O 2 -", "must run 1..2"),
    ("1U2-_2Q1-", "bad P-data item"),
    # Gauss code 1,2,1,2 with equal geometric signs cannot be drawn in the plane
    ("1: O 3 +\n2: O 4 +\n3: U 1 +\n4: U 2 +", "non-planar"),
])
def test_malformed(text, words):
    with pytest.raises(ValueError) as e:
        T.parse_pdata(text)
    msg = str(e.value)
    assert words in msg and "\n" not in msg


# ---------------------------------------------------------------- symmetries
def test_symmetries_are_involutions_and_commute():
    for s in TEST_STATES:
        p = T.parse_pdata(s)
        for f in (T.mirror, T.reverse, T.flip):
            assert f(f(p)) == p
            assert T.Diagram(f(p)).planar
        assert T.mirror(T.reverse(p)) == T.reverse(T.mirror(p))
        assert T.flip(T.reverse(p)) == T.reverse(T.flip(p))


def test_reverse_matches_points_reversed():
    for pts in (open_trefoil(), open_figure8(), loop_curve()):
        assert T.pdata_from_points(pts[::-1]) == T.reverse(T.pdata_from_points(pts))


def test_mirror_and_flip_match_points():
    pts = open_trefoil()
    assert T.pdata_from_points(pts * [1, -1, 1]) == T.mirror(T.pdata_from_points(pts))
    assert T.pdata_from_points(pts * [1, -1, -1]) == T.flip(T.pdata_from_points(pts))


# ---------------------------------------------------------------- from points
def test_straight_and_loop():
    assert T.pdata_from_points(straight()) == T.UNKNOT
    p = T.pdata_from_points(loop_curve())
    assert p.n == 1


def test_sign_convention():
    # segment 0 along +x under, a strand along -y above it: (over x under).z = (-y x x).z > 0
    pts = np.array([[0, 0, 0], [1, 0, 0], [2, 0, 0], [2.5, 1, 0], [0.5, 1, 0.1], [0.5, -1, 0.1]], float)
    p = T.pdata_from_points(pts)
    assert str(p) == "1: U 2 +\n2: O 1 +"
    # the upper strand going +y: sign -
    pts2 = pts.copy()
    pts2[3:, 1] *= -1
    pts2[4, 1] = -1
    pts2[5, 1] = 1
    assert str(T.pdata_from_points(pts2)) == "1: U 2 -\n2: O 1 -"


def test_passage_params_ordered_and_in_range():
    pd, par = T.crossings_from_points(open_trefoil())
    assert pd.n == 3 and len(par) == 6
    assert np.all(np.diff(par) >= 0) and par[0] >= 0 and par[-1] <= 21
    # a segment holding two passages: they keep their order along the segment (no subdivision)
    pts = np.array([[0, 0, 0], [10, 0, 0], [10, 1, 0], [7, 1, 0], [7, -1, 1], [3, -1, 1], [3, 1, 1],
                    [2, 1, 1]], float)
    pd, par = T.crossings_from_points(pts)
    assert pd.n == 2
    assert str(pd) == "1: U 4 -\n2: U 3 +\n3: O 2 +\n4: O 1 -"
    np.testing.assert_allclose(par, [0.3, 0.7, 3.5, 5.5])


def test_segment_spans():
    pd, par = T.crossings_from_points(open_trefoil())
    sp = T.segment_spans(par)
    assert len(sp) == 2 * pd.n + 1 and sp[0][0] == 0.0 and sp[-1][1] == 21.0
    assert all(a <= b for a, b in sp)
    assert T.move_segments(T.R2(1, 3, True, True, False)) == (1, 3)
    assert T.move_segments(T.R1(2, 1, False)) == (2,)


def test_vertex_crossing_counted_once():
    # the rope passes exactly through a vertex of the other strand
    pts = np.array([[0, 0, 0], [1, 0, 0], [2, 0, 0], [3, 0, 0], [3, 1, 0.1], [1, 1, 0.1],
                    [1, -1, 0.1]], float)
    assert T.pdata_from_points(pts).n == 1
    # touching a vertex without passing to the other side: no crossing, or two, never one
    pts2 = np.array([[0, 0, 0], [1, 0, 0], [2, 0, 0], [3, 0, 0], [3, 1, 0.1], [1.5, 1, 0.1],
                     [1, 0, 0.1], [0.5, 1, 0.1]], float)
    assert T.pdata_from_points(pts2).n in (0, 2)


def test_collinear_overlap_and_equal_heights_do_not_crash():
    # the upper strand runs along the lower one for a while, then leaves to the other side
    pts = np.array([[0, 0, 0], [10, 0, 0], [10, 2, 0], [4, 2, 0], [4, 0, 0], [6, 0, 0], [6, -2, 0]], float)
    p = T.pdata_from_points(pts)
    assert p.n == 1 and T.Diagram(p).planar
    # equal heights: the later segment is over
    pts = np.array([[0, 0, 0], [1, 0, 0], [2, 0, 0], [2.5, 1, 0], [0.5, 1, 0], [0.5, -1, 0]], float)
    assert str(T.pdata_from_points(pts)) == "1: U 2 +\n2: O 1 +"


def test_random_points_planar():
    rng = np.random.default_rng(0)
    for _ in range(200):
        pts = np.cumsum(rng.normal(size=(22, 3)), axis=0)
        p = T.pdata_from_points(pts)
        assert T.Diagram(p).planar
        assert T.parse_pdata(str(p)) == p


def test_degenerate_grid_walks_always_planar():
    # walks on an integer grid: repeated points, fold-backs, collinear overlaps, strands
    # through vertices, triple points and equal heights everywhere
    rng = np.random.default_rng(1)
    for _ in range(1500):
        n = int(rng.integers(4, 23))
        xy = np.concatenate([[[0, 0]], np.cumsum(rng.integers(-2, 3, size=(n - 1, 2)), 0)]).astype(float)
        P = np.column_stack([xy, rng.integers(0, 3, size=n).astype(float)])
        p, par = T.crossings_from_points(P)
        assert T.Diagram(p).planar
        assert len(par) == 2 * p.n and np.all(np.diff(par) >= 0)


def test_bad_points():
    with pytest.raises(ValueError, match="shape"):
        T.pdata_from_points(np.zeros((5, 2)))
    with pytest.raises(ValueError, match="NaN"):
        T.pdata_from_points(np.full((5, 3), np.nan))


# ---------------------------------------------------------------- moves and graph
REF_COUNTS = {0: 1, 1: 4, 2: 40, 3: 528, 4: 7968}
_KT: dict = {}


def kt(p):
    if p not in _KT:
        _KT[p] = K.knot_type(p)
    return _KT[p]


@pytest.fixture(scope="module")
def graph_ref():
    return T.build_graph(4, complete=False)


@pytest.fixture(scope="module")
def graph():
    return T.build_graph(4)


def test_reference_move_set_counts_exact(graph_ref):
    assert T.graph_counts(graph_ref) == REF_COUNTS
    # the reference code's moves make 25,708 distinct edges
    assert graph_ref.number_of_edges() == 25708


def test_complete_move_set_counts(graph, graph_ref):
    assert T.graph_counts(graph) == REF_COUNTS
    assert set(graph_ref.edges) <= set(graph.edges)
    assert graph.number_of_edges() - graph_ref.number_of_edges() == 2400
    for a, b, mv in graph.edges(data="moves"):
        assert mv and all(isinstance(m, (T.R1, T.R2, T.Cross)) for m in mv)


def test_reference_successor_statistics(graph_ref):
    # the reference code's mean successful move tuples and distinct children (all / Cross / R1 / R2)
    by = {n: [p for p in graph_ref if p.n == n] for n in range(4)}
    expect = {0: (8, 8, 0, 4, 4), 1: (40, 36, 8, 11, 18), 2: (68.4, 63.4, 13.6, 18.8, 31.5),
              3: (91.03, 85.27, 17.45, 26.48, 41.67)}
    for n, (tup, dist, dc, d1, d2) in expect.items():
        rows = []
        for p in by[n]:
            su = T.successors(p, complete=False)
            rows.append((len(su), len({c for _, c in su}),
                         *(len({c for m, c in su if m.kind == k}) for k in ("Cross", "R1", "R2"))))
        np.testing.assert_allclose(np.mean(rows, axis=0), (tup, dist, dc, d1, d2), atol=0.01)


def test_test_set_states_in_graph(graph, graph_ref):
    for s in TEST_STATES:
        p = T.parse_pdata(s)
        assert p in graph and p in graph_ref


def test_round_trip_all_states(graph):
    assert graph.number_of_nodes() == 8541
    for p in graph:
        assert T.parse_pdata(str(p)) == p
        assert T.parse_pdata(p.compact()) == p


def test_successors_planar_and_r2_bigons(graph):
    for p in graph:
        if p.n > 3:
            continue
        moves = set()
        for mv, c in T.successors(p):
            assert mv not in moves
            moves.add(mv)
            d = T.Diagram(c)
            assert d.planar and len(d.faces) == c.n + 1
            assert c.n == p.n + (2 if mv.kind == "R2" else 1)
            if mv.kind == "R2":
                assert any(len(f) == 2 for f in d.faces)


def test_symmetry_classes(graph):
    # the reference code's symmetry classes: under reversal, + flip-over, + mirror
    expect = {0: (1, 1, 1), 1: (2, 2, 1), 2: (24, 17, 10), 3: (264, 158, 79), 4: (4044, 2164, 1102)}
    for n, (r, rf, rfm) in expect.items():
        S = [p for p in graph if p.n == n]
        for f in (T.mirror, T.reverse, T.flip):
            assert all(f(p) in graph for p in S)
        def classes(fs):
            seen, k = set(), 0
            for p in S:
                if p in seen:
                    continue
                k += 1
                orbit, todo = {p}, [p]
                while todo:
                    q = todo.pop()
                    for f in fs:
                        g = f(q)
                        if g not in orbit:
                            orbit.add(g)
                            todo.append(g)
                seen |= orbit
            return k
        assert classes([T.reverse]) == r
        assert classes([T.reverse, T.flip]) == rf
        assert classes([T.reverse, T.flip, T.mirror]) == rfm


def test_apply_move(graph):
    p = T.parse_pdata(TEST_STATES[0])
    for mv, c in T.successors(p):
        assert T.apply_move(p, mv) == c
    q = T.parse_pdata("1: U 2 -\n2: O 1 -")
    with pytest.raises(ValueError, match="not feasible"):
        T.apply_move(q, T.Cross(1, 1, 1))
    assert T.apply_move(T.UNKNOT, T.R1(0, 1, True)).n == 1
    # reference-style R2 without under_left: the shared face decides
    assert T.apply_move(T.UNKNOT, T.R2(0, 0, True, True)).n == 2
    with pytest.raises(Exception):
        T.R1(0, 1, True).idx = 3
    for a, b, mv in list(graph.edges(data="moves"))[:300]:
        assert T.moves_between(a, b) == mv


def test_symmetry_maps_of_moves(graph):
    # the image of every move under mirror/reverse/flip makes the image of its child
    for p in graph:
        if p.n > 3:
            continue
        su = T.successors(p)
        for sym, smove in ((T.mirror, T.mirror_move), (T.reverse, T.reverse_move), (T.flip, T.flip_move)):
            d = dict(T.successors(sym(p)))
            for mv, c in su:
                assert d[smove(mv, p.n)] == sym(c)


def test_r1_r2_keep_knot_type(graph):
    # every R1/R2 from every state to 3 crossings that stays within the 4-crossing graph
    for p in graph:
        if p.n > 3:
            continue
        for mv, c in T.successors(p, max_crossings=4):
            if mv.kind != "Cross":
                assert kt(c) == kt(p), (p, mv)


@pytest.mark.slow
def test_r1_r2_keep_knot_type_all(graph):
    # including R2 from 3 to 5 crossings (about 72,000 checks)
    for p in graph:
        if p.n > 3:
            continue
        for mv, c in T.successors(p):
            if mv.kind != "Cross":
                assert kt(c) == kt(p), (p, mv)


# ---------------------------------------------------------------- knot types
def test_trefoil_chirality_convention():
    # the all-positive alternating ABCABC diagram closes to the right-handed trefoil
    p = T.parse_pdata("1: O 4 +\n2: U 5 +\n3: O 6 +\n4: U 1 +\n5: O 2 +\n6: U 3 +")
    k = K.knot_type(p)
    assert (k.name, k.chirality, k.ambiguous) == ("3_1", "right", False)
    assert k.jones == "t+t^3-t^4"
    assert K.knot_type(T.mirror(p)).chirality == "left"


def test_mirror_flips_chirality(graph):
    n_tref = 0
    for p in graph:
        if p.n < 3:
            continue
        k = kt(p)
        if "3_1" not in k.name:
            continue
        km = kt(T.mirror(p))
        swap = {"left": "right", "right": "left", None: None}
        if not k.ambiguous:
            n_tref += 1
            assert km.name == "3_1" and km.chirality == swap[k.chirality]
        sw = lambda s: s.replace("left", "L").replace("right", "left").replace("L", "right")
        assert km.closures == tuple(sw(c) for c in k.closures)
        # reversal keeps the knot type; flip-over swaps the over and the under closure
        assert kt(T.reverse(p)) == k
        assert kt(T.flip(p)).closures == k.closures[::-1]
    assert n_tref == 4 + 140


def test_parametric_curves():
    for pts, name in ((open_trefoil(), "3_1"), (open_figure8(), "4_1"), (loop_curve(), "0_1"),
                      (straight(), "0_1")):
        for q in (pts, pts[::-1], pts @ np.array([[0, -1, 0], [1, 0, 0], [0, 0, 1]]) + 3.0):
            k = K.knot_type(T.pdata_from_points(q))
            assert k.name == name and not k.ambiguous
    assert K.knot_type(open_trefoil()).chirality == "left"
    assert K.knot_type(open_trefoil() * [1, -1, 1]).chirality == "right"
    # the curves' diagrams are named targets
    t = K.named_targets()
    assert T.pdata_from_points(open_trefoil()) in t["overhand-left"]
    assert T.pdata_from_points(open_figure8()) in t["figure8"]


def _closed(gauss):
    """Closed Gauss code [(label, over, sign), ...] for K._bracket_jones."""
    return [(abs(g), g > 0, s) for g, s in gauss]


def test_named_jones_polynomials():
    # (2,5) torus knot, positive: 5_1 right
    g = [(1, 1), (-2, 1), (3, 1), (-4, 1), (5, 1), (-1, 1), (2, 1), (-3, 1), (4, 1), (-5, 1)]
    assert K._name_of(K._bracket_jones(_closed(g))) == ("5_1", "right")
    tref = [(1, 1), (-2, 1), (3, 1), (-1, 1), (2, 1), (-3, 1)]
    mir = [(10 + a if a > 0 else a - 10, -s) for a, s in tref]
    assert K._name_of(K._bracket_jones(_closed(tref))) == ("3_1", "right")
    assert K._name_of(K._bracket_jones(_closed(tref + [(10 + a if a > 0 else a - 10, s)
                                                       for a, s in tref]))) == ("3_1#3_1", "right")
    assert K._name_of(K._bracket_jones(_closed(tref + mir))) == ("3_1#3_1*", None)
    fig8 = [(1, 1), (-2, 1), (3, -1), (-4, -1), (2, 1), (-1, 1), (4, -1), (-3, -1)]
    assert K._name_of(K._bracket_jones(_closed(fig8))) == ("4_1", None)


def test_test_set_closure_types():
    # closure types of the published sets (ends apart counted separately)
    expect = {"3-easy": {"0_1": 10}, "3-medium": {"0_1": 5, "apart": 5},
              "3-hard": {"0_1": 4, "3_1(left)": 1, "apart": 5}, "3-eval": {"0_1": 18, "apart": 12},
              "4-eval": {"0_1": 4, "3_1(right)": 1, "apart": 5}}
    for name, want in expect.items():
        got: dict = {}
        for s in TESTSETS["sets"][name]:
            p = T.parse_pdata(s)
            if not T.Diagram(p).ends_share_face:
                key = "apart"
            else:
                k = kt(p)
                key = k.name + (f"({k.chirality})" if k.chirality else "")
            got[key] = got.get(key, 0) + 1
        assert got == want, name


def test_ambiguous_closures():
    # the tail laid over the loop of a kink: ends in different faces, closures differ or not
    n_amb = sum(kt(p).ambiguous for p in T.build_graph(3) if p.n == 3)
    assert n_amb == 96
    for p in T.build_graph(3):
        d = T.Diagram(p)
        if d.ends_share_face:
            assert not kt(p).ambiguous


# ---------------------------------------------------------------- named targets
def test_named_targets():
    t = K.named_targets()
    assert {k: len(v) for k, v in t.items()} == {"unknot": 1, "overhand": 4, "overhand-left": 2,
                                                 "overhand-right": 2, "figure8": 8}
    assert t["unknot"] == [T.UNKNOT]
    assert sorted(map(str, t["overhand-left"])) == sorted(str(T.mirror(p)) for p in t["overhand-right"])
    assert {T.mirror(p) for p in t["figure8"]} == set(t["figure8"])
    for p in t["overhand"]:
        assert p.n == 3 and kt(p).name == "3_1" and not kt(p).ambiguous
    for p in t["figure8"]:
        assert p.n == 4 and kt(p).name == "4_1" and not kt(p).ambiguous
    # 3-hard holds one left overhand
    hard = {T.parse_pdata(s) for s in TESTSETS["sets"]["3-hard"]}
    assert len(hard & set(t["overhand-left"])) == 1 and not hard & set(t["overhand-right"])
    assert K.resolve_target("figure8") == t["figure8"]
    assert K.resolve_target(TEST_STATES[0]) == [T.parse_pdata(TEST_STATES[0])]
    with pytest.raises(ValueError, match="unknown target"):
        K.resolve_target("granny")


def test_named_targets_without_cache(tmp_path, monkeypatch):
    monkeypatch.setenv("KNOT_CACHE", str(tmp_path / "c"))
    a = K.named_targets(use_cache=False)
    assert a == K.named_targets()


def test_named_targets_disk_cache(tmp_path, monkeypatch):
    # written atomically under a key over topology.py and knots.py, then read back without computing
    monkeypatch.setenv("KNOT_CACHE", str(tmp_path))
    want = K.named_targets()
    monkeypatch.setattr(K, "_TARGETS", None)
    assert K.named_targets() == want
    assert [f.name for f in tmp_path.iterdir()] == [f"targets-{K._source_hash()}.json"]
    monkeypatch.setattr(K, "_TARGETS", None)
    monkeypatch.setattr(K, "_compute_targets", lambda: pytest.fail("the cache was not read"))
    assert K.named_targets() == want


def test_clear_graph_cache():
    g = T.build_graph(2)
    assert T.build_graph(2) is g
    T.clear_graph_cache()
    g2 = T.build_graph(2)
    assert g2 is not g and set(g2.edges) == set(g.edges)


# ---------------------------------------------------------------- CLI
def _cli(args):
    from click.testing import CliRunner
    import knot
    res = CliRunner().invoke(knot.cli, args)
    return res, (json.loads(res.output.strip().splitlines()[-1]) if "--json" in args and res.exit_code == 0 else None)


def test_cli_targets():
    res, out = _cli(["targets", "--json"])
    assert res.exit_code == 0
    assert out["counts"] == {"unknot": 1, "overhand": 4, "overhand-left": 2, "overhand-right": 2,
                             "figure8": 8}
    assert all(K.knot_type(s).name == "4_1" for s in out["figure8"])


def test_cli_show(tmp_path):
    res, out = _cli(["show", "--pdata", TEST_STATES[0], "--png", str(tmp_path / "a.png"), "--json"])
    assert res.exit_code == 0, res.output
    assert out["pdata"] == TEST_STATES[0] and out["crossings"] == 3 and out["knot"] == "0_1"
    assert (tmp_path / "a.png").read_bytes()[:4] == b"\x89PNG"
    np.save(tmp_path / "t.npy", open_trefoil())
    res, out = _cli(["show", "--points", str(tmp_path / "t.npy"), "--png", str(tmp_path / "b.png"), "--json"])
    assert res.exit_code == 0, res.output
    assert (out["knot"], out["chirality"], out["ambiguous"]) == ("3_1", "left", False)
    assert len(out["passage_params"]) == 6 and (tmp_path / "b.png").exists()


@pytest.mark.parametrize("args", [["show"], ["show", "--pdata", "1: U 2 -\n2: O 1 +"],
                                  ["show", "--points", "/nonexistent.npy"],
                                  ["show", "--pdata", "", "--points", "x.npy"]])
def test_cli_show_bad_input(args):
    res, _ = _cli(args)
    assert res.exit_code == 2
    assert "error:" in res.output and len(res.output.strip().splitlines()) == 1


def test_cli_graph_and_bench():
    res, out = _cli(["graph", "--max-crossings", "2", "--list", "--json"])
    assert res.exit_code == 0
    assert out["counts"] == {"0": 1, "1": 4, "2": 40} and len(out["states"]) == 45
    res, out = _cli(["graph", "--max-crossings", "4", "--reference", "--json"])
    assert out["counts"]["4"] == 7968 and out["edges"] == 25708
    res, out = _cli(["bench", "topology", "--seconds", "0.2", "--json"])
    assert res.exit_code == 0 and out["pdata_per_s"] > 0 and out["graph4_seconds"] > 0
