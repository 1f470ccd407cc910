#!/usr/bin/env bash
# Issue #14: the network's own accuracy against training time, from one run.
#
#   bench/curve.sh [OBJECT] [MINUTES]   (default: duck, 60)
#
# Trains OBJECT with the quick preset and spatial-softmax heatmaps (the network's
# better variant, bench/RESULTS.md) for about MINUTES of supervised steps at this
# machine's rate, writing a snapshot of the network every 5 minutes
# (`pr3 train --snapshot-every-s 300`), then scores every snapshot and the final
# model with `pr3 eval --no-align` on the val and test splits. The cosine
# learning-rate schedule spans the whole run, so a snapshot halfway was trained at
# a higher rate than a training ending there would be. Extra `pr3 train` flags come
# from PR3_TRAIN_FLAGS; outputs go to bench/out/curve/OBJECT/.
set -euo pipefail
repo=$(cd "$(dirname "$0")/.." && pwd)
pr3="${CARGO_TARGET_DIR:-$repo/target}/debug/pr3"
datasets="$repo/../shared/datasets"
name=${1:-duck}
minutes=${2:-60}
# Supervised steps per second of the quick preset on a quiet machine
# (PR3_STEPS_PER_S; 6.4 on the AMD EPYC 2-vCPU VM of bench/RESULTS.md, 8.7 on
# another), 250 steps per epoch.
rate=${PR3_STEPS_PER_S:-6.4}
epochs=$(python3 -c "print(max(1, round($minutes * 60 * $rate / 250)))")
out="$repo/bench/out/curve/$name"
rm -rf "$out/model" "$out/model-snapshots"
mkdir -p "$out"
start=$(date +%s)
# PR3Net's curve: without the heading stage, which the snapshots would not have.
# shellcheck disable=SC2086
"$pr3" train --dataset "$datasets/$name" --out "$out/model" --preset quick --seed 1 --heatmap-loss softmax \
    --epochs "$epochs" --snapshot-every-s 300 --no-heading ${PR3_TRAIN_FLAGS:-} 2>&1 | tee "$out/train.log"
echo "$(( $(date +%s) - start ))" > "$out/train_wall_s.txt"
table="$out/curve.md"
echo "| snapshot | training time s | supervised steps | val: SR % / APE px / AAE ° | test: SR % / APE px / AAE ° |" > "$table"
echo "|---|---|---|---|---|" >> "$table"
for model in "$out"/model-snapshots/* "$out/model"; do
    row="| $(basename "$model") |"
    if [ "$model" = "$out/model" ]; then
        row="$row $(cat "$out/train_wall_s.txt") (with fine-tuning) | $(python3 -c 'import json,sys; print(json.load(open(sys.argv[1]))["steps"])' "$model/metrics.json") |"
    else
        row="$row $(python3 -c 'import json,sys; m=json.load(open(sys.argv[1])); print("%.0f | %d" % (m["elapsed_s"], m["steps"]))' "$model/metrics.json") |"
    fi
    for split in val test; do
        "$pr3" eval --model "$model" --dataset "$datasets/$name" --split "$split" --no-align --json > "$out/eval.json"
        row="$row $(python3 -c 'import json,sys; m=json.load(open(sys.argv[1])); print("%.1f / %.2f / %.2f" % (m["sr"], m["ape"], m["aae"]))' "$out/eval.json") |"
    done
    echo "$row" | tee -a "$table"
done
rm -f "$out/eval.json"
