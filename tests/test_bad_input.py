"""Bad input never gives a traceback: the corpus.

Every case is a command line (and the files it reads) that knot must refuse before any work
starts: exit code 2, exactly one line on stderr, which names the value or the file and says what is
wrong with it, and no traceback anywhere. The cases run in this process (`knot.main()` with a
patched sys.argv), each under a time limit, so that a hang fails too. Files that carry a pickled
payload (a .npy, a .pt, a YAML tag) would create the file PWNED if they were ever run; the test
checks that they are refused and that it does not exist.

Also here: a tie that does not reach its goal exits 3, and Ctrl-C in `knot train` exits 130 with a
line saying how to resume.

Counting, for a before/after table (every case as a subprocess of the given command line):

    python tests/test_bad_input.py --count "cd /tmp/before && python /tmp/before/knot.py" [RESULTS.jsonl]
    python tests/test_bad_input.py --count knot

(with RESULTS.jsonl, each case's result is kept there and a rerun goes on where it stopped).
"""
from __future__ import annotations

import json
import os
import shlex
import shutil
import signal
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

import util  # noqa: E402

CASE_TIMEOUT_S = 20  # a case that runs longer hangs
MARKER = "PWNED"  # what a payload would create


# ---------------------------------------------------------------------------------------------
# the files cases read
# ---------------------------------------------------------------------------------------------
class Payload:
    """Unpickled, this runs `touch <marker>`: a file holding it must be refused without being read."""

    def __init__(self, marker):
        self.marker = str(marker)

    def __reduce__(self):
        return (os.system, (f"touch {shlex.quote(self.marker)}",))


SHIPPED_CONFIG = json.loads((ROOT / "policies" / "level0" / "config.json").read_text())
SHIPPED_AGENT = ROOT / "policies" / "level0" / "best" / "G0.pt"
SHIPPED_TESTSETS = json.loads((ROOT / "policies" / "testsets.json").read_text())


def config(**changes) -> str:
    """The shipped level-0 config.json with changes: {'train.M': 0}; a value None deletes the key."""
    conf = json.loads(json.dumps(SHIPPED_CONFIG))
    for key, v in changes.items():
        *path, last = key.split(".")
        d = conf
        for k in path:
            d = d[k]
        if v is None:
            d.pop(last, None)
        else:
            d[last] = v
    return json.dumps(conf)


def npy(arr, allow_pickle=False):
    """A .npy file of `arr`, whatever the file's name."""
    def make(path, d):
        with open(path, "wb") as f:
            np.save(f, arr, allow_pickle=allow_pickle)
    return make


def npy_payload(path, d):
    arr = np.empty(1, dtype=object)
    arr[0] = Payload(d / MARKER)
    npy(arr, allow_pickle=True)(path, d)


def npz(**arrays):
    def make(path, d):
        with open(path, "wb") as f:
            np.savez(f, **arrays)
    return make


def npy_header(shape, dtype="<f8"):
    """A .npy header that claims `shape`, and no data after it."""
    def make(path, d):
        header = repr({"descr": dtype, "fortran_order": False, "shape": tuple(shape)}).encode()
        header += b" " * ((64 - (10 + len(header) + 1) % 64) % 64) + b"\n"
        path.write_bytes(b"\x93NUMPY\x01\x00" + len(header).to_bytes(2, "little") + header)
    return make


def truncated(make, keep: int):
    """A file made by `make`, cut after `keep` bytes."""
    def cut(path, d):
        make(path, d)
        path.write_bytes(path.read_bytes()[:keep])
    return cut


def archive(**over):
    """A one-configuration knot archive (.npz), with arrays replaced or removed (None)."""
    arrays = {"snapshots": np.zeros((1, 93)), "points": np.zeros((1, 22, 3)), "state_index": np.zeros(1, np.int64),
              "states": np.array([""], dtype=str), "seen": np.ones(1, np.int64), "cap": np.asarray(2)}
    arrays.update(over)

    return npz(**{k: v for k, v in arrays.items() if v is not None})


def archive_payload(path, d):
    arr = np.empty(1, dtype=object)
    arr[0] = Payload(d / MARKER)
    archive(states=arr)(path, d)


def torch_file(obj_of_d):
    def make(path, d):
        import torch

        torch.save(obj_of_d(d), path)
    return make


def inverse_ckpt(**over):
    base = {"format": "knot-inverse/1", "hidden": 8, "layers": 1, "enc_max_crossings": 8, "state_dict": {}}
    return torch_file(lambda d: {**base, **over})


TRAJ_CURVE = [3, 0.1, 0.1, 0.03]


def trajectory(**over) -> str:
    t = {"format": "knot-trajectory/1", "steps": [{"curve": TRAJ_CURVE, "pdata": ""}], "final_pdata": ""}
    t.update(over)
    return json.dumps({k: v for k, v in t.items() if v is not None})


def sweep(**over) -> str:
    import yaml

    doc = {"grid": {"partition": "C", "seed": 0}, "train": {"steps": 10}}
    for key, v in over.items():
        *path, last = key.split(".")
        d = doc
        for k in path:
            d = d.setdefault(k, {})
        d[last] = v
    return yaml.safe_dump(doc)


def make_testsets(**over) -> str:
    ts = json.loads(json.dumps(SHIPPED_TESTSETS))
    ts.update(over)
    return json.dumps({k: v for k, v in ts.items() if v is not None})


def nested(depth: int, open_="[", close="]") -> str:
    return open_ * depth + close * depth


LATIN1 = "caf\u00e9: 1\n".encode("latin-1")


# ---------------------------------------------------------------------------------------------
# the corpus
# ---------------------------------------------------------------------------------------------
@dataclass
class Case:
    id: str
    argv: list  # {d} is the case's folder
    expect: tuple  # every one of these is in the error line ({d} substituted)
    files: dict = field(default_factory=dict)  # path under {d} -> text, bytes or make(path, d)
    env: dict = field(default_factory=dict)
    payload: bool = False  # the files carry a payload: PWNED must not appear


CASES: list[Case] = []


