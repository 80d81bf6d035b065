"""The rule of little-data.md, applied to tune-little-data.sh's scores: for each
candidate, dice's LL less the constant covariance's on each of the 6 development
folds (3 per sequence), its mean, and the folds where it is above v1's. The candidate
with the highest mean is adopted if that mean is above v1's and it is above v1 on at
least 4 of the 6 folds; otherwise v1 stays.
Usage: python3 experiments/real/choose.py OUT SEQUENCE...
"""
import json
import statistics
import sys
from pathlib import Path

out, sequences = Path(sys.argv[1]), sys.argv[2:]


def gains(candidate):
    """dice's LL − the constant's per (sequence, fold), in nats a sample."""
    g = {}
    for seq in sequences:
        rows = json.loads((out / candidate / seq / "real.json").read_text())["rows"]
        ll = {(r["method"], r["fold"]): r["ll"] for r in rows if r["method"] != "odometry"}
        for fold in sorted({f for _, f in ll}):
            g[(seq, fold)] = ll[("dice", fold)] - ll[("constant", fold)]
    return g


names = sorted(p.name for p in out.iterdir() if (p / sequences[0] / "real.json").exists())
scores = {n: gains(n) for n in names}
v1 = scores["v1"]
print("# The little-data candidates on the development folds (choose.py)")
print()
print("dice's LL less the constant covariance's, nats a sample, each held fold of scripts/reproduce-real.sh:")
print()
print("| candidate | " + " | ".join(f"{s} fold {f}" for s, f in v1) + " | mean | folds above v1 |")
print("|---|" + "---|" * (len(v1) + 2))
for n in ["v1"] + [n for n in names if n != "v1"]:
    g = scores[n]
    above = sum(g[k] > v1[k] for k in v1)
    cells = " | ".join(f"{g[k]:+.3f}" for k in v1)
    print(f"| {n} | {cells} | {statistics.mean(g.values()):+.3f} | {'' if n == 'v1' else above} |")
best = max((n for n in names if n != "v1"), key=lambda n: statistics.mean(scores[n].values()))
mean = statistics.mean(scores[best].values())
above = sum(scores[best][k] > v1[k] for k in v1)
adopted = best if mean > statistics.mean(v1.values()) and above >= 4 else "v1"
print()
print(f"best candidate by mean: {best} ({mean:+.3f} nats a sample, above v1 on {above} of {len(v1)} folds); "
      f"adopted: {adopted}")
