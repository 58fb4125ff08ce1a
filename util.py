"""Small things every layer needs: opening input files, writing output files, durations, and the
one-line error for bad input.

Every file knot reads is opened by `open_input`: a regular file (or a link to one) of at most a
size cap for its kind; a FIFO, a device, a socket or a folder is refused by its `stat` before any
`open`, so that nothing ever waits on a pipe or reads /dev/zero without end.

Every file knot writes goes through `atomic_write`: the bytes land in a temporary file in the same
folder, are flushed to disk, and replace the target with one `os.replace`, so a kill at any moment
leaves either the old file or the new one, never half of one. A symbolic link is followed and its
target replaced (the link stays a link); a FIFO or a character device (/dev/null, /dev/stdout) and
`-` (stdout) are written through, never replaced; anything else that is not a regular file is refused.
"""
from __future__ import annotations

import errno
import json
import math
import os
import re
import signal
import stat
import sys
import tempfile
from contextlib import contextmanager
from pathlib import Path


_UMASK = os.umask(0)
os.umask(_UMASK)


class BadInput(ValueError):
    """Input that knot refuses: the CLI prints `error: <message>` (one line) and exits 2."""


class MachineState(Exception):
    """The machine, not the input, stopped the work: a full disk or quota, a closed or broken
    stdout. The CLI prints `error: <message>` (one line) and exits MACHINE_STATE_EXIT."""


MACHINE_STATE_EXIT = 4
NO_SPACE = (errno.ENOSPC, errno.EDQUOT)


def machine_state(e: OSError, where: str = "") -> MachineState | None:
    """The MachineState an OSError stands for (a full disk or quota, a broken pipe), else None.
    Without `where` (and a file name in `e`) it is stdout's, which is then pointed at /dev/null."""
    place = where or (e.filename and str(e.filename))
    if e.errno in NO_SPACE:
        what = "disk quota exceeded" if e.errno == errno.EDQUOT else "no space left on the device"
        if not place:
            _stdout_gone()
            return MachineState(f"stdout: {what} (a full disk or /dev/full): the results were not all written")
        return MachineState(f"{place}: {what}; nothing half-written was kept, free some space and rerun")
    if e.errno == errno.EFBIG:
        return MachineState(f"{place or 'stdout'}: file too large for this process's file size limit (ulimit -f) "
                            "or its file system; nothing half-written was kept")
    if e.errno == errno.EPIPE:
        if not place:
            _stdout_gone()
        return MachineState(f"{place or 'stdout'}: the pipe's reader left before knot finished writing")
    return None


def _stdout_gone() -> None:
    """fd 1 to /dev/null: nothing more can reach the real stdout, and exiting must not fail on it."""
    try:
        os.dup2(os.open(os.devnull, os.O_WRONLY), 1)
    except OSError:
        pass


def check_stdout() -> None:
    """MachineState when file descriptor 1 is closed (`knot ... >&-`)."""
    try:
        os.fstat(1)
        closed = sys.stdout is None
    except OSError:
        closed = True
    if closed:
        raise MachineState("stdout is closed, so the results would be lost: redirect it (e.g. >/dev/null)")


def known_exit(e: BaseException):
    """(one-line message, exit code) for what is not a bug: the machine's state (exit 4: a full disk
    or quota, a closed stdout, a pipe whose reader left, which click and rich make a quiet exit 1) or a
    file name too long (bad input, exit 2); None for anything else."""
    if isinstance(e, SystemExit):  # click's and rich's answer to EPIPE on stdout: a quiet exit 1
        cause = e.__context__  # (click 8.3 exits after its handler, losing the context; it wraps stdout then)
        piped = e.code == 1 and (isinstance(cause, OSError) and cause.errno == errno.EPIPE
                                 or type(sys.stdout).__name__ == "_PacifyFlushWrapper")
        return (machine_state(OSError(errno.EPIPE, "")).args[0], MACHINE_STATE_EXIT) if piped else None
    if isinstance(e, OSError) and e.errno == errno.ENAMETOOLONG:
        return f"{e.filename}: a file or folder name longer than the file system allows (255 bytes)", 2
    state = e if isinstance(e, MachineState) else machine_state(e) if isinstance(e, OSError) else None
    return (state.args[0], MACHINE_STATE_EXIT) if state else None


