"""The MuJoCo rope: a 21-capsule chain on a table, the curve primitive, rest detection,
snapshot/restore, the 22 rope points and a process pool (DESIGN §3).

Model. The chain is rooted at the middle link (free joint on link 10, its frame at the link centre)
and every other link hangs outward from it by a z-then-y hinge pair at the joint point nearer the
root, so the model is its own mirror image under reversal (link i <-> 20 - i, rotated 180° about z).
Rope-rope contacts carry a 3 mm collision skin (forces start 3 mm before the capsules touch);
rope-table contacts have none. One model and MjData per `RopeSim`, built once.

Curve (link, dx, dy, z_max). A weld (`data.eq_active`) grasps the link's centre to a mocap hand.
The hand lifts it to height radius + z_max (never pushing it down), carries it by (dx, dy) (the
target clipped to the workspace square), lowers it to the table and holds until it has caught up,
then releases; each segment has a cosine ease-in/out at a bounded mean speed and the mocap leads
the desired path by `lead` x velocity to cancel the weld's lag. Lowering stops (release) when the
link is more than `block_height` above the path or presses into another link. After release the
rope is simulated, `rest_every` steps per call, until the fastest of the 22 points moves slower
than `rest_speed`, or up to `settle_cap_steps` (then `settled` is False).

Every curve starts from a freshly reset MjData holding only (qpos, qvel), so the result depends on
the snapshot and the curve alone: bit-identical across calls, processes and the pool.
Instability (MuJoCo's bad-qacc auto-reset, non-finite state, huge accelerations or point speeds,
a rope far off the table) is reported in `CurveResult.stable`, never raised.

Everything that is physics lives in `PhysicsConfig`.
"""
from __future__ import annotations

import math
import os
import time
from dataclasses import asdict, dataclass, field

import mujoco
import numpy as np

N_LINKS = 21
N_POINTS = N_LINKS + 1
MID = N_LINKS // 2  # the root link (10)

LINK_RANGE = (0, N_LINKS - 1)
D_RANGE = (-0.5, 0.5)
Z_RANGE = (1e-4, 0.07)


@dataclass(frozen=True)
class PhysicsConfig:
    """Every physics constant of the rope, the hand and the rest rule."""

    # geometry (as in the reference composite)
    radius: float = 0.01  # capsule radius, m
    half_length: float = 0.015  # capsule half-length (cylinder part), m
    spacing: float = 0.04  # distance between neighbouring link centres, m
    density: float = 1000.0  # kg/m^3 (13.6 g per link)
    # joints and contacts
    joint_damping: float = 0.005  # hinge damping, N m s/rad
    friction: tuple = (1.0, 0.005, 0.0001)  # sliding, torsional, rolling
    contact_solref: tuple = (0.01, 1.0)  # contact time constant <= weld's / 2 (no push-through)
    contact_solimp: tuple = (0.95, 0.99, 0.001)  # stiffer than MuJoCo's default (0.9, 0.95): less sinking in
    # rope-rope collision skin: the total margin of a rope-rope pair (m). Contact forces start at this
    # distance, so fast or tense strands do not sink into each other (worst geometric overlap of
    # non-adjacent capsules over 200 walk curves: 4.5 mm without, 2.9 mm at 2 mm, 1.4 mm at 3 mm).
    # Table contacts have no skin.
    skin: float = 0.003
    # grasp weld
    weld_solref: tuple = (0.02, 1.0)
    weld_solimp: tuple = (0.9, 0.95, 0.001)
    # integration (measured: reference/mujoco_rope_speed.md). With these settings the P-data after a
    # walk curve equals a dt = 1 ms, 100-iteration run in 78/80 curves (the prototype's: 76/80).
    timestep: float = 0.005
    integrator: str = "Euler"  # equals implicitfast here; only joint damping is velocity-dependent
    solver: str = "Newton"
    iterations: int = 30
    tolerance: float = 1e-10
    ls_iterations: int = 50
    jacobian: str = "sparse"  # measured 10 % cheaper per step than dense for this tree, same results
    island: bool = False  # constraint islands off: one island anyway once the rope touches itself; 5 % cheaper
    # the hand
    hand_speed: float = 0.5  # mean speed of the lift and the carry, m/s (peak pi/2 x this)
    # mean speed of the lowering segment, m/s: half the carry speed, so a link lowered onto rope does
    # not hit it fast (worst overlap over 300 walk curves 4.1 mm -> 1.9 mm, with the skin and solimp)
    lower_speed: float = 0.25
    lead: float = 0.04  # feed-forward lead of the mocap, s (= 2 x weld time constant)
    workspace: float = 0.5  # the carried link's target is clipped to [-w, w]^2, m
    block_height: float = 0.008  # lowering stops (release) when the link is this far above the hand path, m
    block_overlap: float = 0.0  # ... or when the grasped capsule overlaps another link by more than this, m
    hold_tol: float = 0.002  # after lowering, hold until the link is this close to the hand, m
    hold_cap_steps: int = 60  # ... or at most this many steps
    # rest rule: the fastest of the 22 points, by finite difference over rest_every steps
    # 10 mm/s: against 5 mm/s on 150 walk curves the P-data after the curve was the same in 148/150
    # (the 1e-6 chaos floor is 0.98) and the curve 26 % shorter (mean 335 -> 247 steps); the reference
    # note found the same agreement with a 1 ms reference (0.92) at 2, 5 and 10 mm/s. The rope may
    # creep on slowly afterwards (it does at 5 mm/s too).
    rest_speed: float = 0.01  # m/s
    rest_every: int = 4  # steps per rest check (window 20 ms at dt 5 ms)
    settle_cap_steps: int = 1000  # 5 s at dt 5 ms; hitting it gives settled=False
    # instability
    # |qacc| above this (m/s^2 or rad/s^2) counts as a blow-up; normal curves reach 4e4 (rad/s^2 of a
    # light link at an impact), MuJoCo's own reset threshold is 1e10
    max_qacc: float = 1e6
    max_point_speed: float = 20.0  # m/s; faster is a blow-up
    max_height: float = 0.5  # a point above this (m) is a blow-up
    check_every: int = 8  # steps between instability checks while the hand moves

    def to_dict(self) -> dict:
        return asdict(self)


