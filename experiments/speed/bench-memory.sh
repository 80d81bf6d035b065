#!/usr/bin/env bash
# Peak memory at scale (issue 5): `dice train` (configs/light.json, one epoch) on
# 5,000 and 50,000 simulated light-sensor frames, against the size of the
# prepared tensors (frames at the network's 48x64 input, f32), and `dice predict`
# on 10,000 and 100,000 frames. Peak RSS from GNU time. Writes experiments/speed/results/memory.txt.
# Usage: experiments/speed/bench-memory.sh [WORKDIR]   (default: runs/memory; needs about 1 GB of disk)
set -euo pipefail
cd "$(dirname "$0")/../.."
work=${1:-runs/memory}
cargo build --release -q --workspace  # target/release/dice, as the README's Install builds it
dice=$(realpath target/release/dice)
rm -rf "$work"
mkdir -p "$work" experiments/speed/results
"$dice" simulate light --out "$work/all" --n 100000 --seed 5 > /dev/null
# Smaller sets: the first n rows, the frames hard-linked (a dataset refuses symbolic links).
for n in 5000 10000 50000; do
    mkdir "$work/n$n"
    head -n $((n + 1)) "$work/all/labels.csv" > "$work/n$n/labels.csv"
    cp -al "$work/all/frames" "$work/n$n/frames"
done
peak() { /usr/bin/time -f "%M" -o "$work/time.txt" "$@" > /dev/null 2>&1; cat "$work/time.txt"; }
{
    echo "machine: $(nproc) cores, $(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2 | sed 's/^ //')"
    echo "dice train (configs/light.json, 1 epoch): frames, prepared tensors, peak RSS, peak minus prepared"
    for n in 5000 50000; do
        kib=$(peak "$dice" train --config configs/light.json --data "$work/n$n" --out "$work/run$n" --epochs 1)
        awk -v n=$n -v k="$kib" 'BEGIN { p = n * 48 * 64 * 4 / 1048576; printf "  %6d frames  %6.0f MiB  %6.0f MiB  %6.0f MiB\n", n, p, k / 1024, k / 1024 - p }'
    done
    echo "dice predict: frames, peak RSS"
    for n in 10000 100000; do
        data=$work/n$n; [[ $n == 100000 ]] && data=$work/all
        kib=$(peak "$dice" predict --model "$work/run5000" "$data" -o "$work/covs$n.csv")
        awk -v n=$n -v k="$kib" 'BEGIN { printf "  %6d frames  %6.0f MiB\n", n, k / 1024 }'
    done
} | tee experiments/speed/results/memory.txt
