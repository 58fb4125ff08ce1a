"""One-off (2026-12-20): the learned executors now act in float64, rounded to float32 at the end
(sac.exact_forward), so that a record replays bit for bit on any CPU. Before, their float32 (and,
on CPUs with AMX, bf16) matmuls differed between CPUs in the last bits, and the rope turned that
into other curves: the same seed gave another run on another machine (random curves, which use no
network, replay exactly). The learned columns' records made that way (inverse, skills-C,
skills-C-b12) move to results/eval-paper-f32/, with each record's `trajectory` rewritten; the
random records stay. Idempotent: a folder already moved is left alone. Then both tables are
rewritten. Run from the repository root: python results/eval-paper/supersede_f32.py"""
import json
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))
import evaluate  # noqa: E402

SRC, DST = ROOT / "results" / "eval-paper", ROOT / "results" / "eval-paper-f32"
for s in sorted(p.name for p in (SRC / "runs").iterdir()):
    for col in ("inverse", "skills-C", "skills-C-b12"):
        old, new = SRC / "runs" / s / col, DST / "runs" / s / col
        if not old.exists() or new.exists():
            continue
        new.parent.mkdir(parents=True, exist_ok=True)
        old.rename(new)
        for f in sorted(new.rglob("g*_s*.json")):
            if f.name.endswith(".traj.json"):
                continue
            d = json.loads(f.read_text())
            d["trajectory"] = str(f.with_name(f.name[:-5] + ".traj.json").relative_to(ROOT))
            f.write_text(json.dumps(d, indent=1))
        print(f"{s}/{col}: moved to {new.relative_to(ROOT)}")
for out in (SRC, DST):
    evaluate.write_reports(out)
