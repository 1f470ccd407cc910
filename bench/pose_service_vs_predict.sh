#!/usr/bin/env bash
# The pose service against `pr3 predict`, as an outside check would run it: the real
# pose-service binary with --model, driven by grpcurl only (no .proto files), one
# EstimatePose per image of IMAGES_DIR, each pose compared with what `pr3 predict`
# prints for the same model and image, and each outcome with predict's doubt.
#
#   bench/pose_service_vs_predict.sh MODEL_DIR IMAGES_DIR [N]
#
# Prints how many of the first N images (default: all) agree to the printed digits.
set -euo pipefail
model=$1 images=$2 n=${3:-100000}
repo=$(cd "$(dirname "$0")/.." && pwd)
target=${CARGO_TARGET_DIR:-$repo/target}
grpcurl=$repo/.venv-ur/grpcurl
work=$(mktemp -d)
trap 'kill $service 2>/dev/null || true; rm -rf "$work"' EXIT

mapfile -t files < <(find "$images" -maxdepth 1 \( -name '*.jpg' -o -name '*.png' \) | sort | head -n "$n")
"$target/debug/pr3" predict --model "$model" --images "${files[@]}" > "$work/predict.csv" 2> "$work/predict.err"

PR3_STATE_DIR="$work/state" PR3_LOG=warn "$target/debug/pose-service" --listen 127.0.0.1:0 \
    --model "m=$model" > "$work/service.out" &
service=$!
for _ in $(seq 1 300); do
    address=$(sed -n 's/^pose-service listening on //p' "$work/service.out")
    [ -n "$address" ] && "$grpcurl" -plaintext "$address" grpc.health.v1.Health/Check 2>/dev/null \
        | grep -q '"SERVING"' && break
    sleep 0.2
done

same=0 differ=0 outcome_mismatch=0
for file in "${files[@]}"; do
    name=$(basename "$file")
    answer=$(printf '{"model": "m", "image": {"data": "%s"}}' "$(base64 -w0 "$file")" \
        | "$grpcurl" -plaintext -d @ "$address" pr3.v1.PoseService/EstimatePose)
    ours=$(printf '%s' "$answer" | python3 -c '
import json, sys
a = json.load(sys.stdin); p = a.get("pose", {})
print("%s,%.4f,%.4f,%.4f %s" % (sys.argv[1], p.get("u", 0), p.get("v", 0), p.get("thetaDeg", 0), a["outcome"]))' "$name")
    row=$(grep "^$name," "$work/predict.csv")
    if [ "${ours% *}" = "$row" ]; then same=$((same + 1)); else differ=$((differ + 1)); echo "differs: $row vs ${ours% *}"; fi
    doubtful=no; grep -q "^$file:" "$work/predict.err" && doubtful=yes
    found=no; [ "${ours#* }" = OUTCOME_FOUND ] && found=yes
    if [ "$doubtful" = "$found" ]; then outcome_mismatch=$((outcome_mismatch + 1)); echo "outcome: $name ${ours#* } vs predict doubtful=$doubtful"; fi
done
echo "${#files[@]} images: $same poses equal to pr3 predict's printed digits, $differ differ; $outcome_mismatch outcomes disagree with predict's doubt"
kill -TERM $service; wait $service