def _check_range(name: str, value, lo, hi):
    if not (lo <= value <= hi):  # also rejects NaN
        raise ValueError(f"{name}={value!r} is out of range [{lo}, {hi}]")


@dataclass(frozen=True)
class Curve:
    """One manipulation: grasp `link`, lift to radius + z_max, move its centre by (dx, dy), lower, release."""

    link: int
    dx: float
    dy: float
    z_max: float

    def __post_init__(self):
        if isinstance(self.link, (bool, np.bool_)) or not isinstance(self.link, (int, np.integer)):
            raise ValueError(f"link={self.link!r} must be an integer in [0, {N_LINKS - 1}]")
        _check_range("link", int(self.link), *LINK_RANGE)
        for name in ("dx", "dy", "z_max"):
            v = getattr(self, name)
            if isinstance(v, (bool, np.bool_)) or not isinstance(v, (int, float, np.integer, np.floating)):
                raise ValueError(f"{name}={v!r} must be a number")
        _check_range("dx", float(self.dx), *D_RANGE)
        _check_range("dy", float(self.dy), *D_RANGE)
        _check_range("z_max", float(self.z_max), *Z_RANGE)
        object.__setattr__(self, "link", int(self.link))
        for name in ("dx", "dy", "z_max"):
            object.__setattr__(self, name, float(getattr(self, name)))

    def to_list(self) -> list:
        return [self.link, self.dx, self.dy, self.z_max]

    @classmethod
    def from_list(cls, values) -> "Curve":
        if len(values) != 4:
            raise ValueError(f"a curve has 4 values (link, dx, dy, z_max), got {len(values)}")
        link = values[0]
        if isinstance(link, float) and link.is_integer():
            link = int(link)
        return cls(link, values[1], values[2], values[3])

    def mirrored(self) -> "Curve":
        """The same curve applied to the reversed rope: (20 - link, -dx, -dy, z_max)."""
        return Curve(N_LINKS - 1 - self.link, -self.dx, -self.dy, self.z_max)


def random_curve(rng: np.random.Generator) -> Curve:
    """A curve drawn uniformly over the ranges."""
    return Curve(
        int(rng.integers(0, N_LINKS)),
        float(rng.uniform(*D_RANGE)),
        float(rng.uniform(*D_RANGE)),
        float(rng.uniform(*Z_RANGE)),
    )


@dataclass
class CurveResult:
    snapshot: np.ndarray  # concat(qpos, qvel) at rest
    points: np.ndarray  # (22, 3)
    steps: int  # simulation steps of the whole curve
    stable: bool  # False: NaN, huge acceleration or MuJoCo auto-reset; discard the sample
    settled: bool  # False: the settle cap was hit (still moving a little)
    phase_steps: dict = field(default_factory=dict)  # steps per phase: move, lower, hold, settle
    blocked: bool = False  # lowering stopped early because the rope below blocked the link
    max_overlap_mm: float | None = None  # worst non-adjacent capsule overlap (only with track_overlap)
    reason: str = ""  # why unstable
    cpu_s: float = 0.0  # CPU time of execute() in its thread (for benchmarks)

    @property
    def ok(self) -> bool:
        return self.stable and self.settled


