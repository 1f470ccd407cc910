#!/usr/bin/env bash
# Issue #14's table: the quick preset on every dev object, scored on one labeled split.
#
#   bench/five.sh [--split val|test] [OBJECT...]   (default: val, all five objects)
#
# For each object of ../shared/datasets: trains with the quick preset (annotated
# image, background and unlabeled images only; skipped when the model folder is
# already there, so a change to the alignment is re-scored on the same network:
# PR3_RETRAIN=1 trains anew), then `pr3 eval --split SPLIT --details` with and
# without the alignment (and, for a model with a heading stage, without both: PR3Net
# alone, eval-cnn-SPLIT.json), scores `pr3 predict`'s CSV with the independent
# tools/eval_poses.py, and prints bench/pose_table.py's table over all objects.
# Extra `pr3 train` flags come from PR3_TRAIN_FLAGS; outputs go to
# bench/out/five[-TAG]/OBJECT/ (TAG from PR3_BENCH_TAG). PR3_PROFILE=release runs
# target/release/pr3 (`cargo build --release -p pr3-cli` first): the fps of a
# production build, with the same poses as the dev build's (bench/RESULTS.md).
set -euo pipefail
repo=$(cd "$(dirname "$0")/.." && pwd)
profile=${PR3_PROFILE:-debug}
case "$profile" in
    debug) build="cargo build -p pr3-cli" ;;
    release) build="cargo build --release -p pr3-cli" ;;
    *) echo "five.sh: PR3_PROFILE must be debug or release, not '$profile'" >&2; exit 2 ;;
esac
pr3="${CARGO_TARGET_DIR:-$repo/target}/$profile/pr3"
[ -x "$pr3" ] || { echo "five.sh: $pr3 is not built; run \`$build\` first" >&2; exit 2; }
datasets="$repo/../shared/datasets"
split=val
if [ "${1:-}" = "--split" ]; then split=$2; shift 2; fi
[ $# -gt 0 ] || set -- duck mug jenga shape_a shape_b
root="$repo/bench/out/five${PR3_BENCH_TAG:+-$PR3_BENCH_TAG}"
runs=()
for name in "$@"; do
    out="$root/$name"
    mkdir -p "$out"
    if [ ! -f "$out/model/config.json" ] || [ -n "${PR3_RETRAIN:-}" ]; then
        rm -rf "$out/model"
        start=$(date +%s.%N)
        # shellcheck disable=SC2086
        "$pr3" train --dataset "$datasets/$name" --out "$out/model" --preset quick --seed 1 ${PR3_TRAIN_FLAGS:-} \
            2>&1 | tee "$out/train.log"
        echo "$(date +%s.%N) - $start" | bc > "$out/train_wall_s.txt"
    fi
    "$pr3" eval --model "$out/model" --dataset "$datasets/$name" --split "$split" \
        --details "$out/details-$split.csv" | tee "$out/eval-$split.txt"
    "$pr3" eval --model "$out/model" --dataset "$datasets/$name" --split "$split" --no-align --json \
        --details "$out/details-network-$split.csv" > "$out/eval-network-$split.json"
    if [ -f "$out/model/heading.safetensors" ]; then
        # The network alone twice: with its heading stage (above) and PR3Net's pose alone.
        "$pr3" eval --model "$out/model" --dataset "$datasets/$name" --split "$split" --no-align --no-heading \
            --json --details "$out/details-cnn-$split.csv" > "$out/eval-cnn-$split.json"
    fi
    "$pr3" predict --model "$out/model" --images "$datasets/$name/$split"/*.jpg --out "$out/preds-$split.csv" \
        2> "$out/predict-doubts-$split.txt"
    python3 "$datasets/../tools/eval_poses.py" "$datasets/$name" "$out/preds-$split.csv" --split "$split" --json \
        | tee "$out/scorer-$split.json"
    runs+=("$name=$out/details-$split.csv,$out/details-network-$split.csv")
done
python3 "$repo/bench/pose_table.py" --split "$split" --datasets "$datasets" "${runs[@]}" | tee "$root/table-$split.md"
