#!/usr/bin/env bash
# The service against the model directory it serves, side by side in one run (issue 19 item 2):
#   benches/service_vs_model.sh [OUT_DIR]      (default target/bench-service-vs-model)
# First `aranet bench --model models/aranet-rail --scan SCAN` at WORKERS workers: the batcher's
# inference call alone, then `--whole-request` (each request's pre- and post-processing around
# it, everything the service runs short of the transport). Then a fresh release `aranet serve`
# with the same workers, stepped through RATES by `aranet-loadtest` (open loop) with SCAN as a
# raw f32 body over REST, the same bytes over gRPC, and its points as a JSON body over REST.
# benches/service_table.py writes OUT_DIR/table.md. The load generator shares the cores.
# Needs `cargo build --release -p aranet -p aranet-loadtest`.
# Environment: ARANET_BIN, LOADTEST_BIN, SCAN, WORKERS, BATCH, RATES, DURATION_S.
set -euo pipefail
cd "$(dirname "$0")/.."
out=${1:-target/bench-service-vs-model}
bin=${ARANET_BIN:-target/release/aranet}
loadtest=${LOADTEST_BIN:-target/release/aranet-loadtest}
scan=${SCAN:-tests/fixtures/aranet-rail/coupler/partial.bin}
workers=${WORKERS:-2}
batch=${BATCH:-1,8}
rates=${RATES:-120,160,200,240,280,320}
duration=${DURATION_S:-8}
http=127.0.0.1:18680
grpc=127.0.0.1:18681
mkdir -p "$out"
nproc > "$out/cores.txt"

for mode in served whole; do
  extra=()
  [ "$mode" = whole ] && extra=(--whole-request)
  "$bin" bench --model models/aranet-rail --scan "$scan" --batch "$batch" --workers "$workers" \
    --reps 60 "${extra[@]}" --json "$out/bench-$mode.json" > /dev/null
done

python3 - "$scan" "$out/scan.json" <<'PY'
import json, struct, sys
raw = open(sys.argv[1], "rb").read()
xyz = struct.unpack(f"<{len(raw) // 4}f", raw)
points = [list(xyz[i:i + 3]) for i in range(0, len(xyz), 3)]
json.dump({"points": points}, open(sys.argv[2], "w"))
PY

# shellcheck source=benches/lib/server.sh
. benches/lib/server.sh
for body in rest-raw grpc-raw rest-json; do
  run="$out/$body"
  mkdir -p "$run"
  start_server "$run" --workers "$workers"
  case $body in
    rest-raw) target=(--target "http://$http" --body "$scan" --content-type application/octet-stream) ;;
    grpc-raw) target=(--target "http://$grpc" --protocol grpc --body "$scan" --content-type application/octet-stream) ;;
    rest-json) target=(--target "http://$http" --body "$out/scan.json" --content-type application/json) ;;
  esac
  /usr/bin/time -f '%U %S' -o "$run/loadtest-cpu.txt" \
    "$loadtest" "${target[@]}" --rates "$rates" --duration-s "$duration" \
    --metrics "http://$http/metrics" --out "$run" > /dev/null
  stop_server "$run"
done
python3 benches/service_table.py "$out" > "$out/table.md"
cat "$out/table.md"
