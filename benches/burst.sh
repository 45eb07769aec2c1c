#!/usr/bin/env bash
# Burst: what a short overload leaves behind in the release server. Records the server's threads
# and RSS when ready, right after an open-loop burst of RATE req/s for SECONDS, and after IDLE_S
# idle seconds; with MIMALLOC_SHOW_STATS=1 in the environment the allocator's own counts (threads
# and heaps created) end up in OUT_DIR/server.log at exit.
#   benches/burst.sh RATE SECONDS [OUT_DIR]      (default target/bench-burst)
# Not run by CI. Environment: ARANET_BIN, LOADTEST_BIN, IDLE_S (60), POINTS, WORKERS, SERVE_FLAGS.
set -euo pipefail
cd "$(dirname "$0")/.."
rate=${1:?usage: benches/burst.sh RATE SECONDS [OUT_DIR]}
seconds=${2:?usage: benches/burst.sh RATE SECONDS [OUT_DIR]}
out=${3:-target/bench-burst}
bin=${ARANET_BIN:-target/release/aranet}
loadtest=${LOADTEST_BIN:-target/release/aranet-loadtest}
idle_s=${IDLE_S:-60}
points=${POINTS:-2048}
workers=${WORKERS:-2}
serve_flags=${SERVE_FLAGS:---max-batch 4 --max-queue-delay-ms 5}
http=127.0.0.1:18480
grpc=127.0.0.1:18481
mkdir -p "$out"
# shellcheck source=benches/lib/server.sh
. benches/lib/server.sh
# shellcheck disable=SC2086 # the flags are words
start_server "$out" --workers "$workers" $serve_flags
# "moment,threads,rss_kib" of the server now.
snapshot() {
  awk -v m="$1" '/^Threads:/ {t = $2} /^VmRSS:/ {r = $2} END {print m "," t "," r}' \
    "/proc/$server/status"
}
echo "moment,threads,rss_kib" > "$out/burst.csv"
snapshot ready >> "$out/burst.csv"
load_target rest
"$loadtest" "${target[@]}" --rates "$rate" --duration-s "$seconds" --points "$points" \
  --metrics "http://$http/metrics" --out "$out" > /dev/null
snapshot after_burst >> "$out/burst.csv"
sleep "$idle_s"
snapshot "after_${idle_s}s_idle" >> "$out/burst.csv"
stop_server "$out"
cat "$out/burst.csv"
