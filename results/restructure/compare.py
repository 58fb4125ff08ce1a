"""Compare two folders written by results/restructure/run.sh (the code before and after a change):
the two ties' curves, the training run's evaluations and end record, and the best actor's weights.
usage: python results/restructure/compare.py BEFORE AFTER"""
import json
import sys


def lines(p):
    return [json.loads(x) for x in open(p)]


def main(B: str, A: str) -> None:
    for name in ("tie-random", "tie-skills"):
        b = json.load(open(f"{B}/{name}/trajectory.json"))
        a = json.load(open(f"{A}/{name}/trajectory.json"))
        print(f"{name}: steps identical={b['steps'] == a['steps']} ({len(a['steps'])} curves), curves simulated "
              f"{b['curves_simulated']} -> {a['curves_simulated']}, final same={a['final_pdata'] == b['final_pdata']}")
    mb, ma = lines(f"{B}/train/level0/metrics.jsonl"), lines(f"{A}/train/level0/metrics.jsonl")
    evb = [(r["step"], r["success_rate"], r["per_agent"], r["outcomes"]) for r in mb if r["kind"] == "eval"]
    eva = [(r["step"], r["success_rate"], r["per_agent"], r["outcomes"]) for r in ma if r["kind"] == "eval"]
    print("train eval records identical:", evb == eva, evb)
    eb = [r for r in mb if r["kind"] == "end"][-1]
    ea = [r for r in ma if r["kind"] == "end"][-1]
    for k in ("steps", "episodes", "invalid_episodes", "success_rate", "best_success_rate", "rolling_success", "updates",
              "archive"):
        print(f"  {k}: {eb[k]} -> {ea[k]} {'same' if eb[k] == ea[k] else 'DIFFERENT'}")
    import torch

    sb = torch.load(f"{B}/train/level0/best/G0.pt", weights_only=True)
    sa = torch.load(f"{A}/train/level0/best/G0.pt", weights_only=True)
    print("best/G0 actor weights identical:", all(torch.equal(sb["actor"][k], sa["actor"][k]) for k in sb["actor"]))


if __name__ == "__main__":
    if len(sys.argv) != 3 or sys.argv[1] in ("-h", "--help"):
        print(__doc__)
        sys.exit(0 if sys.argv[1:2] in (["-h"], ["--help"]) else 2)
    main(*sys.argv[1:])