def case(id, argv, expect, files=None, env=None, payload=False):
    CASES.append(Case(id, list(argv), (expect,) if isinstance(expect, str) else tuple(expect), files or {},
                      env or {}, payload))


TIE = ["tie", "--target", "overhand", "--executor", "random", "--out", "{d}/out"]
EVAL = ["eval", "--set", "overhand", "--executor", "random", "--out", "{d}/out"]
TRAIN = ["train", "--steps", "10", "--out", "{d}/out", "--quiet"]
INVERSE = ["train-inverse", "--samples", "10", "--out", "{d}/out"]
RUN = {"run/level0/config.json": config(), "run/level0/best/G0.pt": SHIPPED_AGENT.read_bytes()}

# -- durations: positive and finite --
BAD_DURATIONS = ["-5m", "0", "nan", "inf", "abc", "", "5x", "-0s", "1e999s", "0.0h"]
for v in BAD_DURATIONS:
    case(f"tie-budget[{v}]", TIE + ["--budget", v], ("--budget", repr(v)))
    case(f"eval-cap[{v}]", EVAL + ["--cap", v], ("--cap", repr(v)))
    case(f"train-max-time[{v}]", TRAIN + ["--max-time", v], ("--max-time", repr(v)))

# -- workers: 1 .. a bound (4 per core; 256 Ray actors with --address) --
BAD_WORKERS = ["0", "-1", "10000", "abc", "1.5", ""]
for v in BAD_WORKERS:
    case(f"tie-workers[{v}]", TIE + ["--workers", v], ("--workers", v))
    case(f"eval-workers[{v}]", EVAL + ["--workers", v], ("--workers", v))
    case(f"train-workers[{v}]", TRAIN + ["--workers", v], ("--workers", v))
    case(f"train-inverse-workers[{v}]", INVERSE + ["--workers", v], ("--workers", v))
    case(f"skill-eval-workers[{v}]", ["skill-eval", "--policies", "{d}", "--workers", v], ("--workers", v))
for v in ["1", "0", "10000", "x"]:
    case(f"bench-sim-workers[{v}]", ["bench", "sim", "--workers", v], ("--workers", v))
if util.max_local_workers() < util.MAX_CLUSTER_WORKERS:  # more than this machine's bound, fine for a cluster
    over = str(util.max_local_workers() + 1)
    case("tie-workers-over-local", TIE + ["--workers", over], ("--workers", over, "--address"))
    case("train-workers-over-local", TRAIN + ["--workers", over], ("--workers", over, "--address"))
    case("eval-workers-over-local", EVAL + ["--workers", over], ("--workers", over))

# -- seeds: non-empty, non-negative, distinct integers --
BAD_SEEDS = [",", "", "-1", "a", "1,1", "0,,1", "1.5", "99999999999", " , ", "0;1"]
for v in BAD_SEEDS:
    case(f"eval-seeds[{v}]", EVAL + ["--seeds", v], ("--seeds", repr(v)))
    case(f"bench-sac-seeds[{v}]", ["bench", "sac", "--no-sb3", "--seeds", v], ("--seeds", repr(v)))
for v in ["-1", "abc", "1.5", "99999999999"]:
    case(f"tie-seed[{v}]", TIE + ["--seed", v], ("--seed", v))
    case(f"train-seed[{v}]", TRAIN + ["--seed", v], ("--seed", v))
    case(f"train-inverse-seed[{v}]", INVERSE + ["--seed", v], ("--seed", v))
    case(f"bench-sim-seed[{v}]", ["bench", "sim", "--seed", v], ("--seed", v))

# -- output folders: checked before any work --
OUTS = {"file": ({"f": "x"}, "{d}/f", "is a file"), "in-a-file": ({"f": "x"}, "{d}/f/sub", "is a file"),
        "read-only": ({}, "/proc/knot-out", "cannot write"), "broken-link": ({}, "{d}/link", "broken")}
for kind, (files, path, why) in OUTS.items():
    def with_out(argv, path=path):
        return [path if a == "{d}/out" else a for a in argv]

    extra = {"link": lambda p, d: os.symlink(d / "nowhere", p)} if kind == "broken-link" else {}
    case(f"tie-out-{kind}", with_out(TIE), ("--out", path, why), {**files, **extra})
    case(f"eval-out-{kind}", with_out(EVAL), ("--out", path, why), {**files, **extra})
    case(f"train-out-{kind}", with_out(TRAIN), ("--out", path, why), {**files, **extra})
    case(f"train-inverse-out-{kind}", with_out(INVERSE), ("--out", path, why), {**files, **extra})
    case(f"sweep-out-{kind}", ["sweep", "{d}/s.yaml", "--out", path], ("--out", path, why),
         {**files, **extra, "s.yaml": sweep()})
    case(f"export-dst-{kind}", ["export-policies", "{d}", path], ("DST", path, why), {**files, **extra})
case("show-png-folder", ["show", "--pdata", "1U2-_2O1-", "--png", "{d}"], ("--png", "is a directory"))
case("show-png-in-a-file", ["show", "--pdata", "1U2-_2O1-", "--png", "{d}/f/x.png"], ("--png", "{d}/f"), {"f": "x"})
case("replay-points-out-folder", ["replay", "{d}/t.json", "--points-out", "{d}"], ("--points-out", "is a folder"),
     {"t.json": trajectory()})
case("replay-points-out-read-only", ["replay", "{d}/t.json", "--points-out", "/proc/x.npy"],
     ("--points-out", "/proc"), {"t.json": trajectory()})

