"""What the diagnostics of the loop closure share: a simulated sequence's labels, its
stretches (runs of consecutive frames of one class other than clean) and the size of a
stretch's errors (ln det of their second moment), and how often a predicted size orders
two stretches as their own sizes do."""
import csv
import math
from itertools import combinations


def labels(path):
    return list(csv.DictReader(open(path)))


def stretches(rows):
    """(start, end) of each run of consecutive frames of one class other than clean."""
    out, start = [], 0
    for i in range(1, len(rows) + 1):
        if i == len(rows) or rows[i]["class"] != rows[start]["class"]:
            if rows[start]["class"] != "clean":
                out.append((start, i))
            start = i
    return out


PAIRS = [(0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2)]


def second_moment(rows):
    e = [[float(r[f"e{k}"]) for k in range(3)] for r in rows]
    return [sum(x[i] * x[j] for x in e) / len(e) for i, j in PAIRS]


def log_det(u):
    a, b, c, d, e, f = u  # the upper triangle of a symmetric 3×3 matrix, row by row
    return math.log(a * (d * f - e * e) - b * (b * f - e * c) + c * (b * e - d * c))


def agreeing(sizes):
    """[pairs of (predicted size, own size) ordered alike, all pairs] over every two of `sizes`."""
    pairs = list(combinations(sizes, 2))
    return [sum((x[0] - y[0]) * (x[1] - y[1]) > 0 for x, y in pairs), len(pairs)]
