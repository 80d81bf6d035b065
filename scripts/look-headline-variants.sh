#!/usr/bin/env bash
# Variants of the headline `dice+cramer-rao`, looked at on the 48 headline tuning loops
# (scripts/tune-headline.sh's, which must have run) with the tables' run and each SEED's
# (WORKDIR/seed-SEED/run):
#   - the bound under R in other ways: as a floor, max(R, c·B) in the Loewner order, and
#     as a quarter member, ¾R + ¼c·B (scripts/score-bound-floor.py, into
#     WORKDIR/bound-floor/seed-N);
#   - the ensemble's members combined by the log-Cholesky mean of their LDL parameters
#     instead of the mean of their covariances, alone and mixed with the bound
#     (scripts/score-ensemble-mean.py, into WORKDIR/ensemble-mean/seed-N);
#   - each member's last epoch instead of its best validation epoch, alone and mixed
#     with the bound (scripts/score-last-epoch.py, into WORKDIR/last-epoch/seed-N).
# Writes results/headline-variants.md, the odds of a final draw for each
# (scripts/draw-odds.py, over the 36 loops on unseen floors), and
# results/headline-variants-margins.md, their margins over the constant on all 48
# (scripts/tuning_table.py), and results/member-widths.md, how wide the tables' run and
# each of its members are on their training set's frames, beside the last-epoch copy
# (scripts/diagnose-member-widths.py). Those loops chose the headline, so this is a look, not a
# choice: a variant would have to pass a rule on fresh tuning loops to replace it.
# Usage: scripts/look-headline-variants.sh [WORKDIR] SEED...   (WORKDIR: reproduce-paper's, default runs/paper)
set -euo pipefail
cd "$(dirname "$0")/.."
source scripts/training-sets.sh
work=runs/paper
if [[ -d "${1:-}" ]]; then work=$1; shift; fi
cargo build --release -q --workspace  # target/release/dice, as the README's Install builds it
python=$(numpy_python)
rows=()
for seed in 0 "$@"; do
    run=$(seed_run "$work" "$seed")
    scored=$work/headline/seed-$seed
    [[ -d "$scored" ]] || { echo "no $scored: run scripts/tune-headline.sh first" >&2; exit 1; }
    for variant in bound-floor ensemble-mean last-epoch; do
        out=$work/$variant/seed-$seed
        [[ $(find "$out" -name trajectory.json 2>/dev/null | wc -l) == $(find "$scored" -mindepth 2 -maxdepth 2 -name trajectory.json | wc -l) ]] ||
            "$python" "scripts/score-$variant.py" "$run" "$scored" "$out"
    done
    floor=$work/bound-floor/seed-$seed mean=$work/ensemble-mean/seed-$seed last=$work/last-epoch/seed-$seed
    rows+=("dice+cramer-rao, ½R + ½c·B, training seed $seed=$floor@dice+cramer-rao"
           "floor, max(R, c·B), training seed $seed=$floor@file:floor.csv"
           "quarter, ¾R + ¼c·B, training seed $seed=$floor@file:quarter.csv"
           "log-Cholesky mean R̄ alone, training seed $seed=$mean@file:log-cholesky.csv"
           "½R̄ + ½c·B, training seed $seed=$mean@file:log-cholesky+cramer-rao.csv"
           "last epochs alone, training seed $seed=$last@file:last-epoch.csv"
           "last epochs + ½c·B, training seed $seed=$last@file:last-epoch+cramer-rao.csv")
done
python3 scripts/draw-odds.py results/headline-variants.md \
    "Variants of the headline method, looked at on the headline tuning loops" "${rows[@]}" > /dev/null
python3 scripts/tuning_table.py results/headline-variants-margins.md \
    "Variants of the headline method: margins over the constant on the headline tuning loops" "${rows[@]}" > /dev/null
"$python" scripts/diagnose-member-widths.py results/member-widths.md "$work/train" "$work/run" \
    "$work/last-epoch/seed-0-run" > /dev/null
