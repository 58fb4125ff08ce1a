"""One-off (2026-12-17): records written before `knot eval` recorded the digest of the weights each
executor acted with get that field, so that a resume after new policies ship refuses to mix them in.
Every record here was made with the policies of this commit: policies/inverse.pt is unchanged since
2026-12-15 (40c913e) and the skills since 2544c61, both older than every record under runs/.
Run from the repository root: python results/eval-paper/backfill_weights.py"""
import json, sys
from pathlib import Path
sys.path.insert(0, ".")
import planner, util

digest = {"random": None, "inverse": planner.make_executor("inverse").weights(),
          "skills-C": planner.make_executor("skills").weights()}
n = 0
for f in sorted(Path("results/eval-paper/runs").glob("*/*/*/g*_s*.json")):
    if f.name.endswith(".traj.json"):
        continue
    rec = json.loads(f.read_text())
    if "weights" not in rec:
        rec["weights"] = digest[rec["column"]]
        util.write_json(f, rec)
        n += 1
print(n, "records given their weights:", digest)
