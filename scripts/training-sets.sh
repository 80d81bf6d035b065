# Sourced by scripts/reproduce-paper.sh, scripts/tune.sh and scripts/seed-spread.sh: one
# labelled data set made of several simulated ones, their frames named relative to it, and
# the loops a folder of scored loops holds.
# append_set SET PREFIX DEST appends the rows of SET's labels.csv and cramer-rao.csv to
# DEST's, every frame path (the `frame` and `previous` columns) prefixed by PREFIX/.
append_set() {
    local set=$1 prefix=$2 dest=$3 f
    for f in labels.csv cramer-rao.csv; do
        tail -n +2 "$set/$f" | sed "s|frames/|$prefix/frames/|g" >> "$dest/$f"
    done
}
# loop_specs DIR prints SCENARIO:SEED:FLOOR for each loop folder (SCENARIO-SEED-FLOOR) in
# DIR, as scripts/score-loops.sh takes them.
loop_specs() {
    local l p n
    for l in $(ls "$1"); do
        IFS=- read -r -a p <<< "$l"
        n=${#p[@]}
        echo "$(IFS=-; echo "${p[*]:0:n-2}"):${p[n-2]}:${p[n-1]}"
    done
}
# loop_length DIR prints the frames per loop of the scored loops in DIR (its first loop's).
loop_length() {
    local first
    first=$(ls "$1" | head -1)
    echo $(($(wc -l < "$1/$first/data/labels.csv") - 1))
}