def one_line(e: BaseException | str, limit: int = 300) -> str:
    """The first line of an exception's message (or its type name), at most `limit` characters."""
    text = str(e).strip()
    if isinstance(e, (BadInput, MachineState)):  # knot's own one-line messages: a newline is in a name they quote
        text = "".join(c if c.isprintable() else repr(c)[1:-1] for c in text)
    first = text.splitlines()[0] if text else (type(e).__name__ if isinstance(e, BaseException) else "")
    return first[:limit]


def _kind(mode: int) -> str:
    return ("a folder" if stat.S_ISDIR(mode) else "a FIFO (named pipe)" if stat.S_ISFIFO(mode) else
            "a character device" if stat.S_ISCHR(mode) else "a block device" if stat.S_ISBLK(mode) else
            "a socket" if stat.S_ISSOCK(mode) else "not a regular file")


def is_stdout(path) -> bool:
    """`path` is `-` or names the file this process's stdout writes to (/dev/stdout, its pipe)."""
    if str(path) == "-":
        return True
    try:
        return os.path.samestat(os.stat(path), os.fstat(sys.stdout.fileno()))
    except (OSError, ValueError, AttributeError):
        return False


def _special_target(path: Path):
    """None for a path `atomic_write` replaces (a regular file, a link to one, or nothing yet);
    the path itself for a FIFO or a character device (written through); BadInput otherwise."""
    try:
        st = os.stat(path)
    except FileNotFoundError:
        return None
    except OSError as e:
        raise BadInput(f"{path}: cannot write it ({e.strerror or one_line(e)})") from None
    if stat.S_ISREG(st.st_mode):
        return None
    if stat.S_ISFIFO(st.st_mode) or stat.S_ISCHR(st.st_mode):
        return path  # opened as named: /dev/stdout's link leads to a pipe that has no path
    raise BadInput(f"{path}: is {_kind(st.st_mode)}; give a file name to write")


@contextmanager
def _write_through(path: Path | None, mode: str):
    """Write into an existing FIFO or character device (None: stdout), never replacing it. A FIFO
    with no reader is refused at once (O_NONBLOCK), never waited on."""
    import io

    sys.stdout.flush()  # what was printed before comes first
    if path is None:
        fd = os.dup(1)
    else:
        try:
            fd = os.open(path, os.O_WRONLY | os.O_NONBLOCK)
        except OSError as e:
            why = "a FIFO with no reader" if e.errno == errno.ENXIO else (e.strerror or one_line(e))
            raise BadInput(f"{path}: cannot write it ({why})") from None
        os.set_blocking(fd, True)
    buf = io.BytesIO() if "b" in mode else io.StringIO()  # writers that seek (np.save) get a file that can
    try:
        with os.fdopen(fd, mode) as f:
            yield buf
            f.write(buf.getvalue())
            f.flush()
    except OSError as e:
        state = machine_state(e, "" if path is None else str(path))
        if state is not None:
            raise state from None
        raise


_OUT_ROOTS: list[tuple[str, str, str]] = []  # (absolute path, real path, option) of this process's output folders


def confine(folder, what: str = "--out") -> None:
    """From now on, a file written under `folder` must resolve inside it: a link planted there never
    leads a write elsewhere (`check_confined`)."""
    entry = (os.path.abspath(folder), os.path.realpath(folder), what)
    if entry not in _OUT_ROOTS:
        _OUT_ROOTS.append(entry)


def within(folder: str, path: str) -> bool:
    """`path` is `folder` or lies below it (both absolute, compared as given)."""
    return os.path.commonpath([folder, path]) == folder


def check_confined(path) -> None:
    """BadInput when `path` lies under an output folder given to `confine` but resolves, through a
    symbolic link on the way, to a place outside it."""
    a = os.path.abspath(path)
    for root, real, what in _OUT_ROOTS:
        if a != root and within(root, a):
            p = os.path.realpath(a)
            if not within(real, p):
                raise BadInput(f"{path}: a symbolic link on the way leads to {p}, outside {what} {root}; knot "
                               "writes only inside its output folder")


