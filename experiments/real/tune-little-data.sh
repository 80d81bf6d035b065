#!/usr/bin/env bash
# Issue 45, item 6: what makes dice worth using on a few hundred real frames, chosen on
# the development sequences only (EuRoC MH01 and KITTI 00, whose first scoring is
# final and reported: from here on they are tuning data). Each candidate config in
# experiments/real/candidates/ and configs/real.json as it was scored (v1) runs the
# real-sensor protocol (scripts/reproduce-real.sh, three contiguous folds, planar) on
# both sequences, and the rule of experiments/real/little-data.md, committed before
# any candidate was scored, picks configs/real.json's next version. What it picks is
# judged on sequences no one has scored (experiments/real/fresh.sh), never on these.
# Writes OUT/CANDIDATE/SEQUENCE/real.json and OUT/choice.md.
# Usage: experiments/real/tune-little-data.sh EUROC_DIR KITTI_DIR OUT   (DICE_BIN: a built dice)
set -euo pipefail
cd "$(dirname "$0")/../.."
[[ $# == 3 ]] || { echo "usage: experiments/real/tune-little-data.sh EUROC_DIR KITTI_DIR OUT" >&2; exit 2; }
euroc=$1 kitti=$2 out=$3
mkdir -p "$out"
candidates=(v1 experiments/real/candidates/*.json)
for c in "${candidates[@]}"; do
    name=$(basename "$c" .json) config=$c
    [[ $c == v1 ]] && config=experiments/real/real-v1.json
    for seq in "$euroc" "$kitti"; do
        dir=$out/$name/$(basename "$seq")
        [[ -f $dir/real.json ]] && continue
        rm -rf "$dir"
        bash scripts/reproduce-real.sh "$seq" "$dir" --config "$config" > /dev/null
    done
    echo "scored $name" >&2
done
# v1 again must be the first scoring again: every row of its tables (experiments/real/results).
for seq in "$euroc" "$kitti"; do
    name=$(basename "$seq")
    if cmp -s <(grep '^|' "$out/v1/$name/real.md") <(grep '^|' "experiments/real/results/real-$name.md"); then
        echo "v1 on $name: every row equals the first scoring's" >&2
    else
        echo "v1 on $name: differs from the first scoring (experiments/real/results/real-$name.md)" >&2
    fi
done
python3 experiments/real/choose.py "$out" "$(basename "$euroc")" "$(basename "$kitti")" | tee "$out/choice.md"