def _fmt(v) -> str:
    return " ".join(repr(float(x)) for x in v)


def build_xml(cfg: PhysicsConfig) -> str:
    """The rope model as MJCF: link 10 free at the origin, links 11..20 on +x, 9..0 on -x."""
    r, h, s = cfg.radius, cfg.half_length, cfg.spacing
    half = s / 2.0

    def link_xml(i: int, side: int, depth: str) -> str:
        # body origin = joint point nearer the root; the link extends along side*x.
        nxt = i + side
        inner = ""
        if 0 <= nxt < N_LINKS:
            inner = link_xml(nxt, side, depth + "  ")
        tip = ""
        if nxt < 0 or nxt >= N_LINKS:  # the rope's end point
            tip_id = 0 if side < 0 else N_POINTS - 1
            tip = f'{depth}  <site name="p{tip_id}" pos="{side * s} 0 0"/>\n'
        # point site at the body origin: p_{i+1} on the -x side, p_i on the +x side
        pid = i + 1 if side < 0 else i
        body_pos = f"{side * (half if abs(i - MID) == 1 else s)} 0 0"
        return (
            f'{depth}<body name="link{i}" pos="{body_pos}">\n'
            f'{depth}  <joint name="hz{i}" type="hinge" axis="0 0 1"/>\n'
            f'{depth}  <joint name="hy{i}" type="hinge" axis="0 1 0"/>\n'
            f'{depth}  <geom name="g{i}" type="capsule" size="{r} {h}" pos="{side * half} 0 0" zaxis="1 0 0"/>\n'
            f'{depth}  <site name="p{pid}"/>\n'
            f'{depth}  <site name="c{i}" pos="{side * half} 0 0"/>\n'
            f"{tip}{inner}{depth}</body>\n"
        )

    welds = "\n".join(
        f'    <weld name="grab{i}" site1="hand" site2="c{i}" active="false" '
        f'solref="{_fmt(cfg.weld_solref)}" solimp="{_fmt(cfg.weld_solimp)}"/>'
        for i in range(N_LINKS)
    )
    fr = cfg.friction
    pairs = "\n".join(
        f'    <pair geom1="table" geom2="g{i}" condim="3" margin="0" friction="{_fmt((fr[0], fr[0], fr[1], fr[2], fr[2]))}" '
        f'solref="{_fmt(cfg.contact_solref)}" solimp="{_fmt(cfg.contact_solimp)}"/>'
        for i in range(N_LINKS)
    )
    return f"""<mujoco model="rope">
  <compiler angle="radian"/>
  <option timestep="{cfg.timestep}" integrator="{cfg.integrator}" solver="{cfg.solver}"
          iterations="{cfg.iterations}" tolerance="{cfg.tolerance}" ls_iterations="{cfg.ls_iterations}"
          cone="pyramidal" jacobian="{cfg.jacobian}">
    <flag island="{'enable' if cfg.island else 'disable'}"/>
  </option>
  <default>
    <joint damping="{cfg.joint_damping}"/>
    <geom condim="3" friction="{_fmt(cfg.friction)}" solref="{_fmt(cfg.contact_solref)}" solimp="{_fmt(cfg.contact_solimp)}"
          density="{cfg.density}" margin="{cfg.skin / 2}"/>
  </default>
  <worldbody>
    <geom name="table" type="plane" size="0 0 1" contype="2" conaffinity="2"/>
    <body name="link{MID}" pos="0 0 {r}">
      <freejoint name="root"/>
      <geom name="g{MID}" type="capsule" size="{r} {h}" zaxis="1 0 0"/>
      <site name="c{MID}"/>
{link_xml(MID + 1, +1, "      ")}{link_xml(MID - 1, -1, "      ")}    </body>
    <body name="hand" mocap="true" pos="0 0 0.3"><site name="hand"/></body>
  </worldbody>
  <contact>
{pairs}
  </contact>
  <equality>
{welds}
  </equality>
</mujoco>
"""


def _bad_warnings(d) -> int:
    return int(d.warning[mujoco.mjtWarning.mjWARN_BADQACC].number) + int(
        d.warning[mujoco.mjtWarning.mjWARN_BADQPOS].number
    ) + int(d.warning[mujoco.mjtWarning.mjWARN_BADQVEL].number)


