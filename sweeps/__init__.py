"""Sweeps on Ray Tune and the rope worker pool on a Ray cluster.

- `sweeps.runner`: the YAML schema (`load_sweep`), the grid expansion and the Ray Tune runner
  (`run_sweep`), used by `knot sweep FILE.yaml`.
- `sweeps.cluster`: `make_pool(workers, address=None)`, which returns `rope_sim.Pool` without an
  address and a `RayPool` (the same interface, as Ray actors on an existing cluster) with one.
- `sweeps/*.yaml`: the shipped sweep files (partitions, rewards, smoke).

Nothing here imports Ray at module level: Ray is imported only when a sweep runs or an address
is given.
"""
