#!/usr/bin/env bash
# The paper's simulation experiment (Sec. IV) at the scale of the core issue:
# 4000 training and 1000 test samples of the light sensor (different seeds, one
# map), training with configs/light.json, and the comparison with the constant
# CELLO and oracle covariances. Writes experiments/light-sim/results/sim-light.md (the table, the
# training time, how much of the constant-to-oracle LL gap dice closes) and the
# figures in experiments/light-sim/results/sim-light-figures/, and the mean LL of each method on four more
# draws of the training and test sets.
# Usage: experiments/light-sim/reproduce-sim.sh [WORKDIR]   (default: runs/sim)
set -euo pipefail
cd "$(dirname "$0")/../.."
work=${1:-runs/sim}
cargo build --release -q --workspace  # target/release/dice, as the README's Install builds it
dice=target/release/dice
rm -rf "$work"
mkdir -p "$work" experiments/light-sim/results
"$dice" simulate light --out "$work/train" --n 4000 --seed 11
"$dice" simulate light --out "$work/test" --n 1000 --seed 12
start=$(date +%s.%N)
"$dice" train --config configs/light.json --data "$work/train" --out "$work/run"
end=$(date +%s.%N)
"$dice" eval --model "$work/run" --data "$work/test" --baseline constant,cello,oracle --fit-scale \
    --plots "$work/plots" | tee "$work/table.txt"
"$dice" eval --model "$work/run" --data "$work/test" --baseline constant,cello,oracle --json > "$work/eval.json"
"$dice" plot-training "$work/run" --out "$work/plots/training.png"
# The same experiment on further draws of the training and test sets (seeds fixed here,
# never chosen on a result), so that the table above is not one lucky draw.
draws="13:14 15:16 17:18 19:20"
for d in $draws; do
    IFS=: read -r a b <<< "$d"
    "$dice" simulate light --out "$work/draw-$a/train" --n 4000 --seed "$a" > /dev/null
    "$dice" simulate light --out "$work/draw-$a/test" --n 1000 --seed "$b" > /dev/null
    "$dice" train --config configs/light.json --data "$work/draw-$a/train" --out "$work/draw-$a/run" > /dev/null
    "$dice" eval --model "$work/draw-$a/run" --data "$work/draw-$a/test" --baseline constant,cello,oracle --json \
        > "$work/draw-$a/eval.json"
    echo "scored the draw of seeds $a (training) and $b (test)"
done
mkdir -p experiments/light-sim/results/sim-light-figures
cp "$work"/plots/*.png experiments/light-sim/results/sim-light-figures/
python3 - "$work" "$start" "$end" "$draws" <<'PY'
import csv, json, os, sys
def cpu():
    name = next((l.split(':', 1)[1].strip() for l in open('/proc/cpuinfo') if l.startswith('model name')), 'an unknown CPU')
    return f"{os.cpu_count()} cores, {name}"
work, start, end = sys.argv[1], float(sys.argv[2]), float(sys.argv[3])
m = {r["method"]: r for r in json.load(open(f"{work}/eval.json"))["methods"]}
d, c, o, ce = m["dice"], m["constant"], m["oracle"], m["cello"]
gap = (d["ll"] - c["ll"]) / (o["ll"] - c["ll"])
rows = list(csv.DictReader(open(f"{work}/run/metrics.csv")))
cello = json.load(open(f"{work}/run/cello.json"))
kld = [float(r["val_kld"]) for r in rows]
lines = [
    "# Simulated light sensor (Sec. IV): 4000 training, 1000 test samples",
    "",
    f"Produced by `experiments/light-sim/reproduce-sim.sh` on {cpu()}.",
    "",
    "```",
    open(f"{work}/table.txt").read().rstrip(),
    "```",
    "",
    f"- training time (configs/light.json, {len(rows)} epochs): {end - start:.0f} s",
    f"- dice's mean KLD / constant's: {d['kld'] / c['kld']:.3f}",
    f"- share of the constant-to-oracle LL gap closed by dice: {100 * gap:.1f} %",
    f"- CELLO's LL {ce['ll']:.4f}: between the constant ({c['ll']:.4f}) and the oracle ({o['ll']:.4f}): "
    f"{c['ll'] < ce['ll'] < o['ll']}; dice above CELLO by {d['ll'] - ce['ll']:.4f} nats",
    f"- CELLO's hyper-parameters, chosen on the validation split: k = {cello['k']}, "
    f"h = {cello['bandwidth']}, w0 = {cello['prior_weight']}",
    f"- validation KLD over the epochs: first {kld[0]:.4f}, lowest {min(kld):.4f}, last {kld[-1]:.4f}",
]
ll = lambda path: {r["method"]: r["ll"] for r in json.load(open(path))["methods"]}
draws = [("11", "12", ll(f"{work}/eval.json"))] + [
    (a, b, ll(f"{work}/draw-{a}/eval.json")) for a, b in (d.split(":") for d in sys.argv[4].split())]
lines += ["", f"Mean LL on {len(draws)} draws of the training and test sets (seeds training/test; the first is the table's):", "",
          "| seeds | constant | CELLO | dice | oracle | dice − CELLO |", "|---|---|---|---|---|---|"]
lines += [f"| {a}/{b} | {m['constant']:.4f} | {m['cello']:.4f} | {m['dice']:.4f} | {m['oracle']:.4f} | {m['dice'] - m['cello']:+.4f} |"
          for a, b, m in draws]
above = sum(m["dice"] > m["cello"] for _, _, m in draws)
gaps = [m["dice"] - m["cello"] for _, _, m in draws]
lines += ["", f"dice above CELLO on {above} of {len(draws)} draws (by {min(gaps):+.4f} to {max(gaps):+.4f} nats), "
          f"above the constant on {sum(m['dice'] > m['constant'] for _, _, m in draws)} of {len(draws)}."]
open("experiments/light-sim/results/sim-light.md", "w").write("\n".join(lines) + "\n")
print("\n".join(lines[7:]))
PY