# -- points files (knot show --points) --
POINTS = {
    "missing": (None, "no such"),
    "folder": ("dir", "is a folder"),
    "npz": (npz(a=np.zeros((22, 3))), ".npz archive"),
    "empty": (b"", "not a .npy"),
    "text": ("0 0 0\n1 1 1\n", "not a .npy"),
    "truncated": (truncated(npy(np.zeros((22, 3))), 200), "truncated"),
    "header-only": (truncated(npy(np.zeros((22, 3))), 20), "not a readable"),
    "huge-header": (npy_header((10**9, 3)), "points"),
    "pickled": (npy_payload, "Python objects"),
    "shape-22x2": (npy(np.zeros((22, 2))), "shape"),
    "shape-1x3": (npy(np.zeros((1, 3))), "shape"),
    "shape-1d": (npy(np.zeros(66)), "shape"),
    "shape-3d": (npy(np.zeros((2, 22, 3))), "shape"),
    "strings": (npy(np.array([["a", "b", "c"]] * 22)), "not real numbers"),
    "complex": (npy(np.zeros((22, 3), complex)), "not real numbers"),
    "bool": (npy(np.zeros((22, 3), bool)), "not real numbers"),
    "nan": (npy(np.full((22, 3), np.nan)), "NaN"),
    "inf": (npy(np.r_[np.zeros((21, 3)), [[np.inf, 0, 0]]]), "NaN or inf"),
    "3000-points": (npy(np.c_[np.linspace(0, 1, 3000), np.zeros(3000), np.zeros(3000)]), "3,000 points"),
    "fortran-3d": (npy(np.zeros((3, 22, 3), order="F")), "shape"),
}
for kind, (content, why) in POINTS.items():
    files = {} if content is None else {"p.npy": content} if content != "dir" else {"p.npy/x": "x"}
    case(f"show-points-{kind}", ["show", "--points", "{d}/p.npy"], ("{d}/p.npy", why), files,
         payload=kind == "pickled")
case("show-neither", ["show"], "exactly one of --pdata or --points")
case("show-both", ["show", "--pdata", "", "--points", "x.npy"], "exactly one of --pdata or --points")

# -- P-data strings (knot show --pdata, knot tie --target) --
BAD_PDATA = {
    "item": ("1X4-", "bad P-data item"),
    "odd": ("1: U 2 -\n2: O 1 -\n3: U 1 +", "odd number"),
    "self": ("1U1-_2O2-", "paired with itself"),
    "range": ("1U4-_2O1-", "does not exist"),
    "both-under": ("1U2-_2U1-", "both under"),
    "sign": ("1U2-_2O1+", "inconsistent sign"),
    "unpaired": ("1U2-_2O3-_3U4+_4O3+", "unpaired"),
    "numbering": ("2U1-_1O2-", "numbered"),
    "line": ("1: U 2 -\nfoo", "bad P-data line"),
    "nonplanar": ("1U3+_2U4+_3O1+_4O2+", "non-planar"),
    "huge": ("1U2-_2O1-_" * 11000, "characters"),  # 110,000 (one argument of a command line is at most 128 KiB)
    "junk": ("\u2603", "bad P-data item"),
}
for kind, (text, why) in BAD_PDATA.items():
    case(f"show-pdata-{kind}", ["show", "--pdata", text], ("--pdata", why))
    case(f"tie-target-{kind}", TIE[:1] + ["--target", text] + TIE[3:], ("target", why))
case("tie-target-name", TIE[:1] + ["--target", "granny-knot"] + TIE[3:], "unknown target 'granny-knot'")
case("tie-target-5-crossings", TIE[:1] + ["--target", "1U2-_2O1-_3U4-_4O3-_5U6-_6O5-_7U8-_8O7-_9U10-_10O9-"] + TIE[3:],
     "crossings; the planner plans up to 4")
case("tie-executor", ["tie", "--target", "overhand", "--executor", "magic"], "--executor")

# -- trajectories (knot replay) --
TRAJ = {
    "missing": (None, "no such"),
    "folder": ("dir", "is a folder"),
    "not-json": ("{not json", "not JSON"),
    "latin-1": (LATIN1, "not UTF-8"),
    "deep": (nested(100000), "nested deeper"),
    "list": ("[]", "not a knot-trajectory/1"),
    "format": (trajectory(format="other"), "not a knot-trajectory/1"),
    "no-steps": (trajectory(steps=None), "not a knot-trajectory/1"),
    "steps-dict": (trajectory(steps={}), "not a knot-trajectory/1"),
    "step-number": (trajectory(steps=[3]), "steps[0]"),
    "curve-short": (trajectory(steps=[{"curve": [1, 2]}]), "steps[0].curve"),
    "curve-link": (trajectory(steps=[{"curve": [99, 0, 0, 0.03]}]), "link=99"),
    "curve-dx": (trajectory(steps=[{"curve": [3, 5.0, 0, 0.03]}]), "dx=5.0"),
    "curve-z": (trajectory(steps=[{"curve": [3, 0, 0, -1]}]), "z_max=-1"),
    "curve-text": (trajectory(steps=[{"curve": ["a", 0, 0, 0.03]}]), "link='a'"),
    "curve-held": (trajectory(steps=[{"curve": [3, 0, 0, 0.03, 25]}]), "held=25"),
    "curve-held-grasped": (trajectory(steps=[{"curve": [3, 0, 0, 0.03, 4]}]), "held=4"),
    "curve-too-long": (trajectory(steps=[{"curve": [3, 0, 0, 0.03, 9, 1]}]), "got 6"),
    "curve-nan": ('{"format": "knot-trajectory/1", "final_pdata": "", "steps": [{"curve": [3, NaN, 0, 0.03]}]}',
                  "dx=nan"),
    "step-pdata": (trajectory(steps=[{"curve": TRAJ_CURVE, "pdata": "1X2-"}]), "steps[0].pdata"),
    "final-missing": (trajectory(final_pdata=None), "final_pdata"),
    "final-bad": (trajectory(final_pdata="1U2-"), "final_pdata"),
    "physics-unknown": (trajectory(physics={"gravity": 1}), "unknown fields"),
    "physics-type": (trajectory(physics={"timestep": "fast"}), "physics.timestep"),
    "physics-range": (trajectory(physics={"timestep": 1e-9}), "physics.timestep"),
    "physics-negative": (trajectory(physics={"settle_cap_steps": -5}), "physics.settle_cap_steps"),
    "physics-list": (trajectory(physics={"friction": [1.0]}), "physics.friction"),
    "physics-not-dict": (trajectory(physics=[1, 2]), "physics"),
    "physics-solver": (trajectory(physics={"solver": "Magic"}), "physics cannot build"),
    "too-many-steps": (trajectory(steps=[{"curve": TRAJ_CURVE}] * 10001), "10,001 steps"),
    "too-big": (lambda p, d: p.write_text(trajectory(junk="x" * (65 * 2**20))), "bytes"),
}
for kind, (content, why) in TRAJ.items():
    files = {} if content is None else {"t.json": content} if content != "dir" else {"t.json/x": "x"}
    case(f"replay-{kind}", ["replay", "{d}/t.json"], ("{d}/t.json", why), files)

