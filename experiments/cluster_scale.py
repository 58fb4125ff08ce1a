"""`knot train --address` on a local multi-node Ray cluster at N rope workers: a head node and
further nodes on loopback, one CPU each, so that N workers span N nodes (`ray.cluster_utils.Cluster`,
token authentication), each `knot train` a separate driver process, as a user's would be. Each N
trains the same short G0 run (the shipped level-0 recipe without prior data, seed 0); the run's own
loop record gives curves/s, updates/s and the learner's waiting. A local pool at the same N is
measured beside it, in the same run. On a 2-core machine the nodes share those 2 cores: the figures
show that the cluster path works and what it costs, not how it scales.

    python -m experiments.cluster_scale OUT.json [--steps 1500] [--random-steps 250] [--workers 1,2,4] [--nodes 4]"""
import argparse
import json
import os
import secrets
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import util

ROOT = Path(__file__).resolve().parent.parent


def train(out: Path, workers: int, steps: int, random_steps: int, staleness: int, address: str | None,
          env: dict) -> dict:
    """One short `knot train` run as its own process; its JSON result."""
    cmd = [sys.executable, "-m", "knot", "train", "--config", "recipes/skills-C-level0.yaml", "--prior-curves", "0",
           "--bc-steps", "0", "--steps", str(steps), "--random-steps", str(random_steps),
           "--eval-every", "0", "--eval-episodes", "8",
           "--staleness", str(staleness), "--seed", "0", "--workers", str(workers), "--quiet", "--json",
           "--out", str(out)] + (["--address", address] if address else [])
    t = time.monotonic()
    r = subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True, timeout=1800)
    if r.returncode != 0:
        raise SystemExit(f"{' '.join(cmd)}: exit {r.returncode}: {r.stderr[-2000:]}")
    res = json.loads(r.stdout.strip().splitlines()[-1])
    loop = res["loop"]
    return {"workers": workers, "staleness": staleness, "cluster": address is not None,
            "curves": loop["curves"], "loop_seconds": loop["seconds"], "process_seconds": time.monotonic() - t,
            "curves_per_s": loop["curves"] / loop["seconds"], "updates_per_s": loop["updates"] / loop["seconds"],
            "learner_wait_share": loop["wait_seconds"] / loop["seconds"]}


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(prog="python -m experiments.cluster_scale", description=__doc__.split("\n\n")[0])
    ap.add_argument("out", help="the JSON file to write")
    ap.add_argument("--steps", type=int, default=1500)
    ap.add_argument("--random-steps", type=int, default=250, 
                    help="uniform curves before SAC (the recipe's 1,000 would leave a short run without updates)")
    ap.add_argument("--workers", default="1,2,4")
    ap.add_argument("--nodes", type=int, default=4, help="Ray nodes, the head included (1 CPU each)")
    ap.add_argument("--staleness", type=int, default=1)
    a = ap.parse_args(argv)
    ns = [int(x) for x in a.workers.split(",")]
    if a.steps < 1 or a.nodes < 1 or min(ns) < 1 or not 0 <= a.random_steps < a.steps:
        ap.error("--steps, --nodes and --workers must be positive, and --random-steps below --steps")
    try:
        util.check_out_file(a.out, "OUT")
    except ValueError as e:  # util.BadInput: one line, exit 2
        ap.error(util.one_line(e))
    from ray.cluster_utils import Cluster

    token = secrets.token_hex(32)
    os.environ.update(RAY_AUTH_MODE="token", RAY_AUTH_TOKEN=token, RAY_USAGE_STATS_ENABLED="0")
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    work = Path(tempfile.mkdtemp(prefix="knot-cluster-"))
    rows = []
    cluster = Cluster(initialize_head=True, head_node_args={"num_cpus": 1, "include_dashboard": False})
    try:
        for _ in range(a.nodes - 1):
            cluster.add_node(num_cpus=1)
        cluster.wait_for_nodes()
        for n in ns:
            for address in (None, cluster.address):
                row = train(work / f"n{n}-{'ray' if address else 'local'}", n, a.steps, a.random_steps, a.staleness,
                            address, env)
                rows.append(row)
                print(json.dumps(row), flush=True)
    finally:
        cluster.shutdown()
        shutil.rmtree(work, ignore_errors=True)
    util.write_json(a.out, {"nodes": a.nodes, "cpus_per_node": 1, "host_cpus": os.cpu_count(), "steps": a.steps,
                            "random_steps": a.random_steps, "staleness": a.staleness, "rows": rows,
                            "date": time.strftime("%Y-%m-%d")})


if __name__ == "__main__":
    main()
