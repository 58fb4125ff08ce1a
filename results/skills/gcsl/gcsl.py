"""Iterated goal-conditioned supervised learning (GCSL, Ghosh et al. 2019) at one level, against
the one-shot behaviour cloning of the prior-data recipe. Round 0 is that recipe's first stage:
PRIOR single random curves from the level's start archive, labelled in hindsight, and a fresh actor
fitted to the successes (1,000 steps, as `knot train --bc-steps 1000`). Every later round runs
ROUND single curves from fresh (start, move) goals of the same archive with the current actor
(its stochastic action, a share UNIFORM of uniform curves instead), labels them in hindsight the
same way, adds the successes to all so far and fits a fresh actor to the lot. After every round:
skill-eval on the level's 100 shipped goals (deterministic actions, M = 7), which does not count
as training curves. Deterministic under its seeds. Run from the repository root:
    python results/skills/gcsl/gcsl.py LEVEL ARCHIVE PRIOR ROUND ROUNDS UNIFORM WORKERS OUT.json"""
import json, sys, time
import numpy as np, torch
sys.path.insert(0, ".")
sys.path.insert(0, "results/skills/gcsl")
import rope_sim, train, prior, sac, skills
from mdp import OBS_BASE_DIM, ACT_DIM
from common import CFG as cfg, R, shipped_eval

torch.set_num_threads(1)
level, archive, n_prior, n_round, rounds, p_uni, workers, out_path = (
    int(sys.argv[1]), sys.argv[2], int(sys.argv[3]), int(sys.argv[4]), int(sys.argv[5]), float(sys.argv[6]),
    int(sys.argv[7]), sys.argv[8])
key, BC_STEPS = f"G{level}", 1000


def fit(o, a):
    agent = sac.SAC(OBS_BASE_DIM, ACT_DIM, cfg, seed=skills.agent_seed(0, key))
    info = prior.bc_warm_start(agent, o[:, :OBS_BASE_DIM], a, BC_STEPS, cfg.batch_size, cfg.actor_lr, seed=31)
    return agent, info


def actor_policy(agent):
    """The actor's tanh-Gaussian sample, its noise (and the uniform rows) from each curve's own
    generator, so results do not depend on batching."""
    def make(rngs):
        def pol(obs, srcs, moves, idx=None):
            idx = range(len(obs)) if idx is None else idx
            with torch.no_grad():
                mean, log_std = agent.actor(torch.from_numpy(np.asarray(obs, np.float32)[:, :OBS_BASE_DIM]))
            mean, std = mean.numpy(), np.exp(log_std.numpy())
            out = np.empty((len(obs), ACT_DIM), np.float32)
            for j, i in enumerate(idx):
                r = rngs[i]
                u, eps = r.random(), r.standard_normal(ACT_DIM)
                out[j] = r.uniform(-1, 1, ACT_DIM) if u < p_uni else np.tanh(mean[j] + std[j] * eps)
            return out
        pol.uses_index = True
        return pol
    return make


res = {"level": level, "archive": archive, "prior": n_prior, "round": n_round, "uniform": p_uni, "rounds": []}
with rope_sim.Pool(workers) as pool:
    arch = train.Archive.load(archive)
    sample = lambda n, rng: train.sample_goals(arch, "C", level, n, rng)
    O, A, curves, t0 = [], [], 0, time.time()
    for r in range(rounds + 1):
        t = time.time()
        if r == 0:
            data = prior.collect(pool, sample, n_prior, R, "C", [0, level])
        else:
            data = prior.collect(pool, sample, n_round, R, "C", [0, level, 1000 + r], policy=actor_policy(agent))
        curves += data.curves
        o, a = data.successes.get(key, (np.zeros((0, OBS_BASE_DIM + 12), np.float32), np.zeros((0, ACT_DIM), np.float32)))
        O.append(o); A.append(a)
        collect_s = time.time() - t
        agent, info = fit(np.concatenate(O), np.concatenate(A))
        ev = shipped_eval(pool, level, agent)
        row = {"round": r, "curves": curves, "new_success_labels": int(len(o)), "success_labels": int(sum(len(x) for x in O)),
               "success_curves": data.success_curves, "goal_curves": data.goal_curves, "by_type": data.by_type, "collect_s": round(collect_s, 1),
               "wall_s": round(time.time() - t0, 1), "bc": {k: info[k] for k in ("loglik_train_after", "loglik_holdout_after", "seconds")},
               "skill_eval": ev["success_rate"], "per_move_type": ev["per_move_type"], "failures": ev["failures"]}
        res["rounds"].append(row)
        print(json.dumps({k: row[k] for k in ("round", "curves", "new_success_labels", "success_curves", "goal_curves", "collect_s", "wall_s", "skill_eval", "per_move_type")}), flush=True)
        json.dump(res, open(out_path, "w"), indent=1)
