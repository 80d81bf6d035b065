#!/usr/bin/env bash
# The variance ceiling on 24 fresh tuning loops (8 per scenario, half on the training
# floor, half on floors 40-51 that no other loop or training set shows): the same
# trained networks scored without the ceiling (FREE, a run trained before it or with
# `variance_ceiling: false`) and with it (CAPPED), into WORKDIR/{free,capped}; writes
# results/tuning-ceiling-fresh.md.
#
# Why: the ceiling was adopted on the 22 tuning loops by counting failing loops, and it
# raised dice's mean APE ratio there a little on Unseen-Dynamic (0.64 to 0.68). The rule
# for these loops, written before any of them was scored: the ceiling stays the default
# only if, on them, dice with it fails the per-loop bar (mean LL below the constant's, or
# loop-closed APE above 1.25 times the constant's) on no more loops than without, and in
# no scenario its mean APE ratio to the constant is more than 0.05 above the one without;
# otherwise `variance_ceiling` defaults to false.
# Usage: scripts/tune-ceiling-fresh.sh FREE CAPPED WORKDIR
set -euo pipefail
cd "$(dirname "$0")/.."
source scripts/training-sets.sh
free=$1 capped=$2 work=$3
loops="dynamic:401:7 dynamic:402:7 dynamic:403:7 dynamic:404:7 dynamic:405:40 dynamic:406:41 dynamic:407:42 dynamic:408:43
    white-wall:409:7 white-wall:410:7 white-wall:411:7 white-wall:412:7 white-wall:413:44 white-wall:414:45 white-wall:415:46 white-wall:416:47
    unseen-dynamic:417:7 unseen-dynamic:418:7 unseen-dynamic:419:7 unseen-dynamic:420:7
    unseen-dynamic:421:48 unseen-dynamic:422:49 unseen-dynamic:423:50 unseen-dynamic:424:51"
cargo build --release -q --workspace  # target/release/dice, as the README's Install builds it
# shellcheck disable=SC2086 # the loop list is words
bash scripts/score-loops.sh "$free" "$work/free" "$loop_frames" $loops
# shellcheck disable=SC2086
bash scripts/score-loops.sh "$capped" "$work/capped" "$loop_frames" $loops
python3 scripts/tuning_table.py results/tuning-ceiling-fresh.md \
    "The variance ceiling on 24 fresh tuning loops" \
    "the networks without the ceiling=$work/free" "the same networks with it=$work/capped"