class RopeSim:
    """One rope model and its data. Build once, then restore/execute as often as needed."""

    def __init__(self, cfg: PhysicsConfig | None = None):
        self.cfg = cfg or PhysicsConfig()
        self.model = mujoco.MjModel.from_xml_string(build_xml(self.cfg))
        self.data = mujoco.MjData(self.model)
        m, d = self.model, self.data
        sid = lambda n: mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, n)
        self._p_ids = np.array([sid(f"p{i}") for i in range(N_POINTS)])
        self._c_ids = np.array([sid(f"c{i}") for i in range(N_LINKS)])
        self._link_of_geom = np.full(m.ngeom, -1)
        for i in range(N_LINKS):
            g = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, f"g{i}")
            self._link_of_geom[g] = i
        self.nq, self.nv = m.nq, m.nv
        # cached views into MjData (valid for the lifetime of self.data)
        self._qpos, self._qvel, self._qacc = d.qpos, d.qvel, d.qacc
        self._site_xpos = d.site_xpos
        self._mocap_pos, self._mocap_quat = d.mocap_pos, d.mocap_quat
        self._eq = d.eq_active
        self.phase = "idle"  # the phase of the running curve (read by monitors)
        mujoco.mj_resetData(m, d)
        mujoco.mj_forward(m, d)
        self._straight = self.snapshot()

    # ---- state ----
    def reset(self) -> np.ndarray:
        """The straight rope along x, centred at the origin, at rest. Returns its snapshot."""
        self.restore(self._straight)
        return self.snapshot()

    def snapshot(self) -> np.ndarray:
        return np.concatenate([self._qpos, self._qvel])

    def restore(self, snap: np.ndarray) -> None:
        snap = np.asarray(snap, dtype=np.float64)
        if snap.shape != (self.nq + self.nv,):
            raise ValueError(f"snapshot must have shape ({self.nq + self.nv},), got {snap.shape}")
        m, d = self.model, self.data
        # reset everything else (time, warm start, mocap, welds) so the result depends only on the snapshot
        mujoco.mj_resetData(m, d)
        d.qpos[:] = snap[: self.nq]
        d.qvel[:] = snap[self.nq :]
        mujoco.mj_forward(m, d)

    def points(self) -> np.ndarray:
        """The 22 rope points (20 joints + 2 tips), from link 0's tip to link 20's tip."""
        return self._site_xpos[self._p_ids].copy()

    # ---- the curve ----
    def _unstable(self) -> str:
        d = self.data
        if _bad_warnings(d):
            return "mujoco warning (bad qacc/qpos/qvel; state was auto-reset)"
        if not (np.isfinite(self._qpos).all() and np.isfinite(self._qvel).all()):
            return "non-finite state"
        if np.abs(self._qacc).max() > self.cfg.max_qacc:
            return "huge acceleration"
        return ""

    def execute(self, curve: Curve, track_overlap: bool = False, monitor=None) -> CurveResult:
        """Execute `curve` from the current state (canonicalised to its snapshot first).

        track_overlap: step one at a time and record the worst capsule overlap (same physics).
        monitor: optional callable(sim) run after every single step (for benchmarks and tests).
        """
        if not isinstance(curve, Curve):
            raise TypeError("execute() needs a Curve")
        cpu0 = time.thread_time()
        cfg, m, d = self.cfg, self.model, self.data
        self.restore(self.snapshot())  # results depend on (qpos, qvel, curve) only
        dt = cfg.timestep
        link = curve.link
        cid = self._c_ids[link]
        sx = self._site_xpos
        mpos = self._mocap_pos
        phase = {"move": 0, "lower": 0, "hold": 0, "settle": 0}
        worst = [0.0]
        reason = ""
        steps = 0

        if track_overlap or monitor is not None:
            def step(n=1):
                for _ in range(n):
                    mujoco.mj_step(m, d)
                    if track_overlap:
                        worst[0] = max(worst[0], self._overlap())
                    if monitor is not None:
                        monitor(self)
        else:
            def step(n=1):
                mujoco.mj_step(m, d, n)

        # grasp
        start = sx[cid].copy()
        quat = np.empty(4)
        mujoco.mju_mat2Quat(quat, d.site_xmat[cid])
        mpos[0] = start
        self._mocap_quat[0] = quat
        self._eq[:] = 0
        self._eq[link] = 1
        r = cfg.radius
        w = cfg.workspace
        tx = min(max(start[0] + curve.dx, -w), w)
        ty = min(max(start[1] + curve.dy, -w), w)
        ztop = max(start[2], r + curve.z_max)
        top1 = np.array([start[0], start[1], ztop])
        top2 = np.array([tx, ty, ztop])
        bottom = np.array([tx, ty, r])
        move = np.concatenate([self._segment(start, top1), self._segment(top1, top2)])
        lower_des, lower_cmd = self._segment(top2, bottom, with_desired=True, speed=cfg.lower_speed)

        blocked = False
        # lift and carry
        self.phase = "move"
        for k in range(len(move)):
            mpos[0] = move[k]
            step()
            if k % cfg.check_every == 0:
                reason = self._unstable()
                if reason:
                    break
        steps += len(move) if not reason else k + 1
        phase["move"] = steps
        # lower, stopping when blocked
        self.phase = "lower"
        if not reason:
            n = 0
            # after mj_step, site_xpos holds the positions at the start of that step, where the
            # desired height was the previous one's
            prev_z = top2[2]
            for k in range(len(lower_cmd)):
                mpos[0] = lower_cmd[k]
                step()
                n += 1
                if sx[cid, 2] - prev_z > cfg.block_height or self._pressing(link):
                    blocked = True
                    break
                prev_z = lower_des[k, 2]
            steps += n
            phase["lower"] = n
            reason = self._unstable()
        # hold until the link has caught up with the hand
        self.phase = "hold"
        if not reason and not blocked:
            n = 0
            mpos[0] = bottom
            tol2 = cfg.hold_tol ** 2
            while n < cfg.hold_cap_steps:
                diff = sx[cid] - bottom
                if diff @ diff < tol2:
                    break
                step()
                n += 1
            steps += n
            phase["hold"] = n
        # release and settle
        self._eq[:] = 0
        self.phase = "settle"
        settled = False
        if not reason:
            ids = self._p_ids
            every = cfg.rest_every
            thr = cfg.rest_speed * every * dt
            thr2 = thr * thr
            vmax2 = (cfg.max_point_speed * every * dt) ** 2
            mujoco.mj_kinematics(m, d)
            prev = sx[ids]
            n = 0
            while n < cfg.settle_cap_steps:
                step(every)
                n += every
                cur = sx[ids]
                dd = cur - prev
                sp2 = np.einsum("ij,ij->i", dd, dd).max()
                prev = cur
                if not sp2 <= vmax2:  # NaN lands here too
                    reason = "point speed" if np.isfinite(sp2) else "non-finite state"
                    break
                reason = self._unstable()
                if reason:
                    break
                if sp2 < thr2:
                    settled = True
                    break
            steps += n
            phase["settle"] = n
        if not reason:
            reason = self._unstable()
        mujoco.mj_kinematics(m, d)
        pts = self.points()
        if not reason and (pts[:, 2].max() > cfg.max_height or pts[:, 2].min() < -cfg.radius):
            reason = "rope left the table region"
        stable = not reason
        return CurveResult(
            snapshot=self.snapshot(),
            points=pts,
            steps=steps,
            stable=stable,
            settled=settled and stable,
            phase_steps=phase,
            blocked=blocked,
            max_overlap_mm=worst[0] * 1000.0 if track_overlap else None,
            reason=reason,
            cpu_s=time.thread_time() - cpu0,
        )

    def _segment(self, a: np.ndarray, b: np.ndarray, with_desired: bool = False, speed: float | None = None):
        """Cosine ease-in/out from a to b at mean speed hand_speed; mocap commands with the lead."""
        cfg = self.cfg
        dt = cfg.timestep
        length = float(np.linalg.norm(b - a))
        n = max(1, math.ceil(length / ((speed or cfg.hand_speed) * dt)))
        k = np.arange(1, n + 1)
        phi = np.pi * k / n
        s = (1.0 - np.cos(phi)) / 2.0
        sdot = np.pi / (2.0 * n * dt) * np.sin(phi)
        des = a + np.outer(s, b - a)
        cmd = des + cfg.lead * np.outer(sdot, b - a)
        if with_desired:
            return des, cmd
        return cmd

    def _pressing(self, link: int) -> bool:
        """Is the grasped link pushed into another rope link (geometric overlap > block_overlap)?"""
        d = self.data
        nc = d.ncon
        if nc == 0:
            return False
        con = d.contact
        dist = con.dist[:nc]
        if dist.min() >= -self.cfg.block_overlap:
            return False
        l1, l2 = self._link_of_geom[con.geom1[:nc]], self._link_of_geom[con.geom2[:nc]]
        hit = ((l1 == link) & (l2 >= 0)) | ((l2 == link) & (l1 >= 0))
        return bool((hit & (dist < -self.cfg.block_overlap)).any())

    def _overlap(self) -> float:
        """Worst penetration (m, >= 0) between non-adjacent rope capsules in the current contacts."""
        d = self.data
        nc = d.ncon
        if nc == 0:
            return 0.0
        con = d.contact
        g1, g2, dist = con.geom1[:nc], con.geom2[:nc], con.dist[:nc]
        l1, l2 = self._link_of_geom[g1], self._link_of_geom[g2]
        mask = (l1 >= 0) & (l2 >= 0) & (np.abs(l1 - l2) >= 2)
        if not mask.any():
            return 0.0
        return max(0.0, -float(dist[mask].min()))

    def run_sequence(self, snap: np.ndarray, curves) -> list[CurveResult]:
        self.restore(snap)
        out = []
        for c in curves:
            res = self.execute(c)
            out.append(res)
            if not res.stable:
                break
        return out


