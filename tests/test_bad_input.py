"""Bad input never gives a traceback: the corpus.

Every case is a command line (and the files it reads) that knot must refuse before any work
starts: exit code 2, exactly one line on stderr, which names the value or the file and says what is
wrong with it, and no traceback anywhere, and no file changed outside --out (a snapshot of the
case's folder, with a victim folder that links point into, before and after). The cases run in this
process (`knot.main()` with a patched sys.argv), each under a time limit, so that a hang fails too:
FIFOs, devices, sockets and folders where a file belongs, oversized (sparse) files, zip bombs, names
that would leave --out, numbers out of range. Files that carry a pickled
payload (a .npy, a .pt, a YAML tag) would create the file PWNED if they were ever run; the test
checks that they are refused and that it does not exist.

Also here: a tie that does not reach its goal exits 3; Ctrl-C in `knot train` exits 130 with a
line saying how to resume; outputs that are devices, FIFOs, stdout or links are written through or
followed, never replaced; rich markup in paths is printed as given; a full disk, /dev/full, a closed
or a broken stdout exit 4 with one line and no partial file.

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
import stat
import subprocess
import sys
import tempfile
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
                    ("--n-envs", "0", "n_envs=0"), ("--random-frac", "2", "random_frac=2"), ("--action-space", "segments", "action space"),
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


# -- hostile files: a FIFO, a device, a socket or a folder where a regular file belongs; links to
#    devices; files too big. Each is refused by its stat before any open, so nothing hangs --
def fifo(path, d):
    os.mkfifo(path)


def socket_file(path, d):
    os.mknod(path, stat.S_IFSOCK | 0o600)


def link_to(target):
    """A symbolic link to `target` ({d}: the case's folder, {v}: its victim folder)."""
    return lambda path, d: os.symlink(sub(target, d), path)


def oversize(nbytes):
    """A sparse file of `nbytes` (no disk used)."""
    def make(path, d):
        with open(path, "wb") as f:
            f.truncate(nbytes)
    return make


SPECIAL = {"fifo": (fifo, "FIFO"), "dev-zero": (link_to("/dev/zero"), "character device"),
           "dev-null": (link_to("/dev/null"), "character device"), "socket": (socket_file, "socket"),
           "link-to-fifo": (lambda p, d: (os.mkfifo(d / "fifo.real"), os.symlink(d / "fifo.real", p)), "FIFO")}
SITES = {  # where knot reads a file: (argv, the file under {d}, other files)
    "replay": (["replay", "{d}/t.json"], "t.json", {}),
    "show-points": (["show", "--points", "{d}/p.npy"], "p.npy", {}),
    "tie-agent": (TIE[:-2] + ["--executor", "skills", "--policies", "{d}/run", "--out", "{d}/o"], "run/level0/best/G0.pt",
                  RUN),
    "export-agent": (["export-policies", "{d}/run", "{d}/dst"], "run/level0/best/G0.pt", RUN),
    "tie-inverse": (TIE[:3] + ["--executor", "inverse", "--policies", "{d}/inv.pt", "--out", "{d}/o"], "inv.pt", {}),
    "archive": (["archive", "{d}/a.npz"], "a.npz", {}),
    "train-archive": (TRAIN + ["--archive", "{d}/a.npz"], "a.npz", {}),
    "sweep": (["sweep", "{d}/s.yaml", "--out", "{d}/out"], "s.yaml", {}),
    "testsets": (EVAL[:2] + ["3-easy"] + EVAL[3:], "ts.json", {}),
    "eval-manifest": (EVAL, "out/runs/overhand/random/manifest.json", {}),
    "train-resume-checkpoint": (["train", "--out", "{d}/run", "--resume", "--steps", "10", "--quiet"],
                                "run/level0/checkpoint.pt", RUN),
    "skill-eval-goals": (["skill-eval", "--policies", "{d}/run"], "run/level0/goals.npz", RUN),
    "train-recipe": (TRAIN + ["--config", "{d}/r.yaml"], "r.yaml", {}),
}
INSIDE_OUT = {"eval-manifest", "train-resume-checkpoint"}  # a link there leads out of --out: refused as such
for site, (argv, rel, base) in SITES.items():
    env = {"KNOT_TESTSETS": "{d}/ts.json"} if site == "testsets" else {}
    for kind, (make, why) in SPECIAL.items():
        why = "symbolic link" if site in INSIDE_OUT and kind in ("dev-zero", "dev-null", "link-to-fifo") else why
        case(f"{site}-{kind}", argv, ("{d}/" + rel, why), {**base, rel: make}, env=env)
    case(f"{site}-is-a-folder", argv, ("{d}/" + rel, "no inverse model" if site == "tie-inverse" else "folder"), {**{k: v for k, v in base.items() if k != rel}, rel + "/x": "x"},
         env=env)
for site, rel, nbytes, argv, base in [
        ("replay", "t.json", 65 * 2**20, SITES["replay"][0], {}), ("show-points", "p.npy", 2**21, SITES["show-points"][0], {}),
        ("sweep", "s.yaml", 2**21, SITES["sweep"][0], {}), ("tie-config", "run/level0/config.json", 2**21, SITES["tie-agent"][0], RUN),
        ("testsets", "ts.json", 17 * 2**20, SITES["testsets"][0], {}),
        ("eval-manifest", "out/runs/overhand/random/manifest.json", 65 * 2**20, EVAL, {})]:
    env = {"KNOT_TESTSETS": "{d}/ts.json"} if site == "testsets" else {}
    case(f"{site}-sparse-oversize", argv, ("{d}/" + rel, "bytes"), {**base, rel: oversize(nbytes)}, env=env)
for arg in ["/dev/zero", "/dev/null", "/dev/stdin", "/proc/self/fd/0"]:
    case(f"replay-arg[{arg}]", ["replay", arg], (arg, "not a trajectory"))
    case(f"show-points-arg[{arg}]", ["show", "--points", arg], (arg, "not a points file"))
    case(f"archive-arg[{arg}]", ["archive", arg], arg)
    case(f"sweep-arg[{arg}]", ["sweep", arg, "--out", "{d}/out"], (arg, "not a sweep file"))
case("testsets-env-dev-zero", EVAL, ("/dev/zero", "test-set file"), env={"KNOT_TESTSETS": "/dev/zero"})

# -- outputs that are not regular files: refused (a folder, a socket, a FIFO with no reader), never replaced --
for kind, make, why in [("socket", socket_file, "socket"), ("fifo-no-reader", fifo, "no reader")]:
    case(f"replay-points-out-{kind}", ["replay", "{d}/t.json", "--points-out", "{d}/p.npy"], ("{d}/p.npy", why),
         {"t.json": trajectory(), "p.npy": make})
case("eval-report-fifo", EVAL, ("{d}/out/table.md", "FIFO"), {"out/table.md": fifo})
case("show-png-socket", ["show", "--pdata", "1U2-_2O1-", "--png", "{d}/x.png"], ("{d}/x.png", "socket"),
     {"x.png": socket_file})
case("show-png-fifo-no-reader", ["show", "--pdata", "1U2-_2O1-", "--png", "{d}/x.png"], ("{d}/x.png", "no reader"),
     {"x.png": fifo})
case("replay-points-out-stdout-and-json", ["replay", "{d}/t.json", "--points-out", "-", "--json"], "--json",
     {"t.json": trajectory()})
EXPORTED = {"dst/level0/config.json": config(), "dst/level0/best/G0.pt": SHIPPED_AGENT.read_bytes()}
for kind, files, bad in [
        ("level-link", {"victim/best/precious.pt": b"x", "dst/MANIFEST.json": "{}", "dst/level0": link_to("{v}")},
         "{d}/dst/level0"),
        ("best-link", {"dst/level0/config.json": config(), "dst/level0/best": link_to("{v}")}, "{d}/dst/level0/best"),
        ("agent-link", {**EXPORTED, "dst/level0/best/G0.pt": link_to("{v}/precious.pt")}, "{d}/dst/level0/best/G0.pt"),
        ("stale-link", {**EXPORTED, "dst/level0/best/G9.pt": link_to("{v}/precious.pt")}, "{d}/dst/level0/best/G9.pt"),
        ("manifest-link", {**EXPORTED, "dst/MANIFEST.json": link_to("{v}/precious.pt")}, "{d}/dst/MANIFEST.json"),
        ("dst-link", {"dst": link_to("{v}")}, "{d}/dst")]:
    case(f"export-force-{kind}", ["export-policies", "{d}/run", "{d}/dst", "--force"], (bad, "symbolic link"),
         {**RUN, **files})

# -- names that become path components: a safe pattern, and never outside --out --
BAD_NAMES = {"dotdot": "..", "dot": ".", "up": "../../../../victim", "up-victim": "../../victim", "slash": "a/b",
             "absolute": "/tmp/x", "newline": "x\ny", "trailing-newline": "x\n", "empty": "", "hidden": ".x",
             "space": "a b", "long": "x" * 101, "nul": "a\u0000b", "markup": "a[/x]", "tab": "a\tb", "unicode": "\u00e9t\u00e9"}
for kind, name in BAD_NAMES.items():
    case(f"testsets-set-name-{kind}", EVAL[:2] + ["3-easy"] + EVAL[3:], ("{d}/ts.json", "set name"),
         {"ts.json": make_testsets(sets={**SHIPPED_TESTSETS["sets"], name: ["1U2-_2O1-"]})},
         env={"KNOT_TESTSETS": "{d}/ts.json"})
    case(f"sweep-name-{kind}", ["sweep", "{d}/s.yaml", "--out", "{d}/out"], "name", {"s.yaml": sweep(name=name)})
for kind in ("dotdot", "up", "newline", "slash"):
    case(f"testsets-cap-name-{kind}", EVAL[:2] + ["3-easy"] + EVAL[3:], ("{d}/ts.json", "set name"),
         {"ts.json": make_testsets(time_cap_minutes={BAD_NAMES[kind]: 5})}, env={"KNOT_TESTSETS": "{d}/ts.json"})
    case(f"sweep-reward-name-{kind}", ["sweep", "{d}/s.yaml", "--out", "{d}/out"], "grid.rewards",
         {"s.yaml": sweep(**{"grid.rewards": {BAD_NAMES[kind]: {"reward_goal": 1, "reward_stay": 0, "reward_other": -1}}})})
case("eval-runs-link-outside", EVAL, ("outside --out", "{d}/out"), {"out/runs": link_to("{v}")})
LONG = "x" * 256
for name, argv in [("tie", TIE), ("eval", EVAL), ("train", TRAIN), ("train-inverse", INVERSE)]:
    long_out = [a.replace("{d}/out", "{d}/" + LONG) for a in argv]
    case(f"{name}-out-name-too-long", long_out, ("--out", "255"))
case("sweep-out-name-too-long", ["sweep", "{d}/s.yaml", "--out", "{d}/" + LONG], ("--out", "255"), {"s.yaml": sweep()})
case("replay-name-too-long", ["replay", "{d}/" + LONG], "255 bytes")
case("show-png-name-too-long", ["show", "--pdata", "1U2-_2O1-", "--png", "{d}/" + LONG + ".png"], "255")
case("replay-points-out-name-too-long", ["replay", "{d}/t.json", "--points-out", "{d}/" + LONG], "255",
     {"t.json": trajectory()})

# -- numbers read from files, range-checked as their command-line options are --
BIG = "1" * 401
for kind, text, why in [
        ("int-401-digits-dx", trajectory().replace('"curve": [3, 0.1', f'"curve": [3, {BIG}'), "401 digits"),
        ("int-401-digits-link", trajectory().replace('"curve": [3,', f'"curve": [{BIG},'), "401 digits"),
        ("physics-int-401-digits", trajectory(physics={"iterations": 7}).replace(": 7}", f": {BIG}}}"), "401 digits"),
        ("physics-block-overlap", trajectory(physics={"block_overlap": 1e300}), "physics.block_overlap"),
        ("physics-block-overlap-negative", trajectory(physics={"block_overlap": -0.001}), "physics.block_overlap"),
        ("physics-crawl", trajectory(physics={"hand_speed": 0.01, "lower_speed": 0.005}), "solver work"),
        ("physics-fine-steps", trajectory(physics={"timestep": 0.0001, "iterations": 300}), "solver work"),
        ("physics-settle", trajectory(physics={"settle_cap_steps": 100000, "hold_cap_steps": 6000, "timestep": 0.001}),
         "solver work"),
        ("physics-int-float", trajectory(physics={"iterations": 30.5}), "physics.iterations"),
        ("physics-huge-float", trajectory(physics={"timestep": 1e308}), "physics.timestep"),
        ("curve-1e308", trajectory(steps=[{"curve": [3, 1e308, 0, 0.03]}]), "dx="),
        ("curve-inf", trajectory(steps=[{"curve": [3, 0, 0, 0.03]}]).replace("0.03", "Infinity"), "z_max=inf")]:
    case(f"replay-{kind}", ["replay", "{d}/t.json"], ("{d}/t.json", why), {"t.json": text})
for kind, text, why in [
        ("cap-1e308", make_testsets(time_cap_minutes={"3-easy": 1e308}), "time_cap_minutes.3-easy"),
        ("cap-401-digits", make_testsets(time_cap_minutes={"3-easy": 5}).replace('"3-easy": 5', f'"3-easy": {BIG}'),
         "401 digits"),
        ("cap-nan", make_testsets(time_cap_minutes={"3-easy": 5}).replace('"3-easy": 5', '"3-easy": NaN'),
         "time_cap_minutes.3-easy"),
        ("cap-bool", make_testsets(time_cap_minutes={"3-easy": True}), "time_cap_minutes.3-easy"),
        ("goal-5-crossings", make_testsets(sets={"3-easy": ["1U2-_2O1-_3U4-_4O3-_5U6-_6O5-_7U8-_8O7-_9U10-_10O9-"]}),
         "planner plans up to 4"),
        ("goal-number", make_testsets(sets={"3-easy": [5]}), "sets.3-easy[0]"),
        ("too-many-goals", make_testsets(sets={"3-easy": ["1U2-_2O1-"] * 1001}), "sets.3-easy"),
        ("sets-list", make_testsets(sets=[1, 2]), "'sets'")]:
    case(f"testsets-{kind}", EVAL[:2] + ["3-easy"] + EVAL[3:], ("{d}/ts.json", why), {"ts.json": text},
         env={"KNOT_TESTSETS": "{d}/ts.json"})
for kind, over, why in [("seed-2-70", {"grid.seed": 2**70}, "grid.seed[0]"), ("seed-2-32", {"grid.seed": 2**32}, "grid.seed[0]"),
                        ("M-1000", {"grid.M": 1000}, "grid.M[0]"), ("cpu-1e300", {"resources.cpu": 1e300}, "resources.cpu"),
                        ("cpu-nan", {"resources.cpu": float("nan")}, "resources.cpu"),
                        ("cpu-1000", {"resources.cpu": 1000}, "resources.cpu"),
                        ("trials-200000", {"grid.seed": list(range(2000)), "grid.M": list(range(1, 101))}, "200,000 trials"),
                        ("trials-10001", {"grid.seed": list(range(10001))}, "10,001 trials"),
                        ("steps-2-70", {"train.steps": 2**70}, "train.steps"),
                        ("max-time-1e308", {"train.max_time": "1e308s"}, "train.max_time"),
                        ("eval-cap-huge", {"eval.set": "overhand", "eval.cap": "99999h"}, "eval.cap")]:
    case(f"sweep-{kind}", ["sweep", "{d}/s.yaml", "--out", "{d}/out"], why, {"s.yaml": sweep(**over)})
for v in ["745h", "1e9s", "999999h", "43201m"]:
    case(f"tie-budget-over-30-days[{v}]", TIE + ["--budget", v], ("--budget", "30 days"))
    case(f"eval-cap-over-30-days[{v}]", EVAL + ["--cap", v], ("--cap", "30 days"))


def _rng_state():
    return json.dumps(np.random.default_rng(0).bit_generator.state)


def checkpoint(**over):
    """A knot-skills-train-v1 checkpoint of partition C level 0 whose fields up to `best` are sound."""
    base = {"format": "knot-skills-train-v1", "partition": "C", "level": 0, "step": 10, "episodes": 1, "invalid": 0,
            "eval_curves": 0, "elapsed": 1.0, "rng": _rng_state(), "best": {}}
    return torch_file(lambda d: {**base, **over})


for kind, over, why in [("step-10-30", {"step": 10**30}, "step"), ("step-negative", {"step": -1}, "step"),
                        ("step-float", {"step": 10.5}, "step"), ("step-bool", {"step": True}, "step"),
                        ("step-text", {"step": "10"}, "step"), ("episodes-10-30", {"episodes": 10**30}, "episodes"),
                        ("eval-curves-negative", {"eval_curves": -5}, "eval_curves"),
                        ("elapsed-nan", {"elapsed": float("nan")}, "elapsed"), ("elapsed-inf", {"elapsed": float("inf")}, "elapsed"),
                        ("elapsed-negative", {"elapsed": -1.0}, "elapsed"), ("elapsed-text", {"elapsed": "1"}, "elapsed"),
                        ("best-text-nan", {"best": {"G0": "nan"}}, "best.G0"), ("best-nan", {"best": {"G0": float("nan")}}, "best.G0"),
                        ("best-1e300", {"best": {"G0": 1e300}}, "best.G0"), ("best-list", {"best": {"G0": [1]}}, "best.G0")]:
    case(f"train-resume-checkpoint-{kind}", ["train", "--out", "{d}/run", "--resume", "--steps", "10", "--quiet"],
         ("{d}/run/level0/checkpoint.pt", why), {**RUN, "run/level0/checkpoint.pt": checkpoint(**over)})


def nan_actor(path, d):
    import torch

    sd = torch.load(SHIPPED_AGENT, weights_only=True)
    first = next(iter(sd["actor"]))
    sd["actor"][first] = torch.full_like(sd["actor"][first], float("nan"))
    torch.save(sd, path)


case("tie-agent-nan-weights", SITES["tie-agent"][0], ("{d}/run/level0/best/G0.pt", "NaN or inf weights"),
     {**RUN, "run/level0/best/G0.pt": nan_actor})
case("export-agent-nan-weights", SITES["export-agent"][0], ("{d}/run/level0/best/G0.pt", "NaN or inf weights"),
     {**RUN, "run/level0/best/G0.pt": nan_actor})


# -- goal sets (goals.npz of a shipped level, read by skill-eval): types, values, zip bombs --
def goals_npz(**over):
    arrays = {"snapshots": np.zeros((1, 93)), "points": np.zeros((1, 22, 3)), "src": np.array([""]),
              "move_index": np.zeros(1, np.int64), "target": np.array(["1U2-_2O1-"])}
    arrays.update(over)
    return npz(**{k: v for k, v in arrays.items() if v is not None})


def zip_bomb(path, d):
    """A small .npz whose member declares 4 GiB unpacked (the central directory says so)."""
    goals_npz()(path, d)
    data = bytearray(path.read_bytes())
    at = data.rfind(b"PK\x01\x02")  # the last member's central-directory entry
    while at >= 0:
        data[at + 24:at + 28] = (0xFFFFFFF0).to_bytes(4, "little")  # its uncompressed size
        at = data.rfind(b"PK\x01\x02", 0, at)
    path.write_bytes(bytes(data))


for kind, content, why in [
        ("strings", goals_npz(points=np.array([["a"] * 3] * 22)[None]), "wrong types"),
        ("points-1e300", goals_npz(points=np.full((1, 22, 3), 1e300)), "far outside"),
        ("snapshots-1e300", goals_npz(snapshots=np.full((1, 93), 1e300)), "far outside"),
        ("src-numbers", goals_npz(src=np.zeros(1)), "wrong types"),
        ("zip-bomb", zip_bomb, "unpack to"),
        ("missing-key", goals_npz(target=None), "not a knot goal set"),
        ("pickled", lambda p, d: archive_payload(p, d), "not a knot goal set")]:
    case(f"skill-eval-goals-{kind}", ["skill-eval", "--policies", "{d}/run"], ("{d}/run/level0/goals.npz", why),
         {**RUN, "run/level0/goals.npz": content}, payload=kind == "pickled")
case("archive-zip-bomb", ["archive", "{d}/a.npz"], ("{d}/a.npz", "unpack to"), {"a.npz": zip_bomb})

# -- points files with huge coordinates: one line naming the file, no numpy warnings --
for kind, arr in [("1e300", np.full((22, 3), 1e300)), ("1e7", np.full((22, 3), 1e7) * np.arange(22)[:, None]),
                  ("int64-max", np.full((22, 3), 2**62, np.int64)), ("float16-inf", np.full((22, 3), np.inf, np.float16))]:
    case(f"show-points-huge-{kind}", ["show", "--points", "{d}/p.npy"], ("{d}/p.npy",), {"p.npy": npy(arr)})

# -- a link planted inside --out that leads out of it: refused before any work, never written through --
for kind, argv, rel, base in [
        ("eval-table-md", EVAL, "out/table.md", {}), ("eval-table-json", EVAL, "out/table.json", {}),
        ("eval-anytime", EVAL, "out/anytime_overhand.png", {}),
        ("eval-record", EVAL, "out/runs/overhand/random+scored/cap600s/g00_s0.json", {}),
        ("train-resume-metrics", ["train", "--out", "{d}/run", "--resume", "--steps", "10", "--quiet"],
         "run/level0/metrics.jsonl", {**RUN, "run/level0/checkpoint.pt": b"x"}),
        ("train-resume-checkpoint", ["train", "--out", "{d}/run", "--resume", "--steps", "10", "--quiet"],
         "run/level0/checkpoint.pt", RUN),
        ("train-resume-archive", ["train", "--out", "{d}/run", "--resume", "--steps", "10", "--quiet"],
         "run/level0/archive.npz", {**RUN, "run/level0/checkpoint.pt": b"x"}),
        ("tie-force", TIE + ["--force"], "out/trajectory.json", {})]:
    for target in ("{v}/notes.txt", "{v}/new.txt"):  # a file there, and a name not yet written
        case(f"out-link-{kind}[{target.split('/')[-1]}]", argv, ("{d}/" + rel, "symbolic link", "outside"),
             {**base, rel: link_to(target)})

# -- numbers that had no range check: refused as the option that sets them --
for opt, v, why in [("--level0-variants", "-1", "level0_variants"), ("--level0-variants", "-3", "level0_variants"),
                    ("--archive-max-crossings", "-1", "archive_max_crossings"), ("--eval-every", "-1", "eval_every"),
                    ("--log-seconds", "-1", "log_seconds"), ("--log-seconds", "1e9", "log_seconds"),
                    ("--random-steps", "-1", "random_steps"), ("--prior-curves", "-1", "prior_curves"),
                    ("--prior-ratio", "1.5", "prior_ratio"), ("--bc-steps", "-1", "bc_steps"),
                    ("--log-std-min", "3", "log_std_min"), ("--n-critics", "100000", "n_critics"),
                    ("--batch-size", "99999999", "batch_size")]:
    case(f"train{opt}[{v}]", TRAIN + [opt, v], why)
for cmd, argv in [("eval", EVAL), ("tie", TIE), ("train", TRAIN)]:
    case(f"{cmd}-out-empty", argv + ["--out", ""], "--out ''")

GOOD_MANIFEST = {"set": "overhand", "column": "random", "cap_s": 600.0, "max_curves": None, "seeds": [0],
                 "goals": [["overhand", ["1: U 2 -\n2: O 3 -\n3: U 1 -"]]]}
for kind, over in [("cap-infinity", {"cap_s": float("inf")}), ("cap-huge", {"cap_s": 1e300}),
                   ("goals-numbers", {"goals": [1, 2, 3]}), ("goals-code-numbers", {"goals": [["x", [1]]]}),
                   ("seeds-negative", {"seeds": [-5]}), ("seeds-huge", {"seeds": [2**40]}),
                   ("max-curves-huge", {"max_curves": 10**15})]:
    case(f"eval-manifest-{kind}", EVAL, ("{d}/out/runs/overhand/random/manifest.json", "not an eval manifest"),
         {"out/runs/overhand/random/manifest.json": json.dumps({**GOOD_MANIFEST, **over})})
case("archive-seen-negative", ["archive", "{d}/a.npz"], ("{d}/a.npz", "seen"), {"a.npz": archive(seen=-np.ones(1, np.int64))})
for depth in (100, 2500):
    case(f"train-recipe-nested-{depth}", TRAIN + ["--config", "{d}/r.yaml"], ("{d}/r.yaml", "nested"),
         {"r.yaml": "train: " + nested(depth)})
case("train-recipe-level-11", TRAIN + ["--config", "{d}/r.yaml"], ("{d}/r.yaml", "level"),
     {"r.yaml": "partition: C\nlevel: 11\n"})
case("train-recipe-alias-bomb", TRAIN + ["--config", "{d}/r.yaml"], ("{d}/r.yaml",),
     {"r.yaml": "a: &a [x, x, x, x, x, x, x, x, x]\n" + "".join(
         f"{c}: &{c} [*{p}, *{p}, *{p}, *{p}, *{p}, *{p}, *{p}, *{p}, *{p}]\n" for p, c in zip("abcdefgh", "bcdefghi"))})
case("replay-newline-in-name", ["replay", "{d}/a\nb.json"], "a\\nb.json")
if not os.environ.get("RAY_ADDRESS") and not (Path(tempfile.gettempdir()) / "ray" / "ray_current_cluster").exists():
    case("eval-address-auto-no-ray", EVAL + ["--address", "auto"], ("auto", "no running Ray instance"))
    case("sweep-address-auto-no-ray", ["sweep", "{d}/s.yaml", "--address", "auto", "--out", "{d}/out"],
         ("auto", "no running Ray instance"), {"s.yaml": sweep()})
case("sweep-address-refused", ["sweep", "{d}/s.yaml", "--address", "127.0.0.1:1", "--out", "{d}/out"], "127.0.0.1:1",
     {"s.yaml": sweep()})
case("eval-anytime-is-a-folder", EVAL, ("{d}/out/anytime_overhand.png", "folder"), {"out/anytime_overhand.png/x": "x"})
case("eval-table-md-is-a-folder", EVAL, ("{d}/out/table.md", "folder"), {"out/table.md/x": "x"})

# -- the third held-out pass: --out under a broken link or a loop, careless outputs that would
#    destroy their input, unbounded sizes, damaged npz members, NaN weights --
for kind, make in [("broken", link_to("{d}/nowhere")), ("loop", lambda p, d: os.symlink(p, p))]:
    for cmd, argv in [("tie", TIE), ("train", TRAIN), ("train-inverse", INVERSE), ("eval", EVAL)]:
        case(f"{cmd}-out-under-{kind}-link", [a.replace("{d}/out", "{d}/l/sub") for a in argv],
             ("{d}/l", "broken symbolic link"), {"l": make})
    case(f"export-dst-under-{kind}-link", ["export-policies", "{d}/run", "{d}/l/sub"], ("{d}/l", "broken symbolic link"),
         {**RUN, "l": make})
case("train-buffer-capacity-too-big", TRAIN + ["--buffer-capacity", "100000000"], "buffer_capacity")
case("train-recipe-hidden-too-wide", TRAIN + ["--config", "{d}/r.yaml"], ("{d}/r.yaml", "hidden"),
     {"r.yaml": "sac:\n  hidden: [100000, 100000]\n"})
case("train-recipe-hidden-too-deep", TRAIN + ["--config", "{d}/r.yaml"], ("{d}/r.yaml", "hidden"),
     {"r.yaml": "sac:\n  hidden: [" + ", ".join(["8"] * 17) + "]\n"})
MANY = "_".join(f"{2 * i + 1}U{2 * i + 2}-_{2 * i + 2}O{2 * i + 1}-" for i in range(25))  # 50 passages: 25 crossings
case("show-png-50-crossings", ["show", "--pdata", MANY.replace("-", "+") + "_" + "_".join(
    f"{2 * i + 51}U{2 * i + 52}-_{2 * i + 52}O{2 * i + 51}-" for i in range(25)), "--png", "{d}/x.png"], ("50 crossings", "--png"))
case("show-png-stdout-and-json", ["show", "--pdata", "1U2-_2O1-", "--png", "-", "--json"], ("--png -", "--json"))
case("show-png-is-the-points-file", ["show", "--points", "{d}/p.npy", "--png", "{d}/p.npy"], ("{d}/p.npy", "--points"),
     {"p.npy": npy(np.zeros((22, 3)))})
case("replay-points-out-is-the-trajectory", ["replay", "{d}/t.json", "--points-out", "{d}/t.json"],
     ("{d}/t.json", "trajectory itself"), {"t.json": trajectory()})
for kind, dst in [("same", "{d}/run"), ("inside", "{d}/run/level0/best"), ("level", "{d}/run/level0")]:
    case(f"export-dst-{kind}-src", ["export-policies", "{d}/run", dst, "--force"], ("DST", "SRC"), RUN)
# -- --force clears no input of the run, and no folder reached through a link (every file must survive) --
LEVEL0 = {"out/level0/junk.txt": "x"}
case("train-force-archive-inside", TRAIN + ["--force", "--archive", "{d}/out/level0/a.npz"],
     ("--archive {d}/out/level0/a.npz", "--force would clear"), {**LEVEL0, "out/level0/a.npz": archive()})
case("train-force-config-inside", TRAIN + ["--force", "--config", "{d}/out/level0/r.yaml"],
     ("--config {d}/out/level0/r.yaml", "--force would clear"), {**LEVEL0, "out/level0/r.yaml": "partition: C\nlevel: 0\n"})
case("train-force-out-link", TRAIN + ["--force"], ("{d}/out", "symbolic link"),
     {"out": link_to("{d}/elsewhere"), "elsewhere/level0/a.txt": "keep"})
case("train-force-level-link", TRAIN + ["--force"], ("{d}/out/level0", "symbolic link"),
     {"out/level0": link_to("{d}/elsewhere"), "elsewhere/a.txt": "keep"})
for kind, policies, files in [("inside", "{d}/out/run", {f"out/{k}": v for k, v in RUN.items()}),
                              ("is-out", "{d}/out", {f"out/{k[4:]}": v for k, v in RUN.items()}),
                              ("holds-out", "{d}", {**RUN, "out/x.txt": "x"})]:
    case(f"tie-force-policies-{kind}", TIE + ["--force", "--policies", policies], (f"--policies {policies}", "--force"),
         files)
case("replay-physics-empty-list", ["replay", "{d}/t.json"], ("{d}/t.json", "physics"), {"t.json": trajectory(physics=[])})
case("replay-physics-text", ["replay", "{d}/t.json"], ("{d}/t.json", "physics"), {"t.json": trajectory(physics="x")})


def inverse_nan(path, d):
    import torch

    import inverse

    net = inverse._inverse_net(8, 1)
    sd = {k: torch.full_like(v, float("nan")) for k, v in net.state_dict().items()}
    torch.save({"format": "knot-inverse/1", "hidden": 8, "layers": 1, "enc_max_crossings": inverse.ENC_MAX_CROSSINGS,
                "state_dict": sd}, path)


case("tie-inverse-nan-weights", TIE[:3] + ["--executor", "inverse", "--policies", "{d}/inv.pt", "--out", "{d}/o"],
     ("{d}/inv.pt", "NaN"), {"inv.pt": inverse_nan})


def npz_member(name: str, data: bytes, encrypted: bool = False, repeated: bool = False):
    """A zip holding one member as given (its encryption flag set, or the member twice, on request)."""
    import warnings
    import zipfile

    def make(path, d):
        with zipfile.ZipFile(path, "w") as z, warnings.catch_warnings():
            warnings.simplefilter("ignore")  # zipfile warns of the duplicate name
            for _ in range(2 if repeated else 1):
                z.writestr(name, data)
        raw = bytearray(path.read_bytes())
        if encrypted:  # the flag bit in the local header (offset 6) and the central directory's (offset 8)
            raw[6] |= 1
            at = raw.rfind(b"PK\x01\x02")
            raw[at + 8] |= 1
        path.write_bytes(bytes(raw))
    return make


def npy_bytes(shape, dtype="<f8") -> bytes:
    import io

    buf = io.BytesIO()
    np.lib.format.write_array_header_1_0(buf, {"descr": dtype, "fortran_order": False, "shape": shape})
    return buf.getvalue()


for kind, make, why in [("member-not-npy", npz_member("cap.txt", b"2"), "not an .npy"),
                        ("member-encrypted", npz_member("cap.npy", npy_bytes(()) + b"\0" * 8, encrypted=True), "encrypted"),
                        ("member-huge-header", npz_member("snapshots.npy", npy_bytes((10**10, 93))), "unpack to"),
                        ("member-bad-header", npz_member("cap.npy", b"\x93NUMPY\x01\x00zz"), "not a readable"),
                        ("member-repeated", npz_member("cap.npy", npy_bytes(()) + b"\0" * 8, repeated=True), "repeated")]:
    case(f"archive-{kind}", ["archive", "{d}/a.npz"], ("{d}/a.npz", why), {"a.npz": make})
    case(f"train-archive-{kind}", TRAIN + ["--archive", "{d}/a.npz"], ("{d}/a.npz",), {"a.npz": make})


# ---------------------------------------------------------------------------------------------
# running a case
# ---------------------------------------------------------------------------------------------
def sub(x, d: Path):
    return x.replace("{v}", str(d / VICTIM)).replace("{d}", str(d)) if isinstance(x, str) else x


VICTIM = "victim"  # a folder beside every case's files that no case may change


def build(c: Case, d: Path) -> None:
    (d / VICTIM / "best").mkdir(parents=True, exist_ok=True)
    (d / VICTIM / "precious.pt").write_bytes(b"precious")
    (d / VICTIM / "notes.txt").write_text("keep me")
    for rel, content in c.files.items():
        path = d / rel
        path.parent.mkdir(parents=True, exist_ok=True)
        if callable(content):
            content(path, d)
        elif isinstance(content, bytes):
            path.write_bytes(content)
        else:
            path.write_text(content)


def snapshot(d: Path) -> dict:
    """Every path under `d` (links not followed, FIFOs never opened): its type, and but for a
    folder its size and mtime, and a regular file's bytes."""
    out = {}
    for root, dirs, files in os.walk(d):
        for name in dirs + files:
            p = Path(root) / name
            st = os.lstat(p)
            regular = stat.S_ISREG(st.st_mode) and st.st_size < 2**20
            folder = stat.S_ISDIR(st.st_mode)  # (a folder's mtime changes when a probe file comes and goes)
            out[str(p.relative_to(d))] = (stat.S_IFMT(st.st_mode), None if folder else (st.st_size, st.st_mtime_ns),
                                          p.read_bytes() if regular else None)
    return out


def changed(before: dict, after: dict) -> list:
    """The paths that `before` had and `after` lost or holds changed, and new paths in the victim folder."""
    lost = [k for k, v in before.items() if after.get(k) != v]
    return lost + [k for k in after if k not in before and k.split(os.sep)[0] == VICTIM]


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
    before = snapshot(d)
    code, out, err = run_in_process(c, d, monkeypatch, capsys)
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert code != "hang", f"no answer within {CASE_TIMEOUT_S} s"
    assert not changed(before, snapshot(d)), f"changed outside --out: {changed(before, snapshot(d))}"
    assert stat.S_ISCHR(os.stat("/dev/null").st_mode), "/dev/null was replaced"
    assert "Traceback" not in out + err, err
    assert code == 2, f"exit {code}: {err[-2000:]}"
    assert len(lines) == 1, err
    assert lines[0].startswith("error: "), lines
    for want in c.expect:
        assert sub(want, d) in lines[0], f"{sub(want, d)!r} not in {lines[0]!r}"
    if c.payload:
        assert not (d / MARKER).exists(), "a pickled payload was run"


def test_the_corpus_is_big_and_covers_every_command():
    assert len(CASES) >= 600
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
    for env in ({}, {"KNOT_TRACEBACK": "0"}, {"KNOT_TRACEBACK": ""}):
        code, out, err = run_in_process(Case("targets", ["targets"], (), env=env), tmp_path, monkeypatch, capsys)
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
# outputs that are not regular files: written through, never replaced; links followed
# ---------------------------------------------------------------------------------------------
def _knot(args, cwd, shell=None, timeout=120):
    """`python -m knot ARGS` (or a shell line with {knot} in it) as a subprocess."""
    knot = f"{shlex.quote(sys.executable)} -m knot"
    line = shell.replace("{knot}", knot) if shell else f"{knot} {shlex.join(args)}"
    return subprocess.run(["bash", "-c", line], cwd=cwd, capture_output=True, text=True, timeout=timeout,
                          env={**os.environ, "PYTHONPATH": str(ROOT)})


def _npy_bytes(arr) -> int:
    import io

    buf = io.BytesIO()
    np.save(buf, arr)
    return len(buf.getvalue())


def test_points_out_to_stdout_is_the_npy_alone_and_devices_stay_devices(tmp_path):
    (tmp_path / "t.json").write_text(trajectory(steps=[]))
    r = _knot(None, tmp_path, shell="{knot} replay t.json --points-out /dev/stdout | wc -c")
    assert r.returncode == 0 and int(r.stdout.strip()) == _npy_bytes(np.zeros((22, 3))), (r.stdout, r.stderr[-2000:])
    assert "replayed 0 curves" in r.stderr  # the report went to stderr
    r = _knot(None, tmp_path, shell="{knot} replay t.json --points-out - > out.npy")
    assert r.returncode == 0 and np.load(tmp_path / "out.npy").shape == (22, 3), r.stderr[-2000:]
    r = _knot(["replay", "t.json", "--points-out", "/dev/null"], tmp_path)
    assert r.returncode == 0 and stat.S_ISCHR(os.stat("/dev/null").st_mode), r.stderr[-2000:]
    node = tmp_path / "null"
    try:
        os.mknod(node, stat.S_IFCHR | 0o666, os.makedev(1, 3))  # a private /dev/null (needs CAP_MKNOD)
    except (PermissionError, OSError) as e:
        pytest.skip(f"cannot make a device node here ({e.strerror}); /dev/null itself was checked")
    for argv in (["replay", "t.json", "--points-out", str(node)], ["show", "--pdata", "1U2-_2O1-", "--png", str(node)]):
        r = _knot(argv, tmp_path)
        assert r.returncode == 0, r.stderr[-2000:]
        assert stat.S_ISCHR(os.stat(node).st_mode), f"{argv}: the device node was replaced"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["null", "out.npy", "t.json"]  # no temporary file left


@pytest.mark.parametrize("report", ["table.md", "table.json", "anytime_overhand.png"])
def test_a_fifo_among_evals_reports_is_refused_before_any_run(report, tmp_path, monkeypatch, capsys):
    c = Case("eval-report-fifo", EVAL + ["--seeds", "0", "--max-curves", "6", "--workers", "1", "--quiet"], (),
             {f"out/{report}": fifo})
    build(c, tmp_path)
    code, out, err = run_in_process(c, tmp_path, monkeypatch, capsys)
    assert code == 2 and f"out/{report}" in err and "FIFO" in err, err[-2000:]
    assert not (tmp_path / "out" / "runs").exists(), "a run went ahead before the reports were checked"


@pytest.mark.parametrize("damage", ["archive", "level-a-file", "best-a-file", "config-a-folder"])
def test_export_checks_every_level_before_writing_the_first(damage, tmp_path, monkeypatch, capsys):
    files = {**RUN, "run/level1/config.json": config(level=1), "run/level1/best/G1.pt": SHIPPED_AGENT.read_bytes(),
             "run/level0/archive_start.npz": archive(), "dst/keep.txt": "keep"}
    files.update({"archive": {"run/level1/archive_start.npz": b"PK\x03\x04junk"},
                  "level-a-file": {"dst/level1": "x"}, "best-a-file": {"dst/level1/best": "x"},
                  "config-a-folder": {"dst/level1/config.json/x": "x"}}[damage])
    c = Case("export-damaged-level1", ["export-policies", "{d}/run", "{d}/dst", "--force"], (), files)
    build(c, tmp_path)
    code, out, err = run_in_process(c, tmp_path, monkeypatch, capsys)
    assert code == 2 and "level1" in err and "Traceback" not in err, err[-2000:]
    assert not (tmp_path / "dst" / "level0").exists(), "level 0 was written before level 1 failed its checks"


def test_an_output_link_is_followed_and_a_fifo_written_through(tmp_path):
    import threading

    (tmp_path / "t.json").write_text(trajectory(steps=[]))
    os.symlink(tmp_path / "target.npy", tmp_path / "link.npy")
    r = _knot(["replay", "t.json", "--points-out", "link.npy"], tmp_path)
    assert r.returncode == 0, r.stderr[-2000:]
    assert (tmp_path / "link.npy").is_symlink() and np.load(tmp_path / "target.npy").shape == (22, 3)
    os.mkfifo(tmp_path / "pipe")
    got = []
    reader = threading.Thread(target=lambda: got.append((tmp_path / "pipe").read_bytes()))
    reader.start()
    time.sleep(0.2)
    r = _knot(["replay", "t.json", "--points-out", "pipe"], tmp_path)
    reader.join(30)
    assert r.returncode == 0 and stat.S_ISFIFO(os.lstat(tmp_path / "pipe").st_mode), r.stderr[-2000:]
    assert len(got[0]) == _npy_bytes(np.zeros((22, 3)))
    r = _knot(None, tmp_path, shell="{knot} show --pdata 1U2-_2O1- --png - > pic.png")  # the picture alone on stdout
    assert r.returncode == 0 and "1 crossing," in r.stderr, r.stderr[-2000:]
    assert (tmp_path / "pic.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_an_unstable_replay_is_one_line_without_mujoco_warnings(tmp_path):
    """MuJoCo's own warning (printed by its C code, so only a subprocess sees it) never precedes the
    error, and no MUJOCO_LOG.TXT appears in the working folder."""
    (tmp_path / "t.json").write_text(trajectory(physics={"timestep": 0.4, "iterations": 1, "ls_iterations": 1}))
    r = _knot(["replay", "t.json"], tmp_path)
    lines = [ln for ln in (r.stdout + r.stderr).splitlines() if ln.strip()]
    assert r.returncode == 2 and len(lines) == 1 and "unstable" in lines[0], (r.stdout, r.stderr[-2000:])
    assert sorted(p.name for p in tmp_path.iterdir()) == ["t.json"]


# ---------------------------------------------------------------------------------------------
# rich markup in user strings is shown as given, never parsed
# ---------------------------------------------------------------------------------------------
def test_markup_in_paths_and_fields_is_printed_as_given(tmp_path, monkeypatch, capsys):
    c = Case("tie", ["tie", "--target", "unknot", "--executor", "random", "--budget", "5s", "--workers", "1",
                     "--out", "{d}/x[/y]"], ())
    code, out, err = run_in_process(c, tmp_path, monkeypatch, capsys)
    assert code == 0 and "x[/y]" in out and (tmp_path / "x[" / "y]" / "trajectory.json").is_file(), err[-2000:]
    (tmp_path / "a[").mkdir()
    archive()(tmp_path / "a[/x].npz", tmp_path)
    code, out, err = run_in_process(Case("archive", ["archive", "{d}/a[/x].npz"], ()), tmp_path, monkeypatch, capsys)
    assert code == 0 and "a[/x].npz" in out, err[-2000:]
    (tmp_path / "t.json").write_text(trajectory(steps=[], code="[/x] [bold]"))
    code, out, err = run_in_process(Case("replay", ["replay", "{d}/t.json"], ()), tmp_path, monkeypatch, capsys)
    warning = [ln for ln in err.splitlines() if ln.strip()]
    assert code == 0 and len(warning) == 1 and "[/x] [bold]" in warning[0], err  # one line, as given
    c = Case("eval", ["eval", "--set", "overhand", "--executor", "random", "--seeds", "0", "--cap", "1s",
                      "--workers", "1", "--out", "{d}/e[/z]", "--quiet"], ())
    code, out, err = run_in_process(c, tmp_path, monkeypatch, capsys)
    assert code in (0, 3) and "e[/z]" in out and "MarkupError" not in err, err[-2000:]


# ---------------------------------------------------------------------------------------------
# the machine's state: a full disk, /dev/full, a closed or broken stdout (exit 4, one line)
# ---------------------------------------------------------------------------------------------
def _one_error_line(r, code=util.MACHINE_STATE_EXIT) -> str:
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert r.returncode == code and len(lines) == 1 and "Traceback" not in r.stderr, (r.returncode, r.stderr[-2000:])
    return lines[0]


def test_a_full_or_closed_stdout_exits_4(tmp_path):
    assert "no space left" in _one_error_line(_knot(None, tmp_path, shell="{knot} targets > /dev/full"))
    assert "stdout is closed" in _one_error_line(_knot(None, tmp_path, shell="{knot} targets >&-"))
    p = subprocess.Popen([sys.executable, "-m", "knot", "targets"], cwd=tmp_path, stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE, text=True, env={**os.environ, "PYTHONPATH": str(ROOT)})
    p.stdout.close()  # the reader leaves before knot writes
    err = p.stderr.read()
    p.wait(60)
    assert "reader left" in _one_error_line(subprocess.CompletedProcess([], p.returncode, "", err))


def test_a_broken_pipe_and_a_file_size_limit_exit_4(tmp_path):
    r = _knot(None, tmp_path, shell="{knot} graph --list | head -1; exit ${PIPESTATUS[0]}")
    assert "reader left" in _one_error_line(r)
    import resource

    (tmp_path / "t.json").write_text(trajectory(steps=[]))
    r = subprocess.run([sys.executable, "-m", "knot", "replay", "t.json", "--points-out", "p.npy"], cwd=tmp_path,
                       capture_output=True, text=True, timeout=120, env={**os.environ, "PYTHONPATH": str(ROOT)},
                       preexec_fn=lambda: resource.setrlimit(resource.RLIMIT_FSIZE, (0, resource.RLIM_INFINITY)))
    assert "file size limit" in _one_error_line(r)
    assert sorted(os.listdir(tmp_path)) == ["t.json"]  # no partial p.npy, no temporary file


def test_a_signal_during_an_atomic_write_lands_after_it(tmp_path):
    """SIGTERM (as knot and train map it, to KeyboardInterrupt) arriving inside a write: the file is
    whole, and the interrupt comes right after it."""
    with util.as_ctrl_c(signal.SIGTERM), pytest.raises(KeyboardInterrupt):
        with util.atomic_write(tmp_path / "x.bin") as f:
            f.write(b"a" * 1000)
            os.kill(os.getpid(), signal.SIGTERM)
            time.sleep(0.2)  # the handler has run by now
            f.write(b"b" * 1000)
    assert (tmp_path / "x.bin").read_bytes() == b"a" * 1000 + b"b" * 1000
    assert [p.name for p in tmp_path.iterdir()] == ["x.bin"]


def test_a_link_planted_under_out_after_the_checks_is_not_written_through(tmp_path):
    out, victim = tmp_path / "out", tmp_path / "victim.txt"
    victim.write_text("keep me")
    util.check_out_dir(out)
    out.mkdir()
    (out / "sub").symlink_to(tmp_path)  # a folder link that leads out
    (out / "table.md").symlink_to(victim)
    for path in (out / "table.md", out / "sub" / "victim.txt"):
        with pytest.raises(util.BadInput, match="outside --out"):
            util.write_text(path, "x")
        with pytest.raises(util.BadInput, match="outside --out"):
            util.append_line(path, "x")
    assert victim.read_text() == "keep me"
    (out / "inside.txt").write_text("old")
    (out / "to-inside").symlink_to(out / "inside.txt")  # a link that stays inside is followed
    util.write_text(out / "to-inside", "new")
    assert (out / "inside.txt").read_text() == "new" and (out / "to-inside").is_symlink()


def test_a_full_disk_leaves_no_half_line_in_a_log(tmp_path, monkeypatch):
    import errno

    log = tmp_path / "metrics.jsonl"
    util.append_line(log, '{"step": 1}')
    real_write = os.write

    def half_then_full(fd, data):
        real_write(fd, data[:len(data) // 2])
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(os, "write", half_then_full)
    with pytest.raises(util.MachineState, match="no space left"):
        util.append_line(log, '{"step": 2, "padding": "' + "x" * 100 + '"}')
    monkeypatch.undo()
    assert log.read_text() == '{"step": 1}\n'


def test_a_kill_or_a_closed_terminal_ends_a_tie_as_ctrl_c_does(tmp_path):
    p = subprocess.Popen([sys.executable, "-m", "knot", "tie", "--target", "overhand", "--executor", "random",
                          "--workers", "2", "--budget", "60s", "--out", "o", "--quiet"], cwd=tmp_path,
                         stderr=subprocess.PIPE, text=True, env={**os.environ, "PYTHONPATH": str(ROOT)})
    time.sleep(8)
    p.send_signal(signal.SIGTERM)
    err = p.communicate(timeout=60)[1]
    assert p.returncode == 130 and "Traceback" not in err, err
    assert [ln for ln in err.splitlines() if ln.startswith("interrupted")], err


def test_stderr_on_a_full_disk_keeps_the_exit_code_and_a_deleted_working_folder_is_bad_input(tmp_path):
    r = _knot(None, tmp_path, shell="{knot} show --pdata 1X2- 2>/dev/full")
    assert r.returncode == 2
    gone = tmp_path / "gone"
    gone.mkdir()
    r = _knot(None, gone, shell="rmdir ../gone && {knot} show --pdata 1U2-_2O1- --png x.png")
    assert "working folder was deleted" in _one_error_line(r, 2)


def test_the_targets_cache_is_never_written_through_a_link_nor_believed_when_wrong(tmp_path, monkeypatch):
    import knots

    victim = tmp_path / "victim.txt"
    victim.write_text("keep me")
    cache = tmp_path / "cache"
    cache.mkdir()
    monkeypatch.setenv("KNOT_CACHE", str(cache))
    monkeypatch.setattr(knots, "_TARGETS", None)
    path = cache / f"targets-{knots._source_hash()}.json"
    path.symlink_to(victim)
    truth = knots.named_targets(use_cache=False)
    monkeypatch.setattr(knots, "_TARGETS", None)
    assert knots.named_targets() == truth and victim.read_text() == "keep me" and path.is_symlink()
    path.unlink()
    path.write_text(json.dumps({k: [""] if k == "overhand" else [str(p) for p in v] for k, v in truth.items()}))
    monkeypatch.setattr(knots, "_TARGETS", None)
    assert knots.named_targets()["overhand"] == truth["overhand"]  # a planted unknot is not believed
    monkeypatch.setenv("KNOT_CACHE", "")  # empty: the default cache, never the working folder
    monkeypatch.chdir(tmp_path)
    assert knots._cache_dir() != "" and not list(tmp_path.glob("targets-*.json"))


def test_a_damaged_sweep_trial_runs_again_and_never_crashes_the_table(tmp_path):
    from sweeps import report

    good = {"key": "k", "status": "ok", "params": {"seed": 0},
            "metrics": {"train_steps": 10, "eval_by_set": {"3-easy": {"success_rate": 0.5}}}}
    assert report.valid_result(good, "k")
    for bad in ({}, [], {**good, "params": None}, {**good, "metrics": [1]}, {**good, "key": 3},
                {**good, "metrics": {"train_steps": "abc"}}, {**good, "metrics": {"curves_per_s": float("nan")}},
                {**good, "metrics": {"eval_by_set": {"x": {"success_rate": "abc"}}}}):
        assert not report.valid_result(bad), bad
    (tmp_path / "result.json").write_text("{")
    assert report.read_result(tmp_path / "result.json") is None
    lv = tmp_path / "train" / "level0"
    lv.mkdir(parents=True)
    (lv / "metrics.jsonl").write_bytes(b'{"kind": "eval", "step": "abc"}\n[1]\n{"kind": "end"}\ncaf\xe9\n'
                                       b'{"kind": "eval", "step": 5, "seconds": 1.0, "success_rate": 0.25}\n')
    assert [p["step"] for p in report.learning_curve(tmp_path / "train")] == [5]


def test_a_record_with_a_bad_number_is_run_again_not_a_crash(tmp_path):
    import evaluate

    for curves in ("many", -1, float("nan"), 10**15):
        p = tmp_path / "g00_s0.json"
        p.write_text(json.dumps({"seed": 0, "goal": 0, "status": "failed", "seconds": 1.0, "curves": curves}))
        assert evaluate._read_record(p) is None


def test_a_full_disk_exits_4_and_leaves_no_partial_file(tmp_path):
    """On a 64 kB tmpfs, filled, in a private mount namespace (needs root and unshare)."""
    if os.geteuid() != 0 or not shutil.which("unshare"):
        pytest.skip("needs root and unshare for a private tmpfs")
    mnt = tmp_path / "full"
    mnt.mkdir()
    (tmp_path / "t.json").write_text(trajectory(steps=[]))
    knot = f"{shlex.quote(sys.executable)} -m knot"
    script = (f"mount -t tmpfs -o size=64k tmpfs {mnt} || exit 99; head -c 62000 /dev/zero > {mnt}/fill; "
              f"{knot} show --pdata 1U2-_2O1- --png {mnt}/x.png; echo rc=$? >&2; ls -A {mnt} >&2")
    r = subprocess.run(["unshare", "-m", "bash", "-c", script], cwd=tmp_path, capture_output=True, text=True,
                       timeout=120, env={**os.environ, "PYTHONPATH": str(ROOT)})
    if "rc=" not in r.stderr:
        pytest.skip(f"no private tmpfs here: {r.stderr.strip()[-200:]}")
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert lines[-2:] == [f"rc={util.MACHINE_STATE_EXIT}", "fill"], lines  # no x.png, no temporary file
    assert len(lines) == 3 and "no space left" in lines[0] and "x.png" in lines[0], lines


# ---------------------------------------------------------------------------------------------
# train --resume of a real run whose metrics.jsonl is a FIFO, a device or a folder
# ---------------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory):
    """A real, finished 10-step training run (about 5 s of CPU)."""
    d = tmp_path_factory.mktemp("tiny")
    r = _knot(["train", "--steps", "10", "--n-envs", "1", "--eval-episodes", "1", "--hidden", "8,8", "--workers", "1",
               "--eval-every", "0", "--quiet", "--out", str(d / "run")], d, timeout=300)
    assert r.returncode == 0, r.stderr[-2000:]
    return d / "run"


@pytest.mark.parametrize("kind", ["fifo", "dev-zero", "folder", "oversize"])
def test_resume_refuses_a_metrics_log_that_is_not_a_regular_file(kind, tiny_run, tmp_path, monkeypatch, capsys):
    run = tmp_path / "run"
    shutil.copytree(tiny_run, run)
    metrics = run / "level0" / "metrics.jsonl"
    metrics.unlink()
    {"fifo": fifo, "dev-zero": link_to("/dev/zero"), "folder": lambda p, d: (p / "x").mkdir(parents=True),
     "oversize": oversize(257 * 2**20)}[kind](metrics, tmp_path)
    before = snapshot(tmp_path)
    c = Case("resume", ["train", "--out", "{d}/run", "--resume", "--steps", "12", "--quiet"], ())
    code, out, err = run_in_process(c, tmp_path, monkeypatch, capsys)
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert code == 2 and len(lines) == 1 and str(metrics) in lines[0], err[-2000:]
    assert not [k for k in changed(before, snapshot(tmp_path)) if "checkpoint" in k or "metrics" in k]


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
