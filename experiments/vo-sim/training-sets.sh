# Sourced by experiments/vo-sim/reproduce-paper.sh, experiments/vo-sim/tune.sh, experiments/vo-sim/seed-spread.sh, the lever
# scripts and experiments/vo-sim/diagnose-ranking.py: which runs are trained; one labelled data set
# made of several simulated ones, their frames named relative to it; the loops a folder of
# scored loops holds; the final draws' records; the run of each training seed; a Python
# with numpy; and the protocol's loops.
# trained RUN: whether RUN is a run `dice train` finished. manifest.json is written as
# training starts, so it does not tell; familiarity.json is the last file written, and a
# stopped training keeps its lock.
trained() {
    [[ -f "$1/familiarity.json" && ! -e "$1/lock" ]]
}
# append_set SET PREFIX DEST appends the rows of SET's labels.csv, cramer-rao.csv and
# robust-shift.csv to DEST's (begun with SET's header where DEST has none), every frame
# path (the `frame` and `previous` columns) prefixed by PREFIX/.
append_set() {
    local set=$1 prefix=$2 dest=$3 f
    for f in labels.csv cramer-rao.csv robust-shift.csv; do
        [[ -f "$dest/$f" ]] || head -1 "$set/$f" > "$dest/$f"
        tail -n +2 "$set/$f" | sed "s|frames/|$prefix/frames/|g" >> "$dest/$f"
    done
}
# paper_training_set DICE DIR makes DIR the training set of experiments/vo-sim/reproduce-paper.sh
# at its full size (static, white-wall and two dynamic sets of 1500 frames, seeds 101–104,
# floor 7), with the binary DICE, unless DIR holds it already.
paper_training_set() {
    local dice=$1 dir=$2 t name scenario seed
    [[ -f "$dir/labels.csv" ]] && return 0
    mkdir -p "$dir"
    for t in static:static:101 white-wall:white-wall:102 dynamic:dynamic:103 dynamic-2:dynamic:104; do
        IFS=: read -r name scenario seed <<< "$t"
        "$dice" simulate vo --out "$dir/$name" --scenario "$scenario" --n 1500 --seed "$seed" \
            --floor-seed 7 --crossing-gap 100..220 > /dev/null
    done
    for name in static white-wall dynamic dynamic-2; do append_set "$dir/$name" "$name" "$dir"; done
}
# loop_specs DIR prints SCENARIO:SEED:FLOOR for each loop folder (SCENARIO-SEED-FLOOR) in
# DIR, as experiments/vo-sim/score-loops.sh takes them.
loop_specs() {
    local l p n
    for l in $(ls "$1"); do
        [[ -d "$1/$l" ]] || continue  # e.g. a final draw's drawn.txt
        IFS=- read -r -a p <<< "$l"
        n=${#p[@]}
        echo "$(IFS=-; echo "${p[*]:0:n-2}"):${p[n-2]}:${p[n-1]}"
    done
}
# record_final_draw DIR LOOP... writes experiments/vo-sim/results/final-draws/NAME.txt for the final draw DIR
# (WORKDIR/NAME, experiments/vo-sim/draw-final-loops.sh's): its drawn.txt line, then each LOOP
# (SCENARIO:SEED:FLOOR) on a line. Committed, it lets a clean clone score the same draws.
record_final_draw() {
    local record
    record=experiments/vo-sim/results/final-draws/$(basename "$1").txt
    mkdir -p experiments/vo-sim/results/final-draws
    { head -1 "$1/drawn.txt"; shift; printf '%s\n' "$@"; } > "$record.tmp"
    mv "$record.tmp" "$record"
}
# restore_final_draws WORKDIR makes WORKDIR/NAME, its drawn.txt and a folder per loop, for
# each draw recorded in experiments/vo-sim/results/final-draws/ that WORKDIR lacks (experiments/vo-sim/reproduce-paper.sh
# then scores it as it scores the draws kept on disk).
restore_final_draws() {
    local record dir scenario seed floor
    for record in experiments/vo-sim/results/final-draws/*.txt; do
        [[ -f "$record" ]] || continue
        dir=$1/$(basename "$record" .txt)
        [[ -e "$dir" ]] && continue
        mkdir -p "$dir"
        head -1 "$record" > "$dir/drawn.txt"
        tail -n +2 "$record" | while IFS=: read -r scenario seed floor; do
            mkdir -p "$dir/$scenario-$seed-$floor"
        done
    done
}
# loop_length DIR prints the frames per loop of the scored loops in DIR (its first loop's).
loop_length() {
    local first
    first=$(loop_specs "$1" | head -1 | tr : -)
    echo $(($(wc -l < "$1/$first/data/labels.csv") - 1))
}
# seed_run WORKDIR SEED prints the run of configs/vo.json trained with SEED on WORKDIR's
# training set: reproduce-paper's for 0, experiments/vo-sim/seed-spread.sh's for any other.
seed_run() {
    if [[ $2 == 0 ]]; then echo "$1/run"; else echo "$1/seed-$2/run"; fi
}
# score_loops_once [--data-from SCORED] RUN OUT LOOP... scores RUN on the loops
# (experiments/vo-sim/score-loops.sh, at loop_frames frames, copying their data from SCORED where it
# is there) into OUT, unless OUT already holds a report for each.
score_loops_once() {
    local from=()
    if [[ $1 == --data-from ]]; then from=(--data-from "$2"); shift 2; fi
    local run=$1 out=$2
    shift 2
    [[ $(find "$out" -name trajectory.json 2>/dev/null | wc -l) == "$#" ]] ||
        bash experiments/vo-sim/score-loops.sh "${from[@]}" "$run" "$out" "$loop_frames" "$@"
}
# score_seed_loops WORKDIR SEED ROOT LOOP... trains configs/vo.json with SEED on WORKDIR's
# training set where its run (seed_run) is absent, and scores it on the loops into
# ROOT/seed-SEED/loops (score_loops_once), copying the loops' data from seed 0's scoring
# for any other seed; it prints that folder.
score_seed_loops() {
    local work=$1 seed=$2 root=$3 run from=()
    shift 3
    run=$(seed_run "$work" "$seed")
    trained "$run" ||
        target/release/dice train --config configs/vo.json --data "$work/train" --out "$run" --seed "$seed" >&2
    [[ $seed == 0 ]] || from=(--data-from "$root/seed-0/loops")
    score_loops_once "${from[@]}" "$run" "$root/seed-$seed/loops" "$@" >&2
    echo "$root/seed-$seed/loops"
}
# fresh_loops SEED FLOOR prints 12 loops per scenario (SCENARIO:SEED:FLOOR, as
# experiments/vo-sim/score-loops.sh takes them), seeds SEED+1.. and each on a floor FLOOR+1.. of its own.
fresh_loops() {
    local seed=$1 floor=$2 scenario
    for scenario in dynamic white-wall unseen-dynamic; do
        for _ in $(seq 12); do
            seed=$((seed + 1)) floor=$((floor + 1))
            echo "$scenario:$seed:$floor"
        done
    done
}
# numpy_python prints a Python with numpy for the lever scripts' measurements (a venv under
# target/, made where absent: a fresh machine's python3 has no numpy).
numpy_python() {
    local venv=target/bound-factors-venv
    [[ -x "$venv/bin/python" ]] || python3 -m venv "$venv" >&2 || return 1
    "$venv/bin/pip" install -q --disable-pip-version-check 'numpy==2.4.6' >&2 || return 1
    echo "$venv/bin/python"
}
# The protocol's loops (SCENARIO:SEED:FLOOR, as experiments/vo-sim/score-loops.sh takes them): the
# TUNING loops, on which every choice is made, and the TEST loops, drawn apart and
# reported (experiments/vo-sim/reproduce-paper.sh says which is which).
# Frames per loop (the full protocol's; `reproduce-paper.sh --quick` draws shorter ones).
loop_frames=500
tuning_loops="dynamic:201:7 white-wall:202:7 unseen-dynamic:203:7 dynamic:211:8 white-wall:212:8 unseen-dynamic:213:8
        dynamic:221:10 white-wall:222:10 unseen-dynamic:223:10 dynamic:224:11
        dynamic:231:12 dynamic:232:13 dynamic:233:14 dynamic:234:15
        white-wall:241:16 white-wall:242:17 white-wall:243:18 white-wall:244:19
        unseen-dynamic:251:24 unseen-dynamic:252:25 unseen-dynamic:253:26 unseen-dynamic:254:27"
test_loops="dynamic:301:7 dynamic:302:7 dynamic:303:9 dynamic:304:9
         white-wall:305:7 white-wall:306:7 white-wall:307:9 white-wall:308:9
         unseen-dynamic:309:7 unseen-dynamic:310:7 unseen-dynamic:311:9 unseen-dynamic:312:9"
