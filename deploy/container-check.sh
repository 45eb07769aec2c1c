#!/usr/bin/env bash
# Builds the service's container image around a binary built on this host and runs it, with no
# registry pull and nothing compiled twice (docs/operations.md "Container"):
#   1. podman, debootstrap and runc from apt when missing;
#   2. a Debian base image of the host's release (its glibc runs the host's binary) made by
#      `debootstrap --variant=minbase` from the configured Debian mirror and `podman import`ed
#      as localhost/debian:<release>-slim (kept: a second run skips this);
#   3. the Dockerfile's `prebuilt` target from a context of the binary, models/ and the
#      healthcheck;
#   4. the image run with its ports published on 127.0.0.1: it must run as uid 10001, answer
#      /readyz and one completion of a fixture scan, and exit 0 on SIGTERM within the
#      service's 25 s shutdown grace.
# Prints the seconds each step took.
#   deploy/container-check.sh [BINARY]   # default target/release/aranet, else target/debug/aranet
set -euo pipefail
cd "$(dirname "$0")/.."

bin=${1:-}
if [ -z "$bin" ]; then
  for b in target/release/aranet target/debug/aranet; do
    [ -x "$b" ] && bin=$b && break
  done
fi
[ -x "${bin:-}" ] || { echo "no aranet binary (build it, or pass its path)" >&2; exit 1; }

missing=()
for tool in podman debootstrap runc; do command -v "$tool" >/dev/null || missing+=("$tool"); done
if [ ${#missing[@]} -gt 0 ]; then
  apt-get update -qq
  DEBIAN_FRONTEND=noninteractive apt-get install -y -qq "${missing[@]}" >/dev/null
fi

# This sandbox's cgroups are hybrid (crun refuses them) and it cannot raise limits: runc and
# explicit ulimits on every build and run.
limits=(--runtime runc --ulimit nofile=20000:20000 --ulimit nproc=4096:4096)
grace_s=25
work=$(mktemp -d)
name="aranet-check-$$"
cleanup() {
  podman rm -f "$name" >/dev/null 2>&1 || true
  rm -rf "$work"
}
trap cleanup EXIT
step_start=$SECONDS
step() { echo "== $1 ($((SECONDS - step_start)) s)"; step_start=$SECONDS; }

# shellcheck source=/dev/null
. /etc/os-release
release=${VERSION_CODENAME:?no VERSION_CODENAME in /etc/os-release}
base="localhost/debian:${release}-slim"
if ! podman image exists "$base"; then
  mirror=${DEBIAN_MIRROR:-$(awk '/^URIs:/ {print $2; exit}' /etc/apt/sources.list.d/debian.sources 2>/dev/null || true)}
  mirror=${mirror:-http://deb.debian.org/debian}
  debootstrap --variant=minbase "$release" "$work/root" "$mirror" >"$work/debootstrap.log" 2>&1 \
    || { tail -20 "$work/debootstrap.log" >&2; exit 1; }
  rm -rf "$work"/root/var/cache/apt/archives/*.deb "$work"/root/var/lib/apt/lists/*
  tar -C "$work/root" -c . | podman import --quiet - "$base" >/dev/null
  rm -rf "$work/root"
  step "base image $base from $mirror ($(podman image inspect --format '{{.Size}}' "$base") bytes)"
fi

ctx="$work/context"
mkdir -p "$ctx/deploy/docker"
cp "$bin" "$ctx/aranet"
cp -r models "$ctx/models"
cp deploy/docker/healthcheck "$ctx/deploy/docker/healthcheck"
podman build --quiet --format docker "${limits[@]}" --target prebuilt --build-arg "RUNTIME_BASE=$base" \
  -f Dockerfile -t localhost/aranet:check "$ctx" >/dev/null
step "image localhost/aranet:check ($(podman image inspect --format '{{.Size}}' localhost/aranet:check) bytes, binary $bin)"

free_port() { python3 -c 'import socket; s = socket.socket(); s.bind(("127.0.0.1", 0)); print(s.getsockname()[1])'; }
http_port=$(free_port)
ops_port=$(free_port)
# (podman's complaints that it cannot schedule the healthcheck without systemd kept apart)
podman run -d --name "$name" "${limits[@]}" \
  -p "127.0.0.1:$http_port:8080" -p "127.0.0.1:$ops_port:8081" localhost/aranet:check \
  >/dev/null 2>"$work/run.log" || { cat "$work/run.log" >&2; exit 1; }
for _ in $(seq 1 240); do
  curl -fs "http://127.0.0.1:$ops_port/readyz" >/dev/null 2>&1 && break
  [ "$(podman inspect --format '{{.State.Running}}' "$name")" = true ] \
    || { podman logs "$name" >&2; echo "the container exited before it was ready" >&2; exit 1; }
  sleep 0.5
done
curl -fs "http://127.0.0.1:$ops_port/readyz" >/dev/null \
  || { podman logs "$name" >&2; echo "not ready after 120 s" >&2; exit 1; }
step "ready on 127.0.0.1:$ops_port"

# The image's HEALTHCHECK, run once by hand (podman schedules it through systemd, absent here).
podman healthcheck run "$name" >/dev/null 2>&1 \
  || { echo "the image's HEALTHCHECK fails on a ready server" >&2; exit 1; }
uid=$(podman exec "$name" id -u)
[ "$uid" = 10001 ] || { echo "the service runs as uid $uid, not 10001" >&2; exit 1; }
answer=$(curl -fsS -H 'content-type: application/octet-stream' \
  --data-binary @tests/fixtures/aranet-rail/coupler/partial.bin "http://127.0.0.1:$http_port/v1/complete")
python3 - "$answer" <<'EOF'
import json, sys
a = json.loads(sys.argv[1])
assert a["model"] == "aranet-rail", a["model"]
predicted = sum(1 for s in a["source"] if s == 1)
assert predicted > 0 and len(a["points"]) == len(a["source"]), predicted
print(f"completion: {a['sampling']['input_points']} points in, {predicted} predicted")
EOF
step "healthcheck, and a completion through 127.0.0.1:$http_port as uid $uid"

start=$(date +%s.%N)
podman stop -t $((grace_s + 30)) "$name" >/dev/null 2>>"$work/run.log"
stopped=$(python3 -c "import time; print(f'{time.time() - $start:.1f}')")
code=$(podman inspect --format '{{.State.ExitCode}}' "$name")
[ "$code" = 0 ] || { podman logs "$name" >&2; echo "exit status $code on SIGTERM" >&2; exit 1; }
python3 -c "import sys; sys.exit(0 if $stopped <= $grace_s else 1)" \
  || { echo "SIGTERM took $stopped s, the grace is $grace_s s" >&2; exit 1; }
step "exit 0 on SIGTERM after $stopped s"
