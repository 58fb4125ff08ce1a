"""Does behaviour cloning at a level fail for want of fitting its data, or of generalising to
other start configurations? CURVES single random curves from the level's start archive (its own
seed), labelled in hindsight. The archive's configurations are split in two halves A and B (by a
hash of the snapshot); a fresh actor is fitted to the successes of the curves started from A
only (1,000 and 5,000 steps). Then, with deterministic actions and M = 7, it is asked for the move
that a successful random curve made, from that curve's start: 100 such goals from A ('seen': the
very pairs it was fitted to), 100 from B ('unseen': goals as easy, from starts it never saw), and
the level's 100 shipped goals ('shipped': uniform over moves, mostly ones random curves seldom
make). Run from the repository root:
    python results/skills/gcsl/memorize.py LEVEL CURVES ARCHIVE WORKERS OUT.json"""
import json, sys
import numpy as np, torch
sys.path.insert(0, ".")
import rope_sim, train, prior, sac, skills, mdp
from mdp import OBS_BASE_DIM, ACT_DIM

torch.set_num_threads(1)
level, n_curves, archive, workers, out_path = int(sys.argv[1]), int(sys.argv[2]), sys.argv[3], int(sys.argv[4]), sys.argv[5]
R = mdp.Rewards(1.0, -0.05, -0.25, -1.0)
key = f"G{level}"
arch = train.Archive.load(archive)
rng = np.random.default_rng([7, level])
goals = train.sample_goals(arch, "C", level, n_curves, rng)
with rope_sim.Pool(workers) as pool:
    pol = mdp.random_policy([np.random.default_rng([7, level, i]) for i in range(n_curves)])
    eps = mdp.run_episodes(pool, [g[0] for g in goals], [g[1] for g in goals], pol, 1, rewards=R)
    import zlib
    O, A, seen, unseen = [], [], [], []
    for e, g in zip(eps, goals):
        if e.outcome == "invalid":
            continue
        half = zlib.crc32(np.ascontiguousarray(g[0].snapshot).tobytes()) % 2
        moves = mdp.successor_moves(e.src).get(e.achieved) or []
        if moves:
            (seen if half == 0 else unseen).append((g[0], moves[0]))
        if half:
            continue
        for f in prior.labelled_episodes(e):
            for m, tr in mdp.her_copies(f, R) + ([(f.move, mdp.episode_transitions(f, R))] if f.success else []):
                O.append(tr[0][0]); A.append(tr[1][0])
    O, A = np.stack(O).astype(np.float32), np.stack(A).astype(np.float32)
    cfg = sac.SACConfig()
    out = {"level": level, "curves": n_curves, "seen_success_curves": len(seen), "unseen_success_curves": len(unseen),
           "labels": len(O)}
    for steps in (1000, 5000):
        agent = sac.SAC(OBS_BASE_DIM, ACT_DIM, cfg, seed=skills.agent_seed(0, key))
        info = prior.bc_warm_start(agent, O[:, :OBS_BASE_DIM], A, steps, cfg.batch_size, cfg.actor_lr, seed=31)
        sk = skills.Skills({key: agent}, "C", M=7, rewards=R).policy(True)
        row = {"loglik_train": info["loglik_train_after"], "loglik_holdout": info["loglik_holdout_after"]}
        for name, gs in (("seen", seen), ("unseen", unseen)):
            pick = np.random.default_rng(3).permutation(len(gs))[:100]
            r = skills.evaluate_goals(pool, [gs[i] for i in pick], sk, 7, R, "C")
            row[name], row[name + "_per_type"] = r["success_rate"], r["per_move_type"]
        r = skills.evaluate_goals(pool, skills.load_goals(f"policies/level{level}/goals.npz"), sk, 7, R, "C")
        row["shipped"], row["shipped_per_type"] = r["success_rate"], r["per_move_type"]
        out[f"bc{steps}"] = row
        print(steps, json.dumps(out[f"bc{steps}"]), flush=True)
    json.dump(out, open(out_path, "w"), indent=1)
