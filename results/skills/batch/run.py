"""An executor with BATCH episodes per planned move instead of its default (skills 3, random and
inverse 6), at Table I's budget (8,000 curves, the set's 30-minute cap behind it), one rope worker,
beside the defaults' records in results/eval-paper/ (same goals, seeds and weights; only the batch
differs; each batch is its own column, e.g. skills-C-b1, inverse-b1). Why: within one configuration
a skill's episodes succeed or fail together (results/skills/temperature/batch_l*.json: per curve
spent, one episode per goal solves the most goals at levels 0, 1 and 2), so under a curve budget
small batches buy more configurations and plans. Records land in results/skills/batch/ as each run
ends (OUT=folder writes them elsewhere); a rerun resumes. Run from the repository root:
    python results/skills/batch/run.py [EXECUTOR] BATCH SET SEEDS
e.g. 3 3-medium 0 (EXECUTOR defaults to skills); inverse 1 overhand 0,7,42,101,324"""
import os
import sys
sys.path.insert(0, ".")
import evaluate, planner

args = sys.argv[1:]
name = args.pop(0) if not args[0].isdigit() else "skills"
batch, set_name, seeds = int(args[0]), args[1], [int(x) for x in args[2].split(",")]
ex = planner.make_executor(name, "policies", batch=batch)
res = evaluate.run_eval(set_name, ex, os.environ.get("OUT", "results/skills/batch"), seeds=seeds, cap_s=1800.0, workers=1,
                        policies="policies" if name != "random" else None, max_curves=evaluate.PAPER_CURVES)
print({k: res[k] for k in ("set", "success_rate") if k in res}, flush=True)
