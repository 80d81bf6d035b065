#!/usr/bin/env python3
"""The ensemble with each member's last epoch instead of its best validation epoch.

`dice train` keeps, for each member, the weights of the epoch with the best validation
NLL, and stops a member `patience` epochs after it. The validation blocks hold few
crossings, so that NLL is noisy and some members are kept at an early epoch: in the
tables' run two of five were kept at epochs 33 and 36 (the others at 80–92), and on
the clean frames of the training set they predict 10–77 times the error's variance in
y and yaw, which the ensemble's mean of covariances carries over to every clean frame.
Each member's run folder still holds the weights of the epoch it stopped at
(checkpoint-EPOCH/weights.bpk). This builds OUT-run, a copy of RUN whose members are
those weights (the manifests' hashes updated; everything fitted without the networks,
the constant, CELLO and the bound's factor, unchanged), and, for each loop scored by
scripts/score-loops.sh under SCORED, writes to OUT/LOOP/ its covariances
(last-epoch.csv, `dice predict` of OUT-run) and their mixture with the scaled bound,
½(R + c·B) (last-epoch+cramer-rao.csv), scored as `file:` methods with `dice eval` and
`dice trajectory` beside the constant and RUN's `dice+cramer-rao`.

Usage: scripts/score-last-epoch.py RUN SCORED OUT   (needs target/release/dice, numpy)
"""
import hashlib
import json
import shutil
import sys
from pathlib import Path

from file_methods import each_loop, score_loop

run_dir, scored, out = (Path(a).resolve() for a in sys.argv[1:4])


def last_epoch_copy(run, dest):
    """A copy of run whose every member's model.bpk is the weights of its last epoch."""
    if dest.exists():
        shutil.rmtree(dest)
    shutil.copytree(run, dest, ignore=shutil.ignore_patterns("checkpoint-*"))
    for member in [run, *sorted(run.glob("member-*"))]:
        (checkpoint,) = member.glob("checkpoint-*")  # the folder of the epoch it stopped at
        target = dest / member.relative_to(run)
        shutil.copyfile(checkpoint / "weights.bpk", target / "model.bpk")
        manifest = json.loads((target / "manifest.json").read_text())
        data = (target / "model.bpk").read_bytes()
        manifest["files"]["model.bpk"] = [hashlib.sha256(data).hexdigest(), len(data)]
        (target / "manifest.json").write_text(json.dumps(manifest, indent=2))
        print(f"{target.name}: the weights of {checkpoint.name}")


last = out.with_name(out.name + "-run")
last_epoch_copy(run_dir, last)
c = json.load(open(run_dir / "cramer-rao.json"))["scale"]
for loop, dest, r, b in each_loop(last, scored, out):
    methods = {"last-epoch": r, "last-epoch+cramer-rao": {f: 0.5 * (r[f] + c * b[f]) for f in r}}
    score_loop(run_dir, loop, dest, methods, "constant,dice+cramer-rao")
    print(f"scored {loop.name}")