# -- config.json of a policies or run folder --
CONFIGS = {
    "not-json": ("{'partition': 'C'}", "not JSON"),
    "latin-1": (LATIN1, "not UTF-8"),
    "list": ("[]", "not a knot training config"),
    "deep": (nested(100000, "{\"a\":", "}").replace("}", "1}", 1), "nested deeper"),
    "no-train": (config(train=None), "not a knot training config"),
    "no-partition": (config(partition=None), "not a knot training config"),
    "partition": (config(partition="Z"), "partition"),
    "level": (config(level=-1), "level"),
    "level-text": (config(level="0"), "level"),
    "M": (config(**{"train.M": 0}), "train.M"),
    "M-text": (config(**{"train.M": "7"}), "train.M"),
    "reward-nan": (config(**{"train.reward_goal": "NAN_HERE"}).replace('"NAN_HERE"', "NaN"), "train.reward_goal"),
    "reward-text": (config(**{"train.reward_stay": "zero"}), "train.reward_stay"),
    "huge": (lambda p, d: p.write_text(config(junk="x" * (2 * 2**20))), "bytes"),
}
for kind, (content, why) in CONFIGS.items():
    cf = "{d}/run/level0/config.json"
    files = {**RUN, "run/level0/config.json": content}
    case(f"tie-policies-config-{kind}", TIE[:-2] + ["--executor", "skills", "--policies", "{d}/run", "--out", "{d}/o"],
         (cf, why), files)
    case(f"skill-eval-config-{kind}", ["skill-eval", "--policies", "{d}/run"], (cf, why), files)
    case(f"export-config-{kind}", ["export-policies", "{d}/run", "{d}/dst"], (cf, why), files)
    case(f"train-resume-config-{kind}", ["train", "--out", "{d}/run", "--resume", "--steps", "10", "--quiet"],
         (cf, why), {**files, "run/level0/checkpoint.pt": b"x"})
RESUME_CONFIGS = {
    "unknown-field": (config(**{"train.gravity": 1}), "train.gravity"),
    "field-type": (config(**{"train.n_envs": "8"}), "train.n_envs"),
    "field-range": (config(**{"train.n_envs": 0}), "n_envs=0"),
    "sac-field": (config(**{"sac.actor_lr": "fast"}), "actor_lr"),
    "sac-unknown": (config(**{"sac.momentum": 0.9}), "momentum"),
    "no-sac": (config(sac=None), "'sac'"),
}
for kind, (content, why) in RESUME_CONFIGS.items():
    case(f"train-resume-{kind}", ["train", "--out", "{d}/run", "--resume", "--steps", "10", "--quiet"],
         ("{d}/run/level0/config.json", why), {**RUN, "run/level0/config.json": content, "run/level0/checkpoint.pt": b"x"})

# -- agent files (.pt) of a policies folder, and training checkpoints --
AGENTS = {
    "garbage": (b"not a checkpoint", "not a readable torch checkpoint"),
    "empty": (b"", "not a readable torch checkpoint"),
    "truncated": (lambda p, d: p.write_bytes(SHIPPED_AGENT.read_bytes()[:5000]), "not a readable torch checkpoint"),
    "pickled": (torch_file(lambda d: {"format": "knot-sac-policy-v1", "x": Payload(d / MARKER)}),
                "not a readable torch checkpoint"),
    "foreign": (torch_file(lambda d: {"weights": [1, 2]}), "foreign file"),
    "fields": (torch_file(lambda d: {"format": "knot-sac-policy-v1"}), "damaged"),
    "obs-dim": (torch_file(lambda d: {"format": "knot-sac-policy-v1", "obs_dim": 3, "act_dim": 1, "seed": 0,
                                      "config": {"hidden": [4]}, "actor": {}}), "damaged"),
}
for kind, (content, why) in AGENTS.items():
    files = {**RUN, "run/level0/best/G0.pt": content}
    pt = "{d}/run/level0/best/G0.pt"
    case(f"tie-policies-agent-{kind}", TIE[:-2] + ["--executor", "skills", "--policies", "{d}/run", "--out", "{d}/o"],
         (pt, why), files, payload=kind == "pickled")
    case(f"export-agent-{kind}", ["export-policies", "{d}/run", "{d}/dst"], (pt, why), files, payload=kind == "pickled")
CHECKPOINTS = {
    "garbage": (b"not a checkpoint", "not a readable checkpoint"),
    "pickled": (torch_file(lambda d: {"format": "knot-skills-train-v1", "x": Payload(d / MARKER)}),
                "not a readable checkpoint"),
    "foreign": (torch_file(lambda d: [1, 2, 3]), "not a knot skills checkpoint"),
    "other-run": (torch_file(lambda d: {"format": "knot-skills-train-v1", "partition": "G", "level": 0}),
                  "partition G level 0 run"),
    "fields": (torch_file(lambda d: {"format": "knot-skills-train-v1", "partition": "C", "level": 0}), "damaged"),
}
for kind, (content, why) in CHECKPOINTS.items():
    case(f"train-resume-checkpoint-{kind}", ["train", "--out", "{d}/run", "--resume", "--steps", "10", "--quiet"],
         ("{d}/run/level0/checkpoint.pt", why), {**RUN, "run/level0/checkpoint.pt": content},
         payload=kind == "pickled")
case("train-existing-run", ["train", "--out", "{d}/run", "--steps", "10", "--quiet"], ("{d}/run/level0", "--resume"),
     {**RUN, "run/level0/checkpoint.pt": b"x"})

