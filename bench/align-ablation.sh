#!/usr/bin/env bash
# Ablation of the template alignment: the quick models that bench/run.sh trained
# (bench/out/NAME/model), evaluated with one alignment setting changed at a time in a
# copy of the model folder. No retraining: the network is the same in every row.
#
#   bench/align-ablation.sh [NAME...]   (default: duck mug; data from ../shared/datasets)
#
# Appends one JSON line per row to bench/out/align-ablation.jsonl.
set -euo pipefail
repo=$(cd "$(dirname "$0")/.." && pwd)
pr3="${CARGO_TARGET_DIR:-$repo/target}/debug/pr3"
[ $# -gt 0 ] || set -- duck mug
out="$repo/bench/out/align-ablation.jsonl"
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
variants=(
    "full:"
    'no-parallax:parallax={"gamma":[0,0]}'
    "one-sector:sectors=1"
    "uniform-weights:centre_weight=1.0"
    'rgb:features="rgb"'
    "intensity-weight-1:intensity_weight=1.0"
    "angle-weight-0.25:angle_weight=0.25"
    "no-global-fallback:global_below=null"
    "whole-image-no-network:search_radius_px=2000 global_below=null"
)
for name in "$@"; do
    for spec in "${variants[@]}"; do
        variant=${spec%%:*}
        rm -rf "$work/model"
        cp -r "$repo/bench/out/$name/model" "$work/model"
        # shellcheck disable=SC2086
        python3 - "$work/model/config.json" ${spec#*:} <<'PY'
import json, sys
path, changes = sys.argv[1], sys.argv[2:]
config = json.load(open(path))
for change in changes:
    key, value = change.split("=", 1)
    config["align"][key] = json.loads(value)
json.dump(config, open(path, "w"), indent=2)
PY
        result=$("$pr3" eval --model "$work/model" --dataset "$repo/../shared/datasets/$name" --json)
        echo "{\"dataset\":\"$name\",\"variant\":\"$variant\",\"eval\":$result}" | tee -a "$out"
    done
done
