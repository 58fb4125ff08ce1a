"""A local Ray cluster for the slow cluster tests (test_eval.py, test_sweeps.py): a head node and,
if asked, further nodes on loopback."""
from __future__ import annotations

import contextlib
import shutil
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path


def free_port() -> int:
    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port


PORTS = ["--node-manager-port", "--object-manager-port", "--dashboard-agent-listen-port", "--dashboard-agent-grpc-port",
         "--runtime-env-agent-port", "--metrics-export-port"]


def _stop(proc) -> None:
    proc.send_signal(signal.SIGTERM)
    try:
        proc.wait(60)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait(10)


@contextlib.contextmanager
def ray_head(tmp_path: Path, env: dict, workers: int = 0):
    """`ray start --head --block` (2 CPUs, free ports, its own temp folder) with environment `env`
    (which holds its RAY_AUTH_TOKEN), and `workers` further nodes of 1 CPU each joined to it, each
    stopped by signalling its own process only. Yields {'address', 'token'}."""
    from cluster import short_temp_dir

    temp = short_temp_dir()
    port = free_port()
    ray = str(Path(sys.executable).parent / "ray")
    cmd = [ray, "start", "--head", "--block", f"--port={port}", "--num-cpus=2",
           f"--temp-dir={temp}", "--include-dashboard=false", "--disable-usage-stats",
           f"--object-store-memory={100 * 2**20}"] + [f"{p}={free_port()}" for p in PORTS]
    log = open(tmp_path / "head.log", "w")
    proc = subprocess.Popen(cmd, env=env, cwd=tmp_path, stdout=log, stderr=subprocess.STDOUT, start_new_session=True)
    nodes = []
    try:
        deadline = time.monotonic() + 60
        while True:
            assert proc.poll() is None, (tmp_path / "head.log").read_text()[-2000:]
            try:
                socket.create_connection(("127.0.0.1", port), timeout=0.5).close()
                break
            except OSError:
                assert time.monotonic() < deadline, "the Ray head did not come up"
                time.sleep(0.2)
        for k in range(workers):
            node = [ray, "start", "--block", f"--address=127.0.0.1:{port}", "--num-cpus=1",
                    f"--object-store-memory={100 * 2**20}"] + [f"{p}={free_port()}" for p in PORTS]
            nodes.append(subprocess.Popen(node, env=env, cwd=tmp_path, stdout=log, stderr=subprocess.STDOUT,
                                          start_new_session=True))
        if workers:
            _wait_for_nodes(f"127.0.0.1:{port}", 1 + workers, env, tmp_path)
        yield {"address": f"127.0.0.1:{port}", "token": env["RAY_AUTH_TOKEN"]}
    finally:
        for p in nodes:
            _stop(p)
        _stop(proc)
        log.close()
        shutil.rmtree(temp, ignore_errors=True)


def _wait_for_nodes(address: str, n: int, env: dict, tmp_path: Path) -> None:
    """Until the cluster at `address` has `n` live nodes (a probe driver asks it)."""
    probe = ("import ray, sys, time\n"
             f"ray.init(address={address!r}, logging_level='ERROR')\n"
             "t = time.monotonic()\n"
             f"while sum(x['Alive'] for x in ray.nodes()) < {n}:\n"
             "    assert time.monotonic() - t < 90, ray.nodes()\n"
             "    time.sleep(0.5)\n")
    r = subprocess.run([sys.executable, "-c", probe], env=env, cwd=tmp_path, capture_output=True, text=True, timeout=180)
    assert r.returncode == 0, r.stderr[-2000:] + (tmp_path / "head.log").read_text()[-2000:]
