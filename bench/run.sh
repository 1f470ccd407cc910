#!/usr/bin/env bash
# Benchmarks the quick preset on rendered data sets and records what it measured.
#
#   bench/run.sh [DATASET_DIR...]   (default: ../shared/datasets/duck ../shared/datasets/mug)
#
# For each data set: trains with the quick preset (annotated image, background and
# unlabeled images only), evaluates on test/ with `pr3 eval --json`, predicts every
# test image with `pr3 predict` and scores that CSV with the independent
# tools/eval_poses.py, then measures synthesis samples/s and inference GFLOP/s.
# Also the share of poses the alignment's acceptance calls doubtful (accept.txt).
# Extra `pr3 train` flags (an ablation, say) come from PR3_TRAIN_FLAGS; outputs go
# to bench/out/NAME[-TAG]/ (TAG from PR3_BENCH_TAG) and one line per run is
# appended to bench/out/runs.jsonl.
set -euo pipefail
repo=$(cd "$(dirname "$0")/.." && pwd)
pr3="${CARGO_TARGET_DIR:-$repo/target}/debug/pr3"
scorer="$repo/../shared/tools/eval_poses.py"
[ $# -gt 0 ] || set -- "$repo/../shared/datasets/duck" "$repo/../shared/datasets/mug"
mkdir -p "$repo/bench/out"
for dataset in "$@"; do
    name=$(basename "$dataset")${PR3_BENCH_TAG:+-$PR3_BENCH_TAG}
    out="$repo/bench/out/$name"
    mkdir -p "$out"
    steal0=$(awk '/^cpu /{print $9}' /proc/stat); total0=$(awk '/^cpu /{s=0; for(i=2;i<=NF;i++) s+=$i; print s}' /proc/stat)
    start=$(date +%s.%N)
    # shellcheck disable=SC2086
    "$pr3" train --dataset "$dataset" --out "$out/model" --preset quick ${PR3_TRAIN_FLAGS:-} 2>&1 | tee "$out/train.log"
    train_s=$(echo "$(date +%s.%N) - $start" | bc)
    steal1=$(awk '/^cpu /{print $9}' /proc/stat); total1=$(awk '/^cpu /{s=0; for(i=2;i<=NF;i++) s+=$i; print s}' /proc/stat)
    steal_pct=$(echo "scale=1; 100 * ($steal1 - $steal0) / ($total1 - $total0)" | bc)
    eval_json=$("$pr3" eval --model "$out/model" --dataset "$dataset" --json --details "$out/details.csv")
    echo "$eval_json"
    # The same weights without the template alignment: what the network alone gives.
    network_json=$("$pr3" eval --model "$out/model" --dataset "$dataset" --json --no-align \
        --details "$out/details-network.csv")
    echo "network alone: $network_json"
    # What a cell that acts only on accepted poses would see (the alignment's
    # acceptance: score and angle margin), in words.
    "$pr3" eval --model "$out/model" --dataset "$dataset" | tee "$out/accept.txt"
    "$pr3" predict --model "$out/model" --images "$dataset"/test/*.jpg --out "$out/preds.csv" 2> "$out/predict-doubts.txt"
    scorer_json=$(python3 "$scorer" "$dataset" "$out/preds.csv" --json)
    echo "independent scorer: $scorer_json"
    "$pr3" bench --dataset "$dataset" --model "$out/model" | tee "$out/bench.txt"
    printf '{"dataset":"%s","flags":"%s","train_wall_s":%.1f,"cpu_steal_pct":%s,"eval":%s,"network_only":%s,"scorer":%s}\n' \
        "$name" "${PR3_TRAIN_FLAGS:-}" "$train_s" "$steal_pct" "$eval_json" "$network_json" "$scorer_json" \
        >> "$repo/bench/out/runs.jsonl"
done
