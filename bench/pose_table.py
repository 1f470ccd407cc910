#!/usr/bin/env python3
"""Summarises `pr3 eval --details` CSVs of one or more data sets as issue #14 reads them.

    bench/pose_table.py [--split val|test] [--json] NAME=DETAILS.csv[,NETWORK_DETAILS.csv] ...

Per data set: APE / AAE / SR (448x300 scale, success < 10 px and < 10 deg), the mean
errors of the successes, the failures the acceptance let through (not called
doubtful), the share of correct poses it called doubtful, and the radial bias of
the correct poses: the least-squares slope of their position error along the
direction from the image centre against their distance from it, in percent (a
parallax offset set too high shows as a negative slope: poses pulled toward the
centre). With a second CSV (`pr3 eval --no-align --details`), the network's own
share within 10 px and 10 deg.

The errors are the CSV's own columns (`pos_err_px448`, `ang_err_deg`, written with
the model's symmetry order), the labels are read from DATASET/SPLIT/labels.csv only
for the radial bias; the image centre is dataset.json's camera (cx, cy).
"""
import argparse
import csv
import json
import math
import os
import sys

DATASETS = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "..", "shared", "datasets")


def read_rows(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def summarise(name, details, network, split, root):
    rows = read_rows(details)
    meta = json.load(open(os.path.join(root, name, "dataset.json")))
    cx, cy = meta["camera"]["cx"], meta["camera"]["cy"]
    labels = {r["file"]: r for r in read_rows(os.path.join(root, name, split, "labels.csv"))}
    n = len(rows)
    pos = [float(r["pos_err_px448"]) for r in rows]
    ang = [float(r["ang_err_deg"]) for r in rows]
    ok = [r["success"] == "1" for r in rows]
    doubt = [bool(r["doubt"]) for r in rows]
    succ = [i for i in range(n) if ok[i]]
    # Radial bias of the correct poses, native pixels over native pixels.
    num = den = 0.0
    for i in succ:
        r, gt = rows[i], labels[rows[i]["file"]]
        gu, gv = float(gt["u"]), float(gt["v"])
        du, dv = float(r["u"]) - gu, float(r["v"]) - gv
        ru, rv = gu - cx, gv - cy
        d = math.hypot(ru, rv)
        if d < 1e-9:
            continue
        num += (du * ru + dv * rv) / d * d
        den += d * d
    out = {
        "object": name,
        "n": n,
        "ape": sum(pos) / n,
        "aae": sum(ang) / n,
        "sr": 100.0 * len(succ) / n,
        "success_pos": sum(pos[i] for i in succ) / max(1, len(succ)),
        "success_ang": sum(ang[i] for i in succ) / max(1, len(succ)),
        "failures": n - len(succ),
        "failures_accepted": sum(1 for i in range(n) if not ok[i] and not doubt[i]),
        "accepted_failures": [rows[i]["file"] for i in range(n) if not ok[i] and not doubt[i]],
        "correct_doubtful_pct": 100.0 * sum(1 for i in succ if doubt[i]) / max(1, len(succ)),
        "radial_bias_pct": 100.0 * num / den if den else float("nan"),
    }
    if network:
        net = read_rows(network)
        out["network_sr"] = 100.0 * sum(1 for r in net if r["success"] == "1") / len(net)
        out["network_ape"] = sum(float(r["pos_err_px448"]) for r in net) / len(net)
        out["network_aae"] = sum(float(r["ang_err_deg"]) for r in net) / len(net)
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("runs", nargs="+", help="NAME=DETAILS.csv[,NETWORK_DETAILS.csv]; NAME is the data set folder")
    ap.add_argument("--split", default="val", choices=["val", "test"])
    ap.add_argument("--datasets", default=DATASETS, help="folder holding the data sets")
    ap.add_argument("--json", action="store_true", help="one JSON line per data set")
    a = ap.parse_args()
    table = []
    for run in a.runs:
        if "=" not in run:
            print("error: %r is not NAME=DETAILS.csv" % run, file=sys.stderr)
            return 2
        name, files = run.split("=", 1)
        paths = files.split(",")
        table.append(summarise(name, paths[0], paths[1] if len(paths) > 1 else None, a.split, a.datasets))
    if a.json:
        for row in table:
            print(json.dumps(row))
        return 0
    print("| object (%s) | APE px | AAE ° | SR %% | successes px / ° | failures accepted | correct doubtful %% | radial bias %% | network alone SR %% (APE / AAE) |" % a.split)
    print("|---|---|---|---|---|---|---|---|---|")
    for r in table:
        net = ("%.1f (%.2f / %.2f)" % (r["network_sr"], r["network_ape"], r["network_aae"])) if "network_sr" in r else "-"
        acc = "%d of %d%s" % (r["failures_accepted"], r["failures"],
                              (" (" + ", ".join(r["accepted_failures"]) + ")") if r["accepted_failures"] else "")
        print("| %s | %.2f | %.2f | %.1f | %.2f / %.2f | %s | %.1f | %+.3f | %s |" % (
            r["object"], r["ape"], r["aae"], r["sr"], r["success_pos"], r["success_ang"], acc,
            r["correct_doubtful_pct"], r["radial_bias_pct"], net))
    return 0


if __name__ == "__main__":
    sys.exit(main())