# -- the inverse model (inverse.pt) --
INV = {
    "missing": (None, "no inverse model"),
    "garbage": (b"junk", "not a readable inverse-model checkpoint"),
    "pickled": (torch_file(lambda d: {"format": "knot-inverse/1", "x": Payload(d / MARKER)}),
                "not a readable inverse-model checkpoint"),
    "format": (inverse_ckpt(format="knot-inverse/0"), "not a knot-inverse/1"),
    "encoding": (inverse_ckpt(enc_max_crossings=3), "encodes up to 3"),
    "no-hidden": (inverse_ckpt(hidden=None), "hidden None"),
    "hidden-huge": (inverse_ckpt(hidden=10**7), "hidden 10000000"),
    "layers-text": (inverse_ckpt(layers="3"), "layers '3'"),
    "weights": (inverse_ckpt(), "damaged"),
    "weights-type": (inverse_ckpt(state_dict=[1, 2]), "damaged"),
}
for kind, (content, why) in INV.items():
    files = {} if content is None else {"inv.pt": content}
    case(f"tie-inverse-{kind}", TIE[:3] + ["--executor", "inverse", "--policies", "{d}/inv.pt", "--out", "{d}/o"],
         ("{d}/inv.pt", why), files, payload=kind == "pickled")

# -- archives (.npz): knot archive, train --archive, skill-eval's archive_start.npz --
ARCHIVES = {
    "garbage": (b"PK\x03\x04junk", "not a knot archive"),
    "text": ("hello", "not a knot archive"),
    "truncated": (truncated(archive(), 300), "not a knot archive"),
    "npy": (npy(np.zeros(3)), "not a knot archive"),
    "no-cap": (archive(cap=None), "cap"),
    "pickled": (archive_payload, "not a knot archive"),
    "state-index": (archive(state_index=np.array([5])), "state_index"),
    "states-pdata": (archive(states=np.array(["1X2-"])), "bad P-data"),
    "cap-zero": (archive(cap=np.asarray(0)), "cap"),
    "snapshot-dim": (archive(snapshots=np.zeros((1, 7))), "snapshots"),
    "points-nan": (archive(points=np.full((1, 22, 3), np.nan)), "NaN"),
    "points-shape": (archive(points=np.zeros((2, 22, 3))), "points"),
    "seen": (archive(seen=np.ones(3, np.int64)), "seen"),
}
for kind, (content, why) in ARCHIVES.items():
    pl = kind == "pickled"
    case(f"archive-{kind}", ["archive", "{d}/a.npz"], ("{d}/a.npz", why), {"a.npz": content}, payload=pl)
    case(f"train-archive-{kind}", TRAIN + ["--archive", "{d}/a.npz"], ("{d}/a.npz", why), {"a.npz": content}, payload=pl)
    case(f"skill-eval-archive-{kind}", ["skill-eval", "--policies", "{d}/run"], ("{d}/run/level0/archive_start.npz", why),
         {**RUN, "run/level0/archive_start.npz": content}, payload=pl)
case("archive-empty-folder", ["archive", "{d}"], ("{d}", "no archive.npz"))
case("train-archive-missing", TRAIN + ["--archive", "{d}/nothing.npz"], ("{d}/nothing.npz", "no archive"))
case("train-level1-no-level0", TRAIN + ["--level", "1"], ("{d}/out/level0/archive.npz", "not found"))

# -- sweep files (YAML) --
SWEEPS = {
    "missing": (None, "no such sweep file"),
    "yaml": ("grid: [unclosed", "not valid YAML"),
    "latin-1": (LATIN1, "not UTF-8"),
    "deep": (nested(5000), "nested deeper"),
    "deep-mapping": ("a:\n" + "".join("  " * i + " b:\n" for i in range(1, 40)) + "  " * 40 + " 1\n", "nested deeper"),
    "tag": (lambda p, d: p.write_text(f"grid: !!python/object/apply:os.system ['touch {d / MARKER}']\n"),
            "not valid YAML"),
    "huge": (lambda p, d: p.write_text("# " + "x" * 2**21 + "\n"), "bytes"),
    "empty": ("", "empty"),
    "list": ("- 1\n- 2\n", "expected a mapping"),
    "unknown-key": (sweep(gird=1), "gird: unknown key"),
    "seed-negative": (sweep(**{"grid.seed": -1}), "grid.seed[0]"),
    "seed-repeated": (sweep(**{"grid.seed": [1, 1]}), "grid.seed: repeated"),
    "partition": (sweep(**{"grid.partition": "Z"}), "grid.partition[0]"),
    "steps-zero": (sweep(**{"train.steps": 0}), "train.steps"),
    "workers": (sweep(**{"train.workers": 1000}), "train.workers"),
    "eval-set": (sweep(**{"eval.set": "nope"}), "eval.set"),
    "eval-cap": (sweep(**{"eval.set": "overhand", "eval.cap": "-5m"}), "eval.cap"),
    "eval-workers": (sweep(**{"eval.set": "overhand", "eval.workers": 0}), "eval.workers"),
    "cpu": (sweep(**{"resources.cpu": 0}), "resources.cpu"),
    "name": (sweep(name="../x"), "name"),
    "max-time": (sweep(**{"train.max_time": "nan"}), "train.max_time"),
    "hidden": (sweep(**{"sac.hidden": []}), "sac.hidden"),
    "hidden-huge": (sweep(**{"sac.hidden": [100000, 100000]}), "sac: '100000,100000'"),
}
for kind, (content, why) in SWEEPS.items():
    files = {} if content is None else {"s.yaml": content}
    case(f"sweep-{kind}", ["sweep", "{d}/s.yaml", "--out", "{d}/out"], why if kind != "missing" else ("{d}/s.yaml", why),
         files, payload=kind == "tag")
