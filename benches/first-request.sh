#!/usr/bin/env bash
# First request after start: the release server's `timing_ms.inference` of its very first
# completion against the median of the next N (steady state), for the shipped model and the
# coupler fixture as a raw f32 body (issue 15: workers warm up before READY; goal ≤ 1.5×).
# Repeated RUNS times with a fresh server each.
#   benches/first-request.sh [RUNS] [N] [OUT_DIR]      (defaults 5, 30, target/bench-first)
# Not run by CI. Environment: ARANET_BIN.
set -euo pipefail
cd "$(dirname "$0")/.."
runs=${1:-5}
n=${2:-30}
out=${3:-target/bench-first}
bin=${ARANET_BIN:-target/release/aranet}
http=127.0.0.1:18495
grpc=127.0.0.1:18496
body=tests/fixtures/aranet-rail/coupler/partial.bin
mkdir -p "$out"
# shellcheck source=benches/lib/server.sh
. benches/lib/server.sh
inference() {
  curl -fsS -H 'content-type: application/octet-stream' --data-binary "@$body" \
    "http://$http/v1/complete" | python3 -c 'import json, sys; print(json.load(sys.stdin)["timing_ms"]["inference"])'
}
echo "run,first_ms,steady_median_ms,ratio" > "$out/first.csv"
for run in $(seq 1 "$runs"); do
  start_server "$out"
  first=$(inference)
  steady=$(for _ in $(seq 1 "$n"); do inference; done | sort -g | awk '{a[NR] = $1} END {print (NR % 2) ? a[(NR + 1) / 2] : (a[NR / 2] + a[NR / 2 + 1]) / 2}')
  stop_server "$out"
  awk -v r="$run" -v f="$first" -v s="$steady" 'BEGIN {printf "%s,%.2f,%.2f,%.2f\n", r, f, s, f / s}' >> "$out/first.csv"
done
cat "$out/first.csv"
