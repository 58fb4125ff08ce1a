"""One-off (2026-12-20): the skills executor's default batch went from 12 to 3 episodes per planned
move. The records that the old default wrote as column `skills-C` move to `skills-C-b12`, and the
batch-3 records of results/skills/batch/ (same weights, same seeds and budget) become `skills-C`.
Every record's `column`, `policies` and `trajectory`, each trajectory's `executor` and each
manifest's `column` are rewritten to match. Idempotent: a folder already moved is left alone."""
import json
import shutil
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
EVAL = ROOT / "results" / "eval-paper" / "runs"
BATCH = ROOT / "results" / "skills" / "batch" / "runs"


def rewrite(folder: Path, column: str) -> None:
    for f in sorted(folder.rglob("*.json")):
        d = json.loads(f.read_text())
        if f.name == "manifest.json":
            d["column"] = column
        elif f.name.endswith(".traj.json"):
            d["executor"] = column
        else:
            d["column"], d["policies"] = column, None
            d["trajectory"] = str(f.with_name(f.name[:-5] + ".traj.json").relative_to(ROOT))
        f.write_text(json.dumps(d, indent=1))


for s in sorted(p.name for p in EVAL.iterdir()):
    old, b12 = EVAL / s / "skills-C", EVAL / s / "skills-C-b12"
    if old.exists() and not b12.exists():
        old.rename(b12)
        rewrite(b12, "skills-C-b12")
    src = BATCH / s / "skills-C-b3"
    if src.exists() and not old.exists():
        shutil.copytree(src, old)
        rewrite(old, "skills-C")
        print(f"{s}: batch-3 records are now skills-C, the batch-12 ones skills-C-b12")
