#!/usr/bin/env bash
# Soak: the release server on the shipped default model held at one open-loop rate (70 % of the
# capacity benches/capacity.sh measured) for MINUTES one-minute steps; RSS of the server
# process is read from /proc/PID/status every 5 s besides the per-step scrape.
#   benches/soak.sh RATE [OUT_DIR]      (default target/bench-soak)
# Not run by CI. benches/soak_table.py OUT_DIR writes the per-minute table (OUT_DIR/table.md).
# Environment: ARANET_BIN, LOADTEST_BIN, MINUTES (12), POINTS, WORKERS, SERVE_FLAGS, PROTOCOL.
set -euo pipefail
cd "$(dirname "$0")/.."
rate=${1:?usage: benches/soak.sh RATE [OUT_DIR]}
out=${2:-target/bench-soak}
bin=${ARANET_BIN:-target/release/aranet}
loadtest=${LOADTEST_BIN:-target/release/aranet-loadtest}
minutes=${MINUTES:-12}
points=${POINTS:-2048}
workers=${WORKERS:-2}
serve_flags=${SERVE_FLAGS:---max-batch 8 --max-queue-delay-ms 5}
protocol=${PROTOCOL:-rest}
http=127.0.0.1:18480
grpc=127.0.0.1:18481
mkdir -p "$out"
echo "--workers $workers $serve_flags" > "$out/serve-flags.txt"
# shellcheck disable=SC2086 # the flags are words
"$bin" serve --models models --http "$http" --grpc "$grpc" --log-format json \
  --workers "$workers" $serve_flags > "$out/server.log" 2>&1 &
server=$!
for _ in $(seq 1 240); do
  curl -fsS "http://$http/readyz" >/dev/null 2>&1 && break
  sleep 0.5
done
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
case $protocol in
  rest) target=(--target "http://$http" --encoding json) ;;
  grpc) target=(--target "http://$grpc" --protocol grpc) ;;
esac
rates=$(printf "$rate,%.0s" $(seq 1 "$minutes"))
"$loadtest" "${target[@]}" --rates "${rates%,}" --duration-s 60 --points "$points" \
  --metrics "http://$http/metrics" --out "$out" > /dev/null
alive=1
kill -0 "$server" 2>/dev/null || alive=0
kill -TERM "$server"
status=0
wait "$server" || status=$?
kill "$sampler" 2>/dev/null || true
panics=$(grep -c 'panicked' "$out/server.log" || true)
printf '{"alive_after_load": %s, "exit_status": %s, "panics": %s}\n' \
  "$alive" "$status" "$panics" > "$out/server.json"
python3 benches/soak_table.py "$out" > "$out/table.md"
cat "$out/table.md"
