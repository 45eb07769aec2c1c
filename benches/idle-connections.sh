#!/usr/bin/env bash
# Idle connections: normal open-loop traffic (RATE req/s for SECONDS) against the release server,
# first alone, then with IDLE idle connections held open beside it (half plain TCP that never
# sends, half HTTP/1.1 keep-alive connections idle after one answer). Reports each run's p50/p99
# and the server's RSS and open connections (issue 15, docs/operations.md "Connections").
#   benches/idle-connections.sh RATE SECONDS [OUT_DIR]      (default target/bench-idle)
# Not run by CI. Environment: ARANET_BIN, LOADTEST_BIN, IDLE (10000), POINTS, WORKERS.
set -euo pipefail
cd "$(dirname "$0")/.."
rate=${1:?usage: benches/idle-connections.sh RATE SECONDS [OUT_DIR]}
seconds=${2:?usage: benches/idle-connections.sh RATE SECONDS [OUT_DIR]}
out=${3:-target/bench-idle}
bin=${ARANET_BIN:-target/release/aranet}
loadtest=${LOADTEST_BIN:-target/release/aranet-loadtest}
idle=${IDLE:-10000}
points=${POINTS:-2048}
workers=${WORKERS:-2}
http=127.0.0.1:18490
grpc=127.0.0.1:18491
mkdir -p "$out"
# The server and the holder each need one descriptor per idle connection and some to spare.
ulimit -n "$(ulimit -Hn)"
if [ "$(ulimit -n)" != unlimited ] && [ "$(ulimit -n)" -lt $((idle + 1024)) ]; then
  echo "open-file limit $(ulimit -n) is below IDLE + 1024" >&2
  exit 1
fi
# shellcheck source=benches/lib/server.sh
. benches/lib/server.sh
# The idle connections must outlive the run: timeouts above its length, a cap above their count.
start_server "$out" --workers "$workers" --max-batch 4 --max-queue-delay-ms 5 \
  --header-read-timeout-ms 600000 --idle-timeout-ms 600000 --max-connections $((idle + 1024))
load_target rest
rss() { awk '/^VmRSS:/ {print $2}' "/proc/$server/status"; }
open_conns() {
  curl -fsS "http://$http/metrics" | awk '/^aranet_connections_open\{listener="http"\}/ {print $2}'
}
run() {
  local name=$1
  "$loadtest" "${target[@]}" --rates "$rate" --duration-s "$seconds" --points "$points" \
    --metrics "http://$http/metrics" --out "$out/$name" > /dev/null
  python3 - "$out/$name/loadtest.json" "$name" "$(rss)" "$(open_conns)" <<'PY' >> "$out/idle.csv"
import json, sys
report = json.load(open(sys.argv[1]))
step = report["steps"][0]
lat = step['latency_ms']
print(f"{sys.argv[2]},{step['ok']},{lat['p50']:.1f},{lat['p99']:.1f},{int(sys.argv[3]) // 1024},{sys.argv[4]}")
PY
}
echo "run,ok,p50_ms,p99_ms,rss_mib,open_http_connections" > "$out/idle.csv"
echo "ready,,,,$(( $(rss) / 1024 )),$(open_conns)" >> "$out/idle.csv"
run alone
# Hold the idle connections in a helper until told to stop.
python3 - "$http" "$idle" "$out/holder.ready" <<'PY' &
import socket, sys, time, os
host, port = sys.argv[1].rsplit(":", 1)
n = int(sys.argv[2])
conns = []
for i in range(n):
    s = socket.create_connection((host, int(port)))
    if i % 2:
        s.sendall(b"GET /healthz HTTP/1.1\r\nHost: x\r\n\r\n")
    conns.append(s)
for s in conns[1::2]:
    s.recv(4096)
open(sys.argv[3], "w").close()
time.sleep(3600)
PY
holder=$!
for _ in $(seq 1 600); do [ -e "$out/holder.ready" ] && break; sleep 0.2; done
echo "held,,,,$(( $(rss) / 1024 )),$(open_conns)" >> "$out/idle.csv"
run "with_${idle}_idle"
kill "$holder" 2>/dev/null || true
wait "$holder" 2>/dev/null || true
rm -f "$out/holder.ready"
stop_server "$out"
cat "$out/idle.csv"
