#!/usr/bin/env bash
# Capacity of the release server on the shipped default model, REST and gRPC, batching on and
# off, in one run on this machine:
#   benches/capacity.sh [OUT_DIR]      (default target/bench-capacity)
# For each configuration in CONFIGS and each protocol, a fresh `aranet serve --models models`
# on 127.0.0.1 is stepped through RATES by `aranet-loadtest` (open loop, --metrics for the batch
# sizes and RSS), then sent SIGTERM; its exit status and any panic in its log are recorded.
# benches/capacity_table.py turns the reports into BENCHMARKS.md's tables (OUT_DIR/table.md).
# Needs `cargo build --release -p aranet -p aranet-loadtest`.
# Environment: ARANET_BIN, LOADTEST_BIN, RATES, DURATION_S (per step), POINTS, WORKERS,
# CONFIGS ("name=serve flags;…"), PROTOCOLS ("rest grpc").
set -euo pipefail
cd "$(dirname "$0")/.."
out=${1:-target/bench-capacity}
bin=${ARANET_BIN:-target/release/aranet}
loadtest=${LOADTEST_BIN:-target/release/aranet-loadtest}
rates=${RATES:-10,20,30,40,50,60,80,120}
duration=${DURATION_S:-15}
points=${POINTS:-2048}
workers=${WORKERS:-2}
configs=${CONFIGS:-batched=--max-batch 8 --max-queue-delay-ms 5;unbatched=--max-batch 1}
protocols=${PROTOCOLS:-rest grpc}
http=127.0.0.1:18480
grpc=127.0.0.1:18481
mkdir -p "$out"
nproc > "$out/cores.txt"

# shellcheck source=benches/lib/server.sh
. benches/lib/server.sh

IFS=';' read -r -a config_list <<< "$configs"
for entry in "${config_list[@]}"; do
  name=${entry%%=*}
  flags=${entry#*=}
  for protocol in $protocols; do
    run="$out/$name-$protocol"
    mkdir -p "$run"
    # shellcheck disable=SC2086 # the flags are words
    start_server "$run" --workers "$workers" $flags
    load_target "$protocol"
    cut -d' ' -f1-3 /proc/loadavg > "$run/load.txt"
    /usr/bin/time -f '%U %S' -o "$run/loadtest-cpu.txt" \
      "$loadtest" "${target[@]}" --rates "$rates" --duration-s "$duration" --points "$points" \
      --metrics "http://$http/metrics" --out "$run" > /dev/null
    cut -d' ' -f1-3 /proc/loadavg >> "$run/load.txt"
    stop_server "$run"
  done
done
python3 benches/capacity_table.py "$out" > "$out/table.md"
cat "$out/table.md"
