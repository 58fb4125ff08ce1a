"""Random single curves from a level's start archive, kept whole for the success model: per curve
and symmetric image, the scaled points before, the action, the source P-data, the passage params
and the P-data reached. Run from the root:
    python results/skills/q-select/collect.py LEVEL CURVES ARCHIVE OUT.npz [SEED]"""
import sys, time
import numpy as np, torch
sys.path.insert(0, ".")
import rope_sim, train, prior, mdp
torch.set_num_threads(1)
level, n_curves, archive, out = int(sys.argv[1]), int(sys.argv[2]), sys.argv[3], sys.argv[4]
seed = int(sys.argv[5]) if len(sys.argv) > 5 else 0
R = mdp.Rewards(1.0, -0.05, -0.25, -1.0)
arch = train.Archive.load(archive)
rng = np.random.default_rng([seed, level, 13])
eta, act, src, got, params = [], [], [], [], []
t0, done, invalid = time.time(), 0, 0
with rope_sim.Pool(1) as pool:
    while done < n_curves:
        b = min(64, n_curves - done)
        goals = train.sample_goals(arch, "C", level, b, rng)
        pol = mdp.random_policy([np.random.default_rng([seed, level, 14, done + i]) for i in range(b)])
        eps = mdp.run_episodes(pool, [g[0] for g in goals], [g[1] for g in goals], pol, 1, rewards=R)
        done += b
        for e in eps:
            if e.outcome == "invalid":
                invalid += 1
            for f in prior.labelled_episodes(e):
                eta.append(mdp.scale_eta(mdp.observe(f.start.points)))
                act.append(f.actions[0])
                src.append(f.src.compact())
                got.append(f.achieved.compact())
                params.append(np.asarray(f.start.params, np.float32))
        if done % 1280 == 0:
            print(done, round(time.time() - t0), flush=True)
np.savez_compressed(out, eta=np.stack(eta), act=np.stack(act).astype(np.float32), src=np.array(src), got=np.array(got),
                    params=np.stack(params), curves=n_curves, invalid=invalid, seconds=time.time() - t0)
print("saved", len(eta), "images", invalid, "invalid", round(time.time() - t0), "s")