def run_curve(sim: RopeSim, snap: np.ndarray, curve: Curve, track_overlap: bool = False, monitor=None) -> CurveResult:
    """restore + execute."""
    sim.restore(snap)
    return sim.execute(curve, track_overlap=track_overlap, monitor=monitor)


def run_sequence(sim: RopeSim, snap: np.ndarray, curves) -> list[CurveResult]:
    """restore, then execute the curves one after another (stops after an unstable one)."""
    return sim.run_sequence(snap, curves)


# ---- the worker pool ----
_WORKER_SIM: RopeSim | None = None


_THREAD_VARS = ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MUJOCO_NUM_THREADS")


def _worker_init(cfg: PhysicsConfig) -> None:
    global _WORKER_SIM
    for var in _THREAD_VARS:
        os.environ[var] = "1"
    _WORKER_SIM = RopeSim(cfg)


def _worker_ping(i):
    return i


def _worker_run(job):
    snap, curve = job
    return run_curve(_WORKER_SIM, snap, curve)


_WORKER_PREFIX = "RopeSim"


class _SpawnContext:
    """The spawn context, with our worker processes named RopeSim...: they need only this module,
    so they start without re-importing the parent's __main__ (which may be stdin, a notebook or an
    unguarded script, and would otherwise be re-run in every worker, also when one is replaced)."""

    def __init__(self):
        import multiprocessing
        import multiprocessing.spawn as mp_spawn

        self._ctx = multiprocessing.get_context("spawn")
        if not getattr(mp_spawn.get_preparation_data, "_rope_sim", False):
            orig = mp_spawn.get_preparation_data

            def prep(name):
                data = orig(name)
                if str(name).startswith(_WORKER_PREFIX):
                    data.pop("init_main_from_path", None)
                    data.pop("init_main_from_name", None)
                return data

            prep._rope_sim = True
            mp_spawn.get_preparation_data = prep

    def Process(self, *args, **kwargs):
        p = self._ctx.Process(*args, **kwargs)
        p.name = _WORKER_PREFIX + p.name
        return p

    def __getattr__(self, name):
        return getattr(self._ctx, name)


