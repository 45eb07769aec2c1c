#!/usr/bin/env bash
# Runs the fuzz targets (all, or those named) for SECONDS each, one after another, from their
# corpus (fuzz/corpus/<target>, kept out of git) and their seeds (fuzz/seeds/<target>, written
# by fuzz/seeds.py), and prints a Markdown row per target: executions, their rate, coverage,
# corpus size, peak RSS and the crash file if any (docs/fuzzing.md).
#   fuzz/run.sh 600                 # every target, 10 minutes each
#   fuzz/run.sh 60 rest_body ply    # two targets, a minute each
set -uo pipefail
cd "$(dirname "$0")"
secs=${1:?usage: fuzz/run.sh SECONDS [TARGET...]}
shift
export RUSTC_BOOTSTRAP=1
command -v cargo-fuzz >/dev/null || cargo install cargo-fuzz --locked
cargo fuzz build -O || exit 1
if [ $# -gt 0 ]; then targets=("$@"); else mapfile -t targets < <(cargo fuzz list); fi
mkdir -p logs
# The last value libFuzzer printed for final statistic $1 in log $2.
final_stat() { grep -o "$1: *[0-9]*" "$2" | tail -1 | grep -o '[0-9]*$'; }
echo "| target | seconds | executions | per second | coverage | corpus | peak RSS MB | crash |"
echo "|---|---:|---:|---:|---:|---:|---:|---|"
for t in "${targets[@]}"; do
  mkdir -p "corpus/$t"
  dirs=("corpus/$t")
  [ -d "seeds/$t" ] && dirs+=("seeds/$t")
  log="logs/$t.log"
  cargo fuzz run -O "$t" "${dirs[@]}" -- -max_total_time="$secs" -print_final_stats=1 \
    -rss_limit_mb=2048 >"$log" 2>&1
  status=$?
  execs=$(final_stat stat::number_of_executed_units "$log")
  done_line=$(grep -E '^#[0-9]+[[:space:]]+DONE' "$log" | tail -1)
  cov=$(grep -o 'cov: [0-9]*' <<<"$done_line" | grep -o '[0-9]*')
  corp=$(grep -o 'corp: [0-9]*' <<<"$done_line" | grep -o '[0-9]*')
  rss=$(final_stat stat::peak_rss_mb "$log")
  crash=$(grep -o 'Test unit written to [^ ]*' "$log" | head -1 | awk '{print $5}')
  [ "$status" -ne 0 ] && [ -z "$crash" ] && crash="exit $status (see fuzz/$log)"
  rate=$(( ${execs:-0} / (secs > 0 ? secs : 1) ))
  echo "| $t | $secs | ${execs:-?} | $rate | ${cov:-?} | ${corp:-?} | ${rss:-?} | ${crash:-none} |"
done