# the sweep schema's named rewards, single runs, several eval sets and curve budgets; --results
for kind, (content, why) in {
    "rewards-incomplete": (sweep(**{"grid.rewards": {"paper": {"reward_goal": 1.0}}}), "grid.rewards.paper.reward_stay"),
    "rewards-beside": (sweep(**{"grid.rewards": {"p": {"reward_goal": 1, "reward_stay": 0, "reward_other": -1}},
                                "grid.reward_other": -1.0}), "grid.reward_other"),
    "single-run": (sweep(**{"train.single_run": ["Z"]}), "train.single_run[0]"),
    "eval-sets": (sweep(**{"eval.set": ["3-easy", "nope"]}), "eval.set[1]"),
    "max-curves": (sweep(**{"eval.set": "overhand", "eval.max_curves": "many"}), "eval.max_curves"),
    "skill-episodes": (sweep(**{"eval.set": "overhand", "eval.skill_episodes": -3}), "eval.skill_episodes"),
}.items():
    case(f"sweep-{kind}", ["sweep", "{d}/s.yaml", "--out", "{d}/out"], why, {"s.yaml": content})
case("sweep-results-file", ["sweep", "{d}/s.yaml", "--out", "{d}/out", "--results", "{d}/s.yaml"],
     ("--results", "is a file"), {"s.yaml": sweep()})
for v in ["nohost", "host:0", "host:99999", ":6379", "host:port"]:
    case(f"sweep-address[{v}]", ["sweep", "{d}/s.yaml", "--address", v, "--out", "{d}/out"], ("--address", v),
         {"s.yaml": sweep()})
    case(f"tie-address[{v}]", TIE + ["--address", v], ("--address", v))
    case(f"train-address[{v}]", TRAIN + ["--address", v], ("--address", v))
case("tie-address-refused", TIE + ["--workers", "1", "--address", "127.0.0.1:1"], "127.0.0.1:1")
# -- eval on Ray (--parallel, --address) and curve budgets (N or `paper`) --
for v in ["nohost", "host:0", "host:99999", ":6379", "host:port"]:
    case(f"eval-address[{v}]", EVAL + ["--address", v], ("--address", v))
case("eval-address-refused", EVAL + ["--address", "127.0.0.1:1"], "127.0.0.1:1")
for v in ["0", "-1", "abc", "1.5", ""]:
    case(f"eval-parallel[{v}]", EVAL + ["--parallel", v], ("--parallel", v))
case("eval-parallel-over-local", EVAL + ["--parallel", str(util.max_local_workers() + 1)], ("--parallel", "--address"))
for v in ["0", "-1", "abc", "1.5", "", "papers", "1e3", "99999999999"]:
    case(f"eval-max-curves[{v}]", EVAL + ["--max-curves", v], ("--max-curves", v))
    case(f"tie-max-curves[{v}]", TIE + ["--max-curves", v], ("--max-curves", v))

# -- test sets ($KNOT_TESTSETS) --
TESTSETS = {
    "missing": (None, "no such file"),
    "not-json": ("{", "not JSON"),
    "latin-1": (LATIN1, "not UTF-8"),
    "no-sets": (make_testsets(sets=None), "'sets'"),
    "set-not-list": (make_testsets(sets={"3-easy": "1U2-"}), "sets.3-easy"),
    "set-empty": (make_testsets(sets={"3-easy": []}), "sets.3-easy"),
    "goal-pdata": (make_testsets(sets={"3-easy": ["1X2-"]}), "sets.3-easy[0]"),
    "cap": (make_testsets(time_cap_minutes={"3-easy": -1}), "time_cap_minutes.3-easy"),
}
for kind, (content, why) in TESTSETS.items():
    files = {} if content is None else {"ts.json": content}
    case(f"eval-testsets-{kind}", EVAL[:2] + ["3-easy"] + EVAL[3:], ("{d}/ts.json", why), files,
         env={"KNOT_TESTSETS": "{d}/ts.json"})
case("eval-set-unknown", EVAL[:2] + ["nope"] + EVAL[3:], "unknown set 'nope'")
case("eval-folder-manifest", EVAL, ("{d}/out/runs/overhand/random/manifest.json", "not JSON"),
     {"out/runs/overhand/random/manifest.json": "{"})
case("eval-folder-manifest-fields", EVAL, ("{d}/out/runs/x/random/manifest.json", "not an eval manifest"),
     {"out/runs/x/random/manifest.json": json.dumps({"set": "x"})})
case("eval-policies", EVAL[:4] + ["skills", "--policies", "{d}/none"] + EVAL[5:], ("{d}/none", "no trained skills"))

# -- training settings --
for opt, v, why in [("--level", "-1", "--level"), ("--level", "11", "--level"), ("--steps", "0", "--steps"),
                    ("--partition", "X", "--partition"), ("--hidden", "abc", "--hidden"), ("--hidden", "0,0", "--hidden"),
                    ("--hidden", "99999,2", "--hidden"), ("--M", "0", "M=0"), ("--M", "1000", "M=1000"),
                    ("--n-envs", "0", "n_envs=0"), ("--random-frac", "2", "random_frac=2"), ("--explore", "segments", "explore="),
                    ("--reward-goal", "nan", "--reward-goal"), ("--reward-stay", "x", "--reward-stay"),
                    ("--gamma", "2", "gamma"), ("--buffer-capacity", "0", "buffer_capacity=0"),
                    ("--buffer-capacity", "1000000000", "buffer_capacity=1000000000"),
                    ("--batch-size", "0", "batch_size"), ("--actor-lr", "0", "actor_lr"), ("--tau", "5", "tau"),
                    ("--bf16-matmul", "maybe", "--bf16-matmul"), ("--eval-episodes", "0", "eval_episodes=0"),
                    ("--checkpoint-seconds", "0", "checkpoint_seconds"), ("--torch-threads", "99999", "torch_threads")]:
    case(f"train{opt}[{v}]", TRAIN + [opt, v], why)

