"""Tests of the MuJoCo rope (rope_sim.py). Each one can fail: they check real simulations."""
import ast
from pathlib import Path

import mujoco
import numpy as np
import pytest

import rope_sim as rs
from rope_sim import Curve, Pool, RopeSim, run_curve
from rope_walks import walk_states


def _crossings(points):
    """Independent oracle: (i, j, z_i, z_j) for each xy crossing of non-adjacent segments i < j."""
    p = np.asarray(points)
    out = []
    for i in range(len(p) - 1):
        for j in range(i + 2, len(p) - 1):
            a, b, c, d = p[i, :2], p[i + 1, :2], p[j, :2], p[j + 1, :2]
            r, s = b - a, d - c
            den = r[0] * s[1] - r[1] * s[0]
            if abs(den) < 1e-15:
                continue
            t = ((c - a)[0] * s[1] - (c - a)[1] * s[0]) / den
            u = ((c - a)[0] * r[1] - (c - a)[1] * r[0]) / den
            if 0 <= t <= 1 and 0 <= u <= 1:
                zi = p[i, 2] + t * (p[i + 1, 2] - p[i, 2])
                zj = p[j, 2] + u * (p[j + 1, 2] - p[j, 2])
                out.append((i, j, zi, zj))
    return out


# ---- model ----
def test_model_is_middle_rooted_and_straight(sim):
    m = sim.model
    assert (m.nq, m.nv) == (47, 46)
    assert m.jnt_type[0] == mujoco.mjtJoint.mjJNT_FREE
    root = m.jnt_bodyid[0]
    assert mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, root) == "link10"
    sim.reset()
    p = sim.points()
    assert p.shape == (rs.N_POINTS, 3)
    np.testing.assert_allclose(np.diff(p[:, 0]), 0.04, atol=1e-12)
    np.testing.assert_allclose(p[:, 1:], [[0.0, 0.01]] * rs.N_POINTS, atol=1e-12)
    # symmetric under reversal: rotating the reversed point list by 180 degrees about z gives it back
    rot = p[::-1] * np.array([-1, -1, 1])
    np.testing.assert_allclose(rot, p, atol=1e-12)


def test_straight_rope_is_at_rest(sim):
    snap = sim.reset()
    p0 = sim.points()
    mujoco.mj_step(sim.model, sim.data, 200)
    mujoco.mj_kinematics(sim.model, sim.data)
    assert np.abs(sim.points() - p0).max() < 1e-4
    assert np.array_equal(sim.reset(), snap)


# ---- curve arguments ----
@pytest.mark.parametrize(
    "args, name",
    [
        ((-1, 0.0, 0.0, 0.01), "link"),
        ((21, 0.0, 0.0, 0.01), "link"),
        ((2.5, 0.0, 0.0, 0.01), "link"),
        ((True, 0.0, 0.0, 0.01), "link"),
        ((3, 0.51, 0.0, 0.01), "dx"),
        ((3, -0.6, 0.0, 0.01), "dx"),
        ((3, float("nan"), 0.0, 0.01), "dx"),
        ((3, 0.0, 0.7, 0.01), "dy"),
        ((3, 0.0, "0.1", 0.01), "dy"),
        ((3, 0.0, 0.0, 0.0), "z_max"),
        ((3, 0.0, 0.0, 0.08), "z_max"),
        ((3, 0.0, 0.0, float("inf")), "z_max"),
    ],
)
def test_curve_out_of_range_names_the_argument(args, name):
    with pytest.raises(ValueError) as e:
        Curve(*args)
    assert str(e.value).startswith(name + "=")


def test_curve_bounds_are_inclusive_and_roundtrip():
    for c in (Curve(0, -0.5, -0.5, 1e-4), Curve(20, 0.5, 0.5, 0.07), Curve(np.int64(4), np.float32(0.25), 0, 0.01)):
        assert Curve.from_list(c.to_list()) == c
        assert isinstance(c.link, int) and isinstance(c.dx, float)
    assert Curve.from_list([3.0, 0.1, 0.2, 0.03]).link == 3
    with pytest.raises(ValueError):
        Curve.from_list([1, 2, 3])
    assert Curve(3, 0.1, -0.2, 0.03).mirrored() == Curve(17, -0.1, 0.2, 0.03)
    rng = np.random.default_rng(0)
    cs = [rs.random_curve(rng) for _ in range(500)]
    assert {c.link for c in cs} == set(range(21))
    assert min(c.dx for c in cs) < -0.45 and max(c.dy for c in cs) > 0.45


