#!/usr/bin/env bash
# Soak: the release server on the shipped default model held at one open-loop rate (70 % of the
# capacity benches/capacity.sh measured) for MINUTES one-minute steps; RSS and CPU of the server
# process and the machine's busy and steal time are read from /proc every 5 s besides the
# per-step scrape of /metrics, and benches/lib/pause_probe.py (real-time priority) records how
# long the whole machine stopped running in each 5 s.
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
# Every 5 s: the server's RSS and CPU ticks, the whole machine's busy and steal ticks (from
# /proc/stat: busy = user + nice + system + irq + softirq) and the kernel's direct-compaction
# stalls (/proc/vmstat `compact_stall`: a fault on a huge-page region waiting for the kernel to
# defragment memory), so a latency spike can be told apart from other processes, the
# hypervisor, or the kernel's memory management taking the cores.
echo "elapsed_s,rss_kib,server_ticks,busy_ticks,steal_ticks,compact_stalls" > "$out/rss.csv"
start=$(date +%s)
(
  while kill -0 "$server" 2>/dev/null; do
    rss=$(awk '/^VmRSS:/ {print $2}' "/proc/$server/status" 2>/dev/null || true)
    ticks=$(process_ticks "$server")
    machine=$(awk '/^cpu / {print $2 + $3 + $4 + $7 + $8 "," $9}' /proc/stat)
    stalls=$(awk '$1 == "compact_stall" {print $2}' /proc/vmstat)
    [ -n "$rss" ] && [ -n "$ticks" ] &&
      echo "$(( $(date +%s) - start )),$rss,$ticks,$machine,${stalls:-0}" >> "$out/rss.csv"
    sleep 5
  done
) &
sampler=$!
# The pause probe, at real-time priority where allowed (root or CAP_SYS_NICE), else normal.
probe_s=$(( minutes * step_s + 10 ))
chrt -f 10 true 2>/dev/null && rt=(chrt -f 10) || rt=()
"${rt[@]}" python3 benches/lib/pause_probe.py "$probe_s" "$out/pauses.csv" &
probe=$!
echo "${rt[*]:-normal priority}" > "$out/probe-priority.txt"
load_target "$protocol"
rates=$(printf "$rate,%.0s" $(seq 1 "$minutes"))
"$loadtest" "${target[@]}" --rates "${rates%,}" --duration-s "$step_s" --points "$points" \
  --metrics "http://$http/metrics" --out "$out" > /dev/null
kill "$sampler" "$probe" 2>/dev/null || true
stop_server "$out"
python3 benches/soak_table.py "$out" > "$out/table.md"
cat "$out/table.md"
