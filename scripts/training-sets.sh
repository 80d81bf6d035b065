# Sourced by scripts/reproduce-paper.sh and scripts/tune.sh: one labelled data set made
# of several simulated ones, their frames named relative to it.
# append_set SET PREFIX DEST appends the rows of SET's labels.csv and cramer-rao.csv to
# DEST's, every frame path (the `frame` and `previous` columns) prefixed by PREFIX/.
append_set() {
    local set=$1 prefix=$2 dest=$3 f
    for f in labels.csv cramer-rao.csv; do
        tail -n +2 "$set/$f" | sed "s|frames/|$prefix/frames/|g" >> "$dest/$f"
    done
}