@contextmanager
def atomic_write(path, mode: str = "wb"):
    """Open a temporary file beside `path` for writing; on a clean exit it replaces `path`.
    `-` writes to stdout; a FIFO or a character device is written through; a symbolic link is
    followed and its target replaced, unless it leads out of a confined output folder."""
    if str(path) != "-":
        check_confined(path)
    if is_stdout(path):  # `-`, /dev/stdout, or the file stdout is redirected to: written through fd 1
        with _write_through(None, mode) as f:
            yield f
        return
    path = Path(path)
    through = _special_target(path)
    if through is not None:
        with _write_through(through, mode) as f:
            yield f
        return
    if path.is_symlink():  # replace the link's target, never the link
        path = Path(os.path.realpath(path))
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name[:200]}.", suffix=".tmp")
    os.chmod(tmp, 0o666 & ~_UMASK)  # mkstemp makes 0600; a written file gets the usual mode
    _WRITING.append(path)  # a signal of `as_ctrl_c` waits for the file to be whole
    try:
        with os.fdopen(fd, mode) as f:
            yield f
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException as e:
        if os.path.exists(tmp):
            os.unlink(tmp)
        state = machine_state(e, str(path)) if isinstance(e, OSError) else None
        if state is not None:
            raise state from None
        raise
    finally:
        _WRITING.pop()
        if _PENDING and not _WRITING:
            _PENDING.clear()
            raise KeyboardInterrupt()


_WRITING: list = []  # the files being written now
_PENDING: list = []  # a signal that came meanwhile


def append_line(path, line: str) -> None:
    """Append one line to a log file (metrics.jsonl) that must be a regular file."""
    path = Path(path)
    check_confined(path)
    if _special_target(path) is not None:
        raise BadInput(f"{path}: is not a regular file; knot appends only to regular files")
    data = (line + "\n").encode()
    fd = os.open(path, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o666)
    try:
        size = os.fstat(fd).st_size
        try:
            if os.write(fd, data) != len(data):
                raise OSError(errno.ENOSPC, "short write")
        except OSError as e:  # a full disk: never leave half a line
            os.ftruncate(fd, size)
            state = machine_state(e, str(path))
            raise (state or e) from None
    finally:
        os.close(fd)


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


MAX_DURATION_S = 30 * 86400  # a budget, cap or time limit of at most 30 days


def parse_duration(text, need_unit: bool = False) -> float:
    """`90s`, `10m`, `1h` or (unless `need_unit`: the command line's `10` could mean minutes) a bare
    number of seconds -> seconds (> 0 and at most 30 days, else BadInput)."""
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
    if seconds > MAX_DURATION_S:
        raise BadInput(f"bad duration {text!r}: more than {MAX_DURATION_S // 86400} days")
    return seconds


# ---- reading input files, checking output folders: every failure is one BadInput line naming the path ----
MAX_JSON_BYTES = 64 * 2**20  # a trajectory of 10,000 curves is about 15 MB; configs are a few kB
MAX_NESTING = 64  # containers inside containers, for JSON and YAML documents
MAX_METRICS_BYTES = 256 * 2**20  # a run's metrics.jsonl: one line per evaluation and per stage, a few MB
MAX_INT_DIGITS = 18  # an integer in a JSON file fits int64


def check_input(path, what: str = "file", max_bytes: int = MAX_JSON_BYTES) -> int:
    """The size of input file `path`, after checking, by its `stat` and before any `open`, that it
    is a regular file (a link to one is fine) of at most `max_bytes`. BadInput naming it otherwise."""
    try:
        st = os.stat(path)
    except FileNotFoundError:
        raise BadInput(f"{path}: no such {what}") from None
    except OSError as e:
        if e.errno == errno.ENAMETOOLONG:  # the reason first: the path may fill the line
            raise BadInput(f"a name longer than the 255 bytes a file system allows: {path}") from None
        raise BadInput(f"{path}: cannot read it ({e.strerror or one_line(e)})") from None
    if stat.S_ISDIR(st.st_mode):
        raise BadInput(f"{path}: is a folder, not a {what}")
    if not stat.S_ISREG(st.st_mode):
        raise BadInput(f"{path}: is {_kind(st.st_mode)}, not a {what}; knot reads regular files only")
    if st.st_size > max_bytes:
        raise BadInput(f"{path}: {st.st_size:,} bytes, more than the {max_bytes:,} a {what} may have")
    return st.st_size


