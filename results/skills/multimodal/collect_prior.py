"""The prior-data recipe's first stage alone, saved for offline fitting: CURVES single random curves
from the level's start archive (prior.collect, the seed [0, LEVEL] that `knot train --prior-curves`
and results/skills/move-frame/bc_ab.py use, so the same data), labelled in hindsight; writes the
level agent's success examples (observation with the move frame, action). Run from the root:
    python results/skills/multimodal/collect_prior.py LEVEL CURVES ARCHIVE OUT.npz"""
import sys, time
import numpy as np
sys.path.insert(0, ".")
import rope_sim, train, prior, mdp
level, n_curves, archive, out = int(sys.argv[1]), int(sys.argv[2]), sys.argv[3], sys.argv[4]
R = mdp.Rewards(1.0, -0.05, -0.25, -1.0)
with rope_sim.Pool(1) as pool:
    arch = train.Archive.load(archive)
    t = time.time()
    data = prior.collect(pool, lambda n, rng: train.sample_goals(arch, "C", level, n, rng), n_curves, R, "C", [0, level])
    o, a = data.successes[f"G{level}"]
    np.savez_compressed(out, obs=o, act=a)
    print("collected", n_curves, round(time.time() - t), data.by_type, len(o), flush=True)
