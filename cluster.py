"""The rope worker pool on a Ray cluster, and the Ray start-up shared with the sweep runner.

`make_pool(workers, address=None)` is the one hook for `knot train --address` and
`knot tie --address`: without an address it returns `rope_sim.Pool(workers)` and imports nothing
of Ray; with one it returns a `RayPool`, the same interface (`run(jobs) -> results in order`,
`close()`, a context manager) whose workers are Ray actors on that cluster, each holding its own
`RopeSim` built once. Results equal serial execution, as `rope_sim.Pool`'s do: every job is a
restore + execute from its snapshot.

Nothing of Ray is imported at module level; `import ray` happens in `connect()`.

Code on the cluster: with an address, the driver ships its own copy of the package (the flat
modules, the `sweeps` package and the shipped data in `policies/`) as the job's `working_dir`,
so the cluster runs exactly the driver's code; its nodes need only the dependencies (numpy, mujoco,
torch, ray) in a Python of the same minor version. Ray 2.61 clusters use token authentication:
the client needs the cluster's token in ~/.ray/auth_token, $RAY_AUTH_TOKEN_PATH or $RAY_AUTH_TOKEN. Without an address (a private local instance, used by
`knot sweep`), the workers inherit the driver's environment and `PYTHONPATH`.
"""
from __future__ import annotations

import logging
import os
import secrets
import shutil
import socket
import tempfile
from pathlib import Path

import numpy as np

import util

# Set before `import ray`: no usage stats, the legacy Tune reporter (so verbose=0 is silent),
# trials keep the driver's cwd, and no TensorBoard logger (which would import torch into the
# driver).
QUIET_ENV = {
    "RAY_USAGE_STATS_ENABLED": "0",
    "RAY_AIR_NEW_OUTPUT": "0",
    "RAY_CHDIR_TO_TRIAL_DIR": "0",
    "TUNE_DISABLE_AUTO_CALLBACK_LOGGERS": "1",
}

# What a cluster needs of the package: the flat modules (pyproject's py-modules), the sweeps
# package, and the data files that planner.py / evaluate.py find beside them.
CODE_MODULES = ("knot", "util", "evidence", "trajectory", "rope_sim", "topology", "knots", "sac", "mdp", "rope_env", "skills", "train", "prior",
                "inverse", "planner", "evaluate", "pictures", "bench", "display", "options", "cluster",
                "archive", "skill_eval")
CODE_DATA = ("policies",)
ROOT = Path(__file__).resolve().parent

# Ray's Unix sockets live at <temp>/session_<date>_<time>_<usec>_<pid>/sockets/<name>: about
# 62 characters below the temp folder, and the socket path limit is 107 bytes.
MAX_TEMP_DIR_CHARS = 40

# A HOST:PORT address must accept a TCP connection within this many seconds.
REACH_TIMEOUT_S = 5.0

# Rope workers must be placed within this many seconds, or the pool reports the cluster as full.
ACTOR_START_TIMEOUT_S = 120.0


def stage_code() -> str:
    """A fresh temp folder holding a copy of the package's code and data, to ship as a Ray
    `working_dir` (the caller removes it; Ray uploads it during `ray.init`)."""
    dest = Path(tempfile.mkdtemp(prefix="knot-code-"))
    ignore = shutil.ignore_patterns("__pycache__", "*.pyc", "*.tmp*")
    for name in [f"{m}.py" for m in CODE_MODULES] + ["sweeps", *CODE_DATA]:
        src = ROOT / name
        if src.is_dir():
            shutil.copytree(src, dest / name, ignore=ignore)
        elif src.is_file():
            shutil.copy2(src, dest / name)
    return str(dest)


def short_temp_dir() -> str:
    """A fresh, short, absolute folder for a private Ray instance's session files.

    In the system temp folder (never the repository), as `knot-ray-XXXXXXXX`; `/tmp` is used when
    the system temp path is too long for Ray's socket paths. The caller removes it.
    """
    base = tempfile.gettempdir()
    if len(base) > MAX_TEMP_DIR_CHARS - 18 and os.path.isdir("/tmp"):
        base = "/tmp"
    path = tempfile.mkdtemp(prefix="knot-ray-", dir=base)
    if len(path) > MAX_TEMP_DIR_CHARS:
        raise RuntimeError(f"temp folder {path!r} is too long for Ray's socket paths; set TMPDIR=/tmp")
    return path


