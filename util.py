"""Small things every layer needs: atomic writes, durations, and the one-line error for bad input.

Every file knot writes goes through `atomic_write`: the bytes land in a temporary file in the same
folder, are flushed to disk, and replace the target with one `os.replace`, so a kill at any moment
leaves either the old file or the new one, never half of one.
"""
from __future__ import annotations

import json
import math
import os
import tempfile
from contextlib import contextmanager
from pathlib import Path


_UMASK = os.umask(0)
os.umask(_UMASK)


class BadInput(ValueError):
    """Input that knot refuses: the CLI prints `error: <message>` (one line) and exits 2."""


def one_line(e: BaseException | str, limit: int = 300) -> str:
    """The first line of an exception's message (or its type name), at most `limit` characters."""
    text = str(e).strip()
    first = text.splitlines()[0] if text else (type(e).__name__ if isinstance(e, BaseException) else "")
    return first[:limit]


@contextmanager
def atomic_write(path, mode: str = "wb"):
    """Open a temporary file beside `path` for writing; on a clean exit it replaces `path`."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    os.chmod(tmp, 0o666 & ~_UMASK)  # mkstemp makes 0600; a written file gets the usual mode
    try:
        with os.fdopen(fd, mode) as f:
            yield f
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def write_text(path, text: str) -> None:
    with atomic_write(path, "w") as f:
        f.write(text)


def write_json(path, obj) -> None:
    write_text(path, json.dumps(obj, indent=1, default=float))


def save_torch(obj, path) -> None:
    import torch

    with atomic_write(path) as f:
        torch.save(obj, f)


def save_npz(path, **arrays) -> None:
    import numpy as np

    with atomic_write(path) as f:
        np.savez(f, **arrays)


def save_npy(path, array) -> None:
    import numpy as np

    with atomic_write(path) as f:
        np.save(f, array)


def parse_duration(text, need_unit: bool = False) -> float:
    """`90s`, `10m`, `1h` or (unless `need_unit`: the command line's `10` could mean minutes) a bare
    number of seconds -> seconds (> 0 and finite, else BadInput)."""
    t = str(text).strip().lower()
    if need_unit and t[-1:].isdigit():
        raise BadInput(f"duration {text!r} has no unit: write e.g. {t}s or {t}m")
    mult = {"s": 1, "m": 60, "h": 3600}
    try:
        seconds = float(t[:-1]) * mult[t[-1]] if t and t[-1] in mult else float(t)
    except ValueError:
        raise BadInput(f"bad duration {text!r}: use e.g. 90s, 10m or 1h") from None
    if not math.isfinite(seconds) or seconds <= 0:
        raise BadInput(f"bad duration {text!r}: it must be positive and finite")
    return seconds


# ---- reading input files, checking output folders: every failure is one BadInput line naming the path ----
MAX_JSON_BYTES = 64 * 2**20  # a trajectory of 10,000 curves is about 15 MB; configs are a few kB
MAX_NESTING = 64  # containers inside containers, for JSON and YAML documents


def read_text(path, what: str = "file", max_bytes: int = MAX_JSON_BYTES) -> str:
    """A UTF-8 text file of at most `max_bytes` (BadInput naming `path` otherwise)."""
    p = Path(path)
    if not p.exists():
        raise BadInput(f"{path}: no such {what}")
    if p.is_dir():
        raise BadInput(f"{path}: is a folder, not a {what}")
    try:
        size = p.stat().st_size
        if size > max_bytes:
            raise BadInput(f"{path}: {size:,} bytes, more than the {max_bytes:,} a {what} may have")
        data = p.read_bytes()
    except OSError as e:
        raise BadInput(f"{path}: cannot read it ({e.strerror or one_line(e)})") from None
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as e:
        raise BadInput(f"{path}: not UTF-8 text (byte 0x{data[e.start]:02x} at offset {e.start})") from None


def torch_load_reason(e: BaseException) -> str:
    """Why torch.load(weights_only=True) refused a file, in a few words."""
    if "Weights only load failed" in str(e):
        return "it holds pickled Python objects, which are never loaded"
    return one_line(e, 200) if str(e).strip() else type(e).__name__


def check_nesting(obj, where: str, limit: int = MAX_NESTING) -> None:
    """BadInput when lists/dicts nest deeper than `limit` (each container is visited once)."""
    seen, stack = set(), [(obj, 1)]
    while stack:
        x, depth = stack.pop()
        if not isinstance(x, (list, tuple, dict)) or id(x) in seen:
            continue
        if depth > limit:
            raise BadInput(f"{where}: nested deeper than {limit} levels")
        seen.add(id(x))
        stack.extend((v, depth + 1) for v in (x.values() if isinstance(x, dict) else x))


def read_json(path, what: str = "JSON file", max_bytes: int = MAX_JSON_BYTES):
    """A JSON document (BadInput naming `path` for a missing, oversized, non-UTF-8, malformed or
    too deeply nested file)."""
    text = read_text(path, what, max_bytes)
    try:
        obj = json.loads(text)
    except json.JSONDecodeError as e:
        raise BadInput(f"{path}: not JSON (line {e.lineno} column {e.colno}: {e.msg})") from None
    except RecursionError:
        raise BadInput(f"{path}: nested deeper than {MAX_NESTING} levels") from None
    check_nesting(obj, str(path))
    return obj


def _can_write_in(folder: Path) -> bool:
    try:
        fd, tmp = tempfile.mkstemp(dir=folder, prefix=".knot-probe-")
    except OSError:
        return False
    os.close(fd)
    os.unlink(tmp)
    return True


def check_out_dir(path, what: str = "--out") -> Path:
    """An output folder, checked before any work: an existing folder knot can write in, or one it
    can create (its nearest existing ancestor is a writable folder). BadInput naming it otherwise.
    Nothing is created."""
    p = Path(path)
    label = f"{what} {path}"
    if p.is_symlink() and not p.exists():
        raise BadInput(f"{label}: a broken symbolic link")
    if p.exists() and not p.is_dir():
        raise BadInput(f"{label}: is a file, not a folder")
    probe = p.absolute()
    while not probe.exists() and probe.parent != probe:
        probe = probe.parent
    if not probe.is_dir():
        raise BadInput(f"{label}: cannot create it, {probe} is a file")
    if not _can_write_in(probe):
        raise BadInput(f"{label}: cannot write in {probe} (read-only or no permission)")
    return p


def check_out_file(path, what: str) -> Path:
    """An output file, checked before any work: not a folder, in a folder knot can write in or create."""
    p = Path(path)
    if p.is_dir():
        raise BadInput(f"{what} {path}: is a folder, not a file")
    check_out_dir(p.parent if str(p.parent) else ".", f"{what} {path}: its folder")
    return p


def check_fresh_dir(path, force: bool = False, what: str = "--out") -> Path:
    """An output folder that must not mix runs: `check_out_dir`, and an existing non-empty folder is
    refused unless `force` (then `clear_dir` empties it once every other check has passed). A
    symbolic link is never cleared through. Nothing is changed here."""
    p = check_out_dir(path, what)
    if p.is_dir() and any(p.iterdir()):
        if not force:
            raise BadInput(f"{what} {path}: not empty; choose another folder, or pass --force to clear it first")
        if p.is_symlink():
            raise BadInput(f"{what} {path}: a symbolic link; --force clears only a real folder")
    return p


def claim_out_dir(base) -> Path:
    """A new folder for a run's default output: `base`, else base-2, base-3, ... (made atomically,
    so that runs started together do not share one)."""
    base = Path(base)
    base.parent.mkdir(parents=True, exist_ok=True)
    for k in range(1, 100_000):
        p = base if k == 1 else base.with_name(f"{base.name}-{k}")
        try:
            p.mkdir()
            return p
        except FileExistsError:
            continue
    raise BadInput(f"{base}: 100,000 earlier runs are there; pass --out")


def clear_dir(path) -> None:
    """Remove everything inside the folder `path` (not the folder), following no symbolic link."""
    import shutil

    p = Path(path)
    if p.is_symlink() or not p.is_dir():
        return
    for child in p.iterdir():
        if child.is_dir() and not child.is_symlink():
            shutil.rmtree(child)
        else:
            child.unlink()


def check_types(cls, d, where: str, unknown_ok: bool = False):
    """`d`, after checking that it is a mapping whose values for `cls`'s dataclass fields have the
    fields' annotated types (int, finite float, bool, str; other annotations are not checked) and,
    unless `unknown_ok`, that it has no other keys. TypeError naming `where.field` otherwise."""
    import dataclasses
    import typing

    if not isinstance(d, dict):
        raise TypeError(f"{where}: expected a mapping, got {type(d).__name__}")
    hints = typing.get_type_hints(cls)
    names = {f.name for f in dataclasses.fields(cls)}
    checks = {int: lambda x: isinstance(x, int) and not isinstance(x, bool),
              float: lambda x: isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x),
              bool: lambda x: isinstance(x, bool), str: lambda x: isinstance(x, str)}
    for k, v in d.items():
        if k not in names:
            if unknown_ok:
                continue
            raise TypeError(f"{where}.{k}: unknown field")
        if not checks.get(hints[k], lambda x: True)(v):
            raise TypeError(f"{where}.{k}: {v!r} is not a{'n' if hints[k] is int else ''} {hints[k].__name__}")
    return d


def typed_dataclass(cls, d, where: str):
    """`cls(**d)` for a dataclass, after `check_types` (no unknown keys)."""
    return cls(**check_types(cls, d, where))


# ---- values given on the command line (the CLI turns each ValueError into one line, exit 2) ----
MAX_SEED = 2**32 - 1
MAX_CLUSTER_WORKERS = 256  # Ray actors on a cluster
MAX_WIDTH, MAX_LAYERS = 4096, 16  # hidden layers of a network


def usable_cpus() -> int:
    """The cores this process may run on (`taskset -c 1 knot ...` gives it one); os.cpu_count()
    where the platform cannot say."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):
        return os.cpu_count() or 1