def open_input(path, what: str = "file", max_bytes: int = MAX_JSON_BYTES):
    """`path` opened for reading in binary, after `check_input`; opened with O_NONBLOCK, so that
    a FIFO swapped in after the check cannot make it wait, and checked again on the open file."""
    check_input(path, what, max_bytes)
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK)
    except OSError as e:
        raise BadInput(f"{path}: cannot read it ({e.strerror or one_line(e)})") from None
    st = os.fstat(fd)
    if not stat.S_ISREG(st.st_mode) or st.st_size > max_bytes:
        os.close(fd)
        raise BadInput(f"{path}: changed while it was opened; knot reads regular files only")
    os.set_blocking(fd, True)
    return os.fdopen(fd, "rb")


def read_bytes(path, what: str = "file", max_bytes: int = MAX_JSON_BYTES) -> bytes:
    """The bytes of input file `path` (see `open_input`), at most `max_bytes`."""
    with open_input(path, what, max_bytes) as f:
        try:
            data = f.read(max_bytes + 1)
        except OSError as e:
            raise BadInput(f"{path}: cannot read it ({e.strerror or one_line(e)})") from None
    if len(data) > max_bytes:
        raise BadInput(f"{path}: more than the {max_bytes:,} bytes a {what} may have")
    return data


def read_text(path, what: str = "file", max_bytes: int = MAX_JSON_BYTES) -> str:
    """A UTF-8 text file of at most `max_bytes` (BadInput naming `path` otherwise)."""
    data = read_bytes(path, what, max_bytes)
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as e:
        raise BadInput(f"{path}: not UTF-8 text (byte 0x{data[e.start]:02x} at offset {e.start})") from None


MAX_NPZ_BYTES = 2 * 2**30  # what the arrays of one .npz may unpack to, together


def load_npz(path, what: str, max_bytes: int = 2 * 2**30, max_unpacked: int = MAX_NPZ_BYTES) -> dict:
    """The arrays of an .npz file, never pickled objects: the zip members' declared sizes are
    checked before any is unpacked (a zip bomb is refused). BadInput naming the file otherwise."""
    import zipfile
    import zlib

    import numpy as np

    with open_input(path, what, max_bytes) as f:
        try:
            with zipfile.ZipFile(f) as zf:
                infos = zf.infolist()
                if len({i.filename for i in infos}) < len(infos):
                    raise ValueError("a member name is repeated")
                total = max(sum(i.file_size for i in infos), sum(_npy_nbytes(zf, i) for i in infos))
                if total > max_unpacked:
                    raise BadInput(f"{path}: its arrays unpack to {total:,} bytes, more than the "
                                   f"{max_unpacked:,} a {what} may have")
                f.seek(0)
                with np.load(f, allow_pickle=False) as z:
                    return {k: z[k] for k in z.files}
        except BadInput:
            raise
        except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile, zlib.error, NotImplementedError,
                RuntimeError, MemoryError) as e:
            raise BadInput(f"{path}: not a readable {what} ({one_line(e, 200)})") from None


def _npy_nbytes(zf, info) -> int:
    """The bytes the .npy member `info` declares in its header (ValueError for a member that is
    encrypted or not a plain .npy), read before anything is unpacked."""
    import numpy as np

    if info.flag_bits & 0x1 or not info.filename.endswith(".npy"):
        raise ValueError(f"member {info.filename[:60]!r} is encrypted or not an .npy array")
    with zf.open(info) as m:
        version = np.lib.format.read_magic(m)
        shape, _, dtype = (np.lib.format.read_array_header_1_0 if version == (1, 0)
                           else np.lib.format.read_array_header_2_0)(m)
    return int(np.prod(shape, dtype=object)) * dtype.itemsize