# ---- snapshot / restore / determinism ----
def test_restore_equals_original(sim):
    rng = np.random.default_rng(1)
    sim.reset()
    sim.execute(rs.random_curve(rng))
    snap = sim.snapshot()
    pts = sim.points()
    q, v = sim.data.qpos.copy(), sim.data.qvel.copy()
    sim.execute(rs.random_curve(rng))
    assert not np.array_equal(sim.snapshot(), snap)
    sim.restore(snap)
    assert np.array_equal(sim.snapshot(), snap)
    assert np.array_equal(sim.data.qpos, q) and np.array_equal(sim.data.qvel, v)
    assert np.array_equal(sim.points(), pts)
    assert snap.dtype == np.float64 and snap.shape == (sim.nq + sim.nv,)
    with pytest.raises(ValueError):
        sim.restore(snap[:-1])


def test_same_snapshot_and_curve_give_bit_identical_points(sim):
    states = walk_states(sim, 4, seed=2)
    rng = np.random.default_rng(3)
    for snap in states:
        c = rs.random_curve(rng)
        a = run_curve(sim, snap, c)
        run_curve(sim, states[0], rs.random_curve(rng))  # something else in between
        b = run_curve(sim, snap, c)
        fresh = run_curve(RopeSim(), snap, c)
        for r in (b, fresh):
            assert np.array_equal(a.points, r.points)
            assert np.array_equal(a.snapshot, r.snapshot)
            assert a.steps == r.steps
        # the result's points are the points of its snapshot
        sim.restore(a.snapshot)
        assert np.array_equal(sim.points(), a.points)


def test_execute_from_current_state_equals_run_curve(sim):
    rng = np.random.default_rng(4)
    c1, c2 = rs.random_curve(rng), rs.random_curve(rng)
    sim.reset()
    seq = sim.run_sequence(sim.reset(), [c1, c2])
    r1 = run_curve(sim, sim.reset(), c1)
    r2 = run_curve(sim, r1.snapshot, c2)
    assert np.array_equal(seq[1].points, r2.points)
    assert np.array_equal(rs.run_sequence(sim, sim.reset(), [c1, c2])[1].snapshot, r2.snapshot)


def test_overlap_tracking_does_not_change_physics(sim):
    snap = walk_states(sim, 3, seed=5)[-1]
    c = Curve(7, 0.3, -0.1, 0.05)
    a = run_curve(sim, snap, c)
    b = run_curve(sim, snap, c, track_overlap=True)
    assert np.array_equal(a.points, b.points)
    assert a.max_overlap_mm is None and b.max_overlap_mm >= 0.0


# ---- the curve does what it says ----
def test_curve_moves_the_grasped_link_and_releases(sim):
    sim.reset()
    c0 = sim.data.site_xpos[sim._c_ids[20]].copy()
    res = sim.execute(Curve(20, -0.1, 0.15, 0.03))
    assert res.ok and not res.blocked
    c1 = sim.data.site_xpos[sim._c_ids[20]]
    assert np.linalg.norm(c1[:2] - (c0[:2] + [-0.1, 0.15])) < 0.01
    assert abs(c1[2] - sim.cfg.radius) < 0.002
    assert not sim.data.eq_active.any()
    far = res.points[:8]  # the far end hardly moves
    assert np.abs(far - RopeSim().points()[:8]).max() < 0.02
    assert res.phase_steps["move"] > 0 and res.phase_steps["settle"] > 0
    assert res.steps == sum(res.phase_steps.values())


def test_rest_rule_leaves_a_slow_rope(sim):
    snap = walk_states(sim, 3, seed=6)[-1]
    res = run_curve(sim, snap, Curve(5, 0.2, 0.2, 0.04))
    assert res.settled
    sim.restore(res.snapshot)
    p0 = sim.points()
    mujoco.mj_step(sim.model, sim.data, 4)
    mujoco.mj_kinematics(sim.model, sim.data)
    speed = np.linalg.norm(sim.points() - p0, axis=1).max() / (4 * sim.cfg.timestep)
    assert speed < 2 * sim.cfg.rest_speed
    # a tiny cap cannot settle, and says so
    capped = run_curve(RopeSim(rs.PhysicsConfig(settle_cap_steps=8)), snap, Curve(5, 0.2, 0.2, 0.04))
    assert capped.stable and not capped.settled and not capped.ok


