#!/usr/bin/env bash
# The paper's real-data protocol (Sec. V-D, Table I's TUM row) on the two sequences of
# run.sh: a network trained on all of one sequence is fine-tuned on the first samples
# of the other and scored on the rest (scripts/reproduce-real.sh --pretrained), beside
# the same config trained from scratch on those samples:
#   - EuRoC MH01 <- KITTI 00: fine-tuned on EuRoC's first 400 samples (the paper's 400),
#     scored on 400..599;
#   - KITTI 00 <- EuRoC MH01: KITTI has 199 samples, so fine-tuned on its first 133 (two
#     thirds), scored on 133..199.
# Fixed, with configs/real.json, before either is scored. Writes OUT/pretrained-*/ (the
# runs trained on a whole sequence) and OUT/euroc-from-kitti/, OUT/kitti-from-euroc/ as
# reproduce-real.sh does.
# Usage: experiments/real/paper-protocol.sh DEST OUT   (DEST: run.sh's; DICE_BIN as there)
set -euo pipefail
[[ $# -eq 2 ]] || { sed -n 2,14p "$0"; exit 2; }
dest=$1 out=$2
cd "$(dirname "$0")/../.."
if [[ -z ${DICE_BIN:-} ]]; then cargo build --release -q --workspace; fi
dice=${DICE_BIN:-target/release/dice}
mkdir -p "$out"
"$dice" train --config configs/real.json --data "$dest/kitti00-seq" --out "$out/pretrained-kitti" > /dev/null
"$dice" train --config configs/real.json --data "$dest/euroc-mh01" --out "$out/pretrained-euroc" > /dev/null
bash scripts/reproduce-real.sh "$dest/euroc-mh01" "$out/euroc-from-kitti" --pretrained "$out/pretrained-kitti" --first 400
bash scripts/reproduce-real.sh "$dest/kitti00-seq" "$out/kitti-from-euroc" --pretrained "$out/pretrained-euroc" --first 133