# -- the other commands' own values --
for argv, why in [(["skill-eval", "--policies", "{d}", "--level", "-1"], "--level"),
                  (["skill-eval", "--policies", "{d}", "--episodes", "0"], "--episodes"),
                  (["skill-eval", "--policies", "{d}/nothing"], "--policies"),
                  (["skill-eval", "--policies", "{d}"], ("{d}", "no level 0 run")),
                  (["skill-eval", "--policies", "{d}/run", "--executor", "magic"], "--executor"),
                  (INVERSE[:2] + ["5"] + INVERSE[3:], "--samples"), (INVERSE + ["--epochs", "0"], "--epochs"),
                  (INVERSE[:2] + ["many"] + INVERSE[3:], "--samples"),
                  (["export-policies", "{d}", "{d}/dst"], ("{d}", "no trained skills")),
                  (["export-policies", "{d}/none", "{d}/dst"], "SRC"),
                  (["export-policies", "{d}/run", "{d}/dst"], ("{d}/dst", "--force")),
                  (["export-policies", "{d}/run", "{d}/dst", "--which", "worst"], "--which"),
                  (["archive", "{d}/none.npz"], "PATH"),
                  (["graph", "--max-crossings", "6"], "--max-crossings"), (["graph", "--max-crossings", "-1"], "--max-crossings"),
                  (["graph", "--max-crossings", "x"], "--max-crossings"), (["targets", "--bogus"], "--bogus"),
                  (["nosuchcommand"], "nosuchcommand"), (["bench", "sim", "--curves", "5"], "--curves"),
                  (["bench", "topology", "--seconds", "0"], "--seconds"), (["bench", "topology", "--seconds", "nan"], "--seconds"),
                  (["bench", "topology", "--seconds", "100"], "--seconds"), (["bench", "topology", "--seconds", "x"], "--seconds"),
                  (["bench", "sac", "--steps", "10"], "--steps"), (["bench", "sac", "--hidden", "0"], "--hidden"),
                  (["bench", "sac", "--hidden", "a,b"], "--hidden"), (["bench", "sac", "--hidden", "99999"], "--hidden"),
                  (["bench", "sac", "--hidden", ""], "--hidden"), (["bench", "sac", "--lr", "0"], "--lr"),
                  (["bench", "sac", "--lr", "nan"], "--lr"), (["bench", "sac", "--lr", "-1"], "--lr"),
                  (["bench", "sac", "--threads", "0"], "--threads"), (["bench", "nosuch"], "nosuch")]:
    files = {**RUN, "dst/x": "x"} if argv[:2] == ["export-policies", "{d}/run"] else (
        RUN if "{d}/run" in argv else {})
    case("cmd:" + " ".join(a.replace("{d}", "D") for a in argv), argv, why, files)


# ---------------------------------------------------------------------------------------------
# running a case
# ---------------------------------------------------------------------------------------------
def sub(x, d: Path):
    return x.replace("{d}", str(d)) if isinstance(x, str) else x


def build(c: Case, d: Path) -> None:
    for rel, content in c.files.items():
        path = d / rel
        path.parent.mkdir(parents=True, exist_ok=True)
        if callable(content):
            content(path, d)
        elif isinstance(content, bytes):
            path.write_bytes(content)
        else:
            path.write_text(content)


class Hang(BaseException):
    """A case ran past CASE_TIMEOUT_S (a BaseException, so that knot's safety net lets it through)."""


def _on_alarm(*_):
    raise Hang()


def run_in_process(c: Case, d: Path, monkeypatch, capsys):
    import knot

    monkeypatch.chdir(d)
    monkeypatch.setattr(sys, "argv", ["knot", *[sub(a, d) for a in c.argv]])
    monkeypatch.delenv("KNOT_TRACEBACK", raising=False)
    for k, v in c.env.items():
        monkeypatch.setenv(k, sub(v, d))
    old = signal.signal(signal.SIGALRM, _on_alarm)
    signal.alarm(CASE_TIMEOUT_S)
    code = None
    try:
        knot.main()
    except SystemExit as e:
        code = e.code
    except Hang:
        code = "hang"
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, old)
    out, err = capsys.readouterr()
    return code, out, err


@pytest.mark.parametrize("c", CASES, ids=[c.id for c in CASES])
def test_bad_input(c: Case, tmp_path, monkeypatch, capsys):
    d = tmp_path / "case"
    d.mkdir()
    build(c, d)
    code, out, err = run_in_process(c, d, monkeypatch, capsys)
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert code != "hang", f"no answer within {CASE_TIMEOUT_S} s"
    assert "Traceback" not in out + err, err
    assert code == 2, f"exit {code}: {err[-2000:]}"
    assert len(lines) == 1, err
    assert lines[0].startswith("error: "), lines
    for want in c.expect:
        assert sub(want, d) in lines[0], f"{sub(want, d)!r} not in {lines[0]!r}"
    if c.payload:
        assert not (d / MARKER).exists(), "a pickled payload was run"


def test_the_corpus_is_big_and_covers_every_command():
    assert len(CASES) >= 200
    assert len({c.id for c in CASES}) == len(CASES)
    commands = {c.argv[0] if c.argv[0] != "bench" else " ".join(c.argv[:2]) for c in CASES}
    assert {"targets", "show", "graph", "train", "skill-eval", "export-policies", "archive", "train-inverse", "tie",
            "replay", "eval", "sweep", "bench sim", "bench topology", "bench sac"} <= commands
    assert sum(c.payload for c in CASES) >= 8


# ---------------------------------------------------------------------------------------------
# the exit codes of runs that did not reach their goal, and of Ctrl-C
# ---------------------------------------------------------------------------------------------
def test_a_failed_tie_exits_3(tmp_path, monkeypatch, capsys):
    c = Case("tie-not-solved", ["tie", "--target", "figure8", "--executor", "random", "--budget", "0.5s",
                                "--workers", "1", "--out", "{d}/out", "--json"], ())
    code, out, err = run_in_process(c, tmp_path, monkeypatch, capsys)
    assert code == 3, err[-2000:]
    assert json.loads(out.strip().splitlines()[-1])["success"] is False
    assert "not solved" in out and (tmp_path / "out" / "trajectory.json").is_file()


