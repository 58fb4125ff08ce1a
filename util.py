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


def parse_duration(text) -> float:
    """`90s`, `10m`, `1h` or a bare number of seconds -> seconds (> 0 and finite, else BadInput)."""
    t = str(text).strip().lower()
    mult = {"s": 1, "m": 60, "h": 3600}
    try:
        seconds = float(t[:-1]) * mult[t[-1]] if t and t[-1] in mult else float(t)
    except ValueError:
        raise BadInput(f"bad duration {text!r}: use e.g. 90s, 10m or 1h") from None
    if not math.isfinite(seconds) or seconds <= 0:
        raise BadInput(f"bad duration {text!r}: it must be positive and finite")
    return seconds
