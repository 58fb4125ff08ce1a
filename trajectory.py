"""Trajectories: the file a run writes (the curves from the straight rope and the P-data after each,
with the physics and the code they were made under), its checks, and replay in a fresh simulator."""
from __future__ import annotations

import hashlib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

import rope_sim
import topology
import util
from rope_sim import Curve, PhysicsConfig, RopeSim
from topology import PData, pdata_from_points

TRAJECTORY_FORMAT = "knot-trajectory/1"


def _digest(module) -> str:
    return hashlib.sha1(Path(module.__file__).read_bytes()).hexdigest()[:12]


# the simulator and P-data code this process runs (recorded in trajectories: a replay under
# different code may legitimately differ, and says so)
CODE_DIGEST = {"rope_sim": _digest(rope_sim), "topology": _digest(topology)}


def trajectory_dict(steps, *, success, seconds, goals, executor, seed, curves, budget_s, physics, label="",
                    workers=None, max_curves=None, search=None) -> dict:
    final = steps[-1].pdata if steps else topology.parse_pdata("")
    return {
        "format": TRAJECTORY_FORMAT,
        "target": label,
        "goals": [str(g) for g in goals],
        "success": bool(success),
        "seconds": round(float(seconds), 3),
        "executor": executor,
        "search": search,
        "seed": int(seed),
        "workers": workers,
        "budget_s": float(budget_s),
        "max_curves": None if max_curves is None else int(max_curves),
        "curves_simulated": int(curves),
        "physics": _physics_to_json(physics),
        "code": dict(CODE_DIGEST),
        "final_pdata": str(final),
        "steps": [{"curve": s.curve.to_list(), "pdata": str(s.pdata),
                   "points": np.round(np.asarray(s.points, dtype=float), 5).tolist()} for s in steps],
    }


def _physics_to_json(cfg: PhysicsConfig | None) -> dict:
    return (cfg or PhysicsConfig()).to_dict()


PHYSICS_FACTOR = 100.0  # a trajectory's physics numbers lie within this factor of PhysicsConfig's defaults
MAX_ZERO_DEFAULT = 0.1  # ... and those whose default is 0 (lengths in m) between 0 and this
MAX_CURVE_COST = 20.0  # ... and together make a curve at most this many times the default's solver work


def _physics_value(name: str, default, v):
    """One physics field of a trajectory, checked against PhysicsConfig's default (its type, and
    for a positive number within PHYSICS_FACTOR of it, so that a replay cannot be made to crawl)."""
    if isinstance(default, tuple):
        if not isinstance(v, (list, tuple)) or len(v) != len(default):
            raise ValueError(f"physics.{name}: expected a list of {len(default)} numbers, got {v!r}")
        return tuple(_physics_value(f"{name}[{i}]", d, x) for i, (d, x) in enumerate(zip(default, v)))
    if isinstance(default, bool) or isinstance(default, str):
        if type(v) is not type(default):
            raise ValueError(f"physics.{name}: expected a {type(default).__name__}, got {v!r}")
        return v
    if isinstance(v, bool) or not isinstance(v, (int, float)) or (isinstance(default, int) and not isinstance(v, int)):
        raise ValueError(f"physics.{name}: expected {'an integer' if isinstance(default, int) else 'a number'}, got {v!r}")
    if not np.isfinite(v) or (default >= 0 > v):
        raise ValueError(f"physics.{name}: {v!r} is out of range")
    if default > 0 and not default / PHYSICS_FACTOR <= v <= default * PHYSICS_FACTOR:
        raise ValueError(f"physics.{name}: {v!r} is more than {PHYSICS_FACTOR:g} times off the default {default!r}")
    if default == 0 and not 0 <= v <= MAX_ZERO_DEFAULT:
        raise ValueError(f"physics.{name}: {v!r} is not between 0 and {MAX_ZERO_DEFAULT:g}")
    return v


