"""Sweeps on Ray Tune (the rope worker pool on a Ray cluster is the top-level `cluster.py`).

- `sweeps.runner`: the YAML schema (`load_sweep`), the grid expansion and the Ray Tune runner
  (`run_sweep`), used by `knot sweep FILE.yaml`.
- `sweeps/*.yaml`: the shipped sweep files (partitions, rewards, smoke).

Nothing here imports Ray at module level: Ray is imported only when a sweep runs or an address
is given.
"""
