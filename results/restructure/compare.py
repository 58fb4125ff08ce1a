import json, sys
B, A = "/tmp/base/before", "/tmp/base/after"
for name in ("tie-random", "tie-skills"):
    b = json.load(open(f"{B}/{name}/trajectory.json")); a = json.load(open(f"{A}/{name}/trajectory.json"))
    same = b["steps"] == a["steps"]
    print(f"{name}: steps identical={same} ({len(a['steps'])} curves), curves simulated {b['curves_simulated']} -> {a['curves_simulated']}, final same={a['final_pdata']==b['final_pdata']}")
def lines(p):
    return [json.loads(l) for l in open(p)]
mb, ma = lines(f"{B}/train/level0/metrics.jsonl"), lines(f"{A}/train/level0/metrics.jsonl")
evb = [(r["step"], r["success_rate"], r["per_agent"], r["outcomes"]) for r in mb if r["kind"] == "eval"]
eva = [(r["step"], r["success_rate"], r["per_agent"], r["outcomes"]) for r in ma if r["kind"] == "eval"]
print("train eval records identical:", evb == eva, evb)
eb = [r for r in mb if r["kind"] == "end"][-1]; ea = [r for r in ma if r["kind"] == "end"][-1]
for k in ("steps", "episodes", "invalid_episodes", "success_rate", "best_success_rate", "rolling_success", "updates", "archive"):
    print(f"  {k}: {eb[k]} -> {ea[k]} {'same' if eb[k]==ea[k] else 'DIFFERENT'}")
import torch
sb = torch.load(f"{B}/train/level0/best/G0.pt", weights_only=True); sa = torch.load(f"{A}/train/level0/best/G0.pt", weights_only=True)
print("best/G0 actor weights identical:", all(torch.equal(sb["actor"][k], sa["actor"][k]) for k in sb["actor"]))
