#!/usr/bin/env bash
# Training through the training service against `pr3 train`, on the same folder,
# seed and machine: the real training-service binary, the data set uploaded with
# the real grpcurl (scripts/upload-dataset), one job submitted and watched to its
# end; then `pr3 train` on the folder. Prints both wall times (the service's from
# SubmitJob to the job's end, registration included) and whether the weights'
# SHA-256 agree.
#
#   bench/training_service_vs_pr3_train.sh DATASET_DIR [SEED] [EXTRA pr3 train FLAGS...]
#
# EXTRA flags are --epochs N / --samples N / --no-ssf (mapped to the job's options).
set -euo pipefail
dataset=$1 seed=${2:-0}
shift $(( $# >= 2 ? 2 : 1 ))
repo=$(cd "$(dirname "$0")/.." && pwd)
target=${CARGO_TARGET_DIR:-$repo/target}
grpcurl=$repo/.venv-ur/grpcurl
work=$(mktemp -d)
trap 'kill $service 2>/dev/null || true; rm -rf "$work"' EXIT

options="\"seed\": $seed"
while [ $# -gt 0 ]; do
    case $1 in
        --epochs) options+=", \"epochs\": $2"; shift 2 ;;
        --samples) options+=", \"samplesPerEpoch\": $2"; shift 2 ;;
        --no-ssf) options+=", \"noSsf\": true"; shift ;;
        *) echo "unknown flag $1" >&2; exit 2 ;;
    esac
done
flags=()
[[ $options == *epochs* ]] && flags+=(--epochs "$(sed -n 's/.*"epochs": \([0-9]*\).*/\1/p' <<<"$options")")
[[ $options == *samplesPerEpoch* ]] && flags+=(--samples "$(sed -n 's/.*"samplesPerEpoch": \([0-9]*\).*/\1/p' <<<"$options")")
[[ $options == *noSsf* ]] && flags+=(--no-ssf)

PR3_STATE_DIR="$work/state" PR3_LOG=warn "$target/debug/training-service" --listen 127.0.0.1:0 > "$work/service.out" &
service=$!
for _ in $(seq 1 300); do
    address=$(sed -n 's/^training-service listening on //p' "$work/service.out")
    [ -n "$address" ] && "$grpcurl" -plaintext "$address" grpc.health.v1.Health/Check 2>/dev/null \
        | grep -q '"SERVING"' && break
    sleep 0.2
done
"$repo/scripts/upload-dataset" "$address" bench "$dataset" > /dev/null

start=$(date +%s.%N)
job=$("$grpcurl" -plaintext -d "{\"dataset\": \"bench\", \"options\": {$options}}" "$address" \
    pr3.v1.TrainingService/SubmitJob | sed -n 's/^  "id": "\(.*\)",$/\1/p')
"$grpcurl" -plaintext -d "{\"jobId\": \"$job\"}" "$address" pr3.v1.TrainingService/WatchJob > "$work/watch.json"
service_s=$(awk "BEGIN { print $(date +%s.%N) - $start }")
tail -c 2000 "$work/watch.json" | grep -q JOB_STATE_SUCCEEDED || { tail -c 2000 "$work/watch.json"; exit 1; }
service_sha=$(ls "$work/state/artifacts/models" | grep -v partial | head -n1)

start=$(date +%s.%N)
"$target/debug/pr3" train --dataset "$dataset" --out "$work/direct" --seed "$seed" "${flags[@]}" 2> "$work/train.err"
direct_s=$(awk "BEGIN { print $(date +%s.%N) - $start }")
direct_sha=$(sha256sum "$work/direct/model.safetensors" | cut -d' ' -f1)

printf 'service job: %.1f s (submit to SUCCEEDED)\npr3 train:   %.1f s\n' "$service_s" "$direct_s"
if [ "$service_sha" = "$direct_sha" ]; then
    echo "weights: equal (sha256 $direct_sha)"
else
    echo "weights: DIFFER (service $service_sha, pr3 train $direct_sha)"
    exit 1
fi
