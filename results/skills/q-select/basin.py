"""How wide is a move's basin? Random single curves from a level's start archive; every one whose
result is a legal move from its source is run again from the same configuration with its action
perturbed by Gaussian noise of each SIGMA (in action units, where [-1, 1] spans each curve
parameter; the link a0 too), and we count how often the same P-data comes out again.
Run from the root:  python results/skills/q-select/basin.py LEVEL CURVES ARCHIVE OUT.json"""
import json, sys, time
import numpy as np
sys.path.insert(0, ".")
import rope_sim, train, mdp
level, n_curves, archive, out_path = int(sys.argv[1]), int(sys.argv[2]), sys.argv[3], sys.argv[4]
SIGMAS = (0.0, 0.01, 0.03, 0.1, 0.3)
REPEATS = 4
arch = train.Archive.load(archive)
rng = np.random.default_rng([level, 77])
t0 = time.time()
wins = []  # (snapshot, action, source P-data, result P-data)
with rope_sim.Pool(1) as pool:
    for b in range(0, n_curves, 64):
        goals = train.sample_goals(arch, "C", level, 64, rng)
        acts = rng.uniform(-1, 1, (64, mdp.ACT_DIM))
        res = pool.run([(g[0].snapshot, mdp.action_to_curve(a)) for g, a in zip(goals, acts)])
        for (s, _), a, r in zip(goals, acts, res):
            if r.stable:
                p = mdp.crossings(r.points)[0]
                if mdp.successor_moves(s.pdata).get(p):
                    wins.append((s.snapshot, a, s.pdata, p))
    out = {"level": level, "curves": n_curves, "archive": archive, "successes": len(wins), "same_result": {}}
    for sig in SIGMAS:
        jobs, keys = [], []
        for j, (snap, a, src, p) in enumerate(wins):
            for k in range(REPEATS if sig > 0 else 1):
                aa = np.clip(a + sig * rng.standard_normal(mdp.ACT_DIM), -1, 1)
                jobs.append((snap, mdp.action_to_curve(aa)))
                keys.append(j)
        res = pool.run(jobs)
        same = [r.stable and mdp.crossings(r.points)[0] == wins[j][3] for j, r in zip(keys, res)]
        out["same_result"][str(sig)] = float(np.mean(same))
        print(sig, len(jobs), round(float(np.mean(same)), 3), round(time.time() - t0), flush=True)
out["seconds"] = time.time() - t0
json.dump(out, open(out_path, "w"), indent=1)
