"""Start states for the rope tests: short random walks from the straight rope."""
import numpy as np

import rope_sim


def walk_states(sim, n: int, seed: int, walk_len: int = 6) -> list:
    """n snapshots: the straight rope, then the results of random curves, back to the straight rope
    after every `walk_len` curves or an unstable one."""
    rng = np.random.default_rng(seed)
    straight = sim.reset()
    out, state = [], straight
    for i in range(n):
        out.append(state)
        res = rope_sim.run_curve(sim, state, rope_sim.random_curve(rng))
        state = res.snapshot if res.ok and (i + 1) % walk_len else straight
    return out
