"""Tests of pictures.py: every picture is written atomically and is a real PNG / GIF."""
import numpy as np

import pictures
import topology

PNG, GIF = b"\x89PNG", b"GIF8"


def straight(n=22):
    return np.stack([np.linspace(-0.42, 0.42, n), np.zeros(n), np.full(n, 0.01)], 1)


def loop(n=22):
    t = np.linspace(-1.0, 1.0, n)
    x = 0.4 * (t + 0.6 * np.sin(np.pi * (t + 1)))
    y = 0.12 * (1 - np.cos(np.pi * (t + 1)))
    return np.stack([x, y, 0.01 + 0.005 * t], 1)


def only(folder):
    return sorted(f.name for f in folder.iterdir())


def test_draw_points_and_pdata(tmp_path):
    assert pictures.draw_points(loop(), str(tmp_path / "a.png")) == str(tmp_path / "a.png")
    p = topology.parse_pdata("1U4-_2U5+_3O6+_4O1-_5O2+_6U3+")
    pictures.draw_pdata(p, str(tmp_path / "b.png"), title="a test")
    pictures.draw_pdata("", str(tmp_path / "sub" / "c.png"))
    assert (tmp_path / "a.png").read_bytes()[:4] == PNG and (tmp_path / "b.png").read_bytes()[:4] == PNG
    assert (tmp_path / "sub" / "c.png").read_bytes()[:4] == PNG
    assert only(tmp_path) == ["a.png", "b.png", "sub"]


def test_strip_and_gif(tmp_path):
    pts = loop()
    traj = {"target": "test", "success": True,
            "steps": [{"pdata": str(topology.pdata_from_points(pts)), "points": pts.tolist()}]}
    pictures.draw_strip(traj, tmp_path / "strip.png", straight())
    pictures.draw_gif(traj, tmp_path / "tie.gif", straight(), seconds_per_frame=0.1)
    assert (tmp_path / "strip.png").read_bytes()[:4] == PNG
    assert (tmp_path / "tie.gif").read_bytes()[:4] == GIF
    assert only(tmp_path) == ["strip.png", "tie.gif"]
    from PIL import Image

    with Image.open(tmp_path / "tie.gif") as im:  # big enough to see the crossings
        assert min(im.size) >= 480 and im.n_frames == 2


def test_each_panel_names_the_move_its_curve_made():
    none, one = topology.parse_pdata(""), topology.parse_pdata("1U2+_2O1+")
    flipped = topology.parse_pdata("1U2-_2O1-")
    assert pictures.move_made(none, none) == "no change"
    assert pictures.move_made(none, one) == "R1" and pictures.move_made(one, none) == "R1 undone"
    assert pictures.move_made(one, flipped) == "2+ moves (1→1 crossings)"
    pts = loop()
    traj = {"target": "test", "success": True,
            "steps": [{"pdata": str(topology.pdata_from_points(pts)), "points": pts.tolist()}]}
    titles = [t for _, t in pictures._frames(traj, straight())]
    assert titles[0].startswith("start") and titles[-1].startswith("curve 1: ")
    assert "test tied: knot 0_1" in titles[-1]  # the last panel names the knot


def test_save_fig_format(tmp_path):
    plt = pictures._pyplot()
    fig = plt.figure()
    pictures.save_fig(fig, tmp_path / "no-suffix", format="png")
    plt.close(fig)
    assert (tmp_path / "no-suffix").read_bytes()[:4] == PNG
    assert only(tmp_path) == ["no-suffix"]