def torch_load(path, what: str, max_bytes: int = 4 * 2**30):
    """torch.load(weights_only=True) of input file `path` (see `open_input`): pickled code never runs.
    ValueError naming the file for anything torch cannot read."""
    import warnings

    import torch

    with open_input(path, what, max_bytes) as f:
        try:
            with warnings.catch_warnings():  # e.g. "pickle protocol 4" on foreign files: we raise below
                warnings.simplefilter("ignore")
                return torch.load(f, map_location="cpu", weights_only=True)
        except Exception as e:  # pickle/zip errors of every kind
            raise ValueError(f"{path}: not a readable {what} ({torch_load_reason(e)})") from None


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

    def integer(s: str) -> int:  # within int64, so that every later check and numpy can take it
        if len(s.lstrip("-")) > MAX_INT_DIGITS:
            raise BadInput(f"{path}: an integer of {len(s.lstrip('-')):,} digits ({s[:12]}...), more than the "
                           f"{MAX_INT_DIGITS} a knot file holds")
        return int(s)

    try:
        obj = json.loads(text, parse_int=integer)
    except json.JSONDecodeError as e:
        raise BadInput(f"{path}: not JSON (line {e.lineno} column {e.colno}: {e.msg})") from None
    except RecursionError:
        raise BadInput(f"{path}: nested deeper than {MAX_NESTING} levels") from None
    check_nesting(obj, str(path))
    return obj


# ---- names that become path components, and folders knot may clear ----
SAFE_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.+-]{0,99}")  # never '', '.', '..', a '/' or a newline


def check_name(name, what: str) -> str:
    """`name`, which becomes a file or folder name, if it is 1 to 100 letters, digits, '_', '.',
    '+' or '-' starting with a letter or digit (BadInput naming it otherwise)."""
    if not isinstance(name, str) or not SAFE_NAME.fullmatch(name):
        shown = repr(name)[:80]
        raise BadInput(f"{what} {shown}: a name must be 1 to 100 letters, digits, '_', '.', '+' or '-', "
                       "starting with a letter or digit")
    return name


def _raise_ctrl_c(*_):
    if _WRITING:  # within an atomic write: after it
        _PENDING.append(True)
        return
    raise KeyboardInterrupt()


@contextmanager
def as_ctrl_c(*signals):
    """Within: each of `signals` (SIGINT, SIGTERM, SIGHUP) raises KeyboardInterrupt, as Ctrl-C does,
    so that the work ends the same way (saved, a line on resuming), but never inside an atomic write
    (it waits for the file to be whole); the old handlers come back after. Off the main thread,
    where no handler can be set, nothing changes."""
    old = {}
    try:
        for sig in signals:
            old[sig] = signal.signal(sig, _raise_ctrl_c)
    except ValueError:  # not the main thread
        pass
    try:
        yield
    finally:
        for sig, handler in old.items():
            signal.signal(sig, handler)


def same_file(a, b) -> bool:
    """`a` and `b` name one existing file (so writing `a` would destroy input `b`)."""
    try:
        return os.path.samefile(a, b)
    except OSError:
        return False


def inside(base, path, what: str = "--out") -> Path:
    """`path`, after checking that it resolves (links followed) to a place inside folder `base`."""
    b, p = os.path.realpath(base), os.path.realpath(path)
    if not within(b, p):
        raise BadInput(f"{path}: resolves to {p}, outside {what} {base}")
    return Path(path)


def no_links(base, *paths, what: str = "folder") -> None:
    """BadInput when one of `paths`, or a folder between `base` and it, is a symbolic link: a folder
    knot may clear (`--force`) or delete files in is never reached through a link."""
    base = Path(base)
    if base.is_symlink():
        raise BadInput(f"{base}: is a symbolic link; knot never writes over a {what} through a link")
    for path in paths:
        cur = base
        for part in Path(path).relative_to(base).parts:
            cur = cur / part
            if cur.is_symlink():
                raise BadInput(f"{cur}: is a symbolic link; knot never writes over a {what} through a link")


def _can_write_in(folder: Path) -> bool:
    try:
        fd, tmp = tempfile.mkstemp(dir=folder, prefix=".knot-probe-")
    except OSError:
        return False
    os.close(fd)
    os.unlink(tmp)
    return True


