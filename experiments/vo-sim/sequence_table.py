"""The sequence model against per-frame dice on one group of loops, and on the tuning loops the
verdict of the rule in experiments/vo-sim/sequence-model.md.

Usage: sequence_table.py LOOPS LOOPS_MD OUT.md NAME. LOOPS is experiments/vo-sim/sequence-model.sh's folder
of one group's loops (LOOPS/SCENARIO-SEED-FLOOR/{NAME,vo}-S/{eval,trajectory}.json, NAME the candidate's
runs: seq for configs/vo-seq.json); LOOPS_MD the full
study's per-loop listing (experiments/vo-sim/results/loops.md): per-frame dice with training seed 0 is
read from it, and each loop's constant LL must match its record (to two decimals).
"""
import json
import statistics
import sys
from pathlib import Path

from tuning_table import recorded_loops

loops, loops_md, out, name_of_runs = Path(sys.argv[1]), sys.argv[2], Path(sys.argv[3]), sys.argv[4]
SCENARIOS = {"dynamic": "Dynamic", "white-wall": "White-wall", "unseen-dynamic": "Unseen-Dynamic"}

recorded = recorded_loops(loops_md)


def method(report, name, key):
    return next(m[key] for m in report["methods"] if m["method"] == name)


# (training seed, scenario) → one dict per loop.
rows, problems = {}, []
for loop in sorted(p for p in loops.iterdir() if p.is_dir()):
    scenario, seed, floor = loop.name.rsplit("-", 2)
    name = SCENARIOS[scenario]
    full = recorded.get((name, int(seed), int(floor)))
    for run in sorted(loop.glob(f"{name_of_runs}-[0-9]*")):
        s = int(run.name.rsplit("-", 1)[1])
        ev, tr = (json.loads((run / f"{f}.json").read_text()) for f in ("eval", "trajectory"))
        ll_constant, ape_constant = method(ev, "constant", "ll"), method(tr, "constant", "ape_mean")
        if s == 0:
            if full is None or f"{ll_constant:.2f}" != full["LL constant"]:
                problems.append(f"{loop.name}: constant LL {ll_constant:.2f}, loops.md {full and full['LL constant']}")
                continue
            per_frame = (float(full["LL dice"]), float(full["APE dice / constant"]))
        else:
            ev_vo, tr_vo = (json.loads((loop / f"vo-{s}" / f"{f}.json").read_text()) for f in ("eval", "trajectory"))
            per_frame = (method(ev_vo, "dice", "ll"), method(tr_vo, "dice", "ape_mean") / method(tr_vo, "constant", "ape_mean"))
        rows.setdefault((s, name), []).append({
            "loop": loop.name,
            "seq_constant": ll_constant,
            "seq_ar1": method(ev, "constant+ar1", "sequence_ll"),
            "seq_dice": per_frame[0],
            "seq_model": method(ev, "dice", "sequence_ll"),
            "ll_model": method(ev, "dice", "ll"),
            "ape_ar1": method(tr, "constant+ar1", "ape_mean") / ape_constant,
            "ape_dice": per_frame[1],
            "ape_model": method(tr, "dice", "ape_mean") / ape_constant,
        })
if problems:
    sys.exit("the constant's LL differs from the full study's on these loops:\n" + "\n".join(problems))

mean = statistics.mean
lines = ["| seed | scenario | loops | seq LL constant | seq LL constant+ar1 | seq LL dice (per frame) | seq LL sequence model "
         "| sequence above per-frame on | LL sequence model (per frame, P_i) | APE constant+ar1 / constant | APE dice / constant "
         "| APE sequence model / constant (max) |",
         "|---|---|---|---|---|---|---|---|---|---|---|---|"]
