#!/usr/bin/env python3
"""Fits the correct poses' signed angle error against where the object stands.

    bench/angle_slope.py [--split val|test] [--datasets DIR] NAME=DETAILS.csv ...

Per data set (a `pr3 eval --details` CSV): the least-squares fit
    error = const + lateral * (p - c).l / 100 + forward * (p - c).f / 100
over the correct poses, with p the labelled position and c the camera's principal
point (dataset.json), both in native pixels, and f = (cos t, -sin t), l = (sin t,
cos t) the object's forward and lateral axes at its labelled angle t. An unmodelled
height gradient along the object's forward axis turns the view in proportion to its
lateral offset from the image centre, so `lateral` is the parallax model's residue,
in degrees per 100 native pixels. The error is wrapped to the symmetry order
(dataset.json `symmetry_order`).
"""
import argparse
import csv
import json
import math
import os

DATASETS = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "..", "shared", "datasets")


def solve(a, b):
    """Gaussian elimination with partial pivoting for a small square system."""
    n = len(b)
    m = [row[:] + [b[i]] for i, row in enumerate(a)]
    for col in range(n):
        pivot = max(range(col, n), key=lambda r: abs(m[r][col]))
        m[col], m[pivot] = m[pivot], m[col]
        for r in range(col + 1, n):
            k = m[r][col] / m[col][col]
            for c in range(col, n + 1):
                m[r][c] -= k * m[col][c]
    x = [0.0] * n
    for r in reversed(range(n)):
        x[r] = (m[r][n] - sum(m[r][c] * x[c] for c in range(r + 1, n))) / m[r][r]
    return x


def fit(name, details, split, root):
    meta = json.load(open(os.path.join(root, name, "dataset.json")))
    cx, cy = meta["camera"]["cx"], meta["camera"]["cy"]
    period = 360.0 / int(meta.get("symmetry_order", 1))
    with open(os.path.join(root, name, split, "labels.csv"), newline="") as f:
        labels = {r["file"]: r for r in csv.DictReader(f)}
    with open(details, newline="") as f:
        rows = [r for r in csv.DictReader(f) if r["success"] == "1"]
    xs, ys = [], []
    for r in rows:
        gt = labels[r["file"]]
        t = math.radians(float(gt["theta_deg"]))
        du, dv = float(gt["u"]) - cx, float(gt["v"]) - cy
        err = (float(r["theta_deg"]) - float(gt["theta_deg"]) + period / 2) % period - period / 2
        lateral = (du * math.sin(t) + dv * math.cos(t)) / 100.0
        forward = (du * math.cos(t) - dv * math.sin(t)) / 100.0
        xs.append((1.0, lateral, forward))
        ys.append(err)
    ata = [[sum(x[i] * x[j] for x in xs) for j in range(3)] for i in range(3)]
    aty = [sum(x[i] * y for x, y in zip(xs, ys)) for i in range(3)]
    const, lateral, forward = solve(ata, aty)
    resid = [y - (const + lateral * x[1] + forward * x[2]) for x, y in zip(xs, ys)]
    return {
        "object": name,
        "n": len(ys),
        "mean_abs_error_deg": sum(abs(y) for y in ys) / len(ys),
        "const_deg": const,
        "lateral_deg_per_100px": lateral,
        "forward_deg_per_100px": forward,
        "mean_abs_residual_deg": sum(abs(r) for r in resid) / len(resid),
    }


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("runs", nargs="+", help="NAME=DETAILS.csv; NAME is the data set folder")
    ap.add_argument("--split", default="val", choices=["val", "test"])
    ap.add_argument("--datasets", default=DATASETS, help="folder holding the data sets")
    args = ap.parse_args()
    print(f"| object ({args.split}) | n | mean abs error ° | const ° | lateral °/100 px | forward °/100 px | mean abs residual ° |")
    print("|---|---|---|---|---|---|---|")
    for run in args.runs:
        name, details = run.split("=", 1)
        s = fit(name, details, args.split, args.datasets)
        print(
            f"| {name} | {s['n']} | {s['mean_abs_error_deg']:.3f} | {s['const_deg']:+.3f} | "
            f"{s['lateral_deg_per_100px']:+.3f} | {s['forward_deg_per_100px']:+.3f} | {s['mean_abs_residual_deg']:.3f} |"
        )


if __name__ == "__main__":
    main()