def _physics_from_json(d: dict | None) -> PhysicsConfig:
    if d is None or d == {}:
        return PhysicsConfig()
    if not isinstance(d, dict):
        raise ValueError(f"physics: expected a mapping, got {type(d).__name__}")
    defaults = PhysicsConfig().to_dict()
    unknown = sorted(set(d) - set(defaults))
    if unknown:
        raise ValueError(f"trajectory physics has unknown fields {unknown}")
    cfg = PhysicsConfig(**{k: _physics_value(k, defaults[k], v) for k, v in d.items()})
    if cfg.curve_cost() > MAX_CURVE_COST * PhysicsConfig().curve_cost():
        raise ValueError(f"physics: these settings make one curve up to {cfg.curve_cost() / PhysicsConfig().curve_cost():.0f} "
                         f"times the default's solver work, more than the {MAX_CURVE_COST:g} a trajectory may ask")
    return cfg


MAX_TRAJECTORY_STEPS = 10_000  # curves in a trajectory file (a replay runs about 45 a second)


def _check_steps(steps) -> None:
    if len(steps) > MAX_TRAJECTORY_STEPS:
        raise ValueError(f"{len(steps):,} steps, more than the {MAX_TRAJECTORY_STEPS:,} a trajectory may have")
    for i, s in enumerate(steps):
        if not isinstance(s, dict) or not isinstance(s.get("curve"), list):
            raise ValueError(f"steps[{i}]: expected an object with a 'curve' list")
        try:
            Curve.from_list(s["curve"])
        except (ValueError, TypeError) as e:
            raise ValueError(f"steps[{i}].curve: {util.one_line(e)}") from None
        if "pdata" in s:
            try:
                topology.parse_pdata(s["pdata"])
            except ValueError as e:
                raise ValueError(f"steps[{i}].pdata: {util.one_line(e)}") from None


def load_trajectory(path) -> dict:
    """Read and check a trajectory file: its format, every curve (ranges), the P-data, the physics
    and the size. ValueError with a one-line message naming the file when it is not one."""
    traj = util.read_json(path, "trajectory file")
    if not isinstance(traj, dict) or traj.get("format") != TRAJECTORY_FORMAT or not isinstance(traj.get("steps"), list):
        raise ValueError(f"{path}: not a {TRAJECTORY_FORMAT} file")
    try:
        _check_steps(traj["steps"])
        if not isinstance(traj.get("final_pdata"), str):
            raise ValueError("final_pdata: missing, or not a P-data string")
        try:
            topology.parse_pdata(traj["final_pdata"])
        except ValueError as e:
            raise ValueError(f"final_pdata: {util.one_line(e)}") from None
        _physics_from_json(traj.get("physics"))
    except ValueError as e:
        raise ValueError(f"{path}: {util.one_line(e)}") from None
    return traj


@dataclass
class ReplayResult:
    final_pdata: PData
    points: np.ndarray  # (22, 3) at the end
    pdatas: list  # P-data after each curve
    matches: bool  # the final P-data equals the trajectory's
    same_code: bool  # the trajectory was recorded with this rope_sim.py and topology.py


def replay(traj: dict, sim: RopeSim | None = None) -> ReplayResult:
    """Re-execute a trajectory's curves in a fresh simulator, from the straight rope."""
    curves = [Curve.from_list(s["curve"]) for s in traj["steps"]]
    if sim is None:
        try:
            sim = RopeSim(_physics_from_json(traj.get("physics")))
        except Exception as e:  # e.g. an integrator MuJoCo does not know: the file's physics is bad
            raise ValueError(f"the trajectory's physics cannot build the rope ({util.one_line(e)})") from None
    sim.reset()
    pdatas = []
    for c in curves:
        r = sim.execute(c)
        if not r.stable:
            raise ValueError(f"replay: curve {len(pdatas)} was unstable ({r.reason})")
        pdatas.append(pdata_from_points(r.points))
    final = pdatas[-1] if pdatas else pdata_from_points(sim.points())
    return ReplayResult(final, sim.points(), pdatas, final == topology.parse_pdata(traj["final_pdata"]),
                        traj.get("code") == CODE_DIGEST)


def straight_points(traj: dict) -> np.ndarray:
    """The straight rope's points under a trajectory's physics: the first frame of its pictures
    (`pictures.draw_strip`, `pictures.draw_gif`)."""
    sim = RopeSim(_physics_from_json(traj.get("physics")))
    sim.reset()
    return sim.points()
