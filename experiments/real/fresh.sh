#!/usr/bin/env bash
# The fresh-sequence judgement of issue 45, item 7: configs/real.json as the rule of
# little-data.md left it, beside v1 (experiments/real/real-v1.json, the config of the
# first scoring), each through the real-sensor protocol (scripts/reproduce-real.sh,
# three contiguous folds, planar) on sequences no one had scored; run once, after the
# choice was committed, and reported whatever it shows. Where the rule kept v1, v1 alone.
# Writes OUT/{v1,v2}/SEQUENCE/real.{json,md}.
# Usage: experiments/real/fresh.sh OUT SEQUENCE...   (DICE_BIN: a built dice)
set -euo pipefail
cd "$(dirname "$0")/../.."
[[ $# -ge 2 ]] || { echo "usage: experiments/real/fresh.sh OUT SEQUENCE..." >&2; exit 2; }
out=$1
shift
configs=(v1=experiments/real/real-v1.json)
cmp -s configs/real.json experiments/real/real-v1.json || configs+=(v2=configs/real.json)
for seq in "$@"; do
    for c in "${configs[@]}"; do
        bash scripts/reproduce-real.sh "$seq" "$out/${c%%=*}/$(basename "$seq")" --config "${c#*=}" > /dev/null
    done
    echo "scored $seq" >&2
done
