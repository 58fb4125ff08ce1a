"""The skills executor with BATCH episodes per planned move instead of 12, at Table I's budget
(8,000 curves, the set's 30-minute cap behind it), one rope worker, beside the default's records in
results/eval-paper/ (same goals, seeds and weights; only the batch differs). Why: within one
configuration a skill's episodes succeed or fail together (results/skills/temperature/batch_l*.json:
at level 1 one episode solves 2.3 % of goals per curve spent, a batch of 12 0.7 %), so under a
curve budget small batches buy more configurations and plans. Records land in
results/skills/batch/ as each run ends; a rerun resumes. Run from the repository root:
    python results/skills/batch/run.py BATCH SET SEEDS      (e.g. 3 3-medium 0; 3 overhand 0,7,42,101,324)"""
import sys
sys.path.insert(0, ".")
import evaluate, planner

batch, set_name, seeds = int(sys.argv[1]), sys.argv[2], [int(x) for x in sys.argv[3].split(",")]
ex = planner.SkillsExecutor.load("policies", batch=batch)
res = evaluate.run_eval(set_name, ex, "results/skills/batch", seeds=seeds, cap_s=1800.0, workers=1,
                        policies="policies", max_curves=evaluate.PAPER_CURVES)
print({k: res[k] for k in ("set", "success_rate") if k in res}, flush=True)