class Pool:
    """Executes batches of (snapshot, curve) in worker processes, one model each; results in order.

    workers=1 runs serially in this process. Results equal serial execution bit for bit, because
    every curve starts from a freshly reset MjData holding only the snapshot.
    """

    def __init__(self, workers: int | None = None, cfg: PhysicsConfig | None = None):
        workers = (os.cpu_count() or 1) if workers is None else int(workers)
        if workers < 1:
            raise ValueError(f"workers={workers} must be >= 1")
        self.workers = workers
        self.cfg = cfg or PhysicsConfig()
        self._pool = None
        self._sim = None
        if workers == 1:
            self._sim = RopeSim(self.cfg)
        else:
            self._start()

    def _start(self) -> None:
        from concurrent.futures import ProcessPoolExecutor

        # spawn: no inherited threads (torch/OpenMP, Ray's gRPC) or locks from the parent.
        # Single-threaded BLAS/OpenMP in the workers: the variables must be in the environment the
        # children start with (before they import numpy), so set them while the workers start.
        saved = {v: os.environ.get(v) for v in _THREAD_VARS}
        os.environ.update({v: "1" for v in _THREAD_VARS})
        try:
            self._pool = ProcessPoolExecutor(
                self.workers, mp_context=_SpawnContext(), initializer=_worker_init, initargs=(self.cfg,)
            )
            list(self._pool.map(_worker_ping, range(self.workers)))  # start them all now
        finally:
            for v, old in saved.items():
                if old is None:
                    os.environ.pop(v, None)
                else:
                    os.environ[v] = old

    def run(self, jobs) -> list[CurveResult]:
        jobs = [(np.asarray(s, dtype=np.float64), c) for s, c in jobs]
        for _, c in jobs:
            if not isinstance(c, Curve):
                raise TypeError("jobs must be (snapshot, Curve) pairs")
        if self._sim is not None:
            return [run_curve(self._sim, s, c) for s, c in jobs]
        if self._pool is None:
            raise RuntimeError("Pool is closed")
        from concurrent.futures.process import BrokenProcessPool

        chunk = max(1, len(jobs) // (self.workers * 8))
        try:
            return list(self._pool.map(_worker_run, jobs, chunksize=chunk))
        except BrokenProcessPool as e:
            # a worker died (killed, out of memory, crashed): start fresh workers and tell the caller
            self._pool.shutdown(wait=False, cancel_futures=True)
            self._start()
            raise RuntimeError("a rope worker process died during Pool.run; the pool was restarted") from e

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)
            self._pool = None
        self._sim = None

    def terminate(self) -> None:
        """Stop the workers now (e.g. on Ctrl-C), without waiting for running curves."""
        if self._pool is not None:
            for proc in list(getattr(self._pool, "_processes", {}).values()):
                proc.terminate()
            self._pool.shutdown(wait=False, cancel_futures=True)
            self._pool = None
        self._sim = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
        return False