def _check_reachable(address: str) -> None:
    """Fail fast on a HOST:PORT nobody listens on (`ray.init` would retry for minutes); `auto` is
    the address in RAY_ADDRESS or in the file `ray start` leaves in the temp folder (ray/ray_current_cluster)."""
    if address == "auto":
        found = os.environ.get("RAY_ADDRESS", "").strip()
        current = Path(tempfile.gettempdir()) / "ray" / "ray_current_cluster"
        if not found and current.is_file():
            found = current.read_text(errors="replace").strip().splitlines()[0] if current.stat().st_size else ""
        if not found:
            raise RuntimeError("cannot connect to the Ray cluster at 'auto': no running Ray instance was found "
                               "(start one with `ray start --head`, or give --address HOST:PORT)")
        address = found
    if "://" in address or address == "auto":
        return
    host, _, port = address.rpartition(":")
    try:
        socket.create_connection((host or "127.0.0.1", int(port)), timeout=REACH_TIMEOUT_S).close()
    except (OSError, ValueError) as e:
        raise RuntimeError(f"cannot connect to the Ray cluster at {address!r}: "
                           f"{e.strerror or e if isinstance(e, OSError) else 'expected HOST:PORT'}") from None


def private_token() -> None:
    """Give a private local Ray instance a fresh secret: with Ray's token authentication on, every
    connection to its GCS, raylet and workers must present it. Ray 2.61's gRPC servers listen on all
    interfaces whatever node IP is given (measured with `ss -ltnp`), so the token is what keeps the
    instance private. Only this process and the processes it starts (which inherit the environment)
    hold it. A token the user configured already is kept."""
    if not any(os.environ.get(k) for k in ("RAY_AUTH_TOKEN", "RAY_AUTH_TOKEN_PATH")):
        os.environ["RAY_AUTH_TOKEN"] = secrets.token_hex(32)
    os.environ["RAY_AUTH_MODE"] = "token"


def connect(address: str | None = None, *, num_cpus: int | None = None, temp_dir: str | None = None) -> bool:
    """Start Ray quietly: join `address`, or start a private local instance when it is None.

    Returns True when this call initialised Ray (the caller then calls `ray.shutdown()`), False
    when Ray was already initialised in this process (it is reused as it is).
    """
    for key, value in QUIET_ENV.items():
        os.environ.setdefault(key, value)
    import ray

    if ray.is_initialized():
        return False
    kwargs = dict(log_to_driver=False, logging_level=logging.ERROR)
    if address is None:
        # The local workers inherit this environment: make the package importable even when it
        # is not installed (a checkout run as `python -m knot`).
        path = os.environ.get("PYTHONPATH", "")
        if str(ROOT) not in path.split(os.pathsep):
            os.environ["PYTHONPATH"] = os.pathsep.join(p for p in (str(ROOT), path) if p)
        kwargs.update(num_cpus=num_cpus or util.usable_cpus(), include_dashboard=False,
                      object_store_memory=256 * 2**20)
        private_token()
        if temp_dir is not None:
            kwargs["_temp_dir"] = temp_dir
    staged = None
    if address is not None:
        _check_reachable(address)
        staged = stage_code()
        kwargs.update(address=address, runtime_env={"working_dir": staged})
    try:
        ray.init(**kwargs)
    except Exception as e:  # ConnectionError, authentication, a missing ray[client] ...: one line
        if address is None:
            raise
        first = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
        raise RuntimeError(f"cannot connect to the Ray cluster at {address!r}: {first}") from None
    finally:
        if staged is not None:
            shutil.rmtree(staged, ignore_errors=True)
    return True


def _rope_worker_class():
    import ray

    @ray.remote(num_cpus=1)
    class RopeWorker:
        """One rope model, built once; executes chunks of (snapshot, curve) jobs in order."""

        def __init__(self, cfg):
            for var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MUJOCO_NUM_THREADS"):
                os.environ[var] = "1"
            import rope_sim

            self._rope_sim = rope_sim
            self._sim = rope_sim.RopeSim(cfg)

        def ready(self) -> bool:
            return True

        def run(self, jobs):
            return [self._rope_sim.run_curve(self._sim, s, c) for s, c in jobs]

    return RopeWorker