# ---- stability ----
def _check_flagged(res):
    finite = np.isfinite(res.points).all() and np.isfinite(res.snapshot).all()
    if not finite:
        assert not res.stable
    if res.stable:
        assert finite
        assert res.points[:, 2].min() > 0.0 and res.points[:, 2].max() < 0.3


def _random_curves(sim, n, seed):
    rng = np.random.default_rng(seed)
    states = walk_states(sim, n, seed)
    return [run_curve(sim, s, rs.random_curve(rng)) for s in states]


def test_random_curves_no_nan_fast(sim):
    results = _random_curves(sim, 30, seed=7)
    for r in results:
        _check_flagged(r)
    assert sum(r.stable for r in results) == len(results)


@pytest.mark.slow
def test_200_random_curves_no_nan(sim):
    results = _random_curves(sim, 200, seed=8)
    for r in results:
        _check_flagged(r)
    assert sum(r.stable for r in results) == len(results)
    assert sum(r.settled for r in results) >= 0.95 * len(results)


@pytest.mark.parametrize("bad", ["nan", "huge"])
def test_unstable_sample_is_flagged_not_raised(sim, bad):
    snap = sim.reset().copy()
    if bad == "nan":
        snap[sim.nq + 3] = np.nan
    else:
        snap[sim.nq + 10 :] = 1e7  # absurd joint velocities
    res = run_curve(sim, snap, Curve(10, 0.1, 0.1, 0.02))
    assert not res.stable and not res.ok and res.reason
    # the simulator is still usable afterwards
    assert run_curve(sim, sim.reset(), Curve(10, 0.1, 0.1, 0.02)).ok


def test_blow_up_with_absurd_physics_is_flagged():
    cfg = rs.PhysicsConfig(timestep=0.05, contact_solref=(0.1, 1.0), weld_solref=(0.1, 1.0), joint_damping=50.0,
                           hand_speed=5.0, max_qacc=50.0)
    s = RopeSim(cfg)
    res = run_curve(s, s.reset(), Curve(20, -0.5, 0.5, 0.07))
    _check_flagged(res)
    assert not res.stable  # 50 m/s^2 is exceeded by this violent curve


def test_rope_does_not_pass_through_itself(sim):
    """Worst overlap of non-adjacent capsules over every step of 25 walk curves stays under 3 mm."""
    rng = np.random.default_rng(12)
    states = walk_states(sim, 25, seed=12)
    worst = max(run_curve(sim, s, rs.random_curve(rng), track_overlap=True).max_overlap_mm for s in states)
    assert worst <= 3.0


def test_overlap_measure_sees_an_overlap():
    """The overlap monitor itself can fail: without the skin and the pressing rule a push-through shows."""
    weak = rs.PhysicsConfig(skin=0.0, block_overlap=1.0, block_height=1.0, lower_speed=1.0, hand_speed=1.0,
                            contact_solimp=(0.9, 0.95, 0.001))
    worst = []
    for cfg in (weak, rs.PhysicsConfig()):
        s = RopeSim(cfg)
        s.reset()
        s.execute(Curve(20, -0.45, 0.15, 0.01))
        # lower the end straight down onto link 4 of the other arm
        c = s.data.site_xpos[s._c_ids[20]]
        target = s.data.site_xpos[s._c_ids[4]]
        res = s.execute(Curve(20, float(target[0] - c[0]), float(target[1] - c[1]), 0.07), track_overlap=True)
        worst.append(res.max_overlap_mm)
    assert worst[0] > 5.0  # pushed half-way through (measured 10.5 mm)
    assert worst[1] <= 3.0  # the default rules stop the lowering