def check_out_dir(path, what: str = "--out", confined: bool = True) -> Path:
    """An output folder, checked before any work: an existing folder knot can write in, or one it
    can create (its nearest existing ancestor is a writable folder). BadInput naming it otherwise.
    Nothing is created; with `confined`, later writes under it must stay inside it (`confine`)."""
    p = Path(path)
    if not str(path):
        raise BadInput(f"{what} '': an empty folder name; give a folder, e.g. {what} runs/x")
    label = f"{what} {path}"
    long = [part for part in p.parts if len(os.fsencode(part)) > 255]
    if long:
        raise BadInput(f"{label}: the name {long[0][:40]}... has {len(os.fsencode(long[0]))} bytes, more than "
                       "the 255 a file system allows")
    if p.is_symlink() and not p.exists():
        raise BadInput(f"{label}: a broken symbolic link")
    if p.exists() and not p.is_dir():
        raise BadInput(f"{label}: is a file, not a folder")
    probe = p.absolute()
    while not probe.exists() and probe.parent != probe:
        if probe.is_symlink():  # a link to nothing, or a loop of links: mkdir would fail after the work
            raise BadInput(f"{label}: {probe} is a broken symbolic link (or a loop of links)")
        probe = probe.parent
    if not probe.is_dir():
        raise BadInput(f"{label}: cannot create it, {probe} is a file")
    if not _can_write_in(probe):
        raise BadInput(f"{label}: cannot write in {probe} (read-only or no permission)")
    if confined:
        confine(p, what)
        no_escaping_links(p, what)
    return p


MAX_SCANNED = 200_000  # entries of an output folder looked at for links that lead out of it


def no_escaping_links(folder, what: str = "--out") -> None:
    """BadInput, before any work, when a symbolic link inside output folder `folder` leads out of it
    (knot would write through it later); links not followed, at most MAX_SCANNED entries looked at."""
    real, seen = os.path.realpath(folder), 0
    for root, dirs, files in os.walk(folder):
        for name in dirs + files:
            seen += 1
            p = os.path.join(root, name)
            if os.path.islink(p) and not within(real, os.path.realpath(p)):
                raise BadInput(f"{p}: a symbolic link that leads to {os.path.realpath(p)}, outside {what} {folder}; "
                               "knot writes only inside its output folder, so remove the link")
        if seen > MAX_SCANNED:
            return


def check_out_file(path, what: str, regular: bool = False) -> Path:
    """An output file, checked before any work: not a folder, in a folder knot can write in or create.
    `regular`: a file knot keeps inside a run's folder, so a FIFO or a device there is refused too."""
    p = Path(path)
    if is_stdout(p) and not regular:
        return p
    if p.is_dir():
        raise BadInput(f"{what} {path}: is a folder, not a file")
    try:
        special = _special_target(p)  # a block device or a socket is refused; a FIFO or a char device is written through
    except BadInput as e:
        raise BadInput(f"{what} {e}") from None
    if special is not None and regular:
        raise BadInput(f"{what} {path}: is {_kind(os.stat(p).st_mode)}, not a regular file; remove it")
    check_out_dir(p.parent if str(p.parent) else ".", f"{what} {path}: its folder", confined=False)
    return p


def check_fresh_dir(path, force: bool = False, what: str = "--out", root=None, keep: dict | None = None) -> Path:
    """An output folder that must not mix runs: `check_out_dir`, and an existing non-empty folder is
    refused unless `force` (then `clear_dir` empties it once every other check has passed). A folder
    to clear is never reached through a symbolic link (from `root`, the option's own folder, down to
    it), and never holds, nor lies inside, one of the run's inputs (`keep`: option name -> path).
    Nothing is changed here."""
    p = check_out_dir(path, what)
    if p.is_dir() and any(p.iterdir()):
        if not force:
            raise BadInput(f"{what} {path}: not empty; choose another folder, or pass --force to clear it first")
        no_links(root if root is not None else p, p, what="run folder")
        real = os.path.realpath(p)
        for option, given in (keep or {}).items():
            if given is not None and str(given) != "-":
                g = os.path.realpath(given)
                holds = within(real, g)
                if holds or within(g, real):
                    raise BadInput(f"{option} {given}: --force would clear {path}, which "
                                   f"{'holds it' if holds else 'lies inside it'}; move one of them")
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


MAX_COUNT = 10**12  # steps, episodes or curves a file may count


def file_number(v, what: str, lo: float, hi: float, integer: bool = False):
    """A number read from a file: an int (with `integer`) or a finite real, in [lo, hi]; ValueError
    naming `what` otherwise (a bool, a string such as "nan", NaN, or out of range)."""
    kinds = int if integer else (int, float)
    if isinstance(v, bool) or not isinstance(v, kinds) or not lo <= v <= hi:  # NaN is never in range
        raise ValueError(f"{what} {v!r} is not {'an integer' if integer else 'a number'} in [{lo:,g}, {hi:,g}]")
    return v if integer else float(v)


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
