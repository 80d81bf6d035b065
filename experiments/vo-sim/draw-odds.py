#!/usr/bin/env python3
"""How often a final draw of the fresh-loop protocol would pass its bar, per method, from
loops already scored (experiments/vo-sim/tune-headline.sh's WORKDIR/headline/seed-N).

Usage: experiments/vo-sim/draw-odds.py OUT TITLE (DIR | NAME=DIR@METHOD)...

The final draw (experiments/vo-sim/draw-final-loops.sh) is three loops per scenario, each on a floor
no training set shows. Its bar, per scenario: the method's mean LL at least the
constant's on each loop, no loop's loop-closed APE above 1.25 times the constant's, and
the mean APE ratio below 1. Over the loops of DIR that are not on the training floor 7
(those a final draw is like), every set of three distinct loops of a scenario is one
possible draw: the share of them that pass is that scenario's chance, and the product
over the scenarios (drawn apart) the chance that a whole draw passes. The class oracle
(class-oracle.csv: every frame of a class gets that class's second moment of error on
the loop itself) is not a method, and has no LL; its APE half is what covariances that
know each class's error size, and nothing finer, would achieve. The scaled bound and the
oracle do not depend on the networks, so they are listed once. A NAME=DIR@METHOD
argument is one row instead, METHOD as DIR's reports name it (e.g. `file:floor.csv`).
"""
import math
import sys
from itertools import combinations
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from tuning_table import SCENARIOS, bar_misses, loops  # noqa: E402

METHODS = ["dice+cramer-rao", "dice", "cello"]
# Fitted without the networks, so the same for every training seed: listed once.
SEED_FREE = ["cramer-rao", "class oracle"]
TRAINING_FLOOR = "7"


def report_key(reports, method):
    """The name method has in one loop's reports (the oracle's names its file), or None."""
    if method == "class oracle":
        return next((k for k in reports if k.endswith("class-oracle.csv")), None)
    return method if method in reports else None


def loop_outcome(e, t, method):
    """(APE ratio to the constant, whether the loop fails the per-loop bar) for method on one loop;
    the oracle, having no LL, is held to the APE half only."""
    m = report_key(t, method)
    if m is None:
        sys.exit(f"draw-odds: no method {method} in a loop's trajectory.json")
    ratio = t[m]["ape_mean"] / t["constant"]["ape_mean"]
    if method == "class oracle":
        return ratio, ratio > 1.25
    return ratio, bool(bar_misses(e, t, m))


def draw_odds(outcomes, k=3):
    """Share of the k-loop draws from outcomes that pass: no loop failing, mean ratio below 1."""
    draws = list(combinations(outcomes, k))
    ok = sum(not any(f for _, f in d) and sum(r for r, _ in d) / k < 1 for d in draws)
    return ok / len(draws), len(draws)


def row(name, d, method):
    """One table row: method's odds on the loops of d a final draw is like."""
    cells, whole = [], 1.0
    for s, v in loops(d, named=True).items():
        outcomes = [loop_outcome(e, t, method) for e, t, loop in v if loop.rsplit("-", 1)[1] != TRAINING_FLOOR]
        p, n = draw_odds(outcomes)
        whole *= p
        mean = sum(r for r, _ in outcomes) / len(outcomes)
        geometric = math.exp(sum(math.log(r) for r, _ in outcomes) / len(outcomes))
        cells.append(f"{sum(f for _, f in outcomes)} of {len(outcomes)} fail; "
                     f"APE {mean:.2f} (geometric {geometric:.2f}); draw passes {p:.2f}")
    return f"| {name} | " + " | ".join(cells) + f" | {whole:.2f} |", n


def rows(args):
    """The rows the arguments name: each DIR's methods (the seed-free ones after the last DIR),
    or one NAME=DIR@METHOD."""
    dirs = [a for a in args if "=" not in a]
    for a in args:
        if "=" in a:
            name, spec = a.split("=", 1)
            yield row(name, *spec.rsplit("@", 1))
            continue
        seed = Path(a).name.removeprefix("seed-")
        yield from (row(f"{m}, training seed {seed}", a, m) for m in METHODS)
        if a == dirs[-1]:
            yield from (row(m, a, m) for m in SEED_FREE)


if __name__ == "__main__":
    out, title = Path(sys.argv[1]), sys.argv[2]
    body = list(rows(sys.argv[3:]))
    lines = [f"# {title}", "",
             __doc__.split("\n\n")[2].replace("\n", " ").strip(), "",
             f"Each cell: the loops failing the per-loop bar, the mean APE ratio (the bar's) and its geometric "
             f"mean (which a loop the constant happens to close almost exactly does not dominate), and the share of "
             f"the {body[0][1]} possible three-loop draws that pass; the last column, the product.", "",
             "| method | " + " | ".join(SCENARIOS) + " | whole draw passes |",
             "|---" * (len(SCENARIOS) + 2) + "|", *(r for r, _ in body)]
    out.write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
