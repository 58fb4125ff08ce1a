"""A one-node Ray cluster for the slow cluster tests (test_eval.py, test_sweeps.py)."""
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


@contextlib.contextmanager
def ray_head(tmp_path: Path, env: dict):
    """`ray start --head --block` (2 CPUs, free ports, its own temp folder) with environment `env`
    (which holds its RAY_AUTH_TOKEN), stopped by signalling that process only. Yields
    {'address', 'token'}."""
    from cluster import short_temp_dir

    temp = short_temp_dir()
    port = free_port()
    ports = ["--node-manager-port", "--object-manager-port", "--dashboard-agent-listen-port",
             "--dashboard-agent-grpc-port", "--runtime-env-agent-port", "--metrics-export-port"]
    cmd = [str(Path(sys.executable).parent / "ray"), "start", "--head", "--block", f"--port={port}", "--num-cpus=2",
           f"--temp-dir={temp}", "--include-dashboard=false", "--disable-usage-stats",
           f"--object-store-memory={100 * 2**20}"] + [f"{p}={free_port()}" for p in ports]
    log = open(tmp_path / "head.log", "w")
    proc = subprocess.Popen(cmd, env=env, cwd=tmp_path, stdout=log, stderr=subprocess.STDOUT, start_new_session=True)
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
        yield {"address": f"127.0.0.1:{port}", "token": env["RAY_AUTH_TOKEN"]}
    finally:
        proc.send_signal(signal.SIGTERM)
        try:
            proc.wait(60)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(10)
        log.close()
        shutil.rmtree(temp, ignore_errors=True)