preferred, gaps = {}, {}
for (s, name), xs in sorted(rows.items(), key=lambda kv: (kv[0][0], list(SCENARIOS.values()).index(kv[0][1]))):
    above = sum(x["seq_model"] > x["seq_dice"] for x in xs)
    worst = max(xs, key=lambda x: x["ape_model"])
    ape_model, ape_dice = mean(x["ape_model"] for x in xs), mean(x["ape_dice"] for x in xs)
    lines.append(
        f"| {s} | {name} | {len(xs)} | {mean(x['seq_constant'] for x in xs):.2f} | {mean(x['seq_ar1'] for x in xs):.2f} "
        f"| {mean(x['seq_dice'] for x in xs):.2f} | {mean(x['seq_model'] for x in xs):.2f} | {above} of {len(xs)} "
        f"| {mean(x['ll_model'] for x in xs):.2f} | {mean(x['ape_ar1'] for x in xs):.2f} | {ape_dice:.2f} "
        f"| {ape_model:.2f} ({worst['ape_model']:.2f}, {worst['loop']}) |")
    if s == 0:
        preferred[name] = 3 * above >= 2 * len(xs) and ape_model <= ape_dice
        gaps[name] = ape_model - ape_dice

# Over the training seeds: each seed's mean over the scenario's loops, then their mean ± s.d.
seeds = sorted({s for s, _ in rows})
spread = []
if len(seeds) > 1:
    def over_seeds(name, f):
        xs = [f(rows[(s, name)]) for s in seeds if (s, name) in rows]
        return f"{mean(xs):.2f} ± {statistics.stdev(xs):.2f}" if len(xs) > 1 else f"{xs[0]:.2f}"

    spread = ["", f"Over the training seeds {', '.join(map(str, seeds))}: each seed's mean over the loops, then the mean ± "
              "s.d. of those means.", "",
              "| scenario | seq LL dice (per frame) | seq LL sequence model | sequence minus per-frame "
              "| sequence above per-frame on (all seeds) | APE dice / constant | APE sequence model / constant |",
              "|---|---|---|---|---|---|---|"]
    for name in SCENARIOS.values():
        xs = [x for s in seeds for x in rows.get((s, name), [])]
        if not xs:
            continue
        above = sum(x["seq_model"] > x["seq_dice"] for x in xs)
        spread.append(
            f"| {name} | {over_seeds(name, lambda r: mean(x['seq_dice'] for x in r))} "
            f"| {over_seeds(name, lambda r: mean(x['seq_model'] for x in r))} "
            f"| {over_seeds(name, lambda r: mean(x['seq_model'] - x['seq_dice'] for x in r))} | {above} of {len(xs)} "
            f"| {over_seeds(name, lambda r: mean(x['ape_dice'] for x in r))} "
            f"| {over_seeds(name, lambda r: mean(x['ape_model'] for x in r))} |")

text = ("# The sequence model against per-frame dice\n\n"
        f"The loops of `{loops.name}` (experiments/vo-sim/sequence-model.sh, runs `{name_of_runs}`), per training seed\n"
        "and scenario: the mean sequence LL per sample (the joint log-likelihood of a loop's errors; a per-frame method's is its LL), on how\n"
        "many loops the sequence model's is above per-frame dice's, the sequence model's per-frame LL (its marginal\n"
        "covariances), and the mean APE ratio of Eq. 17 to the constant's (the sequence model and constant+ar1 with\n"
        "their whitened residuals). Per-frame dice with seed 0 is results/loops.md's record.\n\n"
        + "\n".join(lines + spread) + "\n")
if loops.name == "tuning":
    kept = sum(preferred.values()) >= 2 and all(g <= 0.05 for g in gaps.values())
    text += ("\nThe rule (experiments/vo-sim/sequence-model.md), training seed 0: preferred in "
             + (", ".join(n for n, p in preferred.items() if p) or "no scenario")
             + "; mean APE ratio minus per-frame dice's: "
             + ", ".join(f"{n} {g:+.2f}" for n, g in gaps.items())
             + (". Verdict: configs/vo-seq.json is recommended for errors that come in runs.\n" if kept else
                ". Verdict: not recommended; configs/vo.json stays the default, the sequence model a documented option.\n"))
tmp = out.with_suffix(".tmp")
tmp.write_text(text)
tmp.replace(out)
print(text)
