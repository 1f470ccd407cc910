#!/usr/bin/env python3
"""How much of the correct poses' angle error follows where the object stands.

    bench/angle_bias.py [--split val|test] NAME=DETAILS.csv ...

For each `pr3 eval --details` CSV: the signed angle error e of the correct poses
(wrapped to the symmetry period) fitted by least squares as
    e = c0 + r·(c1·cos ψ + c2·sin ψ + c3·cos 2ψ + c4·sin 2ψ + c5)
with r the reference point's distance from the image centre (camera cx, cy; in
hundreds of native pixels) and ψ the direction of that offset relative to the
object's heading. A parallax gradient that is wrong along (across) the heading
turns the template by an angle proportional to r·sin ψ (r·cos ψ): where these
terms explain much of the error, the angle is limited by the parallax model, not
by the search. Prints the mean |e| before and after removing the fitted part.
"""
import argparse
import csv
import json
import math
import os

DATASETS = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "..", "shared", "datasets")


def solve(a, b):
    """Least squares by the normal equations (6 unknowns), Gauss-Jordan."""
    n = len(a[0])
    m = [[sum(r[i] * r[j] for r in a) for j in range(n)] + [sum(r[i] * y for r, y in zip(a, b))] for i in range(n)]
    for c in range(n):
        p = max(range(c, n), key=lambda r: abs(m[r][c]))
        m[c], m[p] = m[p], m[c]
        if abs(m[c][c]) < 1e-12:
            return [0.0] * n
        for r in range(n):
            if r != c:
                f = m[r][c] / m[c][c]
                m[r] = [x - f * y for x, y in zip(m[r], m[c])]
    return [m[i][n] / m[i][i] for i in range(n)]


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--split", default="val", choices=["val", "test"])
    ap.add_argument("--datasets", default=DATASETS)
    ap.add_argument("runs", nargs="+", metavar="NAME=DETAILS.csv")
    args = ap.parse_args()
    print("| object | correct poses | mean abs angle error ° | after removing the position-dependent part ° | c0 ° | r·cos ψ | r·sin ψ |")
    print("|---|---|---|---|---|---|---|")
    for run in args.runs:
        name, details = run.split("=", 1)
        meta = json.load(open(os.path.join(args.datasets, name, "dataset.json")))
        period = 360.0 / meta.get("symmetry_order", 1)
        cx, cy = meta["camera"]["cx"], meta["camera"]["cy"]
        with open(os.path.join(args.datasets, name, args.split, "labels.csv"), newline="") as f:
            labels = {r["file"]: r for r in csv.DictReader(f)}
        with open(details, newline="") as f:
            rows = [r for r in csv.DictReader(f) if r["success"] == "1"]
        a, e = [], []
        for r in rows:
            g = labels[r["file"]]
            d = (float(r["theta_deg"]) - float(g["theta_deg"])) % period
            e.append(d - period if d > period / 2 else d)
            du, dv = float(g["u"]) - cx, -(float(g["v"]) - cy)
            rr = math.hypot(du, dv) / 100.0
            psi = math.atan2(dv, du) - math.radians(float(g["theta_deg"]))
            a.append([1.0, rr * math.cos(psi), rr * math.sin(psi), rr * math.cos(2 * psi), rr * math.sin(2 * psi), rr])
        c = solve(a, e)
        residual = [y - sum(ci * xi for ci, xi in zip(c, x)) for x, y in zip(a, e)]
        before = sum(map(abs, e)) / len(e)
        after = sum(map(abs, residual)) / len(residual)
        print(f"| {name} | {len(e)} | {before:.3f} | {after:.3f} | {c[0]:+.3f} | {c[1]:+.3f} | {c[2]:+.3f} |")


if __name__ == "__main__":
    main()
