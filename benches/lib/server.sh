# Sourced by benches/capacity.sh and benches/soak.sh: one release `aranet serve --models models`
# on 127.0.0.1 at a time.
#   start_server DIR FLAGS…   starts it (log in DIR/server.log), waits for /readyz; sets $server
#   stop_server DIR           records whether it outlived the load, sends SIGTERM, waits, and
#                             writes DIR/server.json {alive_after_load, exit_status, panics,
#                             cpu_s: the server's CPU seconds, user + system, over its life}
#   process_ticks PID         the process's CPU (user + system) so far, in clock ticks
#   load_target PROTOCOL      sets $target to aranet-loadtest's target flags for rest or grpc
# Needs $bin, $http and $grpc.

start_server() {
  local dir=$1
  shift
  echo "$*" > "$dir/serve-flags.txt"
  "$bin" serve --models models --http "$http" --grpc "$grpc" --log-format json "$@" \
    > "$dir/server.log" 2>&1 &
  server=$!
  for _ in $(seq 1 240); do
    curl -fsS "http://$http/readyz" >/dev/null 2>&1 && return 0
    kill -0 "$server" 2>/dev/null || break
    sleep 0.5
  done
  echo "server did not become ready (see $dir/server.log)" >&2
  return 1
}

stop_server() {
  local dir=$1 alive=1 status=0 panics cpu_s=null ticks
  kill -0 "$server" 2>/dev/null || alive=0
  ticks=$(process_ticks "$server")
  [ -n "$ticks" ] && cpu_s=$(awk -v t="$ticks" -v hz="$(getconf CLK_TCK)" 'BEGIN {print t / hz}')
  kill -TERM "$server" 2>/dev/null || true
  wait "$server" || status=$?
  panics=$(grep -c 'panicked' "$dir/server.log" || true)
  printf '{"alive_after_load": %s, "exit_status": %s, "panics": %s, "cpu_s": %s}\n' \
    "$alive" "$status" "$panics" "$cpu_s" > "$dir/server.json"
}

# utime + stime of process $1 (fields 14 and 15 of /proc/PID/stat), in clock ticks; empty once
# it is gone.
process_ticks() {
  awk '{print $14 + $15}' "/proc/$1/stat" 2>/dev/null || true
}

load_target() {
  case $1 in
    rest) target=(--target "http://$http" --encoding json) ;;
    grpc) target=(--target "http://$grpc" --protocol grpc) ;;
    *) echo "unknown protocol $1" >&2; return 1 ;;
  esac
}
