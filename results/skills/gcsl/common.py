"""What the behaviour-cloning experiments of this folder share: the recipe's rewards and SAC
settings, the prior data set of a level (collected once, as `knot train --prior-curves` does, and
saved), and skill-eval of one actor on the level's 100 shipped goals. Imported by the scripts here,
run from the repository root."""
import os, sys
import numpy as np
sys.path.insert(0, ".")
import train, prior, sac, skills, mdp

R = mdp.Rewards(1.0, -0.05, -0.25, -1.0)
CFG = sac.SACConfig()


def bc_args():
    """One torch thread; LEVEL CURVES ARCHIVE DATA.npz WORKERS OUT.json from the command line."""
    import torch
    torch.set_num_threads(1)
    a = sys.argv[1:7]
    return int(a[0]), int(a[1]), a[2], a[3], int(a[4]), a[5]


def prior_set(pool, level, n_curves, archive, data_path):
    """(obs, act) of the level agent's success labels from n_curves random curves (seed [0, level]),
    read from data_path if it exists, else collected and saved there. archive '-': the level-0
    start archive `knot train` builds (seed 0)."""
    if os.path.exists(data_path):
        z = np.load(data_path)
        return z["obs"], z["act"]
    arch = train.level0_archive(pool, seed=0) if archive == "-" else train.Archive.load(archive)
    data = prior.collect(pool, lambda n, rng: train.sample_goals(arch, "C", level, n, rng), n_curves, R, "C", [0, level])
    O, A = data.successes[f"G{level}"]
    np.savez_compressed(data_path, obs=O, act=A)
    return O, A


def shipped_eval(pool, level, agent):
    """skill-eval of one agent on policies/level{level}/goals.npz, deterministic actions, M = 7."""
    goals = skills.load_goals(f"policies/level{level}/goals.npz")
    pol = skills.Skills({f"G{level}": agent}, "C", M=7, rewards=R).policy(True)
    return skills.evaluate_goals(pool, goals, pol, 7, R, "C")
