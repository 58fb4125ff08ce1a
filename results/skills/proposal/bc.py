"""Behaviour cloning at a level on prior data collected by uniform curves against the move-aware
proposal (`mdp.move_aware_policy`: each curve carries a link of the requested move's over segment
across its under segment). Both arms: CURVES curves from the archive's starts (seed [0, LEVEL], the
starts and requested moves the same in both), labelled by hindsight as `knot train --prior-curves`
does; a fresh actor (same seed) fitted to the level agent's success labels for 1,000 and 3,000
steps; skill-eval on the level's 100 shipped goals (deterministic actions, M = 7). Run from the root:
    python results/skills/proposal/bc.py LEVEL CURVES ARCHIVE WORKERS OUT.json [uniform,move-aware]"""
import json, sys, time
import numpy as np, torch
sys.path.insert(0, ".")
sys.path.insert(0, "results/skills/gcsl")
import rope_sim, prior, sac, skills, train, mdp
from mdp import OBS_BASE_DIM, ACT_DIM
from common import CFG as cfg, R, shipped_eval

torch.set_num_threads(1)
level, n_curves, archive, workers, out_path = int(sys.argv[1]), int(sys.argv[2]), sys.argv[3], int(sys.argv[4]), sys.argv[5]
arms = sys.argv[6].split(",") if len(sys.argv) > 6 else ["uniform", "move-aware"]
key = f"G{level}"
POLICIES = {"uniform": None, "move-aware": mdp.move_aware_policy}
out = {"level": level, "curves": n_curves, "archive": archive, "arms": []}
with rope_sim.Pool(workers) as pool:
    arch = train.Archive.load(archive)
    for arm in arms:
        t = time.time()
        data = prior.collect(pool, lambda n, rng: train.sample_goals(arch, "C", level, n, rng), n_curves, R, "C",
                             [0, level], policy=POLICIES[arm])
        O, A = data.successes[key]
        row = {"arm": arm, "collect_seconds": round(time.time() - t, 1), "labels": int(len(O)),
               "goal_curves": data.goal_curves, "success_curves": data.success_curves, "by_type": data.by_type,
               "fits": []}
        for steps in (1000, 3000):
            agent = sac.SAC(OBS_BASE_DIM, ACT_DIM, cfg, seed=skills.agent_seed(0, key))
            info = prior.bc_warm_start(agent, O[:, :OBS_BASE_DIM], A, steps, cfg.batch_size, cfg.actor_lr, seed=31)
            ev = shipped_eval(pool, level, agent)
            row["fits"].append({"steps": steps, "loglik_holdout": info["loglik_holdout_after"],
                                "skill_eval": ev["success_rate"], "per_move_type": ev["per_move_type"]})
        out["arms"].append(row)
        print(json.dumps(row), flush=True)
        json.dump(out, open(out_path, "w"), indent=1)
