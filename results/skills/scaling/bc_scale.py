"""Does behaviour cloning at a level grow with the amount of move-aware prior data? Prior data is
collected in chunks of CHUNK curves from the archive's starts (chunk 0 with seed [0, LEVEL], as
`results/skills/proposal/bc.py` and `knot train --prior-curves` draw it; chunk c > 0 with seed
[0, LEVEL, 100 + c]), labelled by hindsight as `knot train --prior-curves` does, and saved one file a
chunk under runs/bc-scale/ (written atomically; a rerun reads the chunks it has and collects the rest).
After 1, 2, 4, 8, ... chunks a fresh actor (same seed) is fitted to all the level agent's success
labels so far for each of STEPS, then skill-eval on the level's 100 shipped goals (deterministic,
M = 7). Run from the repository root:
    python results/skills/scaling/bc_scale.py LEVEL CHUNK N_CHUNKS ARCHIVE WORKERS OUT.json [ARM] [STEPS]
ARM: move-aware (default) or uniform; STEPS: comma-separated BC steps (default 1000,3000,10000)."""
import json, os, sys, time
import numpy as np, torch
sys.path.insert(0, ".")
sys.path.insert(0, "results/skills/gcsl")
import rope_sim, prior, sac, skills, train, mdp
from mdp import OBS_BASE_DIM, ACT_DIM
from common import CFG as cfg, R, shipped_eval

torch.set_num_threads(1)
level, chunk, n_chunks, archive, workers, out_path = (int(sys.argv[1]), int(sys.argv[2]), int(sys.argv[3]),
                                                      sys.argv[4], int(sys.argv[5]), sys.argv[6])
arm = sys.argv[7] if len(sys.argv) > 7 else "move-aware"
steps_list = [int(s) for s in (sys.argv[8] if len(sys.argv) > 8 else "1000,3000,10000").split(",")]
policy = {"uniform": None, "move-aware": mdp.move_aware_policy}[arm]
key = f"G{level}"
folder = f"runs/bc-scale/l{level}-{arm}-{chunk}"
os.makedirs(folder, exist_ok=True)
out = {"level": level, "arm": arm, "chunk_curves": chunk, "archive": archive, "chunks": [], "fits": []}
if os.path.exists(out_path):
    old = json.load(open(out_path))
    if (old.get("level"), old.get("arm"), old.get("chunk_curves")) == (level, arm, chunk):
        out = old
done_fits = {(f["chunks"], f["steps"]) for f in out["fits"]}


def save():
    tmp = out_path + ".tmp"
    json.dump(out, open(tmp, "w"), indent=1)
    os.replace(tmp, out_path)


with rope_sim.Pool(workers) as pool:
    arch = train.Archive.load(archive)
    obs, act = [], []
    for c in range(n_chunks):
        path = f"{folder}/chunk{c}.npz"
        if not os.path.exists(path):
            t = time.time()
            seed = [0, level] if c == 0 else [0, level, 100 + c]
            data = prior.collect(pool, lambda n, rng: train.sample_goals(arch, "C", level, n, rng), chunk, R, "C",
                                 seed, policy=policy)
            O, A = data.successes[key]
            info = {"chunk": c, "seed": seed, "seconds": round(time.time() - t, 1), "labels": int(len(O)),
                    "goal_curves": data.goal_curves, "success_curves": data.success_curves, "by_type": data.by_type}
            np.savez_compressed(path + ".tmp.npz", obs=O[:, :OBS_BASE_DIM], act=A, info=json.dumps(info))
            os.replace(path + ".tmp.npz", path)
        z = np.load(path)
        info = json.loads(str(z["info"]))
        if all(ch["chunk"] != c for ch in out["chunks"]):
            out["chunks"].append(info)
            print(json.dumps(info), flush=True)
            save()
        obs.append(z["obs"]), act.append(z["act"])
        k = c + 1
        if k & (k - 1):  # fit after 1, 2, 4, 8, ... chunks
            continue
        O, A = np.concatenate(obs), np.concatenate(act)
        for steps in steps_list:
            if (k, steps) in done_fits:
                continue
            t = time.time()
            agent = sac.SAC(OBS_BASE_DIM, ACT_DIM, cfg, seed=skills.agent_seed(0, key))
            fit = prior.bc_warm_start(agent, O, A, steps, cfg.batch_size, cfg.actor_lr, seed=31)
            ev = shipped_eval(pool, level, agent)
            row = {"chunks": k, "curves": k * chunk, "labels": int(len(O)), "steps": steps,
                   "goal_curves": sum(ch["goal_curves"] for ch in out["chunks"][:k]),
                   "loglik_holdout": fit["loglik_holdout_after"], "skill_eval": ev["success_rate"],
                   "per_move_type": ev["per_move_type"], "seconds": round(time.time() - t, 1)}
            out["fits"].append(row)
            print(json.dumps(row), flush=True)
            save()
