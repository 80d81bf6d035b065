"""The methods without a network that share the headline's inputs, on every loop group, and the
carry-over baseline on the tuning loops.

Usage: no_network_table.py LOOPS LOOPS_MD OUT.md CARRY.md. LOOPS is experiments/vo-sim/score-no-network.sh's
folder of scored loops (LOOPS/GROUP/SCENARIO-SEED-FLOOR); LOOPS_MD the per-loop listing of the full
study (experiments/vo-sim/results/loops.md), whose constant LL each loop's must match (to its two
decimals: the same loop and the same constant) and whose headline LL and APE ratio are put beside.
c·B + δδᵀ written as a file (bound_plus_shift.py) must score as dice's cramer-rao+shift does, which
checks the formula c_rest·B + δδᵀ is written with.
"""
import json
import statistics
import sys
from pathlib import Path

from tuning_table import recorded_loops

loops, loops_md, out, carry_out = Path(sys.argv[1]), sys.argv[2], Path(sys.argv[3]), Path(sys.argv[4])
SCENARIOS = {"dynamic": "Dynamic", "white-wall": "White-wall", "unseen-dynamic": "Unseen-Dynamic"}
HEADLINE = "rest+cramer-rao+shift"

# The full study's per-loop rows: | Scenario | seed S, floor F | LL constant | … |, columns by header.
recorded = recorded_loops(loops_md)


def method(report, name, key):
    return next(m[key] for m in report["methods"] if m["method"] == name or m["method"].endswith("/" + name))


def close(a, b, what, where):
    if abs(a - b) > 1e-6 * abs(b):
        sys.exit(f"{where}: {what} {a} against {b}")


rows, carry, problems = {}, {}, []
for group in sorted(loops.iterdir(), key=lambda g: (g.name != "tuning", g.name != "test", g.name)):
    for loop in sorted(group.iterdir()):
        scenario, seed, floor = loop.name.rsplit("-", 2)
        name = SCENARIOS[scenario]
        ev, tr, robust = (json.loads((loop / f"{f}.json").read_text()) for f in ("eval", "trajectory", "robust-trajectory"))
        ll_constant, ape_constant = method(ev, "constant", "ll"), method(tr, "constant", "ape_mean")
        for key, report in (("ll", ev), ("ape_mean", tr)):
            close(method(report, "c-shift.csv", key), method(report, "cramer-rao+shift", key), f"c·B + δδᵀ's {key}", loop)
        full = recorded.get((name, int(seed), int(floor)))
        if full is None or f"{ll_constant:.2f}" != full["LL constant"]:
            problems.append(f"{loop.name}: constant LL {ll_constant:.2f}, loops.md {full and full['LL constant']}")
        scored = {
            "c·B + δδᵀ (`cramer-rao+shift`)": (method(ev, "cramer-rao+shift", "ll"), method(tr, "cramer-rao+shift", "ape_mean")),
            "c_rest·B + δδᵀ (the headline without its networks)": (
                method(ev, "c-rest-shift.csv", "ll"), method(tr, "c-rest-shift.csv", "ape_mean")),
            "z_robust closed with the constant": (None, method(robust, "constant", "ape_mean")),
        }
        for m, (ll, ape) in scored.items():
            rows.setdefault((group.name, m), {}).setdefault(name, []).append((ll, ape / ape_constant, ll_constant, loop.name))
        if full is not None:
            rows.setdefault((group.name, f"{HEADLINE}, the headline (loops.md's record)"), {}).setdefault(name, []).append(
                (float(full[f"LL {HEADLINE}"]), float(full[f"APE {HEADLINE} / constant"]), ll_constant, loop.name))
        if any(m["method"] == "constant+ar1" for m in ev["methods"]):
            carry.setdefault(name, []).append({
                "loop": loop.name,
                "seq_constant": method(ev, "constant", "sequence_ll"),
                "seq_ar1": method(ev, "constant+ar1", "sequence_ll"),
                "ll_ar1": method(ev, "constant+ar1", "ll"),
                "ape_ratio": method(tr, "constant+ar1", "ape_mean") / ape_constant,
            })
if problems:
    sys.exit("the constant's LL differs from the full study's on these loops:\n" + "\n".join(problems))


def cell(xs):
    ratios = [r for _, r, _, _ in xs]
    worst = max(xs, key=lambda x: x[1])
    text = f"APE ratio {sum(ratios) / len(ratios):.2f} (max {worst[1]:.2f}, {worst[3]})"
    lls = [(ll, c) for ll, _, c, _ in xs if ll is not None]
    if lls:
        text = f"LL below the constant's on {sum(ll < c for ll, c in lls)} of {len(lls)}; " + text
    return text


def write(path, text):
    tmp = path.with_suffix(".tmp")
    tmp.write_text(text)
    tmp.replace(path)


lines = ["| loops | method | " + " | ".join(SCENARIOS.values()) + " |", "|---|---|" + "---|" * len(SCENARIOS)]
for (group, m), by in rows.items():
    lines.append(f"| {group} | {m} | " + " | ".join(cell(by[s]) if s in by else "–" for s in SCENARIOS.values()) + " |")
n = sum(len(v) for (g, m), by in rows.items() if m.startswith("c·B") for v in by.values())
write(out, (
    "# The methods without a network that share the headline's inputs\n\n"
    f"The methods without a network that share the headline's inputs, on the {n} loops of the protocol\n"
    "(experiments/vo-sim/score-no-network.sh): per group and scenario, on how many loops the mean LL is below\n"
    "the constant's, and the mean APE ratio to the constant's closure (Eq. 17) with the worst loop. Each\n"
    "loop's constant LL equals the one loops.md records (to its two decimals), so the loops, the training split\n"
    "and the constant are the full study's; the headline's row is loops.md's.\n\n" + "\n".join(lines) + "\n"))

lines = ["| scenario | loops | seq LL constant | seq LL constant+ar1 | above the constant's on | LL constant+ar1 (per frame, P) | APE constant+ar1 / constant (max) |",
         "|---|---|---|---|---|---|---|"]
mean = statistics.mean
for name, xs in carry.items():
    worst = max(xs, key=lambda x: x["ape_ratio"])
    lines.append(f"| {name} | {len(xs)} | {mean(x['seq_constant'] for x in xs):.2f} | {mean(x['seq_ar1'] for x in xs):.2f} | "
                 f"{sum(x['seq_ar1'] > x['seq_constant'] for x in xs)} of {len(xs)} | {mean(x['ll_ar1'] for x in xs):.2f} | "
                 f"{mean(x['ape_ratio'] for x in xs):.2f} ({worst['ape_ratio']:.2f}, {worst['loop']}) |")
write(carry_out, (
    "# The carry-over baseline on the tuning loops\n\n"
    "The constant covariance and its carry-over counterpart constant+ar1 (one A and one Q fitted on the training\n"
    f"split's consecutive errors, issue 47) on the {sum(map(len, carry.values()))} tuning loops only "
    "(experiments/vo-sim/score-no-network.sh):\n"
    "the mean sequence LL per sample (the joint log-likelihood of a loop's errors; the constant's is its\n"
    "per-frame LL), and the APE of Eq. 17 closed with constant+ar1's whitened residuals against the constant's.\n\n"
    + "\n".join(lines) + "\n"))
