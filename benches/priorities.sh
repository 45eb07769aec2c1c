#!/usr/bin/env bash
# Priority levels under load, side by side in one run on this machine:
#   benches/priorities.sh [OUT_DIR]      (default target/bench-priorities)
# One release `aranet serve --models models` (the shipped default model) at a time, offered two
# open-loop streams at once by `aranet-loadtest`: a scanner's batch at LOW_RATE req/s (above
# what one worker answers) and an operator's checks at HIGH_RATE req/s. Configurations:
#   one-level        both streams in one FIFO queue of 64 (priority ignored)
#   two-levels       the checks at level 1 (`?priority=1`, queue 8), the batch at level 2
#                    (queue 16), no aging
#   aging-short      the same with aging AGING_MS
#   aging-deep       aging AGING_MS with a batch queue of 64 (waits beyond the bound)
# The table gives each stream's answers, p50 and p99 (ms from the intended send time) and
# refusals. Needs `cargo build --release --bin aranet` and `cargo build --release -p aranet-loadtest`.
# Environment: ARANET_BIN, LOADTEST_BIN, LOW_RATE, HIGH_RATE, DURATION_S, WORKERS, AGING_MS.
set -euo pipefail
cd "$(dirname "$0")/.."
out=${1:-target/bench-priorities}
bin=${ARANET_BIN:-target/release/aranet}
loadtest=${LOADTEST_BIN:-target/release/aranet-loadtest}
low_rate=${LOW_RATE:-70}
high_rate=${HIGH_RATE:-5}
duration=${DURATION_S:-20}
workers=${WORKERS:-1}
aging=${AGING_MS:-300}
http=127.0.0.1:18490
grpc=127.0.0.1:18491
mkdir -p "$out"
nproc > "$out/cores.txt"

# shellcheck source=benches/lib/server.sh
. benches/lib/server.sh

run_pair() {
  local run=$1 low_path=$2 high_path=$3
  shift 3
  mkdir -p "$run/low" "$run/high"
  start_server "$run" --workers "$workers" --max-batch 8 "$@"
  "$loadtest" --target "http://$http" --path "$low_path" --rates "$low_rate" \
    --duration-s "$duration" --out "$run/low" > /dev/null &
  local low=$!
  "$loadtest" --target "http://$http" --path "$high_path" --rates "$high_rate" \
    --duration-s "$duration" --out "$run/high" > /dev/null
  wait "$low"
  stop_server "$run"
}

low="/v1/complete?priority=2"
high="/v1/complete?priority=1"
run_pair "$out/one-level" /v1/complete /v1/complete --max-queue 64
run_pair "$out/two-levels" "$low" "$high" --priority-levels 2 --priority-max-queue 8,16
run_pair "$out/aging-short" "$low" "$high" --priority-levels 2 --priority-max-queue 8,16 \
  --priority-aging-ms "$aging"
run_pair "$out/aging-deep" "$low" "$high" --priority-levels 2 --priority-max-queue 8,64 \
  --priority-aging-ms "$aging"

python3 - "$out" <<'PY' | tee "$out/table.md"
import json, sys
out = sys.argv[1]
print("| configuration | stream | offered req/s | ok | p50 ms | p99 ms | refused (429) |")
print("|---|---|---:|---:|---:|---:|---:|")
for config in ["one-level", "two-levels", "aging-short", "aging-deep"]:
    for stream in ["high", "low"]:
        step = json.load(open(f"{out}/{config}/{stream}/loadtest.json"))["steps"][0]
        lat = step["latency_ms"] or {}
        print(f"| {config} | {'checks' if stream == 'high' else 'batch'} | {step['offered_rps']:.0f} "
              f"| {step['ok']} | {lat.get('p50', float('nan')):.0f} | {lat.get('p99', float('nan')):.0f} "
              f"| {step['codes'].get('429', 0)} |")
PY