class RayPool:
    """`rope_sim.Pool` as Ray actors on an existing cluster: `run(jobs)` returns results in order.

    workers: the number of rope actors, one CPU each (default: the cluster's free CPUs).
    address: the cluster (`auto`, or the head's `HOST:PORT`), as for `ray.init`; a Ray Client
    address (`ray://HOST:10001`) needs the `ray[client]` extra, which knot does not install.
    If Ray is already initialised in this process, that connection is used and kept on close.
    """

    def __init__(self, workers: int | None = None, cfg=None, address: str = "auto"):
        import rope_sim

        if workers is not None and int(workers) < 1:
            raise ValueError(f"workers={workers} must be >= 1")
        self.cfg = cfg or rope_sim.PhysicsConfig()
        self._curve_type = rope_sim.Curve
        self._owns_ray = connect(address)
        import ray

        self._ray = ray
        self._actors = []
        try:
            if workers is None:
                workers = max(1, int(ray.available_resources().get("CPU", 1)))
            self.workers = int(workers)
            cls = _rope_worker_class()
            self._actors = [cls.remote(self.cfg) for _ in range(self.workers)]
            ready, _ = ray.wait([a.ready.remote() for a in self._actors], num_returns=self.workers,
                                timeout=ACTOR_START_TIMEOUT_S)
            if len(ready) < self.workers:
                cpus = ray.cluster_resources().get("CPU", 0)
                raise RuntimeError(f"only {len(ready)} of {self.workers} rope workers started within "
                                   f"{ACTOR_START_TIMEOUT_S:.0f} s (the cluster has {cpus:g} CPUs)")
            ray.get(ready)  # raises the actor's own error if its constructor failed
        except BaseException:
            self.close()
            raise

    def _checked(self, jobs) -> list:
        jobs = [(np.asarray(s, dtype=np.float64), c) for s, c in jobs]
        for _, c in jobs:
            if not isinstance(c, self._curve_type):
                raise TypeError("jobs must be (snapshot, Curve) pairs")
        if not self._actors:
            raise RuntimeError("RayPool is closed")
        return jobs

    def _chunks(self, jobs) -> list:
        """The jobs in chunks of about 1/8 of each actor's share (fewer round trips, still balanced)."""
        size = max(1, len(jobs) // (self.workers * 8))
        return [jobs[i:i + size] for i in range(0, len(jobs), size)]

    def run(self, jobs) -> list:
        jobs = self._checked(jobs)
        if not jobs:
            return []
        ray = self._ray
        chunks = self._chunks(jobs)
        out: list = [None] * len(chunks)
        todo = iter(range(len(chunks)))
        pending = {}

        def submit(actor) -> None:
            i = next(todo, None)
            if i is not None:
                pending[actor.run.remote(chunks[i])] = (i, actor)

        # two chunks in flight per actor, so that an actor never waits for the driver
        for actor in self._actors * 2:
            submit(actor)
        while pending:
            (ref,), _ = ray.wait(list(pending), num_returns=1)
            i, actor = pending.pop(ref)
            out[i] = ray.get(ref)
            submit(actor)
        return [r for chunk in out for r in chunk]

    def submit(self, jobs):
        """Start the curves, the chunks dealt to the actors in turn, and return a function that waits
        for their results (in order): the driver works meanwhile (train's overlapped loop)."""
        refs = [self._actors[k % len(self._actors)].run.remote(chunk)
                for k, chunk in enumerate(self._chunks(self._checked(jobs)))]
        return lambda: [r for chunk in self._ray.get(refs) for r in chunk]

    def close(self) -> None:
        for actor in self._actors:
            self._ray.kill(actor)
        self._actors = []
        if self._owns_ray:
            self._ray.shutdown()
            self._owns_ray = False

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:  # exceptions propagate
        self.close()


def make_pool(workers: int | None = None, address: str | None = None, cfg=None):
    """The rope worker pool: `rope_sim.Pool(workers, cfg)` without an address (no Ray imported;
    workers=None: one per core this process may use),
    a `RayPool` of `workers` actors on the cluster at `address` with one."""
    if address is None:
        import rope_sim

        return rope_sim.Pool(util.usable_cpus() if workers is None else workers, cfg)
    return RayPool(workers, cfg, address)
