"""The MuJoCo rope: a 21-capsule chain on a table, the curve primitive, rest detection,
snapshot/restore, the 22 rope points and a process pool.

Model. The chain is rooted at the middle link (free joint on link 10, its frame at the link centre)
and every other link hangs outward from it by a z-then-y hinge pair at the joint point nearer the
root, so the model is its own mirror image under reversal (link i <-> 20 - i, rotated 180° about z).
Rope-rope contacts carry a 3 mm collision skin (forces start 3 mm before the capsules touch);
rope-table contacts have none. One model and MjData per `RopeSim`, built once.

Curve (link, dx, dy, z_max[, held]). A weld (`data.eq_active`) grasps the link's centre to a mocap hand.
The hand lifts it to height radius + z_max (never pushing it down), carries it by (dx, dy) (the
target clipped to the workspace square), lowers it to the table and holds until it has caught up,
then releases; each segment has a cosine ease-in/out at a bounded mean speed and the mocap leads
the desired path by `lead` x velocity to cancel the weld's lag. Lowering stops (release) when the
link is more than `block_height` above the path or presses into another link. After release the
rope is simulated, `rest_every` steps per call, until the fastest of the 22 points moves slower
than `rest_speed`, or up to `settle_cap_steps` (then `settled` is False).

A second hand (opt-in: `held` names a link, None is the one-hand curve). A second mocap, the
holder, pins the held link's centre at its current place (a `connect` equality, stiffer than the
grasp weld; the link may turn about it) from the grasp until the release, so through the lift, the
carry and the lowering, and lets go with the grasping hand, before the rope settles. The hand path
is kept within reach of the pinned link: every corner lies within `hold_reach` x the rope length
between the two links' centres of the pinned place (or, if the grasped link starts farther out,
its start distance), so the two hands never stretch the chain between them. With held=None the
holder stays inactive and the curve is the one-hand curve, bit for bit.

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

# MuJoCo's own warnings (e.g. "Nan, Inf or huge value in QACC") would be printed on stdout and
# appended to MUJOCO_LOG.TXT in the working folder; this module detects instability itself (a
# blow-up ends the curve as unstable), so the last warning is only kept here, for a debugger.
MUJOCO_WARNINGS: list = []


def _keep_warning(msg: str) -> None:
    MUJOCO_WARNINGS[:] = [msg]


mujoco.set_mju_user_warning(_keep_warning)

N_LINKS = 21
N_POINTS = N_LINKS + 1
MID = N_LINKS // 2  # the root link (10)

LINK_RANGE = (0, N_LINKS - 1)
# the second hand holds a link at least this many links from the grasped one: nearer, the two
# grippers would touch and the short chain between them cannot follow the carry
MIN_HOLD_GAP = 3
D_RANGE = (-0.5, 0.5)
Z_RANGE = (1e-4, 0.07)


@dataclass(frozen=True)
class PhysicsConfig:
    """Every physics constant of the rope, the hand and the rest rule."""

    # geometry (as in TWISTED-RL's MuJoCo 2.x rope composite: 21 links 0.04 m apart, 0.84 m)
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
    # the second hand's pin (a connect: position only), the stiffest the timestep allows (2 x dt),
    # so that the rope dragged past it does not pull the held link off its place
    # (damping ratio 0.5: a stiffer pin for the same damping; 0.3 blows up at this timestep)
    hold_solref: tuple = (0.01, 0.5)
    hold_solimp: tuple = (0.9999, 0.9999, 0.001)
    # the hand path stays within this share of the rope length between the held and the grasped link
    hold_reach: float = 0.9
    # integration: dt 5 ms took a median 37 ms per curve against 83 ms at dt 2 ms, with the same
    # diagram as a dt 1 ms, 100-iteration reference in 92 % of curves (94 % at 2 ms); fewer Newton
    # iterations or a looser tolerance gained nothing. With these settings the P-data after a walk
    # curve equals a dt = 1 ms, 100-iteration run in 78/80 curves (the prototype's: 76/80).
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
    # (the 1e-6 chaos floor is 0.98) and the curve 26 % shorter (mean 335 -> 247 steps); against a
    # dt 1 ms reference the agreement was the same (0.92) at 2, 5 and 10 mm/s. The rope may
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

    def curve_cost(self) -> float:
        """An upper estimate of one curve's solver work: its most steps (the longest lift, carry
        and lowering at the hand's speeds, then the hold and settle caps) times the solver's
        iterations per step. What bounds the time a replay of foreign settings may take."""
        path = 2 * math.sqrt(2) * self.workspace + 2 * self.max_height
        steps = (path / self.hand_speed + self.max_height / self.lower_speed) / self.timestep
        return (steps + self.hold_cap_steps + self.settle_cap_steps) * (self.iterations + self.ls_iterations)


def _check_range(name: str, value, lo, hi):
    if not (lo <= value <= hi):  # also rejects NaN
        raise ValueError(f"{name}={value!r} is out of range [{lo}, {hi}]")


def _check_link(name: str, value) -> int:
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)):
        raise ValueError(f"{name}={value!r} must be an integer in [0, {N_LINKS - 1}]")
    _check_range(name, int(value), *LINK_RANGE)
    return int(value)


@dataclass(frozen=True)
class Curve:
    """One manipulation: grasp `link`, lift to radius + z_max, move its centre by (dx, dy), lower,
    release. `held`: a link the second hand pins in place meanwhile (None: one hand)."""

    link: int
    dx: float
    dy: float
    z_max: float
    held: int | None = None

    def __post_init__(self):
        _check_link("link", self.link)
        if self.held is not None:
            _check_link("held", self.held)
            if abs(int(self.held) - int(self.link)) < MIN_HOLD_GAP:
                raise ValueError(f"held={self.held!r} is within {MIN_HOLD_GAP - 1} links of the grasped link "
                                 f"{self.link}; the second hand holds a link at least {MIN_HOLD_GAP} away")
            object.__setattr__(self, "held", int(self.held))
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
        """[link, dx, dy, z_max], and held as a fifth value when a second hand holds a link."""
        out = [self.link, self.dx, self.dy, self.z_max]
        return out if self.held is None else out + [self.held]

    @classmethod
    def from_list(cls, values) -> "Curve":
        if len(values) not in (4, 5):
            raise ValueError(f"a curve has 4 values (link, dx, dy, z_max) or 5 (..., held), got {len(values)}")
        ints = [v if not (isinstance(v, float) and v.is_integer()) else int(v) for v in (values[0], *values[4:])]
        return cls(ints[0], values[1], values[2], values[3], ints[1] if len(ints) > 1 else None)

    def mirrored(self) -> "Curve":
        """The same curve applied to the reversed rope: (20 - link, -dx, -dy, z_max[, 20 - held])."""
        held = None if self.held is None else N_LINKS - 1 - self.held
        return Curve(N_LINKS - 1 - self.link, -self.dx, -self.dy, self.z_max, held)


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
    holds = "\n".join(
        f'    <connect name="hold{i}" site1="holder" site2="c{i}" active="false" '
        f'solref="{_fmt(cfg.hold_solref)}" solimp="{_fmt(cfg.hold_solimp)}"/>'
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
    <body name="holder" mocap="true" pos="0 0 0.3"><site name="holder"/></body>
  </worldbody>
  <contact>
{pairs}
  </contact>
  <equality>
{welds}
{holds}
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
        self.restore(self.snapshot())  # results depend on (qpos, qvel, curve) only
        step, worst = self._stepper(track_overlap, monitor)
        link = curve.link
        start = self._grasp(link)
        pin = None if curve.held is None else self._hold_link(curve.held)
        top1, top2, bottom = self._waypoints(curve, start)
        if pin is not None:
            top1, top2, bottom = self._within_reach(pin, link, curve.held, start, top1, top2, bottom)
        phase = {"move": 0, "lower": 0, "hold": 0, "settle": 0}
        blocked, settled = False, False
        phase["move"], reason = self._lift_and_carry(start, top1, top2, step)
        if not reason:
            phase["lower"], blocked = self._lower(link, top2, bottom, step)
            reason = self._unstable()
        if not reason and not blocked:
            phase["hold"] = self._hold(link, bottom, step)
        self._eq[:] = 0  # release (both hands)
        if not reason:
            phase["settle"], settled, reason = self._settle(step)
        if not reason:
            reason = self._unstable()
        mujoco.mj_kinematics(self.model, self.data)
        pts = self.points()
        if not reason and (pts[:, 2].max() > self.cfg.max_height or pts[:, 2].min() < -self.cfg.radius):
            reason = "rope left the table region"
        stable = not reason
        return CurveResult(
            snapshot=self.snapshot(),
            points=pts,
            steps=sum(phase.values()),
            stable=stable,
            settled=settled and stable,
            phase_steps=phase,
            blocked=blocked,
            max_overlap_mm=worst[0] * 1000.0 if track_overlap else None,
            reason=reason,
            cpu_s=time.thread_time() - cpu0,
        )

    def _stepper(self, track_overlap: bool, monitor):
        """step(n=1) advancing the simulation n steps, and the list holding the worst overlap (m)."""
        m, d = self.model, self.data
        worst = [0.0]
        if not (track_overlap or monitor is not None):
            return (lambda n=1: mujoco.mj_step(m, d, n)), worst

        def step(n=1):
            for _ in range(n):
                mujoco.mj_step(m, d)
                if track_overlap:
                    worst[0] = max(worst[0], self._overlap())
                if monitor is not None:
                    monitor(self)

        return step, worst

    def _grasp(self, link: int) -> np.ndarray:
        """Weld the hand, placed at the centre of `link` with its orientation; returns that centre."""
        cid = self._c_ids[link]
        start = self._site_xpos[cid].copy()
        quat = np.empty(4)
        mujoco.mju_mat2Quat(quat, self.data.site_xmat[cid])
        self._mocap_pos[0] = start
        self._mocap_quat[0] = quat
        self._eq[:] = 0
        self._eq[link] = 1
        return start

    def _hold_link(self, held: int) -> np.ndarray:
        """Pin the centre of link `held` where it is now with the second hand; returns that place."""
        place = self._site_xpos[self._c_ids[held]].copy()
        self._mocap_pos[1] = place
        self._eq[N_LINKS + held] = 1
        return place

    def _within_reach(self, pin, link: int, held: int, start, top1, top2, bottom):
        """The hand path's corners moved so that the grasped link's joint point towards the held
        link stays in the ball about the pinned place whose radius is hold_reach x the rope length
        between them (half the held link and the links in between; or their start distance, if
        larger): the lift is capped and the target pulled towards the pin. The grasp keeps the
        link's orientation, so that joint point moves with the hand; the ball is convex, so the
        straight segments between the corners stay inside it too."""
        joint = self._site_xpos[self._p_ids[link if held < link else link + 1]]
        centre = pin - (joint - start)  # the ball's centre for the hand (the grasped link's centre)
        length = (abs(held - link) - 0.5) * self.cfg.spacing
        reach = max(self.cfg.hold_reach * length, float(np.linalg.norm(start - centre)))
        pin = centre
        top1, top2, bottom = top1.copy(), top2.copy(), bottom.copy()
        dh = float(np.hypot(*(start[:2] - pin[:2])))
        ztop = max(start[2], min(top1[2], pin[2] + math.sqrt(max(reach * reach - dh * dh, 0.0))))
        top1[2] = top2[2] = ztop
        radius = math.sqrt(max(reach * reach - (ztop - pin[2]) ** 2, 0.0))
        off = top2[:2] - pin[:2]
        dist = float(np.hypot(*off))
        if dist > radius:
            xy = pin[:2] + off * (radius / dist)
            top2[:2] = bottom[:2] = xy
        return top1, top2, bottom

    def _waypoints(self, curve: Curve, start: np.ndarray):
        """The hand path's corners: above the start, above the (clipped) target, on the table there."""
        r, w = self.cfg.radius, self.cfg.workspace
        tx = min(max(start[0] + curve.dx, -w), w)
        ty = min(max(start[1] + curve.dy, -w), w)
        ztop = max(start[2], r + curve.z_max)
        return np.array([start[0], start[1], ztop]), np.array([tx, ty, ztop]), np.array([tx, ty, r])

    def _lift_and_carry(self, start, top1, top2, step) -> tuple[int, str]:
        """Lift the link to top1, carry it to top2. Returns (steps, why unstable or "")."""
        move = np.concatenate([self._segment(start, top1), self._segment(top1, top2)])
        mpos, every = self._mocap_pos, self.cfg.check_every
        for k in range(len(move)):
            mpos[0] = move[k]
            step()
            if k % every == 0:
                reason = self._unstable()
                if reason:
                    return k + 1, reason
        return len(move), ""

    def _lower(self, link: int, top: np.ndarray, bottom: np.ndarray, step) -> tuple[int, bool]:
        """Lower the link from top to bottom, stopping (blocked) when the rope below holds it up
        or it presses into another link. Returns (steps, blocked)."""
        cfg = self.cfg
        des, cmd = self._segment(top, bottom, with_desired=True, speed=cfg.lower_speed)
        sx, cid, mpos = self._site_xpos, self._c_ids[link], self._mocap_pos
        # after mj_step, site_xpos holds the positions at the start of that step, where the
        # desired height was the previous one's
        prev_z = top[2]
        for k in range(len(cmd)):
            mpos[0] = cmd[k]
            step()
            if sx[cid, 2] - prev_z > cfg.block_height or self._pressing(link):
                return k + 1, True
            prev_z = des[k, 2]
        return len(cmd), False

    def _hold(self, link: int, bottom: np.ndarray, step) -> int:
        """Hold the hand at bottom until the link has caught up (or the cap). Returns the steps."""
        sx, cid = self._site_xpos, self._c_ids[link]
        self._mocap_pos[0] = bottom
        tol2 = self.cfg.hold_tol ** 2
        n = 0
        while n < self.cfg.hold_cap_steps:
            diff = sx[cid] - bottom
            if diff @ diff < tol2:
                break
            step()
            n += 1
        return n

    def _settle(self, step) -> tuple[int, bool, str]:
        """Simulate the released rope until the rest rule holds (or the cap).
        Returns (steps, settled, why unstable or "")."""
        cfg, sx, ids = self.cfg, self._site_xpos, self._p_ids
        every = cfg.rest_every
        thr = cfg.rest_speed * every * cfg.timestep
        thr2 = thr * thr
        vmax2 = (cfg.max_point_speed * every * cfg.timestep) ** 2
        mujoco.mj_kinematics(self.model, self.data)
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
                return n, False, "point speed" if np.isfinite(sp2) else "non-finite state"
            reason = self._unstable()
            if reason:
                return n, False, reason
            if sp2 < thr2:
                return n, True, ""
        return n, False, ""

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