# ---- crossings on purpose ----
def test_end_over_the_middle_makes_one_crossing_with_the_carried_end_on_top(sim):
    sim.reset()
    sim.execute(Curve(20, -0.45, 0.15, 0.01))  # drag the end back along the rope into a U
    res = sim.execute(Curve(20, -0.10, -0.30, 0.05))  # lift it and carry it across the other arm
    assert res.ok
    cr = _crossings(res.points)
    assert len(cr) == 1
    i, j, zi, zj = cr[0]
    assert j > 10 and i <= 10  # the carried (link-20) half crosses the other half
    assert zj > zi + 1.5 * sim.cfg.radius  # carried end on top, stacked
    # it persists after 3 more seconds of rest
    mujoco.mj_step(sim.model, sim.data, 600)
    mujoco.mj_kinematics(sim.model, sim.data)
    cr2 = _crossings(sim.points())
    assert len(cr2) == 1 and cr2[0][3] > cr2[0][2] + 1.5 * sim.cfg.radius
    assert abs(cr2[0][0] - i) <= 1 and abs(cr2[0][1] - j) <= 1  # it may creep by a segment, no more
    topology = pytest.importorskip("topology")
    p = topology.pdata_from_points(res.points)
    assert p.n == 1
    assert [o for o, _, _ in p.passages] == [False, True]  # the later passage (carried end) is over


# ---- pool ----
def test_pool_equals_serial(sim):
    rng = np.random.default_rng(9)
    states = walk_states(sim, 6, seed=9)
    jobs = [(s, rs.random_curve(rng)) for s in states]
    serial = [run_curve(sim, s, c) for s, c in jobs]
    with Pool(2) as pool:
        par = pool.run(jobs)
        again = pool.run(jobs[::-1])[::-1]
    with Pool(1) as p1:
        one = p1.run(jobs)
    for a, b, c, d in zip(serial, par, again, one):
        for r in (b, c, d):
            assert np.array_equal(a.snapshot, r.snapshot)
            assert np.array_equal(a.points, r.points)
            assert (a.steps, a.stable, a.settled) == (r.steps, r.stable, r.settled)


@pytest.mark.parametrize("noticed", [False, True], ids=["at-once", "after-the-pool-noticed"])
def test_pool_survives_a_dead_worker_and_terminates(noticed):
    """A killed worker, whether the next run's results or its submission finds it dead."""
    import os
    import signal
    import time

    snap = RopeSim().reset()
    jobs = [(snap, Curve(i, 0.05, 0.05, 0.01)) for i in (3, 17)]
    pool = Pool(2)
    try:
        first = pool.run(jobs)
        os.kill(next(iter(pool._pool._processes)), signal.SIGKILL)
        deadline = time.monotonic() + 30
        while noticed and not pool._pool._broken and time.monotonic() < deadline:
            time.sleep(0.05)
        with pytest.raises(RuntimeError, match="worker process died"):
            pool.run(jobs * 4)
        again = pool.run(jobs)  # restarted
        assert all(np.array_equal(a.snapshot, b.snapshot) for a, b in zip(first, again))
    finally:
        pool.terminate()
    with pytest.raises(RuntimeError):
        pool.run(jobs)


def test_pool_rejects_bad_input():
    with pytest.raises(ValueError):
        Pool(0)
    with Pool(1) as p:
        with pytest.raises(TypeError):
            p.run([(RopeSim().reset(), (1, 0.0, 0.0, 0.01))])


# ---- reversal symmetry ----
def test_reversal_of_a_single_curve_is_exact_enough(sim):
    """One mirrored pair, point by point: the twin's points are the original's, reversed and rotated."""
    c = Curve(16, -0.2, 0.25, 0.05)
    a = run_curve(sim, sim.reset(), c)
    b = run_curve(sim, sim.reset(), c.mirrored())
    rot = b.points[::-1] * np.array([-1, -1, 1])
    assert np.abs(rot - a.points).max() < 0.01


# ---- layering ----
def test_rope_sim_imports_nothing_of_ours():
    """rope_sim is the bottom layer: it imports only the standard library, numpy and mujoco."""
    root = Path(rs.__file__).resolve().parent
    ours = {p.stem for p in root.glob("*.py")} | {p.name for p in root.iterdir() if (p / "__init__.py").exists()}
    tree = ast.parse((root / "rope_sim.py").read_text())
    imported = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            imported |= {a.name.split(".")[0] for a in node.names}
        elif isinstance(node, ast.ImportFrom):
            assert node.level == 0, "no relative imports"
            imported.add(node.module.split(".")[0])
    assert "topology" in ours and "util" in ours  # the check can fail
    assert not imported & ours, imported & ours
    assert imported <= {"__future__", "math", "os", "time", "dataclasses", "multiprocessing", "concurrent",
                        "mujoco", "numpy"}, imported