def max_local_workers() -> int:
    """Simulator processes on this machine at most: 4 per core this process may use."""
    return 4 * usable_cpus()


def parse_seeds(text) -> list[int]:
    """'0,7,42' -> [0, 7, 42]: at least one seed, integers in 0..2^32-1, none repeated."""
    items, out = [t.strip() for t in str(text).split(",")], []
    if not any(items):
        raise BadInput(f"{text!r} has no seed: give comma-separated integers, e.g. 0,7,42")
    for t in items:
        try:
            seed = int(t)
        except ValueError:
            raise BadInput(f"{t!r} in {text!r} is not an integer" if t else f"{text!r} has an empty item") from None
        if not 0 <= seed <= MAX_SEED:
            raise BadInput(f"{seed} in {text!r} is not between 0 and {MAX_SEED}")
        if seed in out:
            raise BadInput(f"{seed} is repeated in {text!r}")
        out.append(seed)
    return out


def parse_widths(text) -> tuple:
    """'256,256' -> (256, 256): 1 to 16 layers of 1 to 4096 units."""
    try:
        v = tuple(int(x) for x in str(text).split(","))
    except ValueError:
        raise BadInput(f"{text!r} is not comma-separated integers, e.g. 256,256") from None
    if not 1 <= len(v) <= MAX_LAYERS or not all(1 <= w <= MAX_WIDTH for w in v):
        raise BadInput(f"{text!r}: give 1 to {MAX_LAYERS} widths, each between 1 and {MAX_WIDTH}")
    return v


def parse_workers(text, lo: int = 1, cluster: bool = False) -> int:
    """A number of simulator workers: lo..4 x this machine's cores (lo..256 Ray actors with `cluster`)."""
    try:
        n = int(str(text).strip())
    except ValueError:
        raise BadInput(f"{text!r} is not an integer") from None
    hi = MAX_CLUSTER_WORKERS if cluster else max_local_workers()
    if not lo <= n <= hi:
        raise BadInput(f"{n} is not between {lo} and {hi}" + ("" if cluster else f" (4 x the {usable_cpus()} cores this process may use)"))
    return n


def check_address(address: str) -> str:
    """A Ray address: auto, ray://..., or HOST:PORT with a port in 1..65535."""
    host, _, port = address.rpartition(":")
    if address != "auto" and not address.startswith("ray://") and (
            not host or not port.isdigit() or not 1 <= int(port) <= 65535):
        raise BadInput(f"{address!r}: expected HOST:PORT (e.g. 10.0.0.5:6379), ray://HOST:PORT or auto")
    return address
