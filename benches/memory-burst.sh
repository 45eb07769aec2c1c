#!/usr/bin/env bash
# The memory burst of issue 15 (docs/decisions.md D-serve-14): BODIES concurrent JSON bodies of
# POINTS points (each over the point limit) against the release server on models/, with the
# server's resident size sampled throughout, 1 s and 10 s after, and a normal completion's
# inference time warm and after a 5 s pause. One JSON line per run in OUT_DIR/results.jsonl.
#   benches/memory-burst.sh NAME [SERVE_FLAGS…]       (e.g. `budget --memory-budget-bytes 956301312`)
# Not run by CI. Environment: ARANET_BIN (target/release/aranet), BODIES (12), POINTS
# (7400000: 222 MB of JSON), OUT_DIR (target/bench-memory); MIMALLOC_PURGE_DELAY passes through.
set -euo pipefail
cd "$(dirname "$0")/.."
name=${1:?usage: benches/memory-burst.sh NAME [SERVE_FLAGS…]}
shift
bin=${ARANET_BIN:-target/release/aranet}
out=${OUT_DIR:-target/bench-memory}
http=127.0.0.1:18590
grpc=127.0.0.1:18591
mkdir -p "$out/$name"
# shellcheck source=benches/lib/server.sh
. benches/lib/server.sh
start_server "$out/$name" "$@"
result=$(python3 benches/python/memory_burst.py 127.0.0.1 18590 "$server" "${BODIES:-12}" \
  "${POINTS:-7400000}")
stop_server "$out/$name"
printf '{"name": "%s", "flags": "%s", "purge_delay": "%s", "result": %s}\n' "$name" "$*" \
  "${MIMALLOC_PURGE_DELAY:-}" "$result" | tee -a "$out/results.jsonl"