# ---- benchmark (DESIGN §10), used by `knot bench sim` ----
def _walk_jobs(sim: RopeSim, n: int, rng: np.random.Generator, walk_len: int):
    """Random curves from random reachable states: random walks of walk_len curves from the straight
    rope (a walk also restarts after an unusable result). Times each curve as it runs."""

    straight = sim.reset()
    state, depth = straight, 0
    out = []
    for _ in range(n):
        c = random_curve(rng)
        t0, c0 = time.perf_counter(), time.thread_time()
        res = run_curve(sim, state, c)
        cpu = time.thread_time() - c0
        wall = time.perf_counter() - t0
        out.append((state, c, (wall, cpu), res))
        depth += 1
        if not res.ok or depth >= walk_len:
            state, depth = straight, 0
        else:
            state = res.snapshot
    return out


def bench_sim(curves: int = 200, seed: int = 0, workers: int = 2, pairs: int | None = None,
              walk_len: int = 10, cfg: PhysicsConfig | None = None, log=None) -> dict:
    """Measure the DESIGN §10 rope figures in one run. Returns a dict of figures (plus details)."""
    import copy

    say = log or (lambda *_: None)
    cfg = cfg or PhysicsConfig()
    rng = np.random.default_rng(seed)
    sim = RopeSim(cfg)
    m = sim.model
    # warm-up
    _walk_jobs(sim, 5, np.random.default_rng(seed + 1000), walk_len)

    # 1. timed curves, one process
    say(f"timing {curves} curves from random-walk states (one process)")
    runs = _walk_jobs(sim, curves, rng, walk_len)
    walls = np.array([w for _, _, (w, _), _ in runs])
    cpus = np.array([c for _, _, (_, c), _ in runs])
    steps = np.array([r.steps for *_, r in runs])
    jobs = [(s, c) for s, c, _, _ in runs]

    # 2. the same curves monitored: overlap at every step, and MjData probes for the bare step time
    say("overlap and bare mj_step time on the same curves")
    probes = []
    counter = [0]

    def probe(s):
        counter[0] += 1
        if counter[0] % 7 == 0:
            probes.append(copy.copy(s.data))

    mon = [run_curve(sim, s, c, track_overlap=True, monitor=probe) for s, c in jobs]
    same_physics = all(np.array_equal(a.points, r.points) for a, (*_, r) in zip(mon, runs))
    # bare stepping from the probed states (CPU time of this thread, so that other processes on a
    # busy machine do not distort the ratio; the curves are timed the same way)
    work = mujoco.MjData(m)
    k = 4
    t_bare = 0.0
    for p in probes:
        mujoco.mj_copyData(work, m, p)
        c0 = time.thread_time()
        mujoco.mj_step(m, work, k)
        t_bare += time.thread_time() - c0
    bare_step = t_bare / (k * max(1, len(probes)))
    overlaps = np.array([r.max_overlap_mm for r in mon])

    # 3. scaling with workers
    say(f"throughput with 1 and {workers} workers")
    with Pool(1, cfg) as p1:
        t0 = time.perf_counter()
        serial = p1.run(jobs)
        t1 = time.perf_counter() - t0
    with Pool(workers, cfg) as pw:
        pw.run(jobs[: 2 * workers])  # start-up and warm-up, not timed
        t0 = time.perf_counter()
        par = pw.run(jobs)
        tw = time.perf_counter() - t0
        pool_equal = all(np.array_equal(a.snapshot, b.snapshot) for a, b in zip(serial, par))
        # CPU per curve inside the workers vs in-process: 1.0 means the pool itself costs nothing and
        # the wall-clock scaling is limited only by free cores
        worker_cpu_ratio = sum(r.cpu_s for r in par) / max(1e-12, sum(r.cpu_s for r in serial))

        # 4. reversal symmetry from the straight rope
        npairs = curves if pairs is None else pairs
        say(f"reversal pairs: {npairs}")
        rev = reversal_pairs(npairs, seed + 1, pool=pw, cfg=cfg)

    fig = {
        "ms_per_curve": float(np.median(walls) * 1e3),
        "steps_per_curve": float(np.median(steps)),
        "overhead_ratio": float(cpus.sum() / (steps.sum() * bare_step)),
        "scaling_2_workers": float(t1 / tw),
        "max_overlap_mm": float(overlaps.max()),
        "reversal_agreement": rev["reversal_agreement"],
    }
    phases = {k2: float(np.median([r.phase_steps.get(k2, 0) for *_, r in runs])) for k2 in ("move", "lower", "hold", "settle")}
    fig.update({
        "curves": curves,
        "workers": workers,
        "ms_per_curve_cpu": float(np.median(cpus) * 1e3),
        "ms_per_curve_mean": float(walls.mean() * 1e3),
        "ms_per_curve_p90": float(np.percentile(walls, 90) * 1e3),
        "steps_per_curve_mean": float(steps.mean()),
        "phase_steps_median": phases,
        "bare_step_us": bare_step * 1e6,
        "curve_step_us": float(cpus.sum() / steps.sum() * 1e6),
        "curve_step_wall_us": float(walls.sum() / steps.sum() * 1e6),
        "settle_cap_hits": int(sum(not r.settled for *_, r in runs)),
        "unstable": int(sum(not r.stable for *_, r in runs)),
        "overlap_p90_mm": float(np.percentile(overlaps, 90)),
        "overlap_curves_over_3mm": int((overlaps > 3.0).sum()),
        "curves_per_s_1_worker": curves / t1,
        f"curves_per_s_{workers}_workers": curves / tw,
        "pool_equals_serial": bool(pool_equal),
        "pool_worker_cpu_ratio": float(worker_cpu_ratio),
        "monitor_same_physics": bool(same_physics),
        "reversal": rev,
        "loadavg": _loadavg(),
    })
    # the same figure restricted to start states with crossings, where topology is available
    try:
        import topology

        ncross = np.array([topology.pdata_from_points(_points_of(sim, s)).n for s, *_ in runs])
        tangled = ncross > 0
        fig["start_state_crossings"] = {int(k2): int((ncross == k2).sum()) for k2 in np.unique(ncross)}
        if tangled.any():
            fig["ms_per_curve_tangled"] = float(np.median(walls[tangled]) * 1e3)
            fig["steps_per_curve_tangled"] = float(np.median(steps[tangled]))
    except ImportError:
        pass
    return fig


