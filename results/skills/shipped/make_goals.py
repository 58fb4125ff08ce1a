"""The goal sets shipped in policies/levelK/goals.npz for the skills shipped there (2026-12-15;
level 1's since 2026-12-17 come from its start archive instead, and this writes its stand-in set
to results/skills/shipped/level1-standin-goals.npz).

Level 0: exactly the 100 goals the level was evaluated on in training (its start archive is
`train.level0_archive(pool, 48, seed=0, cap=200)`, which this rebuilds). Levels 1 and 2: the
archives those levels started from were not kept, so the goals are drawn the same way from
stand-in start configurations harvested by random curves (`evaluate.random_start_archive`).
Run from the repository root: python results/skills/shipped/make_goals.py
"""
import rope_sim
import skills
import train
from evaluate import GOAL_SET_SIZE, random_start_archive

with rope_sim.Pool(2) as pool:
    for level in (0, 1, 2):
        arch = train.level0_archive(pool, 48, seed=0, cap=200) if level == 0 else \
            random_start_archive(pool, level, seed=0, curves=2000)
        goals = train.eval_goals(arch, "C", level, GOAL_SET_SIZE)
        # level 1's shipped goals come from its start archive since 2026-12-17 (knot export-policies
        # writes them); the stand-in ones, on which the earlier G1 was measured, go beside this script
        path = "results/skills/shipped/level1-standin-goals.npz" if level == 1 else f"policies/level{level}/goals.npz"
        skills.save_goals(path, goals)
        print(level, len(goals), {n: len(arch.states(n, n)) for n in range(level + 1)})