def _worker_run_many(jobs):
    return [_worker_run(j) for j in jobs]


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

    def __init__(self, workers: int = 1, cfg: PhysicsConfig | None = None):
        workers = int(workers)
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
        return self.submit(jobs)()

    def submit(self, jobs):
        """Start the curves and return a function that waits for their results (in order), so that
        the caller can work meanwhile. With one worker the curves run when it is called."""
        jobs = [(np.asarray(s, dtype=np.float64), c) for s, c in jobs]
        for _, c in jobs:
            if not isinstance(c, Curve):
                raise TypeError("jobs must be (snapshot, Curve) pairs")
        if self._sim is not None:
            sim = self._sim
            return lambda: [run_curve(sim, s, c) for s, c in jobs]
        if self._pool is None:
            raise RuntimeError("Pool is closed")
        from concurrent.futures.process import BrokenProcessPool

        chunk = max(1, len(jobs) // (self.workers * 8))
        try:  # a worker found dead before these curves start breaks the pool here, not in _results
            futures = [self._pool.submit(_worker_run_many, jobs[i:i + chunk]) for i in range(0, len(jobs), chunk)]
        except BrokenProcessPool as e:
            self._restart(e)
        return lambda: self._results(futures)

    def _results(self, futures) -> list[CurveResult]:
        from concurrent.futures.process import BrokenProcessPool

        try:
            return [r for f in futures for r in f.result()]
        except BrokenProcessPool as e:
            self._restart(e)

    def _restart(self, e: BaseException):
        """A worker died (killed, out of memory, crashed): start fresh workers and tell the caller."""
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