def test_repeated_ties_into_the_default_folder_do_not_clobber_each_other(tmp_path, monkeypatch, capsys):
    c = Case("tie-default", ["tie", "--target", "unknot", "--executor", "random", "--budget", "5s", "--workers", "1"], ())
    for _ in range(3):
        code, out, err = run_in_process(c, tmp_path, monkeypatch, capsys)
        assert code == 0, err[-2000:]
    assert sorted(p.name for p in (tmp_path / "runs" / "tie").iterdir()) == [
        "unknot_random_s0", "unknot_random_s0-2", "unknot_random_s0-3"]


def test_an_eval_folder_left_by_an_empty_seed_list_still_reports(tmp_path):
    """Old runs of `knot eval --seeds ,` wrote a manifest with no seeds; the tables skip it."""
    import evaluate

    util.write_json(tmp_path / "runs" / "overhand" / "random" / "manifest.json",
                    {"set": "overhand", "column": "random", "cap_s": 60.0, "seeds": [], "goals": [["overhand", []]]})
    (tmp_path / "runs" / "overhand" / "random" / "g00_s0.json").write_text("{damaged")
    evaluate.check_folder(tmp_path)
    assert evaluate.write_reports(tmp_path) == {}


def test_an_internal_error_is_one_line_and_exit_1(tmp_path, monkeypatch, capsys):
    import knots

    def boom():
        raise RuntimeError("boom\nsecond line")

    monkeypatch.setattr(knots, "named_targets", boom)
    code, out, err = run_in_process(Case("targets", ["targets"], ()), tmp_path, monkeypatch, capsys)
    assert code == 1 and "Traceback" not in err
    assert err.strip() == "error: internal error: RuntimeError: boom (set KNOT_TRACEBACK=1 for the traceback)"


def test_ctrl_c_in_train_exits_130_with_a_line_on_resuming(tmp_path):
    out = tmp_path / "run"
    args = [sys.executable, "-m", "knot", "train", "--steps", "100000", "--n-envs", "2", "--level0-variants", "4",
            "--hidden", "32,32", "--eval-every", "0", "--quiet", "--out", str(out)]
    p = subprocess.Popen(args, cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                         env={**os.environ, "PYTHONPATH": str(ROOT)})
    t0 = time.monotonic()
    while not (out / "level0" / "config.json").exists():
        assert p.poll() is None and time.monotonic() - t0 < 120, p.communicate()[1][-2000:]
        time.sleep(0.2)
    time.sleep(1.0)  # into the training loop
    p.send_signal(signal.SIGINT)
    stdout, stderr = p.communicate(timeout=120)
    assert p.returncode == 130, stderr[-2000:]
    assert "Traceback" not in stderr
    assert "--resume" in stderr.strip().splitlines()[-1]
    assert (out / "level0" / "checkpoint.pt").is_file()


# ---------------------------------------------------------------------------------------------
# counting, for the before/after table
# ---------------------------------------------------------------------------------------------
def classify(code, out: str, err: str, c: Case, d: Path) -> str:
    lines = [ln for ln in err.splitlines() if ln.strip()]
    if code == "hang":
        return "hangs"
    if "Traceback" in out + err:
        return "tracebacks"
    if code == 0:
        return "exit 0"
    if code != 2:
        return "other exit codes"
    if len(lines) != 1:
        return "multi-line messages"
    if not all(sub(w, d) in lines[0] for w in c.expect):
        return "unnamed (exit 2, one line)"
    return "ok"


def run_subprocess(c: Case, command: str, timeout_s: float) -> str:
    """One case as a subprocess of `command` (a shell command line), classified."""
    import tempfile

    with tempfile.TemporaryDirectory(prefix="knot-bad-") as tmp:
        d = Path(tmp)
        build(c, d)
        line = f"{command} {shlex.join(sub(a, d) for a in c.argv)}"
        env = {**os.environ, **{k: sub(v, d) for k, v in c.env.items()}}
        env.pop("KNOT_TRACEBACK", None)
        try:
            p = subprocess.Popen(["bash", "-c", line], cwd=d, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                 text=True, errors="replace", start_new_session=True)
        except OSError as e:
            return f"not runnable ({e.strerror})"
        try:
            out, err = p.communicate(timeout=timeout_s)
            code = p.returncode
        except subprocess.TimeoutExpired:
            os.killpg(p.pid, signal.SIGKILL)
            out, err = p.communicate()
            code = "hang"
        try:
            os.killpg(p.pid, signal.SIGKILL)  # workers a finished run left behind
        except ProcessLookupError:
            pass
        kind = classify(code, out, err, c, d)
        return "payload run" if c.payload and (d / MARKER).exists() else kind


def count(command: str, log_path: str | None = None, timeout_s: float = 20.0) -> dict:
    """Every case against `command`; with `log_path`, each result is appended there as it comes
    and the cases already logged are not run again (a long count can be resumed)."""
    from collections import Counter

    done = {}
    if log_path and Path(log_path).is_file():
        done = {r["id"]: r["kind"] for r in map(json.loads, Path(log_path).read_text().splitlines()) if r}
    tally, examples = Counter(), {}
    for i, c in enumerate(CASES):
        kind = done.get(c.id) or run_subprocess(c, command, timeout_s)
        if log_path and c.id not in done:
            with open(log_path, "a") as f:
                f.write(json.dumps({"id": c.id, "kind": kind}) + "\n")
        tally[kind] += 1
        examples.setdefault(kind, []).append(c.id)
        print(f"[{i + 1}/{len(CASES)}] {c.id}: {kind}", file=sys.stderr, flush=True)
    return {"command": command, "cases": len(CASES), "counts": dict(tally), "examples": examples}


if __name__ == "__main__":
    if len(sys.argv) in (3, 4) and sys.argv[1] == "--count":
        res = count(sys.argv[2], sys.argv[3] if len(sys.argv) == 4 else None)
        order = ["tracebacks", "exit 0", "hangs", "multi-line messages", "unnamed (exit 2, one line)",
                 "other exit codes", "payload run", "ok"]
        print(f"{res['command']}: {res['cases']} cases")
        for k in order:
            print(f"  {k:28s} {res['counts'].get(k, 0)}")
        print(json.dumps(res))
    else:
        sys.exit(f"usage: python {sys.argv[0]} --count 'COMMAND LINE' [RESULTS.jsonl]")
