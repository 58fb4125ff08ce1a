"""How noisy is the random-curve baseline of `knot skill-eval`? Each level's 100 shipped goals, M
curves an episode, uniform random curves with the generators [EVAL_SEED, k, i] for k = 1 .. DRAWS
(k = 1 is what `knot skill-eval --executor random` uses): the success rate of each draw, and the mean.

    python -m experiments.random_draws DRAWS OUT.json [--policies policies] [--smoke]"""
import argparse

import numpy as np

import mdp
import rope_sim
import skill_eval
import skills
import util


def draws(n: int, policies: str = "policies", goals: int | None = None) -> dict:
    sk = skills.Skills.load(policies)
    out = {"draws": n, "levels": {}}
    with rope_sim.Pool(1) as pool:
        for level in (0, 1, 2):
            gs = skill_eval.load_goals(f"{policies}/level{level}/goals.npz")[:goals]
            rates = []
            for k in range(1, n + 1):
                pol = mdp.random_policy([np.random.default_rng([skill_eval.EVAL_SEED, k, i]) for i in range(len(gs))])
                rates.append(skill_eval.evaluate_goals(pool, gs, pol, sk.M, sk.rewards, sk.partition)["success_rate"])
            out["levels"][level] = {"rates": rates, "mean": float(np.mean(rates))}
            print(level, rates, round(float(np.mean(rates)), 3), flush=True)
    return out


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(prog="python -m experiments.random_draws", description=__doc__.split("\n\n")[0])
    ap.add_argument("draws", type=int, help="draws per level (RESULTS.md: 5)")
    ap.add_argument("out", help="the JSON file to write")
    ap.add_argument("--policies", default="policies")
    ap.add_argument("--smoke", action="store_true", help="the first 2 goals of each level only")
    a = ap.parse_args(argv)
    if a.draws < 1:
        ap.error(f"draws: {a.draws} is not a positive number")
    util.write_json(a.out, draws(a.draws, a.policies, goals=2 if a.smoke else None))


if __name__ == "__main__":
    main()
