#!/usr/bin/env python3
"""How wide each network of an ensemble is on the clean frames it was trained on.

For RUN and each member (`dice predict --member M`), on the frames of TRAIN (its
training set, labels.csv with a `class` column) of each class: the mean of e_k²/R_kk
per component (1 where the variance is the error's; 0.04 where it is 25 times it),
the mean LL, and for a member the epoch `dice train` kept (best validation NLL) and
the epoch it stopped at (its checkpoint-EPOCH). A further RUN (e.g. the last-epoch copy
that scripts/score-last-epoch.py builds) is listed as a whole. Writes OUT.

Usage: scripts/diagnose-member-widths.py OUT TRAIN RUN [RUN...]   (needs target/release/dice, numpy)
"""
import csv
import json
import sys
import tempfile
from pathlib import Path

import numpy as np

from file_methods import predicted

out, train, runs = Path(sys.argv[1]), Path(sys.argv[2]), [Path(a) for a in sys.argv[3:]]
rows = list(csv.DictReader(open(train / "labels.csv")))
classes = [c for c in ["clean", "blank", "occluded"] if any(r["class"] == c for r in rows)]


def cells(covs):
    """Per class: e_k²/R_kk per component and the mean LL."""
    row = []
    for c in classes:
        sel = [r for r in rows if r["class"] == c]
        e = np.array([[float(r[f"e{k}"]) for k in range(3)] for r in sel])
        m = np.array([covs[r["frame"]] for r in sel])
        ratio = (e ** 2 / np.einsum("nkk->nk", m)).mean(axis=0)
        nees = np.einsum("ni,nij,nj->n", e, np.linalg.inv(m), e)
        ll = -0.5 * (np.linalg.slogdet(m)[1] + nees + 3 * np.log(2 * np.pi))
        row.append(f"{' / '.join(f'{v:.3f}' for v in ratio)}; LL {ll.mean():.2f}")
    return row


def epochs(member):
    """(kept, stopped): the best validation epoch and the last one run."""
    state = json.loads((member / "checkpoint.json").read_text())
    return state["best"][1], state["epochs_done"]


lines = ["# How wide each network is on its training set's frames", "",
         __doc__.split("\n\n")[1].replace("\n", " ").strip(), "",
         "Each cell: e_k²/R_kk for x / y / yaw, then the mean LL.", "",
         "| predictor | epoch kept (stopped) | " + " | ".join(classes) + " |",
         "|---" * (len(classes) + 2) + "|"]
with tempfile.TemporaryDirectory() as tmp:
    for i, run in enumerate(runs):
        ensemble = predicted(run, train, Path(tmp) / "ensemble.csv")
        lines.append(f"| {run}, ensemble | – | " + " | ".join(cells(ensemble)) + " |")
        if i:
            continue
        n = json.loads((run / "model.json").read_text())["ensemble"]
        for m in range(1, n + 1):
            folder = run if m == 1 else run / f"member-{m}"
            kept, stopped = epochs(folder)
            covs = predicted(run, train, Path(tmp) / f"member-{m}.csv", "--member", str(m))
            lines.append(f"| {run}, member {m} | {kept} ({stopped}) | " + " | ".join(cells(covs)) + " |")
out.write_text("\n".join(lines) + "\n")
print("\n".join(lines))
