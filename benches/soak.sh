#!/usr/bin/env bash
# Soak: the release server on the shipped default model held at one open-loop rate (70 % of the
# capacity benches/capacity.sh measured) for MINUTES one-minute steps; RSS of the server
# process is read from /proc/PID/status every 5 s besides the per-step scrape.
#   benches/soak.sh RATE [OUT_DIR]      (default target/bench-soak)
# Not run by CI. benches/soak_table.py OUT_DIR writes the per-minute table (OUT_DIR/table.md).
# Environment: ARANET_BIN, LOADTEST_BIN, MINUTES (12), STEP_S (60: seconds per "minute"), POINTS,
# WORKERS, SERVE_FLAGS, PROTOCOL.
set -euo pipefail
cd "$(dirname "$0")/.."
rate=${1:?usage: benches/soak.sh RATE [OUT_DIR]}
out=${2:-target/bench-soak}
bin=${ARANET_BIN:-target/release/aranet}
loadtest=${LOADTEST_BIN:-target/release/aranet-loadtest}
minutes=${MINUTES:-12}
step_s=${STEP_S:-60}
points=${POINTS:-2048}
workers=${WORKERS:-2}
serve_flags=${SERVE_FLAGS:---max-batch 8 --max-queue-delay-ms 5}
protocol=${PROTOCOL:-rest}
http=127.0.0.1:18480
grpc=127.0.0.1:18481
mkdir -p "$out"
# shellcheck source=benches/lib/server.sh
. benches/lib/server.sh
# shellcheck disable=SC2086 # the flags are words
start_server "$out" --workers "$workers" $serve_flags
echo "elapsed_s,rss_kib" > "$out/rss.csv"
start=$(date +%s)
(
  while kill -0 "$server" 2>/dev/null; do
    rss=$(awk '/^VmRSS:/ {print $2}' "/proc/$server/status" 2>/dev/null || true)
    [ -n "$rss" ] && echo "$(( $(date +%s) - start )),$rss" >> "$out/rss.csv"
    sleep 5
  done
) &
sampler=$!
load_target "$protocol"
rates=$(printf "$rate,%.0s" $(seq 1 "$minutes"))
"$loadtest" "${target[@]}" --rates "${rates%,}" --duration-s "$step_s" --points "$points" \
  --metrics "http://$http/metrics" --out "$out" > /dev/null
kill "$sampler" 2>/dev/null || true
stop_server "$out"
python3 benches/soak_table.py "$out" > "$out/table.md"
cat "$out/table.md"
