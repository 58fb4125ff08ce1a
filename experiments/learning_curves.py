"""Learning curves of the skills: training-time evaluation success (the level's 64 fixed goals)
against curves spent and against wall time, per level, the shipped runs beside the recipes tried
against them. Reads the committed metrics files under results/skills/ (seconds).

    python -m experiments.learning_curves [--out results/skills/curves/learning_curves.png]"""
import argparse
import json
from pathlib import Path

from pictures import _pyplot, save_fig

R = Path("results/skills")
RUNS = {  # panel -> [(label, metrics file)]
    "level 0 (seed 0)": [("current recipe", R / "level0-prior/metrics-base.jsonl"),
                         ("prior + BC + 50/50", R / "level0-prior/metrics-prior.jsonl")],
    "level 0 (seed 1)": [("current recipe", R / "level0-prior/seed1/metrics-base.jsonl"),
                         ("prior + BC + 50/50", R / "level0-prior/seed1/metrics-prior.jsonl")],
    "level 1 (seed 0)": [("current recipe", R / "level1-prior/metrics-base.jsonl"),
                         ("prior + BC + 50/50", R / "level1-prior/metrics-prior.jsonl")],
}
EXTRA = R / "curves/extra.json"  # more panels, as {panel: [[label, path], ...]}, written by later runs


def evals(path: Path):
    rows = [json.loads(x) for x in path.read_text().splitlines() if x.strip()]
    rows = [r for r in rows if r.get("kind") == "eval"]
    return [r["step"] for r in rows], [r["seconds"] for r in rows], [100 * r["success_rate"] for r in rows]


def main(out=R / "curves/learning_curves.png"):
    runs = dict(RUNS)
    if EXTRA.is_file():
        runs.update({k: [(a, Path(b)) for a, b in v] for k, v in json.loads(EXTRA.read_text()).items()})
    plt = _pyplot()
    fig, axes = plt.subplots(2, len(runs), figsize=(4.2 * len(runs), 8.0), squeeze=False)
    for j, (panel, arms) in enumerate(runs.items()):
        for label, path in arms:
            steps, secs, succ = evals(path)
            axes[0][j].plot(steps, succ, marker="o", label=label)
            axes[1][j].plot(secs, succ, marker="o", label=label)
        axes[0][j].set_title(panel)
        axes[0][j].set_xlabel("curves (prior + online)")
        axes[1][j].set_xlabel("wall time (s)")
        for ax in (axes[0][j], axes[1][j]):
            ax.set_ylabel("eval success (%)")
            ax.grid(alpha=0.3)
        # one legend per panel, under it, so that it covers no point
        axes[1][j].legend(fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.2))
    fig.tight_layout()
    save_fig(fig, out)
    print(out)


if __name__ == "__main__":
    ap = argparse.ArgumentParser(prog="python -m experiments.learning_curves", description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", default=str(R / "curves/learning_curves.png"), help="the PNG to write")
    main(Path(ap.parse_args().out))