def _points_of(sim: RopeSim, snap: np.ndarray) -> np.ndarray:
    sim.restore(snap)
    return sim.points()


def _loadavg():
    try:
        return [float(x) for x in open("/proc/loadavg").read().split()[:3]]
    except OSError:
        return None


def reversal_pairs(n: int, seed: int, pool: "Pool | None" = None, cfg: PhysicsConfig | None = None) -> dict:
    """The pair test: curve c and its mirror (20-l, -dx, -dy, z) from the straight rope should give
    reversed diagrams. Needs topology.py (imported here only)."""
    import topology

    rng = np.random.default_rng(seed)
    sim = RopeSim(cfg)
    straight = sim.reset()
    curves = [random_curve(rng) for _ in range(n)]
    jobs = [(straight, c) for c in curves] + [(straight, c.mirrored()) for c in curves]
    res = pool.run(jobs) if pool is not None else [run_curve(sim, s, c) for s, c in jobs]
    a, b = res[:n], res[n:]
    agree = 0
    valid = 0
    crossed_low = crossed_high = low = high = 0
    disagreements = []
    for c, ra, rb in zip(curves, a, b):
        if not (ra.stable and rb.stable):
            continue
        valid += 1
        pa, pb = topology.pdata_from_points(ra.points), topology.pdata_from_points(rb.points)
        if topology.reverse(pa) == pb:
            agree += 1
        elif len(disagreements) < 5:
            disagreements.append({"curve": c.to_list(), "pdata": pa.compact(), "mirror_pdata": pb.compact()})
        # crossing rates of the two halves: each curve counts for the half its link is in
        for cur, p in ((c, pa), (c.mirrored(), pb)):
            if cur.link < MID:
                low += 1
                crossed_low += p.n > 0
            elif cur.link > MID:
                high += 1
                crossed_high += p.n > 0
    return {
        "reversal_agreement": agree / valid if valid else float("nan"),
        "pairs": n,
        "valid_pairs": valid,
        "crossing_rate_low_half": crossed_low / low if low else 0.0,
        "crossing_rate_high_half": crossed_high / high if high else 0.0,
        "crossings_low_half": crossed_low,
        "crossings_high_half": crossed_high,
        "curves_low_half": low,
        "curves_high_half": high,
        "disagreements": disagreements,
    }
