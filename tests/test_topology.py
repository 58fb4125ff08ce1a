"""Tests of topology.py: P-data, diagram, moves, graph, knot types, named targets."""
import json
import pathlib

import numpy as np
import pytest

import topology as T

TESTSETS = json.loads((pathlib.Path(__file__).resolve().parents[2] / "shared" / "testsets.json")
                      .read_text()) if (pathlib.Path(__file__).resolve().parents[2] / "shared" /
                                        "testsets.json").exists() else None
TEST_STATES = [s for v in (TESTSETS or {"sets": {}})["sets"].values() for s in v]


# ---------------------------------------------------------------- parametric curves
def open_trefoil(n=22, gap=0.15):
    t = np.linspace(gap, 2 * np.pi - gap, n)
    return np.stack([np.sin(t) + 2 * np.sin(2 * t), np.cos(t) - 2 * np.cos(2 * t), -np.sin(3 * t)], 1)


def open_figure8(n=40, gap=0.12):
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


def test_bad_points():
    with pytest.raises(ValueError, match="shape"):
        T.pdata_from_points(np.zeros((5, 2)))
    with pytest.raises(ValueError, match="NaN"):
        T.pdata_from_points(np.full((5, 3), np.nan))
